//! Cloth scenes beyond springs: the membrane cloth runs, and its fields are validated.

use optistep::scene::{builtin, Scene};

#[test]
fn stiff_membrane_cloth_hangs_from_two_corners() {
    let mut scene = Scene::parse(builtin("stiff-cloth").unwrap()).unwrap();
    scene.set_resolution(8).unwrap();
    let mut sim = scene.simulation().unwrap();
    let names: Vec<&str> = sim.energy().terms().iter().map(|t| t.name()).collect();
    assert_eq!(names, ["springs", "membrane", "gravity"]);
    let e0 = sim.total_energy();
    for _ in 0..20 {
        let s = sim.step().unwrap();
        assert!(s.newton_iterations < 60);
    }
    // It sags (gravity did work) without stretching: the membrane is nearly inextensible, so
    // every structural edge keeps its length to within 2 %.
    assert!(sim.total_energy() < e0);
    let x = &sim.system().positions;
    let n = 8;
    let spacing = 1.0 / (n - 1) as f64;
    for j in 0..n {
        for i in 0..n - 1 {
            let (a, b) = (j * n + i, j * n + i + 1);
            let d = ((0..3)
                .map(|c| (x[3 * a + c] - x[3 * b + c]).powi(2))
                .sum::<f64>())
            .sqrt();
            assert!((d / spacing - 1.0).abs() < 0.02, "edge {a}-{b}: {d}");
        }
    }
}

#[test]
fn membrane_fields_are_validated() {
    let base = optistep::scene::builtin("stiff-cloth").unwrap();
    let err = |from: &str, to: &str| {
        Scene::parse(&base.replace(from, to))
            .unwrap_err()
            .to_string()
    };
    assert_eq!(
        err("poisson_ratio = 0.3", "poisson_ratio = 0.5"),
        "cloth.poisson_ratio: must be in [0, 0.5), got 0.5"
    );
    assert_eq!(
        err("thickness = 1e-3", "thickness = -1.0"),
        "cloth.thickness: must be finite and > 0 m, got -1"
    );
    assert_eq!(
        err("youngs_modulus = 1e7", "youngs_modulus = nan"),
        "cloth.youngs_modulus: must be finite and >= 0 Pa, got NaN"
    );
}
