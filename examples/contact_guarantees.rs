//! The contact guarantee on every built-in contact scene, checked from outside the solver, and
//! what contact costs there. For each scene: every state the solver visits (each step's start,
//! its first iterate, every accepted Newton iterate) is checked by brute force — no edge through
//! a triangle, every pair of primitives apart, nothing passing through anything along the
//! segments between states (`support/geometry.rs`, none of it the code that prevents
//! crossings) — and the run's cost is tabulated: Newton iterations and wall time per step, the
//! broad phase and CCD's share (`contact_ms`), the closest approach to a collider and between
//! two cloth primitives.
//!
//!     cargo run --release --example contact_guarantees [-- RESOLUTION [SCENE...]]
//!
//! Without a resolution each scene runs as built in (minutes for `drape`).

#[path = "support/geometry.rs"]
mod geometry;
#[path = "support/recorder.rs"]
mod recorder;

use optistep::scene::{Scene, BUILTIN};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let resolution: Option<usize> = args.next().map(|a| a.parse()).transpose()?;
    let only: Vec<String> = args.collect();
    println!(
        "{:<14} {:>5} {:>6} {:>9} {:>10} {:>11} {:>12} {:>12} {:>7}",
        "scene",
        "res",
        "steps",
        "its/step",
        "ms/step",
        "contact ms",
        "collider gap",
        "self gap",
        "states"
    );
    let mut failed = false;
    for (name, _) in BUILTIN {
        if !only.is_empty() && !only.iter().any(|o| o == name) {
            continue;
        }
        let mut scene = Scene::builtin(name).ok_or("listed")??;
        if !scene.has_contact() || scene.triangles.is_empty() {
            continue;
        }
        if let (Some(r), Some(_)) = (resolution, &scene.cloth) {
            scene.set_resolution(r)?;
        }
        let surfaces = recorder::surfaces(&scene, 0.0);
        let (mut sim, paths) = recorder::recorded_simulation(&scene)?;
        let (mut its, mut wall, mut contact) = (0usize, 0.0f64, 0.0f64);
        let (mut gap, mut self_gap, mut states) = (f64::INFINITY, f64::INFINITY, 0usize);
        let mut problems = Vec::new();
        for step in 1..=scene.steps {
            let start = Instant::now();
            let stats = sim.step()?;
            wall += start.elapsed().as_secs_f64();
            its += stats.newton_iterations;
            contact += stats.timings.contact.as_secs_f64();
            if let Some(g) = scene.closest_collider_distance(&sim.system().positions, sim.time()) {
                gap = gap.min(g);
            }
            // Check this step's states, then forget them.
            let path = paths.lock().unwrap().pop().unwrap_or_default();
            for (k, x) in path.iter().enumerate() {
                states += 1;
                if let Some(c) = surfaces.crossings(x).first() {
                    problems.push(format!("step {step} state {k}: {c}"));
                }
                let d = surfaces.closest(x);
                if d <= 0.0 {
                    problems.push(format!("step {step} state {k}: two primitives touch"));
                }
                self_gap = self_gap.min(d);
                if k > 0 {
                    if let Some(c) = surfaces.swept_crossings(&path[k - 1], x).first() {
                        problems.push(format!("step {step} segment {k}: {c}"));
                    }
                }
            }
        }
        let n = scene.steps as f64;
        println!(
            "{:<14} {:>5} {:>6} {:>9.1} {:>10.1} {:>11.1} {:>12.3e} {:>12.3e} {:>7}",
            name,
            // a [mesh] cloth has no resolution: "obj"
            scene
                .cloth
                .as_ref()
                .map_or("obj".to_string(), |c| c.resolution.to_string()),
            scene.steps,
            its as f64 / n,
            1e3 * wall / n,
            1e3 * contact / n,
            gap,
            self_gap,
            states
        );
        for p in problems.iter().take(5) {
            println!("    FAILED {p}");
        }
        failed |= !problems.is_empty();
    }
    if failed {
        return Err("a contact guarantee failed".into());
    }
    println!("every guarantee held at every state and along every segment");
    Ok(())
}
