//! The `optistep` command: outputs, determinism, and a clear error for every bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs the command in a scratch folder of its own, never in the repository (with no output
/// flags `run` writes `out/<scene>/` there).
fn optistep(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_optistep"))
        .args(args)
        .current_dir(scratch())
        .output()
        .unwrap()
}

fn scratch() -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("cwd");
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(dir: &Path, name: &str, text: &[u8]) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_string_lossy().into_owned()
}

const NETWORK: &str = r#"
gravity = [0.0, -9.81, 0.0]
[integrator]
method = "backward-euler"
dt = 0.01
steps = 20
[solver]
tolerance = 1e-7
[[nodes]]
position = [0.0, 0.0, 0.0]
mass = 1.0
fixed = true
[[nodes]]
position = [0.5, 0.0, 0.0]
velocity = [0.0, 0.0, 1.0]
mass = 0.5
[[nodes]]
position = [1.0, 0.1, 0.0]
mass = 0.5
[[springs]]
nodes = [0, 1]
stiffness = 200.0
[[springs]]
nodes = [1, 2]
stiffness = 200.0
rest_length = 0.4
"#;

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A failed command: non-zero exit, one line on stderr that starts with `error:` and contains
/// `needle`, and no panic.
fn assert_clear_error(o: &Output, needle: &str) {
    let e = stderr(o);
    assert!(!o.status.success(), "expected failure; stderr: {e}");
    assert!(!e.contains("panicked"), "panic: {e}");
    assert_eq!(e.trim_end().lines().count(), 1, "more than one line: {e}");
    assert!(
        e.starts_with("error: ") && e.contains(needle),
        "expected `{needle}` in: {e}"
    );
}

/// The README's first command leaves a picture to open: with no output flags, `run` writes
/// frames, states, stats, summary and preview to `out/<scene>/` and says where.
#[test]
fn default_scene_runs_and_writes_out_scene() {
    let d = dir("default-out");
    let o = Command::new(env!("CARGO_BIN_EXE_optistep"))
        .args(["run", "--steps", "3"])
        .current_dir(&d)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("3 steps of backward-euler"), "{out}");
    assert!(out.contains("wrote out/cloth"), "{out}");
    let run = d.join("out/cloth");
    for f in ["preview.png", "states.csv", "stats.csv", "summary.json"] {
        assert!(run.join(f).is_file(), "{f}");
    }
    assert_eq!(
        std::fs::read_to_string(run.join("stats.csv"))
            .unwrap()
            .lines()
            .count(),
        4
    );
    assert!(run.join("frames/frame_000003.obj").is_file());
}

/// Every name the library lists parses back to a method of that name.
#[test]
fn every_method_name_round_trips() {
    for name in optistep::integrator::Method::NAMES {
        let m = optistep::integrator::Method::from_name(name).unwrap();
        assert_eq!(m.name(), name);
        assert_eq!(optistep::integrator::Method::parse(name, "x").unwrap(), m);
    }
    assert!(optistep::integrator::Method::from_name("rk4").is_none());
}

#[test]
fn every_method_runs_a_hand_written_network_and_writes_states() {
    let d = dir("methods");
    let scene = write(&d, "net.toml", NETWORK.as_bytes());
    // Every name the library accepts, so a new method is exercised here automatically.
    for method in optistep::integrator::Method::NAMES {
        let states = d.join(format!("{method}.csv"));
        let o = optistep(&[
            "run",
            &scene,
            "--method",
            method,
            "--dt",
            "0.002",
            "--states",
            states.to_str().unwrap(),
            "--quiet",
        ]);
        assert!(o.status.success(), "{method}: {}", stderr(&o));
        let text = std::fs::read_to_string(&states).unwrap();
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some("step,time,node,x,y,z,vx,vy,vz"));
        let rows: Vec<Vec<f64>> = lines
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect();
        assert_eq!(rows.len(), 21 * 3, "{method}");
        // The fixed node never moves; the last row is step 20 at t = 0.04 s.
        assert!(rows
            .iter()
            .filter(|r| r[2] == 0.0)
            .all(|r| r[3] == 0.0 && r[4] == 0.0 && r[6] == 0.0));
        let last = rows.last().unwrap();
        assert_eq!(last[0], 20.0);
        assert!((last[1] - 0.04).abs() < 1e-12);
        assert!(rows.iter().flatten().all(|v| v.is_finite()));
    }
}

