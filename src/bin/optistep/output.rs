//! Files the command writes: states and stats CSV, OBJ frames, summary.json.
//!
//! Every file is written under a temporary name (`.NAME.partial`) and renamed into place only
//! when complete, so a killed run never leaves a file that looks finished.

use anyhow::{Context, Result};
use optistep::solver::StepStats;
use optistep::System;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// A file that appears under its name only on [`AtomicFile::commit`].
pub struct AtomicFile {
    temp: PathBuf,
    path: PathBuf,
    writer: Option<BufWriter<File>>,
}

impl AtomicFile {
    pub fn create(path: &Path) -> Result<Self> {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let temp = path.with_file_name(format!(".{name}.partial"));
        let file =
            File::create(&temp).with_context(|| format!("cannot create {}", temp.display()))?;
        Ok(Self {
            temp,
            path: path.to_path_buf(),
            writer: Some(BufWriter::new(file)),
        })
    }

    pub fn writer(&mut self) -> &mut BufWriter<File> {
        self.writer.as_mut().expect("writer used after commit")
    }

    pub fn commit(mut self) -> Result<()> {
        if let Some(w) = self.writer.take() {
            w.into_inner()
                .map_err(|e| e.into_error())
                .and_then(|f| f.sync_all())
                .with_context(|| format!("cannot write {}", self.temp.display()))?;
        }
        std::fs::rename(&self.temp, &self.path).with_context(|| {
            format!(
                "cannot rename {} to {}",
                self.temp.display(),
                self.path.display()
            )
        })
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.writer.is_some() {
            let _ = std::fs::remove_file(&self.temp);
        }
    }
}

/// An f64 that reads back bit-identically, compact at both ends of the range.
pub struct Num(pub f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.0;
        let a = v.abs();
        if a == 0.0 || (1e-5..1e16).contains(&a) || !v.is_finite() {
            write!(f, "{v}")
        } else {
            write!(f, "{v:e}")
        }
    }
}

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

pub const STATS_HEADER: &str = "step,time,status,newton_iterations,ls_evaluations,factorizations,symbolic_factorizations,regularizations,gradient_fallbacks,line_search_failures,criterion,step_residual,gradient_residual,energy,assembly_ms,factorization_ms,solve_ms,line_search_ms,total_ms,message";

fn quoted(s: &str) -> String {
    format!("\"{}\"", s.replace('"', "\"\""))
}

pub fn write_stats(w: &mut impl Write, s: &StepStats) -> Result<()> {
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    let t = &s.timings;
    let message = match &s.status {
        optistep::solver::StepStatus::Unconverged(reason) => reason.as_str(),
        _ => "",
    };
    writeln!(
        w,
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{}",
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
        quoted(message)
    )?;
    Ok(())
}

pub fn write_failure(w: &mut impl Write, step: usize, time: f64, message: &str) -> Result<()> {
    writeln!(
        w,
        "{step},{},failed,,,,,,,,none,,,,,,,,,{}",
        Num(time),
        quoted(message)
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
    let mut f = AtomicFile::create(path)?;
    let w = f.writer();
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
    f.commit()
}

#[cfg(test)]
mod tests {
    use super::Num;

    #[test]
    fn numbers_round_trip() {
        for v in [
            0.0,
            -0.0,
            1.0,
            0.1,
            1.0 / 3.0,
            1e-300,
            6.02e23,
            -2.5e-7,
            f64::MAX,
            f64::MIN_POSITIVE,
            123456.789,
        ] {
            let s = Num(v).to_string();
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), v.to_bits(), "{s}");
        }
    }
}
