//! What self-contact costs when nothing is in contact: the benchmark cloth (N = 64, no
//! colliders) for its first 20 steps with `self_contact` off and on, alternated in one process
//! (five rounds; each round's on/off ratio pairs two runs made one after the other, so the
//! machine's drift cancels, and the median ratio is reported), with the broad phase and CCD
//! time (`contact_ms`).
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
    let mut ratios = Vec::new();
    for round in 0..5 {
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
        ratios.push(b.0 / a.0);
    }
    for v in [&mut off, &mut on, &mut ratios] {
        v.sort_by(f64::total_cmp);
    }
    println!(
        "N = {n}, {steps} steps: self-contact on / off = {:.3} (median of 5 paired rounds, range {:.3}–{:.3}; medians {:.1} / {:.1} ms per step)",
        ratios[2],
        ratios[0],
        ratios[4],
        1e3 * on[2] / steps as f64,
        1e3 * off[2] / steps as f64
    );
    Ok(())
}
