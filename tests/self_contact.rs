//! The contact guarantee on whole runs, checked from outside the solver: at every state the
//! solver visits (each step's start, its first iterate and every accepted Newton iterate) no
//! edge crosses a triangle, every pair of primitives is apart (so every barrier is finite), and
//! no primitive passes through another along the segments between them — by brute force over
//! every pair (`examples/support/geometry.rs`), none of it the code that prevents crossings.

#[path = "../examples/support/geometry.rs"]
mod geometry;
#[path = "../examples/support/recorder.rs"]
mod recorder;

use geometry::Surfaces;
use optistep::energy::Shape;
use optistep::scene::Scene;
use recorder::Path;

/// The built-in scene `name` at `resolution`.
fn scene(name: &str, resolution: usize) -> Scene {
    let mut s = Scene::builtin(name).expect("built-in").expect("valid");
    s.set_resolution(resolution).unwrap();
    s
}

/// Runs `steps` steps of `scene`, recording the states of each.
fn recorded(scene: &Scene, steps: usize) -> Vec<Path> {
    let (mut sim, paths) = recorder::recorded_simulation(scene).unwrap();
    for step in 1..=steps {
        sim.step()
            .unwrap_or_else(|e| panic!("{}: step {step}: {e}", scene.name));
    }
    let paths = paths.lock().unwrap().clone();
    assert_eq!(paths.len(), steps);
    paths
}

/// The cloth's surface and the scene's (static) mesh colliders.
fn surfaces(scene: &Scene) -> Surfaces {
    recorder::surfaces(scene, 0.0)
}

/// Checks every recorded state and segment; returns the smallest distance between any two
/// primitives sharing no vertex (cloth–cloth and cloth–mesh) over the run, and the number of
/// states checked.
fn check_run(scene: &Scene, paths: &[Path]) -> (f64, usize) {
    let s = surfaces(scene);
    let (mut closest, mut states) = (f64::INFINITY, 0);
    for (step, path) in paths.iter().enumerate() {
        for (k, x) in path.iter().enumerate() {
            let crossings = s.crossings(x);
            assert!(
                crossings.is_empty(),
                "step {} state {k}: {}",
                step + 1,
                crossings[0]
            );
            let d = s.closest(x);
            assert!(d > 0.0, "step {} state {k}: two primitives touch", step + 1);
            closest = closest.min(d);
            states += 1;
            if k > 0 {
                let swept = s.swept_crossings(&path[k - 1], x);
                assert!(
                    swept.is_empty(),
                    "step {} segment {k}: {}",
                    step + 1,
                    swept[0]
                );
            }
        }
    }
    (closest, states)
}

/// The twisted pile (at resolution 10, its first second): self-contact is what keeps the
/// layers apart, and they do come within the barrier's range of each other.
#[test]
fn the_pile_never_passes_through_itself() {
    let s = scene("cloth-pile", 10);
    let paths = recorded(&s, 60);
    let (closest, states) = check_run(&s, &paths);
    assert!(states > 2 * paths.len());
    assert!(
        closest < s.contact.distance,
        "no two layers came within d̂ ({closest:e} m): the test checks nothing"
    );
}

/// The same pile without self-contact passes through itself — the checks above can fail.
#[test]
fn without_self_contact_the_pile_crosses_itself() {
    let mut s = scene("cloth-pile", 10);
    s.contact.self_contact = false;
    let surf = surfaces(&s);
    let mut sim = s.simulation().unwrap();
    let mut crossed = false;
    for _ in 0..60 {
        sim.step().unwrap();
        if !surf.crossings(&sim.system().positions).is_empty() {
            crossed = true;
            break;
        }
    }
    assert!(
        crossed,
        "the pile never crossed itself without self-contact"
    );
}

/// The drape over the mesh bust (resolution 12, 1 s): no cloth edge through a face of the
/// bust or of the cloth, no vertex of either through the other, and the cloth comes to rest
/// within the bust's barrier range. (It lands at 0.5 s and bounces until about 0.95 s: at
/// 0.75 s one path is within `d̂` and another, which left a saddle at step 8, 2.8 `d̂` away;
/// both rest at 1.5–1.7 mm from step 57 on.)
#[test]
fn the_drape_never_passes_through_the_mesh() {
    let s = scene("drape", 12);
    let steps = 60;
    let paths = recorded(&s, steps);
    let (closest, _) = check_run(&s, &paths);
    let end = paths.last().unwrap().last().unwrap();
    let gap = s
        .closest_collider_distance(end, steps as f64 * s.dt)
        .unwrap();
    assert!(
        gap > 0.0 && gap < s.contact.distance,
        "the cloth rests on the bust: gap {gap:e} m"
    );
    assert!(closest < s.contact.distance);
}

