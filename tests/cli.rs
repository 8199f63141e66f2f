//! The `optistep` command: outputs, determinism, and a clear error for every bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn optistep(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_optistep"))
        .args(args)
        .output()
        .unwrap()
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

#[test]
fn default_scene_runs() {
    let o = optistep(&["run", "--steps", "3"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("3 steps of backward-euler"));
}

#[test]
fn every_method_runs_a_hand_written_network_and_writes_states() {
    let d = dir("methods");
    let scene = write(&d, "net.toml", NETWORK.as_bytes());
    // Every name the library accepts, so a new method is exercised here automatically.
    assert_eq!(optistep::integrator::Method::NAMES.len(), 8);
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
    // One Newton iteration allowed, a tolerance it cannot meet, policy error: step 1 fails.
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
    assert_clear_error(&o, "step 1: Newton did not converge in 1 iterations");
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
    assert_eq!(csv.lines().next(), Some("method,dt,error_final"));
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
    assert_eq!(csv.lines().next(), Some("method,dt,tolerance,line_search,error_final,error_l2,error_linf,seconds,newton_iterations,ls_evaluations,status"));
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
