//! `[mesh]` cloths: a grid read from an OBJ gives the generator's energies exactly, the rest
//! shape from texture coordinates has the analytic strain energy, masses are lumped by area,
//! the fingerprint follows contents not names, and every bad mesh is named with its element.

use approx::assert_relative_eq;
use optistep::energy::Energy;
use optistep::scene::Scene;
use optistep::solver::StepStatus;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};

fn dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn load(text: &str, dir: &Path) -> Result<Scene, String> {
    Scene::from_bytes_in(text.as_bytes(), dir).map_err(|e| e.to_string())
}

/// An OBJ of `x` (full flat positions) and `triangles`, 1-based, with per-vertex `uv` if given.
fn obj(x: &[f64], triangles: &[[usize; 3]], uv: Option<&[[f64; 2]]>) -> String {
    let mut s = String::from("# test mesh\n");
    for p in x.chunks(3) {
        s += &format!("v {:?} {:?} {:?}\n", p[0], p[1], p[2]);
    }
    for w in uv.into_iter().flatten() {
        s += &format!("vt {:?} {:?}\n", w[0], w[1]);
    }
    for t in triangles {
        let [a, b, c] = t.map(|i| i + 1);
        s += &if uv.is_some() {
            format!("f {a}/{a} {b}/{b} {c}/{c}\n")
        } else {
            format!("f {a} {b} {c}\n")
        };
    }
    s
}

const SHELL: &str = "youngs_modulus = 2e5\npoisson_ratio = 0.35\nthickness = 2e-3\n\
                     bending_model = \"dihedral\"\nbending_stiffness = 3e-4\n";

/// The generator's cloth written to an OBJ and read back as a `[mesh]` is the same cloth:
/// same triangles, rest shape and elastic energy with its gradient at any positions; only the
/// masses differ, lumped by area instead of equally, and they add up to the same total.
#[test]
fn a_grid_read_from_obj_is_the_generators_cloth() {
    let d = dir("mesh-grid");
    let grid = Scene::parse(&format!(
        "gravity = [0.0, 0.0, 0.0]\n[cloth]\nresolution = 7\nsize = 0.9\nmass = 0.3\n\
         structural_stiffness = 0.0\nshear_stiffness = 0.0\n{SHELL}origin = [0.1, 0.5, -0.2]\n\
         pinned = [0, 6]\n"
    ))
    .unwrap();
    let x = &grid.system.positions;
    std::fs::write(d.join("grid.obj"), obj(x, &grid.triangles, None)).unwrap();
    let mesh = load(
        &format!(
            "gravity = [0.0, 0.0, 0.0]\n[mesh]\nfile = \"grid.obj\"\nmass = 0.3\n{SHELL}pinned = [0, 6]\n"
        ),
        &d,
    )
    .unwrap();
    assert_eq!(mesh.triangles, grid.triangles);
    assert_eq!(mesh.system.fixed, grid.system.fixed);
    assert_eq!(mesh.rest_positions, grid.rest_positions);
    assert_relative_eq!(
        mesh.system.masses.iter().sum::<f64>(),
        0.3,
        max_relative = 1e-13
    );
    // A right-triangle grid: an interior vertex is on six triangles of area s²/2, so it
    // carries ρ s², twice what the two-triangle corner (0, 0) carries.
    let interior = 7 * 3 + 3;
    assert_relative_eq!(
        mesh.system.masses[interior],
        0.3 / 0.81 * (0.9f64 / 6.0).powi(2),
        max_relative = 1e-12
    );
    let (a, b) = (grid.energy().unwrap(), mesh.energy().unwrap());
    assert_eq!(a.len(), b.len());
    let mut rng = StdRng::seed_from_u64(7);
    let y: Vec<f64> = x
        .iter()
        .map(|v| v + rng.random_range(-0.05..0.05))
        .collect();
    assert!(
        a.energy(&y) > 1e-3,
        "the perturbation must strain the cloth"
    );
    assert_relative_eq!(a.energy(&y), b.energy(&y), max_relative = 1e-12);
    let (mut ga, mut gb) = (vec![0.0; y.len()], vec![0.0; y.len()]);
    a.add_gradient(&y, &mut ga);
    b.add_gradient(&y, &mut gb);
    for (p, q) in ga.iter().zip(&gb) {
        assert_relative_eq!(p, q, max_relative = 1e-12, epsilon = 1e-12);
    }
}