#[test]
fn runs_are_deterministic_to_the_byte() {
    let d = dir("determinism");
    let a = d.join("a.csv");
    let b = d.join("b.csv");
    for p in [&a, &b] {
        let o = optistep(&[
            "run",
            "cloth",
            "--steps",
            "10",
            "--resolution",
            "10",
            "--states",
            p.to_str().unwrap(),
            "--quiet",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

#[test]
fn out_dir_holds_frames_states_stats_and_summary() {
    let d = dir("outdir");
    let out = d.join("run");
    let o = optistep(&[
        "run",
        "chain",
        "--steps",
        "40",
        "--frames-every",
        "10",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let frames: Vec<_> = std::fs::read_dir(out.join("frames")).unwrap().collect();
    assert_eq!(frames.len(), 5); // steps 0, 10, 20, 30, 40
    let obj = std::fs::read_to_string(out.join("frames/frame_000040.obj")).unwrap();
    assert_eq!(obj.lines().filter(|l| l.starts_with("v ")).count(), 5);
    assert_eq!(obj.lines().filter(|l| l.starts_with("l ")).count(), 4);
    let stats = std::fs::read_to_string(out.join("stats.csv")).unwrap();
    assert_eq!(stats.lines().count(), 41);
    assert!(stats.lines().nth(1).unwrap().contains(",converged,"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps_completed"], 40);
    assert_eq!(summary["status"], "ok");
    assert!(std::fs::read_dir(&out).unwrap().all(|e| !e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .ends_with(".partial")));
    // A cloth frame is triangles.
    let out2 = d.join("cloth");
    let o = optistep(&[
        "run",
        "cloth",
        "--steps",
        "1",
        "--resolution",
        "4",
        "--out",
        out2.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success());
    let obj = std::fs::read_to_string(out2.join("frames/frame_000001.obj")).unwrap();
    assert_eq!(obj.lines().filter(|l| l.starts_with("f ")).count(), 18);
}

#[test]
fn scenes_and_derivative_check() {
    let o = optistep(&["scenes"]);
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("cloth") && s.contains("chain") && s.contains("bench-cloth"));
    let o = optistep(&["check-derivatives", "cloth", "--resolution", "6"]);
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{s}{}", stderr(&o));
    assert!(
        s.contains("springs") && s.contains("gravity") && s.contains(" ok"),
        "{s}"
    );
}

#[test]
fn bad_inputs_get_one_clear_line() {
    let d = dir("bad");
    let replace = |from: &str, to: &str| {
        assert!(NETWORK.contains(from));
        NETWORK.replacen(from, to, 1)
    };
    let cases: Vec<(String, &str)> = vec![
        (
            replace("method = \"backward-euler\"", "method = \"rk4\""),
            "integrator.method: unknown method `rk4`",
        ),
        (
            replace("tolerance = 1e-7", "line_search = \"wolfe\""),
            "solver.line_search: unknown line search `wolfe`",
        ),
        (
            replace("mass = 0.5", "mass = 0.0"),
            "nodes[1].mass: must be finite and > 0 kg",
        ),
        (replace("mass = 0.5", "mass = nan"), "nodes[1].mass"),
        (replace("mass = 0.5", "mass = -1.0"), "nodes[1].mass"),
        (
            replace("dt = 0.01", "dt = 0.0"),
            "integrator.dt: must be finite and > 0 s",
        ),
        (replace("dt = 0.01", "dt = inf"), "integrator.dt"),
        (
            replace("steps = 20", "steps = -3"),
            "integrator.steps: must be > 0",
        ),
        (
            replace("stiffness = 200.0", "stiffness = nan"),
            "springs[0].stiffness",
        ),
        (
            replace("stiffness = 200.0", "stiffness = -5.0"),
            "springs[0].stiffness: must be finite and >= 0",
        ),
        (
            replace("nodes = [0, 1]", "nodes = [0, 7]"),
            "springs[0].nodes: node 7 does not exist",
        ),
        (
            replace("nodes = [0, 1]", "nodes = [1, 1]"),
            "springs[0].nodes: uses node 1 twice",
        ),
        (replace("dt = 0.01", "dt = [0.01"), "line 6"),
        (
            replace("tolerance = 1e-7", "tolerence = 1e-7"),
            "unknown field `tolerence`",
        ),
        (
            NETWORK.replace("mass = 0.5", "mass = 0.5\nfixed = true"),
            "every node is fixed",
        ),
    ];
    for (i, (text, needle)) in cases.iter().enumerate() {
        let scene = write(&d, &format!("case{i}.toml"), text.as_bytes());
        assert_clear_error(&optistep(&["run", &scene, "--quiet"]), needle);
    }
    let scene = write(&d, "net.toml", NETWORK.as_bytes());
    assert_clear_error(
        &optistep(&["run", &scene, "--method", "rk4"]),
        "--method: unknown method `rk4`",
    );
    assert_clear_error(
        &optistep(&["run", &scene, "--line-search", "exact"]),
        "--line-search: unknown line search",
    );
    assert_clear_error(
        &optistep(&["run", &scene, "--dt", "-1"]),
        "--dt: must be finite and > 0",
    );
    assert_clear_error(&optistep(&["run", &scene, "--dt", "NaN"]), "--dt");
    assert_clear_error(
        &optistep(&["run", &scene, "--steps", "0"]),
        "--steps: must be > 0",
    );
    assert_clear_error(
        &optistep(&["run", &scene, "--tolerance", "0"]),
        "--tolerance",
    );
    assert_clear_error(
        &optistep(&["run", "/nonexistent/scene.toml"]),
        "cannot read /nonexistent/scene.toml",
    );
    let bad = write(&d, "bad-utf8.toml", b"name = \"\xff\xfe\"\n");
    assert_clear_error(&optistep(&["run", &bad]), "not valid UTF-8");
}

#[test]
fn a_failing_run_stops_cleanly_with_consistent_files() {
    let d = dir("failing");
    // One Newton iteration allowed, a tolerance it cannot meet, policy error: step 1 fails,
    // and so does its second attempt by the fallback; the message names both.
    let text = NETWORK.replace("tolerance = 1e-7", "tolerance = 1e-12\nmax_iterations = 1");
    let scene = write(&d, "unconverged.toml", text.as_bytes());
    let (states, stats) = (d.join("s.csv"), d.join("t.csv"));
    let o = optistep(&[
        "run",
        &scene,
        "--states",
        states.to_str().unwrap(),
        "--stats",
        stats.to_str().unwrap(),
    ]);
    assert_clear_error(
        &o,
        "step 1: Newton did not converge in 2 iterations (iteration cap of 1 reached with \
         `progressive`, after `adaptive` did not converge either)",
    );
    let s = std::fs::read_to_string(&states).unwrap();
    assert_eq!(s.lines().count(), 1 + 3, "only step 0 is complete");
    let t = std::fs::read_to_string(&stats).unwrap();
    let last = t.lines().last().unwrap();
    assert!(
        last.starts_with("1,") && last.contains(",failed,") && last.contains("did not converge"),
        "{last}"
    );

    // The same with accept: warnings, and every step is written and flagged.
    let text = text.replace(
        "max_iterations = 1",
        "max_iterations = 1\non_unconverged = \"accept\"",
    );
    let scene = write(&d, "accepted.toml", text.as_bytes());
    let o = optistep(&["run", &scene, "--stats", stats.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success());
    assert!(stderr(&o).contains("warning: step 1: accepted without convergence"));
    let t = std::fs::read_to_string(&stats).unwrap();
    assert_eq!(
        t.lines().filter(|l| l.contains(",unconverged,")).count(),
        20
    );

    // Forward Euler far above its stable step blows up: a message naming the step.
    let text = NETWORK.replace("stiffness = 200.0", "stiffness = 1e9");
    let scene = write(&d, "blowup.toml", text.as_bytes());
    let o = optistep(&[
        "run",
        &scene,
        "--method",
        "forward-euler",
        "--steps",
        "2000",
        "--states",
        states.to_str().unwrap(),
    ]);
    assert_clear_error(&o, "became non-finite");
    let e = stderr(&o);
    let step: usize = e
        .split("step ")
        .nth(1)
        .unwrap()
        .split(':')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let s = std::fs::read_to_string(&states).unwrap();
    assert_eq!(
        s.lines().count(),
        1 + 3 * step,
        "states hold steps 0..{} exactly",
        step - 1
    );
}

#[test]
fn study_commands_write_csv_and_plots() {
    let d = dir("study");
    let out = d.join("order");
    let o = optistep(&[
        "study",
        "order",
        "smooth-chain",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in [
        "order.csv",
        "order_slopes.csv",
        "order.svg",
        "order.png",
        "reference.csv",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let csv = std::fs::read_to_string(out.join("order.csv")).unwrap();
    assert_eq!(csv.lines().next(), Some("method,dt,error_final,host"));
    // Second run: the reference comes from the cache.
    let o = optistep(&[
        "study",
        "order",
        "smooth-chain",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("reference: cached"));
    let out = d.join("wp");
    let o = optistep(&[
        "study",
        "work-precision",
        "smooth-chain",
        "--methods",
        "backward-euler,implicit-midpoint",
        "--repeats",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(out.join("work_precision.csv")).unwrap();
    assert_eq!(csv.lines().next(), Some("method,dt,tolerance,line_search,error_final,error_l2,error_linf,seconds,newton_iterations,ls_evaluations,status,host"));
    assert_eq!(csv.lines().count(), 1 + 2 * 4);
    assert!(out.join("work_precision.png").exists() && out.join("work_precision.svg").exists());
    assert_clear_error(
        &optistep(&["study", "order", "smooth-chain", "--methods", "rk4"]),
        "--methods: unknown method `rk4`",
    );
    assert_clear_error(
        &optistep(&["study", "order", "smooth-chain", "--dts", "0.03"]),
        "does not divide",
    );
}

/// A small order study of the smooth chain: two steps, 0.4 s.
const ORDER_STUDY: [&str; 7] = [
    "study",
    "order",
    "smooth-chain",
    "--dts",
    "0.02,0.01",
    "--t-end",
    "0.4",
];

/// The rows of a CSV file, header first, each field as written.
fn table(path: &Path) -> Vec<Vec<String>> {
    optistep::io::parse_csv(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Runs `args` with `--shard i/3` for i = 1, 2, 3 and merges the shards.
fn three_shards_merged(args: &[&str], shards: &Path) {
    for i in 1..=3 {
        let shard = format!("{i}/3");
        let mut a = args.to_vec();
        a.extend(["--out", shards.to_str().unwrap(), "--shard", &shard]);
        let o = optistep(&a);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let o = optistep(&["study", "merge", shards.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// A study split three ways and merged gives the one-machine table and figure: the stability
/// suite (nothing timed) to the byte, the work-precision study in every column but `seconds`,
/// with the reference computed once for all shards in a shared cache.
#[test]
fn three_shards_merged_equal_the_unsharded_study() {
    let d = dir("shards");
    let stability = [
        "study",
        "stability",
        "--methods",
        "backward-euler,trapezoid,bdf2",
    ];
    let one = d.join("stability-one");
    let o = optistep(&[&stability[..], &["--out", one.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let shards = d.join("stability-shards");
    three_shards_merged(&[&stability[..], &["--jobs", "2"]].concat(), &shards);
    for f in ["stability.csv", "stability.svg"] {
        assert!(
            std::fs::read_to_string(one.join(f)).unwrap()
                == std::fs::read_to_string(shards.join(f)).unwrap(),
            "{f} differs"
        );
    }
    let cache = d.join("cache");
    let wp = [
        "study",
        "work-precision",
        "smooth-chain",
        "--methods",
        "backward-euler,implicit-midpoint",
        "--dts",
        "0.02,0.01",
        "--t-end",
        "0.4",
        "--repeats",
        "1",
        "--reference-cache",
        cache.to_str().unwrap(),
    ];
    let one = d.join("wp-one");
    let o = optistep(&[&wp[..], &["--out", one.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let shards = d.join("wp-shards");
    three_shards_merged(&wp, &shards);
    let (a, b) = (
        table(&one.join("work_precision.csv")),
        table(&shards.join("work_precision.csv")),
    );
    assert_eq!(a.len(), 1 + 4);
    let seconds = a[0].iter().position(|h| h == "seconds").unwrap();
    for (ra, rb) in a.iter().zip(&b) {
        for (c, (x, y)) in ra.iter().zip(rb).enumerate() {
            if c != seconds {
                assert_eq!(x, y, "column {}", a[0][c]);
            }
        }
    }
    // One reference for the five runs.
    assert_eq!(std::fs::read_dir(&cache).unwrap().count(), 1);
    assert!(shards.join("work_precision.png").exists());

    // Merging refuses what does not belong together, naming it.
    let order = d.join("order-shards");
    let o = optistep(
        &[
            &ORDER_STUDY[..],
            &["--out", order.to_str().unwrap(), "--shard", "1/3"],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let merge = |dirs: &[&Path]| {
        let mut a = vec!["study", "merge"];
        a.extend(dirs.iter().map(|p| p.to_str().unwrap()));
        optistep(&a)
    };
    assert_clear_error(
        &merge(&[&shards, &order]),
        "shards of different studies cannot be merged",
    );
    assert_clear_error(&merge(&[&order]), "shard 2/3 is missing");
    let other = d.join("wp-other");
    let o = optistep(
        &[
            &wp[..7],
            &[
                "--t-end",
                "0.2",
                "--repeats",
                "1",
                "--out",
                other.to_str().unwrap(),
                "--shard",
                "2/3",
            ],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::remove_file(shards.join("work_precision.shard-2-of-3.csv")).unwrap();
    assert_clear_error(
        &merge(&[&shards, &other]),
        "shards of different work-precision studies",
    );
    assert_clear_error(
        &optistep(&["study", "order", "smooth-chain", "--shard", "4/3"]),
        "--shard: expected i/n with 1 <= i <= n, got `4/3`",
    );
    assert_clear_error(
        &optistep(&["study", "line-search", "smooth-chain", "--shard", "1/2"]),
        "--shard: line-search compares the run times of its variants",
    );
    assert_clear_error(
        &optistep(&["study", "line-search", "smooth-chain", "--jobs", "2"]),
        "--jobs: line-search compares the run times",
    );
}

/// Arguments that would leave a study with nothing to measure or fit are refused by name: each
/// once wrote empty or NaN tables (or timed one run for none) and exited 0.
#[test]
fn a_study_with_nothing_to_measure_is_refused() {
    for (args, needle) in [
        (
            &["study", "line-search", "smooth-chain", "--study-steps", "0"][..],
            "--study-steps: must be > 0, got 0",
        ),
        (
            &["study", "work-precision", "smooth-chain", "--repeats", "0"][..],
            "--repeats: must be >= 1, got 0",
        ),
        (
            &["study", "order", "smooth-chain", "--dts", "0.04,0.02,0.04"][..],
            "--dts: h = 0.04 s appears twice",
        ),
        (
            &["study", "order", "smooth-chain", "--dts", "0.04"][..],
            "--dts: an order study fits a slope through at least two steps h, got 1",
        ),
    ] {
        assert_clear_error(&optistep(args), needle);
    }
}

/// Shards started together, as a job array starts them, all compute the missing reference and
/// finish together: each writes it under its own temporary name and renames it whole, so the
/// cache ends with one complete reference and no temporary, and the merge has every point.
#[test]
fn shards_started_together_share_one_reference() {
    let d = dir("shards-together");
    let shard = |out: &str, i: usize| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_optistep"));
        c.args(ORDER_STUDY)
            .arg("--out")
            .arg(d.join(out))
            .arg("--reference-cache")
            .arg(d.join(format!("{out}-cache")))
            .args(["--shard", &format!("{i}/3")])
            .current_dir(scratch())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped());
        c
    };
    // All three at once.
    let running: Vec<_> = (1..=3)
        .map(|i| shard("together", i).spawn().unwrap())
        .collect();
    for child in running {
        let o = child.wait_with_output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let names: Vec<String> = std::fs::read_dir(d.join("together-cache"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
    assert!(names[0].starts_with("reference-") && names[0].ends_with(".csv"));
    // One after another.
    for i in 1..=3 {
        let o = shard("in-turn", i).output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
    }
    for out in ["together", "in-turn"] {
        let o = optistep(&["study", "merge", d.join(out).to_str().unwrap()]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let merged = table(&d.join("together/order.csv"));
    assert_eq!(merged.len(), 1 + 2 * 6);
    assert_eq!(merged, table(&d.join("in-turn/order.csv")));
}

#[test]
fn out_dir_gets_a_preview_and_optionally_a_gif() {
    let d = dir("preview");
    let out = d.join("ground");
    let o = optistep(&[
        "run",
        "cloth-ground",
        "--resolution",
        "8",
        "--steps",
        "30",
        "--gif",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let png = std::fs::read(out.join("preview.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let gif = std::fs::read(out.join("animation.gif")).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
    // A spring network gets a preview too (lines and dots).
    let out = d.join("chain");
    let o = optistep(&[
        "run",
        "chain",
        "--steps",
        "5",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("preview.png").exists());
}

#[test]
fn contact_runs_report_their_closest_approach() {
    let d = dir("closest");
    let out = d.join("ground");
    let o = optistep(&[
        "run",
        "cloth-ground",
        "--resolution",
        "8",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("closest approach to a collider: "));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let closest = summary["closest_collider_distance"].as_f64().unwrap();
    let dhat = summary["contact_distance"].as_f64().unwrap();
    // The cloth lands: inside the barrier's range, never through the ground.
    assert!(closest > 0.0 && closest < dhat, "{closest:e}");
}

/// `optistep scenes | head -1`: a reader that goes away is not a crash.
#[test]
fn a_closed_stdout_is_not_a_panic() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_optistep"))
        .arg("scenes")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // close the read end before the child writes
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// `optistep run bench-cloth --resolution N --steps S [extra…] --stats FILE`: the stats file's
/// header and rows, each field as written.
fn bench_cloth_stats(
    name: &str,
    n: usize,
    steps: usize,
    extra: &[&str],
) -> (Vec<String>, Vec<Vec<String>>) {
    let stats = dir(name).join("stats.csv");
    let (n, steps) = (n.to_string(), steps.to_string());
    let mut args = vec!["run", "bench-cloth", "--resolution", &n, "--steps", &steps];
    args.extend_from_slice(extra);
    args.extend(["--stats", stats.to_str().unwrap(), "--quiet"]);
    let o = optistep(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&stats).unwrap();
    let mut lines = text
        .lines()
        .map(|l| l.split(',').map(String::from).collect::<Vec<_>>());
    let header = lines.next().unwrap();
    (header, lines.collect())
}

/// The stage times of every step are disjoint: assembly + factorisation + solve + line search
/// never exceed the step's total (the symbolic analysis of step 1 counts once).
#[test]
fn stage_times_never_exceed_the_total() {
    let (header, rows) = bench_cloth_stats("stages", 24, 4, &[]);
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let stages = [
        "assembly_ms",
        "factorization_ms",
        "solve_ms",
        "line_search_ms",
    ]
    .map(col);
    let total = col("total_ms");
    for row in &rows {
        let f: Vec<f64> = row.iter().map(|v| v.parse().unwrap_or(f64::NAN)).collect();
        let sum: f64 = stages.iter().map(|&c| f[c]).sum();
        // Each field is printed to 1e-4 ms.
        assert!(
            sum <= f[total] + 4e-4,
            "stages {sum} ms > total {} ms: {row:?}",
            f[total]
        );
    }
    assert_eq!(rows.len(), 4);
}

/// A study must not reuse a reference computed for another scene: editing any term changes
/// the cache key, renaming the scene does not.
#[test]
fn an_edited_scene_gets_a_fresh_reference() {
    let d = dir("stale-reference");
    let out = d.join("order");
    let base = optistep::scene::builtin("smooth-chain").unwrap();
    let scene = write(&d, "chain.toml", base.as_bytes());
    let run = |scene: &str| {
        let o = optistep(&[
            "study",
            "order",
            scene,
            "--methods",
            "backward-euler",
            "--dts",
            "0.02,0.01",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    assert!(!run(&scene).contains("reference: cached"));
    assert!(run(&scene).contains("reference: cached"));
    let damped = write(
        &d,
        "chain.toml",
        format!("{base}\n[damping]\nmass = 0.5\n").as_bytes(),
    );
    assert!(
        !run(&damped).contains("reference: cached"),
        "damping edited"
    );
    let renamed = write(
        &d,
        "chain.toml",
        format!("{base}\n[damping]\nmass = 0.5\n")
            .replace("name = \"smooth-chain\"", "name = \"other\"")
            .as_bytes(),
    );
    assert!(run(&renamed).contains("reference: cached"), "renamed only");
}

/// The line-search study's per-iteration table keeps the guard's estimate of the exact Newton
/// step (`newton_estimate`, empty where none was needed), so a step that went on past a
/// passed step-size test shows why. The case of `tests/solver.rs`'s guard test (benchmark
/// cloth at N = 16, trust region with forcing term 0.1 and the f64 exact preconditioner),
/// through the command: an iteration whose residual passes and whose estimate does not is
/// never its step's last, at least one such exists, and every step ends with its estimate (if
/// any) below the tolerance.
#[test]
fn the_line_search_table_shows_where_the_newton_estimate_refused_a_test() {
    let d = dir("estimate-column");
    let o = optistep(&[
        "study",
        "line-search",
        "bench-cloth",
        "--resolution",
        "16",
        "--hessians",
        "trust-region",
        "--line-searches",
        "robust-armijo",
        "--study-steps",
        "20",
        "--inner-tolerance",
        "0.1",
        "--preconditioner",
        "exact",
        "--preconditioner-precision",
        "double",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(d.join("line_search.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (step, residual, estimate) = (col("step"), col("step_residual"), col("newton_estimate"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let tol = 1e-5; // bench-cloth's tolerance
    let mut refused = 0;
    for (k, r) in rows.iter().enumerate() {
        let last = rows.get(k + 1).map_or(true, |n| n[step] != r[step]);
        let e: Option<f64> = (!r[estimate].is_empty()).then(|| r[estimate].parse().unwrap());
        let passed = r[residual].parse::<f64>().unwrap() < tol;
        if passed && e.is_some_and(|e| e >= tol) {
            assert!(!last, "step {} ended on a refused test", r[step]);
            refused += 1;
        }
        if last {
            assert!(passed && e.map_or(true, |e| e < tol), "step {}", r[step]);
        }
    }
    assert!(refused > 0, "no refused test in the table");
}

/// The line-search study crosses strategies and line searches under one scene's settings: a
/// non-monotone weight is kept on the row where it acts (`adaptive`, `robust-armijo`) and
/// dropped from the others, which the settings' own check would refuse — every row runs.
#[test]
fn the_line_search_study_keeps_the_nonmonotone_weight_only_where_it_acts() {
    let d = dir("nonmonotone-study");
    let o = optistep(&[
        "study",
        "line-search",
        "chain",
        "--nonmonotone",
        "0.85",
        "--hessians",
        "adaptive,exact",
        "--line-searches",
        "robust-armijo,backtracking",
        "--study-steps",
        "2",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout);
    let rows: Vec<&str> = table
        .lines()
        .filter(|l| l.contains(" / ") && !l.starts_with("line search"))
        .collect();
    assert_eq!(rows.len(), 4, "{table}");
    for row in rows {
        assert!(row.trim_end().ends_with(" ok"), "{row}");
    }
}

/// `--methods a,b` runs every method given, in the line-search and tolerance studies too.
#[test]
fn single_rule_studies_run_every_method_given() {
    let d = dir("methods-list");
    let out = d.join("ls");
    let o = optistep(&[
        "study",
        "line-search",
        "smooth-chain",
        "--methods",
        "backward-euler,bdf2",
        "--study-steps",
        "3",
        "--line-searches",
        "robust-armijo,none",
        "--hessians",
        "adaptive",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(out.join("line_search_steps.csv")).unwrap();
    let mut seen = std::collections::BTreeSet::new();
    for l in csv.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        seen.insert((f[0].to_string(), f[1].to_string(), f[2].to_string()));
    }
    let expected: std::collections::BTreeSet<_> = [
        ("backward-euler", "none"),
        ("backward-euler", "robust-armijo"),
        ("bdf2", "none"),
        ("bdf2", "robust-armijo"),
    ]
    .into_iter()
    .map(|(m, l)| (m.to_string(), l.to_string(), "adaptive".to_string()))
    .collect();
    assert_eq!(seen, expected);
    assert_eq!(csv.lines().count(), 1 + 4 * 3);
    let out = d.join("tol");
    let o = optistep(&[
        "study",
        "tolerance",
        "smooth-chain",
        "--methods",
        "backward-euler,trapezoid",
        "--repeats",
        "1",
        "--t-end",
        "0.2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(out.join("tolerance.csv")).unwrap();
    let methods: std::collections::BTreeSet<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(
        methods,
        ["backward-euler", "trapezoid"].into_iter().collect()
    );
    assert_clear_error(
        &optistep(&[
            "study",
            "line-search",
            "smooth-chain",
            "--hessians",
            "dense",
        ]),
        "--hessians: unknown Hessian strategy `dense`",
    );
}

/// Output files that are not regular files are written in place, never replaced: a FIFO stays
/// a FIFO and gets the rows, a symlink stays a link to the file it names, `-` is stdout; and a
/// write that fails is an error naming the file.
#[test]
fn special_output_files_are_written_in_place() {
    let d = dir("special");
    // A FIFO, read by a second process.
    let fifo = d.join("stats.fifo");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read_to_string(fifo).unwrap())
    };
    let o = optistep(&[
        "run",
        "chain",
        "--steps",
        "5",
        "--stats",
        fifo.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let got = reader.join().unwrap();
    assert_eq!(got.lines().count(), 6, "{got}");
    use std::os::unix::fs::FileTypeExt;
    assert!(std::fs::symlink_metadata(&fifo)
        .unwrap()
        .file_type()
        .is_fifo());

    // A symlink to a regular file: the file is replaced, the link kept.
    let real = d.join("real.csv");
    std::fs::write(&real, "old").unwrap();
    let link = d.join("link.csv");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    let o = optistep(&[
        "run",
        "chain",
        "--steps",
        "2",
        "--states",
        link.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert_eq!(
        std::fs::read_to_string(&real).unwrap().lines().count(),
        1 + 3 * 5
    );

    // `-`: the CSV on stdout, the summary on stderr.
    let o = optistep(&["run", "chain", "--steps", "2", "--states", "-"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.starts_with("step,time,node"), "{out}");
    assert_eq!(out.lines().count(), 1 + 3 * 5);
    assert!(stderr(&o).contains("2 steps of implicit-midpoint"));
    assert_clear_error(
        &optistep(&["run", "chain", "--states", "-", "--stats", "-"]),
        "cannot both go to standard output",
    );

    // A reader that goes away: the write fails, and the error names the file.
    let fifo = d.join("short.fifo");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            use std::io::Read;
            let mut f = std::fs::File::open(fifo).unwrap();
            let mut buf = [0u8; 64];
            let _ = f.read(&mut buf);
        })
    };
    let o = optistep(&[
        "run",
        "chain",
        "--steps",
        "300",
        "--states",
        fifo.to_str().unwrap(),
        "--quiet",
    ]);
    reader.join().unwrap();
    assert_clear_error(&o, &format!("cannot write {}", fifo.display()));
}

/// A refused value at either end of the range is quoted as the user would write it: `f64`'s
/// `Display` writes 1e-300 as a 302-character decimal, so each message goes through
/// `io::Num`. Flags and scene keys, one line each.
#[test]
fn refused_values_are_quoted_compactly_at_both_ends_of_the_range() {
    for (args, needle) in [
        (
            &["--dt", "1e-300"][..],
            "--dt: must be at least 1e-150 s (the inertia divides by h²), got 1e-300",
        ),
        (
            &["--dt=-1e300"],
            "--dt: must be finite and > 0 s, got -1e300",
        ),
        (
            &["--tolerance=-1e-300"],
            "--tolerance: must be finite and > 0 m/s, got -1e-300",
        ),
        (
            &["--max-step=-1e300"],
            "--max-step: must be finite and > 0 m, got -1e300",
        ),
        (
            &["--inner-tolerance", "1e300"],
            "--inner-tolerance: must be in (0, 0.1] (the largest forcing term), got 1e300",
        ),
        (
            &["--method", "newmark", "--beta", "1e300"],
            "--beta: must be in (0, 0.5], got 1e300",
        ),
    ] {
        let mut a = vec!["run", "chain"];
        a.extend_from_slice(args);
        assert_clear_error(&optistep(&a), needle);
    }
    let d = dir("compact-values");
    let cloth = "[cloth]\nresolution = 4\nsize = 1.0\nmass = 0.1\n";
    for (text, needle) in [
        (
            "[cloth]\nresolution = 4\nsize = 1e300\n".to_string(),
            "cloth.size: must be in [1e-50, 1e50] m, got 1e300",
        ),
        (
            "[cloth]\nresolution = 4\nmass = -1e-300\n".to_string(),
            "cloth.mass: must be finite and > 0, got -1e-300",
        ),
        (
            format!("{cloth}[contact]\ndistance = -1e300\n"),
            "contact.distance: must be finite and > 0 m, got -1e300",
        ),
        (
            format!("{cloth}[[colliders]]\nkind = \"sphere\"\ncenter = [0.0, 0.0, 0.0]\nradius = -1e-300\n"),
            "colliders[0].radius: must be finite and > 0 m, got -1e-300",
        ),
    ] {
        let scene = write(&d, "scene.toml", text.as_bytes());
        assert_clear_error(&optistep(&["run", &scene]), needle);
    }
}

/// Every `[integrator]` and `[solver]` key has a flag, checked by the scene's own validation:
/// a bad value is an error naming the flag.
#[test]
fn every_setting_has_a_validated_flag() {
    for (flag, value, needle) in [
        ("--method", "rk4", "--method: unknown method `rk4`"),
        ("--dt", "-1", "--dt: must be finite and > 0 s, got -1"),
        ("--steps", "-3", "--steps: must be > 0, got -3"),
        (
            "--line-search",
            "wolfe",
            "--line-search: unknown line search",
        ),
        (
            "--tolerance",
            "0",
            "--tolerance: must be finite and > 0 m/s",
        ),
        (
            "--gradient-tolerance",
            "-1",
            "--gradient-tolerance: must be finite and >= 0",
        ),
        (
            "--max-iterations",
            "0",
            "--max-iterations: must be > 0, got 0",
        ),
        (
            "--hessian",
            "dense",
            "--hessian: unknown Hessian strategy `dense`",
        ),
        (
            "--on-unconverged",
            "retry",
            "--on-unconverged: unknown policy `retry`",
        ),
        (
            "--fallback",
            "dense",
            "--fallback: unknown fallback strategy `dense` (expected one of: none, projected",
        ),
        (
            "--saddles",
            "ignore",
            "--saddles: unknown policy `ignore` (expected one of: escape, accept)",
        ),
        ("--max-step", "0", "--max-step: must be finite and > 0 m"),
        (
            "--initial-guess",
            "zero",
            "--initial-guess: unknown initial guess `zero`",
        ),
        ("--threads", "-2", "--threads: must be >= 0"),
        ("--refactor-after", "0", "--refactor-after: must be > 0"),
        (
            "--inner-tolerance",
            "0.5",
            "--inner-tolerance: must be in (0, 0.1] (the largest forcing term), got 0.5",
        ),
        ("--filter", "round", "--filter: unknown filter `round`"),
        ("--warm-start", "-1", "--warm-start: must be >= 0"),
        (
            "--trust-region-after",
            "-1",
            "--trust-region-after: must be >= 0",
        ),
        (
            "--nonmonotone",
            "1.5",
            "--nonmonotone: the weight of the non-monotone average must be in [0, 1], got 1.5",
        ),
        (
            "--nonmonotone",
            "NaN",
            "--nonmonotone: the weight of the non-monotone average must be in [0, 1], got NaN",
        ),
        (
            "--preconditioner",
            "ilu",
            "--preconditioner: unknown preconditioner `ilu`",
        ),
        (
            "--preconditioner-precision",
            "half",
            "--preconditioner-precision: unknown precision `half`",
        ),
        (
            "--ordering",
            "metis",
            "--ordering: unknown ordering `metis`",
        ),
    ] {
        assert_clear_error(&optistep(&["run", "chain", flag, value]), needle);
    }
    assert_clear_error(
        &optistep(&[
            "run",
            "chain",
            "--hessian",
            "exact",
            "--trust-region-after",
            "3",
        ]),
        "--trust-region-after: hands `adaptive` over to the trust region; it does nothing with hessian = \"exact\"",
    );
    // `project` is `adaptive`'s: another strategy cannot take the projected Hessian in place
    // of a modification.
    assert_clear_error(
        &optistep(&[
            "run",
            "chain",
            "--hessian",
            "exact",
            "--modification",
            "project",
        ]),
        "--modification: \"project\" takes the projected Hessian where `adaptive` would modify \
         the exact one; hessian = \"exact\" cannot (use \"shift\" or \"modified-cholesky\")",
    );
    // A non-monotone weight that could never act, like a hand-over without `adaptive`.
    for (flag, value, with) in [
        ("--hessian", "exact", "hessian = \"exact\""),
        (
            "--trust-region-after",
            "0",
            "trust_region_after = 0 (no trust region to hand a step back)",
        ),
        (
            "--line-search",
            "backtracking",
            "line_search = \"backtracking\"",
        ),
    ] {
        assert_clear_error(
            &optistep(&["run", "chain", flag, value, "--nonmonotone", "0.85"]),
            &format!(
                "--nonmonotone: acts in the robust-armijo tail `adaptive`'s stalled trust \
                 region hands back; it does nothing with {with}"
            ),
        );
    }
    assert_clear_error(
        &optistep(&["run", "chain", "--method", "newmark", "--beta", "0.7"]),
        "--beta: must be in (0, 0.5], got 0.7",
    );
    assert_clear_error(
        &optistep(&["run", "chain", "--gamma", "0.7"]),
        "--gamma: beta/theta/gamma apply only to newmark and family",
    );
    // And the good values take effect.
    let o = optistep(&[
        "run",
        "chain",
        "--steps",
        "2",
        "--method",
        "family",
        "--beta",
        "0.6",
        "--theta",
        "0.7",
        "--gamma",
        "0.8",
        "--max-iterations",
        "30",
        "--initial-guess",
        "previous",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("family(beta=0.6, theta=0.7, gamma=0.8)"));
}

/// SIGINT or SIGTERM in the middle of a run: the step in progress finishes, every file is
/// complete up to it (states, stats, summary with status `interrupted`, preview), nothing is
/// left half-written, and the exit code is 128 + the signal.
#[test]
fn a_signal_keeps_what_was_computed() {
    for (signal, code) in [("INT", 130), ("TERM", 143)] {
        let d = dir(&format!("signal-{signal}"));
        let out = d.join("run");
        let mut child = Command::new(env!("CARGO_BIN_EXE_optistep"))
            .args([
                "run",
                "cloth-sphere",
                "--resolution",
                "16",
                "--steps",
                "2000",
                "--out",
                out.to_str().unwrap(),
                "--quiet",
            ])
            .current_dir(&d)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // The rows are flushed as each step completes: wait for three of them.
        let partial = out.join(format!(".stats.csv.{}.partial", child.id()));
        let start = std::time::Instant::now();
        while std::fs::read_to_string(&partial).map_or(0, |t| t.lines().count()) < 4 {
            assert!(start.elapsed().as_secs() < 60, "no rows appeared");
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let killed = Command::new("kill")
            .args([&format!("-{signal}"), &child.id().to_string()])
            .status()
            .unwrap();
        assert!(killed.success());
        let status = child.wait().unwrap();
        let mut err = String::new();
        use std::io::Read;
        child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut err)
            .unwrap();
        assert_eq!(status.code(), Some(code), "{err}");
        assert!(
            err.contains(&format!("interrupted by SIG{signal}")),
            "{err}"
        );
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(summary["status"], "interrupted");
        let steps = summary["steps_completed"].as_u64().unwrap() as usize;
        assert!((3..2000).contains(&steps), "{steps}");
        let states = std::fs::read_to_string(out.join("states.csv")).unwrap();
        assert_eq!(states.lines().count(), 1 + 256 * (steps + 1));
        let stats = std::fs::read_to_string(out.join("stats.csv")).unwrap();
        assert_eq!(stats.lines().count(), 1 + steps);
        assert!(out.join("preview.png").is_file());
        assert!(std::fs::read_dir(&out).unwrap().all(|e| !e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .contains("partial")));
    }
}

/// `stats.csv` writes every counter of the library's [`StepStats`] under its field name: each
/// column equals the count of an in-process run of the same scene (counts are deterministic).
/// The trust region makes factorisations, solves and inner iterations all differ.
#[test]
fn stats_columns_are_the_librarys_counters() {
    let (header, rows) = bench_cloth_stats("stats-columns", 16, 3, &["--hessian", "trust-region"]);
    assert_eq!(rows.len(), 3);

    let mut scene = optistep::scene::Scene::builtin("bench-cloth")
        .unwrap()
        .unwrap();
    scene.set_resolution(16).unwrap();
    scene.solver.hessian = optistep::solver::HessianStrategy::TrustRegion;
    let mut sim = scene.simulation().unwrap();
    let mut factorizations = 0;
    for row in &rows {
        let s = sim.step().unwrap();
        assert!(s.inner_iterations > 0);
        for (name, n) in s.counts() {
            let c = header.iter().position(|h| h == name).expect(name);
            assert_eq!(row[c], n.to_string(), "step {} column {name}", s.step);
        }
        for (name, _) in s.timings.stages() {
            assert!(header.contains(&format!("{name}_ms")), "{name}_ms");
        }
        // What the names mean: every CG iteration applies the preconditioner once.
        let get = |name: &str| -> usize {
            row[header.iter().position(|h| *h == name).unwrap()]
                .parse()
                .unwrap()
        };
        assert!(get("solves") >= get("inner_iterations"));
        factorizations += get("numeric_factorizations");
    }
    assert!(factorizations >= 1);
}

/// `export-hessian --time` factorises with the solver's own ordering: nested dissection's
/// factor is named and differs in size from AMD's (it once timed AMD whatever was asked).
#[test]
fn export_hessian_times_the_ordering_asked_for() {
    let d = dir("export-ordering");
    let factor = |ordering: &str| {
        let out = d.join(format!("{ordering}.mtx"));
        let o = optistep(&[
            "export-hessian",
            "bench-cloth",
            "--resolution",
            "12",
            "--out",
            out.to_str().unwrap(),
            "--time",
            "1",
            "--ordering",
            ordering,
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let text = String::from_utf8_lossy(&o.stdout).into_owned();
        let line = text
            .lines()
            .find(|l| l.starts_with("faer"))
            .unwrap_or_else(|| panic!("no timing line in {text}"))
            .to_string();
        assert!(line.contains(&format!("supernodal, {ordering},")), "{line}");
        // The solver's own factorisation on one and two threads is timed against faer's, and
        // solves the same system to rounding.
        for threads in ["1 thread)", "2 threads)"] {
            let own = text
                .lines()
                .find(|l| l.starts_with("optistep's L Lᵀ") && l.contains(threads))
                .unwrap_or_else(|| panic!("no line for {threads} in {text}"));
            let differs: f64 = own
                .split("differs from faer's by ")
                .nth(1)
                .and_then(|t| t.split(' ').next())
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| panic!("no difference in {own}"));
            assert!(differs < 1e-10, "{own}");
        }
        // The bounded modified factorisation of the same (positive definite) matrix is timed
        // too; the command fails if it does.
        assert!(
            text.lines()
                .any(|l| l.starts_with("optistep's modified L D Lᵀ")),
            "no modified factorisation line in {text}"
        );
        let nnz: usize = line.rsplit(' ').next().unwrap().parse().unwrap();
        (nnz, std::fs::read(&out).unwrap())
    };
    let (amd, amd_file) = factor("amd");
    let (nd, nd_file) = factor("nested-dissection");
    assert_ne!(amd, nd, "both orderings gave nnz(L) = {amd}");
    assert_eq!(
        amd_file, nd_file,
        "the ordering changed the exported matrix"
    );
}

/// A step so long that the first trial flings the cloth to ~1e300 m ends in one clear error,
/// in bounded time: the contact broad phase once hashed such boxes through 2⁶⁴ cells (a span
/// between saturated cell keys wrapped to −1), and the run never returned.
#[test]
fn an_absurd_time_step_fails_clearly_instead_of_hanging() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_optistep"))
        .args([
            "run",
            "drape",
            "--resolution",
            "4",
            "--steps",
            "3",
            "--dt",
            "1e300",
            "--quiet",
            "--stats",
            "absurd-dt.csv",
        ])
        .current_dir(scratch())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed().as_secs() > 120 {
            child.kill().unwrap();
            panic!("still running after 120 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let o = child.wait_with_output().unwrap();
    assert_clear_error(&o, "drape: step 1: Newton did not converge");
}

/// A step the configured strategy does not converge is solved again by the fallback, and the
/// run says so: a note on stderr naming both strategies (for that step only: the fallback
/// then goes first), a line in the summary, `fallback_steps` in `summary.json` and the
/// `fallbacks` column of the statistics. With `--fallback none` the same run stops at that
/// step. (A membrane three times stiffer than `stiff-cloth-1000`: `adaptive` reaches its cap
/// at step 1, `progressive` converges it.)
#[test]
fn a_step_solved_again_by_the_fallback_is_reported() {
    let d = dir("fallback");
    let text = optistep::scene::builtin("stiff-cloth-1000")
        .unwrap()
        .replace("youngs_modulus = 1e10\n", "youngs_modulus = 3e10\n");
    assert!(text.contains("youngs_modulus = 3e10\n"));
    let scene = write(&d, "stiffer.toml", text.as_bytes());
    let out = d.join("out");
    let o = optistep(&[
        "run",
        &scene,
        "--steps",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (e, s) = (stderr(&o), String::from_utf8_lossy(&o.stdout).into_owned());
    assert!(
        e.contains(
            "note: step 1: `adaptive` did not converge; solved again from the step's start by \
             `progressive` ("
        ),
        "{e}"
    );
    assert_eq!(e.matches("note:").count(), 1, "{e}");
    assert!(s.contains("fallback: 1 of 3 steps solved again"), "{s}");
    let stats = std::fs::read_to_string(out.join("stats.csv")).unwrap();
    let header: Vec<&str> = stats.lines().next().unwrap().split(',').collect();
    let column = header.iter().position(|&h| h == "fallbacks").unwrap();
    let fallbacks: Vec<&str> = stats
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(column).unwrap())
        .collect();
    assert_eq!(fallbacks, ["1", "0", "0"]);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["fallback_steps"], 1);

    let o = optistep(&[
        "run",
        &scene,
        "--steps",
        "3",
        "--fallback",
        "none",
        "--quiet",
    ]);
    assert_clear_error(
        &o,
        "step 1: Newton did not converge in 100 iterations (iteration cap of 100 reached);",
    );
}

/// Under `--on-unconverged fallback-then-accept` a step neither strategy converges is kept: the
/// run goes on with one warning per such step naming both strategies (and no note claiming a
/// rescue), and the summary counts the steps as unconverged and as fallen back.
#[test]
fn a_step_neither_strategy_converges_is_accepted_under_fallback_then_accept() {
    let d = dir("fallback-accept");
    let out = d.join("out");
    let o = optistep(&[
        "run",
        "stiff-cloth-1000",
        "--steps",
        "2",
        "--max-iterations",
        "5",
        "--on-unconverged",
        "fallback-then-accept",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    for step in [1, 2] {
        assert!(
            e.contains(&format!(
                "warning: step {step}: accepted without convergence: iteration cap of 5 reached \
                 with `progressive`, after `adaptive` did not converge either"
            )),
            "{e}"
        );
    }
    assert_eq!(e.matches("note:").count(), 0, "{e}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["unconverged_steps"], 2);
    assert_eq!(summary["fallback_steps"], 2);
}