/// A coarse cloth over a sphere (resolution 6: edges 0.2 m long on a sphere of radius 0.3 m)
/// stays outside it along its edges, not only at its vertices: edge–sphere and face–sphere
/// barriers carry it where an edge's middle would sag through.
#[test]
fn a_coarse_cloth_does_not_sag_through_a_sphere() {
    let s = scene("cloth-sphere", 6);
    let Some((center, radius)) = s.colliders.iter().find_map(|c| match c.shape {
        Shape::Sphere { center, radius } => Some((center + c.offset(0.0), radius)),
        _ => None,
    }) else {
        panic!("cloth-sphere has a sphere")
    };
    let paths = recorded(&s, 60);
    let edges = Surfaces::new(&s.triangles).edges;
    let c = [center.x, center.y, center.z];
    let (mut edge_gap, mut sag) = (f64::INFINITY, 0.0f64);
    for x in paths.iter().flatten() {
        let p = |i: usize| [x[3 * i], x[3 * i + 1], x[3 * i + 2]];
        for e in &edges {
            let (a, b) = (p(e[0]), p(e[1]));
            let along = geometry::segment_segment(&c, &c, &a, &b) - radius;
            let ends = geometry::segment_segment(&c, &c, &a, &a)
                .min(geometry::segment_segment(&c, &c, &b, &b))
                - radius;
            edge_gap = edge_gap.min(along);
            sag = sag.max(ends - along);
        }
    }
    assert!(
        edge_gap > 0.0,
        "an edge passed into the sphere: gap {edge_gap:e} m"
    );
    // Some edge's middle came far closer to the sphere than its ends: vertex contact alone
    // would have let it through.
    assert!(
        sag > 10.0 * s.contact.distance,
        "largest sag below the ends {sag:e} m"
    );
}

/// A folder of its own under the system's temporary one, for mesh files; removed with its
/// files when the test ends, passed or failed.
struct Folder(std::path::PathBuf);