/// Positions that are the texture layout stretched by `s` in every direction: the Green strain
/// is `(s² − 1)/2 I` everywhere, so the StVK energy is `A h (2 μ G² + 2 λ G²)` with `A` the
/// layout's area — the rest shape comes from the UVs, and masses from the UV area.
#[test]
fn a_rest_shape_from_texture_coordinates_has_the_analytic_strain_energy() {
    let d = dir("mesh-uv");
    let uv = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.4]];
    let t = [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]];
    let (uv_scale, s) = (0.5, 1.1);
    // The layout stood up in the x–y plane and rotated about z: a rigid map of s·uv·uv_scale.
    let (c, si) = (0.6f64, 0.8f64);
    let x: Vec<f64> = uv
        .iter()
        .flat_map(|w| {
            let (u, v) = (s * uv_scale * w[0], s * uv_scale * w[1]);
            [c * u - si * v, si * u + c * v, 0.3]
        })
        .collect();
    std::fs::write(d.join("uv.obj"), obj(&x, &t, Some(&uv))).unwrap();
    let (y, nu, h, rho) = (1e4, 0.25, 1e-3, 0.2);
    let scene = load(
        &format!(
            "gravity = [0.0, 0.0, 0.0]\n[mesh]\nfile = \"uv.obj\"\nuv_scale = {uv_scale}\n\
             area_density = {rho}\nyoungs_modulus = {y}\npoisson_ratio = {nu}\nthickness = {h}\n"
        ),
        &d,
    )
    .unwrap();
    let area = uv_scale * uv_scale;
    let g = (s * s - 1.0) / 2.0;
    let (mu, lambda) = (y / (2.0 * (1.0 + nu)), y * nu / (1.0 - nu * nu));
    let expected = area * h * (mu * 2.0 * g * g + lambda / 2.0 * (2.0 * g).powi(2));
    let e = scene.energy().unwrap();
    assert_relative_eq!(e.energy(&x), expected, max_relative = 1e-12);
    assert_relative_eq!(
        scene.system.masses.iter().sum::<f64>(),
        rho * area,
        max_relative = 1e-13
    );
    // Without uv_scale the same file rests at its positions: no strain.
    let at_rest = load(
        &format!("gravity = [0.0, 0.0, 0.0]\n[mesh]\nfile = \"uv.obj\"\nyoungs_modulus = {y}\n"),
        &d,
    )
    .unwrap();
    assert!(at_rest.energy().unwrap().energy(&x).abs() < 1e-12);
}

/// Placement and pins: `scale` and `origin` map file units to metres, `pinned` names vertices
/// in the file's order, `pinned_box` pins what lies inside it, `velocity` starts them moving.
#[test]
fn placement_pins_and_quads() {
    let d = dir("mesh-place");
    // Two quads in centimetres, split into four triangles.
    std::fs::write(
        d.join("strip.obj"),
        "v 0 0 0\nv 100 0 0\nv 200 0 0\nv 0 0 100\nv 100 0 100\nv 200 0 100\nf 1 4 5 2\nf 2 5 6 3\n",
    )
    .unwrap();
    let s = load(
        "[mesh]\nfile = \"strip.obj\"\nscale = 0.01\norigin = [0.0, 2.0, 0.0]\n\
         velocity = [0.5, 0.0, 0.0]\nedge_stiffness = 100.0\npinned = [2]\n\
         pinned_box = [[-0.1, 1.9, -0.1], [0.1, 2.1, 1.1]]\n",
        &d,
    )
    .unwrap();
    assert_eq!(s.triangles.len(), 4);
    assert_eq!(s.system.fixed, vec![true, false, true, true, false, false]);
    assert_eq!(s.system.position(5).as_slice(), &[2.0, 2.0, 1.0]);
    assert_eq!(s.system.velocities[3 * 4..3 * 5], [0.5, 0.0, 0.0]);
    // 9 distinct edges of two split quads (4 + 3 sides, 2 diagonals), at their rest lengths.
    assert_eq!(s.springs.len(), 9);
    assert!(s
        .springs
        .iter()
        .all(|sp| (sp.rest_length - 1.0).abs() < 1e-12
            || (sp.rest_length - 2f64.sqrt()).abs() < 1e-12));
    assert_relative_eq!(
        s.system.masses.iter().sum::<f64>(),
        optistep::scene::DEFAULT_AREA_DENSITY * 2.0,
        max_relative = 1e-13
    );
}

