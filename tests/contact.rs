//! Contact: no vertex ever inside (or nearer than 1e-3 d̂ to) a collider, a finite barrier at
//! every accepted step, and a resting node that settles inside the barrier's range.

use nalgebra::Vector3;
use optistep::energy::{Collider, Contact, EnergySet, Gravity, Shape};
use optistep::integrator::Method;
use optistep::scene::{builtin, Scene};
use optistep::{Simulation, System};

#[test]
fn contact_scenes_never_penetrate() {
    for (name, resolution, steps) in [
        ("cloth-ground", None, 90),
        ("cloth-sphere", Some(16), 80),
        ("shell-sphere", Some(16), 80),
    ] {
        let mut scene = Scene::parse(builtin(name).unwrap()).unwrap();
        if let Some(r) = resolution {
            scene.set_resolution(r).unwrap();
        }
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
            let d = scene.closest_collider_distance(x, sim.time()).unwrap();
            // The barrier follows the load: no vertex is pressed nearer than 1e-3 d̂ (before
            // the load rule shell-sphere left one at 1e-7 d̂, where the barrier is so stiff that
            // Newton's step test passed with the gradient still large).
            assert!(
                d > 1e-3 * scene.contact.distance,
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
            closest < scene.contact.distance,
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
    let x = &sim.system().positions;
    let contact = &sim.energy().terms()[1];
    let mut force = [0.0; 3];
    contact.add_gradient(x, &mut force);
    assert!(
        (-force[1] - 0.2 * 9.81).abs() < 1e-3 * 0.2 * 9.81,
        "barrier force {} vs weight {}",
        -force[1],
        0.2 * 9.81
    );
    // The load rule sized the barrier to carry the weight at a tenth of d̂ or farther (the
    // landing's inertia may have stiffened it more), never nearer.
    assert!(rest >= 0.1 * dhat * (1.0 - 1e-3), "rest {rest:e}");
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
        "colliders[0].kind: unknown collider `cube` (expected one of: plane, sphere, mesh)"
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
    let plane =
        "[[colliders]]\nkind = \"plane\"\npoint = [0.0, 0.0, 0.0]\nnormal = [0.0, 1.0, 0.0]\n";
    assert_eq!(
        err(&format!("{plane}friction = -0.1\n")),
        "colliders[0].friction: must be finite and >= 0, got -0.1"
    );
    assert!(err("[contact]\nstick_velocity = 0.0\n")
        .starts_with("contact.stick_velocity: must be finite and > 0 m/s"));
    let scene = Scene::parse(&format!(
        "{base}{plane}friction = 0.5\n[contact]\nstick_velocity = 2e-3\n"
    ))
    .unwrap();
    assert_eq!(scene.colliders[0].friction, 0.5);
    assert_eq!(scene.contact.stick_velocity, 2e-3);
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
        friction: 0.0,
        path: Vec::new(),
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

/// The distance at which the barrier holds up a normal load `load`: `−b'(d) = load`.
fn equilibrium_gap(kappa: f64, dhat: f64, load: f64) -> f64 {
    let force = |d: f64| {
        let (s, l) = (d - dhat, (d / dhat).ln());
        kappa * (2.0 * s * l + s * s / d)
    };
    let (mut lo, mut hi) = (1e-12 * dhat, dhat);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if force(mid) > load {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// A node on an incline of angle α with friction μ: it sticks when tan α < μ and slides when
/// tan α > μ. Sticking under the smoothed law is a slow creep at the speed where the static
/// force `μλ f₁` balances the slope, `v = ε_v (1 − √(1 − tan α/μ))`; sliding is the kinetic
/// law's constant acceleration `a = g (sin α − μ cos α)`, which backward Euler integrates to
/// `s = a t (t + h)/2`.
#[test]
fn a_node_on_an_incline_sticks_below_the_friction_angle_and_slides_above() {
    let (mu, g, m, dhat, h, eps_v): (f64, f64, f64, f64, f64, f64) =
        (0.4, 9.81, 0.2, 1e-3, 0.01, 1e-3);
    let steps = 100;
    for ratio in [0.8, 1.25] {
        let alpha = (ratio * mu).atan();
        let normal = Vector3::new(alpha.sin(), alpha.cos(), 0.0);
        let downhill = Vector3::new(alpha.cos(), -alpha.sin(), 0.0);
        let kappa = Contact::stiffness_rule(m, [0.0, -g, 0.0], dhat);
        // Start at rest where the barrier carries the normal load m g cos α.
        let gap = equilibrium_gap(kappa, dhat, m * g * alpha.cos());
        let start = normal * gap;
        let mut system = System::new();
        system.add_node(start.into(), [0.0; 3], m, false).unwrap();
        let incline = Collider {
            friction: mu,
            ..Collider::fixed(Shape::Plane {
                point: Vector3::zeros(),
                normal,
            })
        };
        let mut energy = EnergySet::new();
        energy.push(Gravity::new([0.0, -g, 0.0], &system.masses));
        energy.push(Contact::new(vec![incline], vec![0], dhat, kappa).with_stick_velocity(eps_v));
        let settings = optistep::solver::SolverSettings {
            tolerance: 1e-8,
            ..Default::default()
        };
        let mut sim = Simulation::new(system, energy, Method::BackwardEuler, h, settings).unwrap();
        for _ in 0..steps {
            sim.step().unwrap();
            let p = Vector3::from_column_slice(&sim.system().positions);
            let d = p.dot(&normal);
            assert!(d > 0.0 && d < dhat, "gap {d:e}");
        }
        let p = Vector3::from_column_slice(&sim.system().positions);
        let v = Vector3::from_column_slice(&sim.system().velocities);
        let (slid, speed) = ((p - start).dot(&downhill), v.dot(&downhill));
        let t = steps as f64 * h;
        if ratio < 1.0 {
            let creep = eps_v * (1.0 - (1.0 - ratio).sqrt());
            assert!(
                (speed - creep).abs() < 0.02 * creep,
                "sticking: speed {speed:e} vs creep {creep:e}"
            );
            assert!(slid < eps_v * t, "sticking: slid {slid:e} m");
        } else {
            let a = g * (alpha.sin() - mu * alpha.cos());
            let expected = 0.5 * a * t * (t + h);
            assert!(
                (slid - expected).abs() < 0.01 * expected,
                "sliding: {slid} m vs {expected} m"
            );
            assert!(
                (speed - a * t).abs() < 0.01 * a * t,
                "sliding: speed {speed}"
            );
        }
    }
}

/// A keyframed path: the ground rises 0.2 m in 0.4 s, holds, then drops away at 6 m/s; a node
/// resting on it is carried up, never passed, tossed 1.3 cm when the ground stops (v²/2g at
/// 0.5 m/s), settles back on it, then falls freely once the ground drops faster than it can.
#[test]
fn a_keyframed_ground_lifts_a_node_and_lets_it_fall() {
    let text = r#"
[integrator]
dt = 0.01
steps = 80
[[nodes]]
position = [0.0, 0.0005, 0.0]
mass = 0.1
[[colliders]]
kind = "plane"
point = [0.0, 0.0, 0.0]
normal = [0.0, 1.0, 0.0]
path = [[0.0, 0.0, 0.0, 0.0], [0.4, 0.0, 0.2, 0.0], [0.6, 0.0, 0.2, 0.0], [0.8, 0.0, -1.0, 0.0]]
"#;
    let scene = Scene::parse(text).unwrap();
    let ground = scene.colliders[0].clone();
    let mut sim = scene.simulation().unwrap();
    let dhat = scene.contact.distance;
    for step in 1..=80 {
        sim.step().unwrap();
        let t = step as f64 * 0.01;
        let gap = sim.system().positions[1] - ground.offset(t).y;
        assert!(gap > 0.0, "step {step}: {gap:e} m behind the ground");
        if (0.52..=0.6).contains(&t) {
            // Held at 0.2 m and landed again (flight time 2v/g = 0.1 s): inside the barrier.
            assert!(gap < dhat, "t = {t}: gap {gap:e}");
        }
    }
    // Free fall from rest at 0.2 m for the last 20 steps: backward Euler gives
    // y = y₀ − g h² N(N+1)/2.
    let y = sim.system().positions[1];
    let expected = 0.2 - 9.81 * 0.01 * 0.01 * 210.0;
    assert!((y - expected).abs() < 2e-3, "{y} vs {expected}");
    let err = |path: &str| {
        Scene::parse(&text.replace(
            "path = [[0.0, 0.0, 0.0, 0.0], [0.4, 0.0, 0.2, 0.0], [0.6, 0.0, 0.2, 0.0], [0.8, 0.0, -1.0, 0.0]]",
            path,
        ))
        .unwrap_err()
        .to_string()
    };
    assert_eq!(
        err("path = [[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]"),
        "colliders[0].path[1]: times must increase, got 0 after 0"
    );
    assert_eq!(
        err("path = [[0.0, 0.0, 0.0, 0.0]]\nvelocity = [0.0, 1.0, 0.0]"),
        "colliders[0].path: give either velocity or path, not both"
    );
    assert!(
        err("path = [[0.0, 0.0, 0.5, 0.0]]").starts_with("colliders[0]: nodes[0] starts inside")
    );
}

/// A node 0.2 m above the ground falling at 30 m/s, steps of 0.01 s: it would cross the ground
/// within its first step.
const FALLING_NODE: &str = r#"
[integrator]
dt = 0.01
steps = 30
[solver]
tolerance = 1e-6
[[nodes]]
position = [0.0, 0.2, 0.0]
velocity = [0.0, -30.0, 0.0]
mass = 0.01
[[colliders]]
kind = "plane"
point = [0.0, 0.0, 0.0]
normal = [0.0, 1.0, 0.0]
"#;

/// A node hitting the ground at 30 m/s: with the impact rule (vertex masses given) the barrier
/// is stiffened before the step so that its force at 0.1 d̂ stops the node's momentum within
/// the step, and the node never comes much closer than 0.1 d̂. Without it the weight-scaled
/// barrier is stiffened only within the step, each time the node passes 1e-2 d̂: it still
/// never comes nearer than 1e-3 d̂ (before that rule, 1e-3·d̂ was where it came to), but comes
/// nearer than with the impact rule.
#[test]
fn an_impact_is_absorbed_near_a_tenth_of_dhat() {
    let scene = Scene::parse(FALLING_NODE).unwrap();
    let dhat = scene.contact.distance;
    let closest = |with_masses: bool| {
        let kappa = Contact::stiffness_rule(0.01, scene.gravity, dhat);
        let mut contact = Contact::new(scene.colliders.clone(), vec![0], dhat, kappa);
        if with_masses {
            contact = contact.with_masses(&scene.system.masses);
        }
        let mut energy = EnergySet::new();
        energy.push(Gravity::new(scene.gravity, &scene.system.masses));
        energy.push(contact);
        let mut sim = Simulation::new(
            scene.system.clone(),
            energy,
            Method::BackwardEuler,
            scene.dt,
            scene.solver.clone(),
        )
        .unwrap();
        let mut closest = f64::INFINITY;
        for _ in 0..scene.steps {
            sim.step().unwrap();
            closest = closest.min(sim.system().positions[1]);
        }
        // Either way it comes to rest on the ground.
        assert!(sim.system().velocities[1].abs() < 1e-3);
        closest
    };
    let (stiffened, soft) = (closest(true), closest(false));
    assert!(stiffened > 0.05 * dhat, "closest {stiffened:e}");
    assert!(soft > 1e-3 * dhat && soft < stiffened, "closest {soft:e}");
}

/// Rules that cannot keep end positions outside colliders are refused up front, naming the
/// field; the damping rules lose energy through a landing (the energy-conserving ones gain it
/// against the stiff barrier, hence the CLI's warning).
#[test]
fn contact_needs_a_rule_that_solves_for_the_end_positions() {
    let text = builtin("cloth-ground").unwrap();
    for method in ["implicit-midpoint", "forward-euler", "symplectic-euler"] {
        let scene = Scene::parse(&text.replace(
            "method = \"backward-euler\"",
            &format!("method = \"{method}\""),
        ))
        .unwrap();
        let err = scene.simulation().err().map(|e| e.to_string()).unwrap();
        assert!(
            err.starts_with(&format!(
                "integrator.method: {method} cannot be used with colliders"
            )),
            "{err}"
        );
    }
    for method in ["backward-euler", "bdf2"] {
        let mut scene = Scene::parse(&text.replace(
            "method = \"backward-euler\"",
            &format!("method = \"{method}\""),
        ))
        .unwrap();
        scene.set_resolution(8).unwrap();
        assert!(scene.method.damps_stiff_modes());
        let mut sim = scene.simulation().unwrap();
        let e0 = sim.total_energy();
        for step in 1..=scene.steps {
            sim.step().unwrap();
            let e = sim.total_energy();
            assert!(e < e0 * (1.0 + 1e-9), "{method} step {step}: {e} > {e0}");
        }
        // Backward Euler all but stops the cloth; BDF2 damps less (it is second order).
        let bound = if method == "bdf2" { 0.9 } else { 0.1 };
        let e = sim.total_energy();
        assert!(e < bound * e0, "{method}: {e} J left of {e0} J");
    }
}

/// A node 0.2 m above the ground at 30 m/s would cross it within one step of 0.01 s: the
/// barrier's collision check must cut that step's first direction short, and its record says by
/// how much (`step_bound < 1`, the accepted length within it); once the node rests on the
/// ground, nothing cuts the steps any more.
#[test]
fn a_collision_check_that_cuts_a_step_is_recorded_as_its_bound() {
    let mut scene = Scene::parse(FALLING_NODE).unwrap();
    scene.solver.record_history = true;
    let mut sim = scene.simulation().unwrap();
    let mut steps = Vec::new();
    for _ in 0..scene.steps {
        steps.push(sim.step().unwrap());
    }
    for s in &steps {
        for r in &s.history {
            assert!(r.step_bound > 0.0 && r.step_bound <= 1.0, "step {}", s.step);
            assert!(r.step_length <= r.step_bound, "step {}", s.step);
        }
    }
    // The line search tries the bound first, and moving that far down decreases `g`.
    let first = steps[0].history[0];
    assert!(first.step_bound < 1.0, "{first:?}");
    assert_eq!(first.step_length, first.step_bound);
    assert!(sim.system().positions[1] > 0.0);
    let last = &steps[steps.len() - 1].history;
    assert!(last.iter().all(|r| r.step_bound == 1.0), "{last:?}");
}

/// A contact scene whose Hessian is a sum of terms large enough to assemble in two parts
/// (`shell-sphere` at 20²: bending, membrane and contact, ~10⁵ entries) runs to the same
/// positions, to the bit, on one thread and on two: the assembly's split does not depend on
/// the thread count, so neither do its sums. Red if the split were chosen by the thread count
/// (the sums' order would then differ) or a part's values went missing on one path.
#[test]
fn a_contact_scene_runs_the_same_on_one_thread_and_two() {
    let mut scene = Scene::builtin("shell-sphere")
        .expect("built-in")
        .expect("valid");
    scene.set_resolution(20).unwrap();
    let run = |threads: i64| {
        let mut s = scene.clone();
        s.solver.parallelism =
            optistep::solver::Parallelism::from_threads(threads, "threads").unwrap();
        let mut sim = s.simulation().unwrap();
        let mut iterations = 0;
        for _ in 0..12 {
            iterations += sim.step().unwrap().newton_iterations;
        }
        (sim.system().positions.clone(), iterations)
    };
    let (one, its_one) = run(1);
    let (two, its_two) = run(2);
    assert!(its_one > 12, "the drape iterates: {its_one}");
    assert_eq!(its_one, its_two);
    assert_eq!(one, two);
}
