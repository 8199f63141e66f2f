//! Contact: no vertex ever inside a collider, a finite barrier at every accepted step, and a
//! resting node that settles inside the barrier's range.

use nalgebra::Vector3;
use optistep::energy::{Collider, Contact, EnergySet, Gravity, Shape};
use optistep::integrator::Method;
use optistep::scene::{builtin, Scene};
use optistep::{Simulation, System};

fn contact_of(scene: &Scene) -> Contact {
    let free: Vec<usize> = (0..scene.system.node_count())
        .filter(|&i| !scene.system.fixed[i])
        .collect();
    Contact::new(scene.colliders.clone(), free, scene.contact_distance, 1.0)
}

#[test]
fn contact_scenes_never_penetrate() {
    for (name, resolution, steps) in [("cloth-ground", None, 90), ("cloth-sphere", Some(12), 80)] {
        let mut scene = Scene::parse(builtin(name).unwrap()).unwrap();
        if let Some(r) = resolution {
            scene.set_resolution(r).unwrap();
        }
        let probe = contact_of(&scene);
        let mut sim = scene.simulation().unwrap();
        let barrier = sim
            .energy()
            .terms()
            .iter()
            .position(|t| t.name() == "contact")
            .unwrap();
        let mut closest = f64::INFINITY;
        for step in 1..=steps {
            sim.step().unwrap_or_else(|e| panic!("{name}: {e}"));
            let x = &sim.system().positions;
            let d = probe.distances(x).fold(f64::INFINITY, f64::min);
            assert!(
                d > 0.0,
                "{name}: step {step}: a vertex at signed distance {d:e}"
            );
            assert!(
                sim.energy().terms()[barrier].energy(x).is_finite(),
                "{name}: step {step}"
            );
            closest = closest.min(d);
        }
        // The cloth did reach the collider: the barrier was active.
        assert!(
            closest < scene.contact_distance,
            "{name}: closest {closest:e}"
        );
    }
}

#[test]
fn a_node_resting_on_the_plane_settles_below_dhat() {
    let dhat = 1e-3;
    let mut system = System::new();
    system
        .add_node([0.0, 0.01, 0.0], [0.0, -0.5, 0.0], 0.2, false)
        .unwrap();
    let g = [0.0, -9.81, 0.0];
    let plane = Collider::fixed(Shape::Plane {
        point: Vector3::zeros(),
        normal: Vector3::new(0.0, 1.0, 0.0),
    });
    let mut energy = EnergySet::new();
    energy.push(Gravity::new(g, &system.masses));
    energy.push(Contact::new(
        vec![plane],
        vec![0],
        dhat,
        Contact::stiffness_rule(0.2, g, dhat),
    ));
    let mut sim = Simulation::new(
        system,
        energy,
        Method::BackwardEuler,
        0.01,
        Default::default(),
    )
    .unwrap();
    let mut heights = Vec::new();
    for _ in 0..200 {
        sim.step().unwrap();
        heights.push(sim.system().positions[1]);
    }
    assert!(heights.iter().all(|&y| y > 0.0));
    let rest = heights[199];
    assert!(rest < dhat && rest > 0.0, "rest height {rest:e}");
    // Settled: the last 50 steps stay within 1e-9 m of each other and the velocity is ~0.
    assert!(heights[150..].iter().all(|y| (y - rest).abs() < 1e-9));
    assert!(sim.system().velocities[1].abs() < 1e-6);
    // Equilibrium: the barrier force balances the weight, −b'(d) = m g (to the solver tolerance).
    let kappa = Contact::stiffness_rule(0.2, g, dhat);
    let (s, l) = (rest - dhat, (rest / dhat).ln());
    let force = kappa * (2.0 * s * l + s * s / rest);
    assert!(
        (force - 0.2 * 9.81).abs() < 1e-3 * 0.2 * 9.81,
        "barrier force {force} vs weight {}",
        0.2 * 9.81
    );
}

#[test]
fn scenes_with_colliders_validate_their_fields() {
    let base = "[[nodes]]\nposition = [0.0, 1.0, 0.0]\nmass = 1.0\n";
    let err = |extra: &str| {
        Scene::parse(&format!("{base}{extra}"))
            .unwrap_err()
            .to_string()
    };
    assert_eq!(
        err("[[colliders]]\nkind = \"cube\"\n"),
        "colliders[0].kind: unknown collider `cube` (expected plane or sphere)"
    );
    assert_eq!(
        err("[[colliders]]\nkind = \"plane\"\npoint = [0.0, 0.0, 0.0]\nnormal = [0.0, 0.0, 0.0]\n"),
        "colliders[0].normal: must be a non-zero vector"
    );
    assert_eq!(
        err("[[colliders]]\nkind = \"sphere\"\ncenter = [0.0, 0.0, 0.0]\nradius = -1.0\n"),
        "colliders[0].radius: must be finite and > 0 m, got -1"
    );
    assert!(
        err("[[colliders]]\nkind = \"sphere\"\ncenter = [0.0, 1.0, 0.0]\nradius = 0.5\n")
            .starts_with("colliders[0]: nodes[0] starts inside")
    );
    assert!(err("[contact]\ndistance = 0.0\n")
        .starts_with("contact.distance: must be finite and > 0 m"));
    assert!(err("[[colliders]]\nkind = \"plane\"\npoint = [0.0, 0.0, 0.0]\nnormal = [0.0, 1.0, 0.0]\nfriction = 0.5\n").contains("friction is not implemented yet"));
}

#[test]
fn a_rising_plane_pushes_a_node_up_without_passing_it() {
    let dhat = 1e-3;
    let mut system = System::new();
    system
        .add_node([0.0, 0.05, 0.0], [0.0; 3], 0.1, false)
        .unwrap();
    let g = [0.0, -9.81, 0.0];
    let plane = Collider {
        shape: Shape::Plane {
            point: Vector3::zeros(),
            normal: Vector3::new(0.0, 1.0, 0.0),
        },
        velocity: Vector3::new(0.0, 0.5, 0.0),
    };
    let mut energy = EnergySet::new();
    energy.push(Gravity::new(g, &system.masses));
    energy.push(Contact::new(
        vec![plane],
        vec![0],
        dhat,
        Contact::stiffness_rule(0.1, g, dhat),
    ));
    let h = 0.01;
    let mut sim =
        Simulation::new(system, energy, Method::BackwardEuler, h, Default::default()).unwrap();
    for step in 1..=100 {
        sim.step().unwrap();
        let gap = sim.system().positions[1] - 0.5 * step as f64 * h;
        assert!(
            gap > 0.0,
            "step {step}: the node is {gap:e} m behind the plane"
        );
    }
    // After the node lands it rides on the plane, at the plane's speed, inside the barrier.
    let gap = sim.system().positions[1] - 0.5;
    assert!(gap < dhat, "gap {gap:e}");
    assert!((sim.system().velocities[1] - 0.5).abs() < 1e-3);
}