/// What decides the trajectory is hashed, not where it came from: the same mesh under two
/// names has one fingerprint (one reference solution); one vertex moved gives another.
#[test]
fn the_fingerprint_hashes_the_meshs_contents_not_its_name() {
    let d = dir("mesh-fingerprint");
    let text = "v 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\nf 1 2 3\nf 1 3 4\n";
    std::fs::write(d.join("a.obj"), text).unwrap();
    std::fs::write(d.join("b.obj"), text).unwrap();
    std::fs::write(d.join("c.obj"), text.replace("v 1 0 1", "v 1 0 1.001")).unwrap();
    let f = |file: &str| {
        load(
            &format!("[mesh]\nfile = \"{file}\"\nyoungs_modulus = 1e4\npinned = [0]\n"),
            &d,
        )
        .unwrap()
        .fingerprint()
    };
    assert_eq!(f("a.obj"), f("b.obj"));
    assert_ne!(f("a.obj"), f("c.obj"));
}

/// Every bad mesh or key gets one line naming the key, the file and the element.
#[test]
fn bad_meshes_are_named_with_their_element() {
    let d = dir("mesh-errors");
    let files = [
        ("empty.obj", "v 0 0 0\nv 1 0 0\n"),
        (
            "flat.obj",
            "v 0 0 0\nv 1 0 0\nv 1 0 1\nv 2 0 0\nf 1 2 3\nf 1 2 4\n",
        ),
        (
            "range.obj",
            "v 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\nf 1 2 3\nf 1 3 9\n",
        ),
        // three triangles on edge 1–2 (a fin)
        (
            "fin.obj",
            "v 0 0 0\nv 1 0 0\nv 0 0 1\nv 0 0 -1\nv 0 1 0\nf 1 2 3\nf 2 1 4\nf 1 2 5\n",
        ),
        // the second triangle runs along 1–3 the same way as the first
        (
            "flip.obj",
            "v 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\nf 1 2 3\nf 1 4 3\n",
        ),
        (
            "lonely.obj",
            "v 0 0 0\nv 1 0 0\nv 1 0 1\nv 5 5 5\nf 1 2 3\n",
        ),
        (
            "seam.obj",
            "v 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.5 0.5\n\
             f 1/1 2/2 3/3\nf 1/5 3/3 4/4\n",
        ),
        (
            "square.obj",
            "v 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\nf 1 2 3\nf 1 3 4\n",
        ),
    ];
    for (name, text) in files {
        std::fs::write(d.join(name), text).unwrap();
    }
    let err = |file: &str, extra: &str| {
        let e = load(
            &format!("[mesh]\nfile = \"{file}\"\nyoungs_modulus = 1e4\n{extra}"),
            &d,
        )
        .expect_err(extra);
        assert!(!e.contains('\n'), "{e}");
        e
    };
    let e = err("nowhere.obj", "");
    assert!(
        e.starts_with("mesh.file: cannot read ") && e.contains("nowhere.obj"),
        "{e}"
    );
    assert_eq!(
        err("empty.obj", ""),
        "mesh.file: empty.obj: has no triangles"
    );
    assert!(
        err("flat.obj", "").starts_with("mesh.file: flat.obj: triangle 1 is degenerate"),
        "{}",
        err("flat.obj", "")
    );
    assert_eq!(
        err("range.obj", ""),
        "mesh.file: range.obj: face 1 (line 6) refers to vertex 9, but the file has 4 vertices"
    );
    let bend = "bending_stiffness = 1e-4\n";
    assert_eq!(
        err("fin.obj", bend),
        "mesh.file: fin.obj: edge (0, 1) is non-manifold: it is on 3 triangles (0, 1, 2), a \
         hinge needs two (bending needs a consistently oriented manifold)"
    );
    assert!(err("flip.obj", bend).starts_with(
        "mesh.file: flip.obj: triangles 0 and 1 are oriented inconsistently across edge (0, 2)"
    ));
    // Without bending neither needs hinges.
    load("[mesh]\nfile = \"fin.obj\"\nyoungs_modulus = 1e4\n", &d).unwrap();
    load("[mesh]\nfile = \"flip.obj\"\nyoungs_modulus = 1e4\n", &d).unwrap();
    assert_eq!(
        err("lonely.obj", ""),
        "mesh.file: lonely.obj: vertex 3 is on no triangle (it would have no mass)"
    );
    assert!(err("seam.obj", "uv_scale = 1.0\n")
        .starts_with("mesh.uv_scale: seam.obj: vertex 0 has two texture coordinates"));
    assert!(err("square.obj", "uv_scale = 1.0\n")
        .starts_with("mesh.uv_scale: square.obj: needs a texture coordinate at every corner"));
    assert_eq!(
        err("square.obj", "pinned = [4]\n"),
        "mesh.pinned: vertex 4 does not exist (square.obj has 4 vertices, 0-based)"
    );
    assert_eq!(
        err(
            "square.obj",
            "pinned_box = [[2.0, 2.0, 2.0], [3.0, 3.0, 3.0]]\n"
        ),
        "mesh.pinned_box: contains no vertex of square.obj (after scale and origin)"
    );
    assert!(err(
        "square.obj",
        "pinned_box = [[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]]\n"
    )
    .starts_with("mesh.pinned_box: must be"));
    assert!(err("square.obj", "mass = 1.0\narea_density = 0.2\n")
        .starts_with("mesh.area_density: give either mesh.mass"));
    assert_eq!(
        err("square.obj", "mass = -1.0\n"),
        "mesh.mass: must be finite and > 0 kg, got -1"
    );
    assert_eq!(
        err("square.obj", "scale = 0.0\n"),
        "mesh.scale: must be finite and > 0, got 0"
    );
    assert!(err("square.obj", "bending_model = \"springs\"\n")
        .starts_with("mesh.bending_model: unknown bending model `springs`"));
    assert!(err("square.obj", "poisson_ratio = 0.5\n")
        .starts_with("mesh.poisson_ratio: must be in [0, 0.5)"));
    assert!(err("square.obj", "colour = 1\n").contains("unknown field `colour`"));
    let e = load("[mesh]\nfile = \"square.obj\"\n", &d).unwrap_err();
    assert!(e.starts_with("mesh: nothing resists stretching"), "{e}");
    let e = load(
        "[mesh]\nfile = \"square.obj\"\nyoungs_modulus = 1e4\n[cloth]\nresolution = 4\n",
        &d,
    )
    .unwrap_err();
    assert_eq!(
        e,
        "mesh: a scene has one of [cloth], [mesh] or [[nodes]], not [cloth] and [mesh]"
    );
    // A vertex inside a collider is named by its number in the file.
    let e = load(
        "[mesh]\nfile = \"square.obj\"\nyoungs_modulus = 1e4\n\
         [[colliders]]\nkind = \"sphere\"\ncenter = [1.0, 0.0, 1.0]\nradius = 0.1\n",
        &d,
    )
    .unwrap_err();
    assert!(
        e.starts_with("colliders[0]: vertex 2 of square.obj starts inside or on the collider"),
        "{e}"
    );
}

/// The built-in mesh scene drapes its OBJ over the sphere: for its first 0.2 s (it lands after
/// 0.08 s) every step converges, every vertex stays outside and some come within the barrier's
/// range.
#[test]
fn the_builtin_tablecloth_drapes_over_the_sphere() {
    let scene = Scene::builtin("tablecloth").unwrap().unwrap();
    assert_eq!(scene.system.node_count(), 469);
    assert_eq!(scene.triangles.len(), 864);
    assert_eq!(scene.mesh.as_deref(), Some("tablecloth.obj"));
    let mut sim = scene.simulation().unwrap();
    let mut closest = f64::INFINITY;
    for _ in 0..12 {
        let stats = sim.step().unwrap();
        assert_eq!(stats.status, StepStatus::Converged, "step {}", stats.step);
        let gap = scene
            .closest_collider_distance(&sim.system().positions, sim.time())
            .unwrap();
        assert!(gap > 0.0);
        closest = closest.min(gap);
    }
    assert!(closest < scene.contact.distance, "closest {closest}");
}