impl std::ops::Deref for Folder {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for Folder {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn folder(name: &str) -> Folder {
    let d = std::env::temp_dir().join(format!(
        "optistep-self-contact-{name}-{}",
        std::process::id()
    ));
    std::fs::create_dir_all(&d).unwrap();
    Folder(d)
}

/// A small cloth over a mesh collider read from `file` in `dir`.
fn mesh_scene(extra: &str) -> String {
    format!(
        "name = \"m\"\ngravity = [0.0, -9.81, 0.0]\n[integrator]\nmethod = \"backward-euler\"\n\
         dt = 0.01\nsteps = 2\n[cloth]\nresolution = 4\nsize = 1.0\nmass = 0.1\n\
         orientation = \"horizontal\"\norigin = [-0.5, 1.0, -0.5]\npinned = \"none\"\n{extra}"
    )
}

const TETRA: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

fn error(text: &str, dir: &std::path::Path) -> String {
    match Scene::from_bytes_in(text.as_bytes(), dir) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_mesh_colliders_are_named() {
    let dir = folder("bad");
    let collider = |file: &str| format!("[[colliders]]\nkind = \"mesh\"\nfile = \"{file}\"\n");
    // Missing file: the field and the path.
    let e = error(&mesh_scene(&collider("nowhere.obj")), &dir);
    assert!(
        e.starts_with("colliders[0].file:") && e.contains("nowhere.obj"),
        "{e}"
    );
    // A zero-area triangle: the file and the triangle.
    std::fs::write(dir.join("flat.obj"), "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n").unwrap();
    let e = error(&mesh_scene(&collider("flat.obj")), &dir);
    assert!(
        e.starts_with("colliders[0].file:") && e.contains("flat.obj") && e.contains("triangle 0"),
        "{e}"
    );
    // No triangles at all.
    std::fs::write(dir.join("empty.obj"), "v 0 0 0\n").unwrap();
    let e = error(&mesh_scene(&collider("empty.obj")), &dir);
    assert!(
        e.starts_with("colliders[0].file:") && e.contains("empty.obj"),
        "{e}"
    );
    // A mesh key on a sphere, and a mesh without its file.
    let e = error(
        &mesh_scene("[[colliders]]\nkind = \"sphere\"\ncenter = [0.0, 0.0, 0.0]\nradius = 0.3\nfile = \"a.obj\"\n"),
        &dir,
    );
    assert!(e.starts_with("colliders[0].file:"), "{e}");
    let e = error(&mesh_scene("[[colliders]]\nkind = \"mesh\"\n"), &dir);
    assert!(e.starts_with("colliders[0].file:"), "{e}");
}

#[test]
fn a_vertex_starting_inside_a_closed_mesh_is_named() {
    let dir = folder("inside");
    // A tetrahedron of edge 0.3 round the cloth's corner vertex 0 at (−0.5, 1, −0.5), which
    // sits at (0.2, 0.2, 0.2) of it in its own coordinates: inside.
    let shifted: String = TETRA
        .lines()
        .map(|l| match l.strip_prefix("v ") {
            Some(v) => {
                let c: Vec<f64> = v.split(' ').map(|s| s.parse().unwrap()).collect();
                format!(
                    "v {} {} {}\n",
                    0.3 * c[0] - 0.56,
                    0.3 * c[1] + 0.94,
                    0.3 * c[2] - 0.56
                )
            }
            None => format!("{l}\n"),
        })
        .collect();
    std::fs::write(dir.join("tet.obj"), shifted).unwrap();
    let e = error(
        &mesh_scene("[[colliders]]\nkind = \"mesh\"\nfile = \"tet.obj\"\n"),
        &dir,
    );
    assert!(
        e.starts_with("colliders[0]") && e.contains("vertex 0 ") && e.contains("inside"),
        "{e}"
    );
}

#[test]
fn a_cloth_starting_through_itself_is_refused_naming_the_edge_and_triangle() {
    let mut scene = Scene::parse(&mesh_scene("[contact]\nself_contact = true\n")).unwrap();
    // Corner nodes 0 and 1 pulled into the sheet's middle, one above it and one below: their
    // edge stands through it.
    scene.system.positions[0..3].copy_from_slice(&[0.05, 1.3, 0.1]);
    scene.system.positions[3..6].copy_from_slice(&[0.1, 0.7, 0.05]);
    let e = scene.validate().unwrap_err().to_string();
    let prefix = "contact.self_contact: the cloth starts self-intersecting: cloth edge (";
    assert!(
        e.starts_with(prefix) && e.contains(") crosses cloth triangle ("),
        "{e}"
    );
    // The named edge and triangle do cross (checked independently).
    let numbers: Vec<usize> = e[prefix.len()..]
        .split(|c: char| !c.is_ascii_digit())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect();
    let p = |i: usize| {
        let x = &scene.system.positions;
        [x[3 * i], x[3 * i + 1], x[3 * i + 2]]
    };
    let [a, b, t0, t1, t2] = numbers[..] else {
        panic!("{e}")
    };
    assert!(scene.triangles.contains(&[t0, t1, t2]), "{e}");
    assert!(
        geometry::segment_through_triangle(&p(a), &p(b), &p(t0), &p(t1), &p(t2)),
        "{e}"
    );
    // Without self-contact the same start is allowed: nothing would keep it apart anyway.
    scene.contact.self_contact = false;
    scene.validate().unwrap();
}

/// A closed mesh (an octahedron of half-diagonal 0.25 m) rising at 0.5 m/s into a sheet pinned
/// at its corners: at every state the solver visits, no cloth edge crosses a face of the mesh
/// where it is at the step's end, and the mesh does lift the sheet.
#[test]
fn a_moving_mesh_lifts_the_cloth_without_crossing_it() {
    let dir = folder("moving");
    let r = 0.25;
    let obj = format!(
        "v {r} 0 0\nv -{r} 0 0\nv 0 {r} 0\nv 0 -{r} 0\nv 0 0 {r}\nv 0 0 -{r}\n\
         f 1 3 5\nf 3 2 5\nf 2 4 5\nf 4 1 5\nf 3 1 6\nf 2 3 6\nf 4 2 6\nf 1 4 6\n"
    );
    std::fs::write(dir.join("octa.obj"), obj).unwrap();
    let text = "name = \"lift\"\ngravity = [0.0, -9.81, 0.0]\n[integrator]\n\
        method = \"backward-euler\"\ndt = 0.01\nsteps = 60\n[solver]\ntolerance = 1e-4\n\
        max_iterations = 200\n[cloth]\nresolution = 9\nsize = 1.0\nmass = 0.1\n\
        youngs_modulus = 1e5\npoisson_ratio = 0.3\nthickness = 1e-3\nstructural_stiffness = 0.0\n\
        shear_stiffness = 0.0\norientation = \"horizontal\"\norigin = [-0.5, 0.5, -0.5]\n\
        pinned = \"corners\"\n[contact]\ndistance = 2e-3\nself_contact = true\n\
        [[colliders]]\nkind = \"mesh\"\nfile = \"octa.obj\"\nvelocity = [0.0, 0.5, 0.0]\n";
    let s = Scene::from_bytes_in(text.as_bytes(), &dir).unwrap();
    let paths = recorded(&s, s.steps);
    let mut top = f64::NEG_INFINITY;
    for (step, path) in paths.iter().enumerate() {
        // The mesh where the step ends (the solve places it there).
        let surf = recorder::surfaces(&s, (step + 1) as f64 * s.dt);
        for (k, x) in path.iter().enumerate().skip(1) {
            let c = surf.crossings(x);
            assert!(c.is_empty(), "step {} state {k}: {}", step + 1, c[0]);
            assert!(surf.closest(x) > 0.0, "step {} state {k}", step + 1);
        }
        let x = path.last().unwrap();
        top = top.max(
            (0..x.len() / 3)
                .map(|i| x[3 * i + 1])
                .fold(f64::NEG_INFINITY, f64::max),
        );
    }
    // The octahedron's top starts at 0.25 m and ends at 0.55 m, 5 cm above the sheet's plane.
    assert!(
        top > 0.52,
        "the sheet was not lifted: highest vertex {top} m"
    );
}
