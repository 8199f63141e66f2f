//! Files the command writes: states and stats CSV, OBJ frames, summary.json — all through
//! [`optistep::io::OutputFile`] (atomic for regular files, in place for special ones, `-` for
//! standard output) with one CSV quoting rule.

use anyhow::Result;
pub use optistep::io::{Num, OutputFile};
use optistep::solver::StepStats;
use optistep::System;
use std::io::Write;
use std::path::Path;

pub const STATES_HEADER: &str = "step,time,node,x,y,z,vx,vy,vz";

pub fn write_states(w: &mut impl Write, step: usize, time: f64, s: &System) -> Result<()> {
    for i in 0..s.node_count() {
        let (p, v) = (
            &s.positions[3 * i..3 * i + 3],
            &s.velocities[3 * i..3 * i + 3],
        );
        writeln!(
            w,
            "{step},{},{i},{},{},{},{},{},{}",
            Num(time),
            Num(p[0]),
            Num(p[1]),
            Num(p[2]),
            Num(v[0]),
            Num(v[1]),
            Num(v[2])
        )?;
    }
    Ok(())
}

/// The header of `stats.csv`: the step, the library's counters ([`StepStats::counts`]), the
/// outcome, the stages' times ([`optistep::solver::Timings::stages`]) and the message.
pub fn stats_header() -> String {
    let s = StepStats::default();
    let mut h: Vec<String> = ["step", "time", "status"].map(String::from).into();
    h.extend(s.counts().map(|(name, _)| name.to_string()));
    h.extend(["criterion", "step_residual", "gradient_residual", "energy"].map(String::from));
    h.extend(s.timings.stages().map(|(name, _)| format!("{name}_ms")));
    h.push("message".into());
    h.join(",")
}

pub fn write_stats(w: &mut impl Write, s: &StepStats) -> Result<()> {
    let message = match &s.status {
        optistep::solver::StepStatus::Unconverged(reason) => reason.as_str(),
        _ => "",
    };
    let mut row = vec![
        s.step.to_string(),
        Num(s.time).to_string(),
        s.status.name().into(),
    ];
    row.extend(s.counts().map(|(_, n)| n.to_string()));
    row.push(s.criterion.name().into());
    row.extend([s.step_residual, s.gradient_residual, s.energy].map(|v| Num(v).to_string()));
    row.extend(
        s.timings
            .stages()
            .map(|(_, d)| format!("{:.4}", d.as_secs_f64() * 1e3)),
    );
    row.push(optistep::io::csv_field(message).to_string());
    writeln!(w, "{}", row.join(","))?;
    Ok(())
}

/// A row for a step that failed: its number, time, `failed`, `none` as criterion and the
/// message; every other column empty.
pub fn write_failure(w: &mut impl Write, step: usize, time: f64, message: &str) -> Result<()> {
    let s = StepStats::default();
    let mut row = vec![step.to_string(), Num(time).to_string(), "failed".into()];
    row.extend(s.counts().map(|_| String::new()));
    row.push("none".into());
    row.extend(["", "", ""].map(String::from));
    row.extend(s.timings.stages().map(|_| String::new()));
    row.push(optistep::io::csv_field(message).to_string());
    writeln!(w, "{}", row.join(","))?;
    Ok(())
}

/// An OBJ frame: triangles for a cloth, `l` lines for a spring network.
pub fn write_obj(
    path: &Path,
    s: &System,
    triangles: &[[usize; 3]],
    lines: &[(usize, usize)],
    comment: &str,
) -> Result<()> {
    let mut f = OutputFile::create(path)?;
    let w = &mut f;
    writeln!(w, "# optistep frame: {comment}")?;
    for i in 0..s.node_count() {
        let p = &s.positions[3 * i..3 * i + 3];
        writeln!(w, "v {} {} {}", Num(p[0]), Num(p[1]), Num(p[2]))?;
    }
    if triangles.is_empty() {
        for (a, b) in lines {
            writeln!(w, "l {} {}", a + 1, b + 1)?;
        }
    } else {
        for t in triangles {
            writeln!(w, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1)?;
        }
    }
    Ok(f.commit()?)
}
