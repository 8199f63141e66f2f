//! What self-contact costs when nothing is in contact: the benchmark cloth (N = 64, no
//! colliders) for its first 20 steps with `self_contact` off and on, alternated in one process
//! (three rounds each, the median kept), with the broad phase and CCD time (`contact_ms`).
//!
//!     cargo run --release --example contact_overhead [-- N STEPS]

use optistep::scene::{builtin, Scene};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map_or(Ok(64), |a| a.parse())?;
    let steps: usize = args.next().map_or(Ok(20), |a| a.parse())?;
    let mut scene = Scene::parse(builtin("bench-cloth").ok_or("no bench-cloth")?)?;
    scene.set_resolution(n)?;
    let run = |self_contact: bool| -> Result<(f64, f64, usize, f64), Box<dyn std::error::Error>> {
        let mut s = scene.clone();
        s.contact.self_contact = self_contact;
        let check = s.surface_check().ok_or("no cloth")?;
        let mut sim = s.simulation()?;
        let (mut contact, mut its) = (0.0, 0);
        let start = Instant::now();
        for _ in 0..steps {
            let st = sim.step()?;
            contact += st.timings.contact.as_secs_f64();
            its += st.newton_iterations;
        }
        let wall = start.elapsed().as_secs_f64();
        Ok((wall, contact, its, check.closest(&sim.system().positions)))
    };
    let mut off = Vec::new();
    let mut on = Vec::new();
    for round in 0..3 {
        let a = run(false)?;
        let b = run(true)?;
        println!(
            "round {round}: off {:.1} ms/step ({} its), on {:.1} ms/step ({} its, contact {:.1} ms/step, closest pair {:.2e} m)",
            1e3 * a.0 / steps as f64,
            a.2,
            1e3 * b.0 / steps as f64,
            b.2,
            1e3 * b.1 / steps as f64,
            b.3
        );
        off.push(a.0);
        on.push(b.0);
    }
    off.sort_by(f64::total_cmp);
    on.sort_by(f64::total_cmp);
    println!(
        "N = {n}, {steps} steps: self-contact on / off = {:.3} (medians {:.1} / {:.1} ms per step)",
        on[1] / off[1],
        1e3 * on[1] / steps as f64,
        1e3 * off[1] / steps as f64
    );
    Ok(())
}
