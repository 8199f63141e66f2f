//! An energy term that adds nothing and records the states the solver visits — each step's
//! start, its first iterate and every accepted Newton iterate — so the contact guarantee can
//! be checked on the very segments the line search moved along, from outside the solver.
#![allow(dead_code)]

use optistep::energy::{Energy, HessianMode, HessianTriplets, Shape, StepContext};
use optistep::scene::Scene;
use optistep::Simulation;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// The states of one step, in the order visited.
pub type Path = Vec<Vec<f64>>;
/// Every step's states so far, shared with the recorder inside a simulation.
pub type Steps = Arc<Mutex<Vec<Path>>>;

#[derive(Default)]
pub struct Recorder {
    pub steps: Steps,
    fresh: AtomicBool,
}

impl Recorder {
    pub fn new() -> (Self, Steps) {
        let r = Self::default();
        let steps = r.steps.clone();
        (r, steps)
    }

    fn push(&self, x: &[f64]) {
        if let Some(path) = self.steps.lock().unwrap().last_mut() {
            if path.last().map(|p| p.as_slice()) != Some(x) {
                path.push(x.to_vec());
            }
        }
    }
}

impl Energy for Recorder {
    fn name(&self) -> &str {
        "recorder"
    }
    fn energy(&self, _x: &[f64]) -> f64 {
        0.0
    }
    fn add_gradient(&self, x: &[f64], _grad: &mut [f64]) {
        // The first gradient of a step is taken at its first iterate.
        if self.fresh.swap(false, Ordering::SeqCst) {
            self.push(x);
        }
    }
    fn add_hessian(&self, _x: &[f64], _mode: HessianMode, _out: &mut HessianTriplets) {}
    fn begin_step(&mut self, step: &StepContext) {
        self.steps.lock().unwrap().push(vec![step.x.to_vec()]);
        self.fresh.store(true, Ordering::SeqCst);
    }
    fn stiffen(&self, x: &[f64]) -> bool {
        self.push(x);
        false
    }
}

/// A simulation of `scene` with a recorder among its terms, and the recorder's steps.
pub fn recorded_simulation(
    scene: &Scene,
) -> Result<(Simulation, Steps), Box<dyn std::error::Error>> {
    let mut energy = scene.energy()?;
    let (rec, steps) = Recorder::new();
    energy.push(rec);
    let sim = Simulation::new(
        scene.system.clone(),
        energy,
        scene.method,
        scene.dt,
        scene.solver.clone(),
    )?;
    Ok((sim, steps))
}

/// The scene's cloth surface and its mesh colliders where they are at time `t`, for the
/// independent checks.
pub fn surfaces(scene: &Scene, t: f64) -> super::geometry::Surfaces {
    let mut s = super::geometry::Surfaces::new(&scene.triangles);
    for c in &scene.colliders {
        if let Shape::Mesh(m) = &c.shape {
            let o = c.offset(t);
            let v = m
                .vertices()
                .iter()
                .map(|p| [p[0] + o.x, p[1] + o.y, p[2] + o.z])
                .collect();
            s.add_obstacle(v, m.triangles().to_vec());
        }
    }
    s
}
