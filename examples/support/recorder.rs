//! An energy term that adds nothing and records the states the solver visits — each step's
//! start, its first iterate and every accepted Newton iterate — so the contact guarantee can
//! be checked on the very segments the line search moved along, from outside the solver.
#![allow(dead_code)]

use optistep::energy::{Energy, HessianMode, HessianTriplets, StepContext};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// The states of one step, in the order visited.
pub type Path = Vec<Vec<f64>>;

#[derive(Default)]
pub struct Recorder {
    pub steps: Arc<Mutex<Vec<Path>>>,
    fresh: AtomicBool,
}

impl Recorder {
    pub fn new() -> (Self, Arc<Mutex<Vec<Path>>>) {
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
