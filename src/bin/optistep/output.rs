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

pub const STATS_HEADER: &str = "step,time,status,newton_iterations,ls_evaluations,factorizations,symbolic_factorizations,regularizations,gradient_fallbacks,line_search_failures,criterion,step_residual,gradient_residual,energy,assembly_ms,factorization_ms,solve_ms,line_search_ms,total_ms,contact_ms,message";

pub fn write_stats(w: &mut impl Write, s: &StepStats) -> Result<()> {
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    let t = &s.timings;
    let message = match &s.status {
        optistep::solver::StepStatus::Unconverged(reason) => reason.as_str(),
        _ => "",
    };
    writeln!(
        w,
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{}",
        s.step,
        Num(s.time),
        s.status.name(),
        s.newton_iterations,
        s.ls_evaluations,
        s.numeric_factorizations,
        s.symbolic_factorizations,
        s.regularizations,
        s.gradient_fallbacks,
        s.line_search_failures,
        s.criterion.name(),
        Num(s.step_residual),
        Num(s.gradient_residual),
        Num(s.energy),
        ms(t.assembly),
        ms(t.factorization),
        ms(t.solve),
        ms(t.line_search),
        ms(t.total),
        ms(t.contact),
        optistep::io::csv_field(message)
    )?;
    Ok(())
}

pub fn write_failure(w: &mut impl Write, step: usize, time: f64, message: &str) -> Result<()> {
    writeln!(
        w,
        "{step},{},failed,,,,,,,,none,,,,,,,,,,{}",
        Num(time),
        optistep::io::csv_field(message)
    )?;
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
