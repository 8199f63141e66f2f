//! `optistep bench` and `optistep export-hessian`: the speed measurements of the benchmark
//! cloth, and the first Newton Hessian for outside tools.

use crate::output::OutputFile;
use crate::Overrides;
use anyhow::{bail, Context, Result};
use optistep::solver::UnconvergedPolicy;
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct BenchArgs {
    /// cloth sizes N (vertices per side), comma-separated
    #[arg(long, default_value = "32,64,81,128")]
    sizes: String,
    /// scene (default the built-in bench-cloth)
    #[arg(long, default_value = "bench-cloth")]
    scene: String,
    /// also write the table as CSV
    #[arg(long)]
    csv: Option<PathBuf>,
    #[command(flatten)]
    overrides: Overrides,
}

/// Peak resident memory since the last reset, MiB (Linux; NaN elsewhere).
fn peak_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kib| kib / 1024.0)
}

fn reset_peak() {
    // Writing 5 to clear_refs resets VmHWM (Linux ≥ 4.0); harmless where unsupported.
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

pub fn bench(args: BenchArgs) -> Result<()> {
    let sizes: Vec<usize> = args
        .sizes
        .split(',')
        .map(|v| {
            v.trim()
                .parse::<usize>()
                .with_context(|| format!("--sizes: `{v}` is not a size"))
        })
        .collect::<Result<_>>()?;
    if sizes.is_empty() {
        bail!("--sizes: give at least one size");
    }
    let header = "N,dofs,nnz_h,nnz_l,newton_per_step,max_newton,capped_steps,factorizations_per_step,solves_per_step,inner_per_step,factorizations_per_iteration,ms_per_step,ms_per_iteration,assembly_pct,factorization_pct,solve_pct,line_search_pct,other_pct,peak_mib,steps";
    say!(
        "{:>4} {:>7} {:>9} {:>10} {:>9} {:>4} {:>4} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9}  {:>5} {:>5} {:>5} {:>5} {:>5}  {:>8}",
        "N", "DOFs", "nnz(H)", "nnz(L)", "its/step", "max", "cap", "fact/st", "solv/st", "inner/st", "fact/it", "ms/step", "ms/iter", "asm%", "fac%", "sol%", "ls%", "oth%", "peak MiB"
    );
    let mut rows = Vec::new();
    for n in sizes {
        let mut overrides = args.overrides.clone();
        overrides.resolution = Some(n);
        let scene = crate::load_scene(&args.scene, &overrides)?;
        reset_peak();
        let mut sim = scene.simulation().map_err(|e| anyhow::anyhow!("{e}"))?;
        let (mut its, mut asm, mut fac, mut sol, mut ls, mut total) =
            (0usize, 0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut capped, mut most, mut facts) = (0usize, 0usize, 0usize);
        let (mut solves, mut inner) = (0usize, 0usize);
        for _ in 0..scene.steps {
            let s = sim.step().map_err(|e| anyhow::anyhow!("N = {n}: {e}"))?;
            its += s.newton_iterations;
            most = most.max(s.newton_iterations);
            facts += s.numeric_factorizations;
            solves += s.solves;
            inner += s.inner_iterations + s.warm_start_iterations;
            capped += usize::from(s.status != optistep::solver::StepStatus::Converged);
            asm += s.timings.assembly.as_secs_f64();
            fac += s.timings.factorization.as_secs_f64();
            sol += s.timings.solve.as_secs_f64();
            ls += s.timings.line_search.as_secs_f64();
            total += s.timings.total.as_secs_f64();
        }
        let peak = peak_mib();
        let (dofs, nnz_h, nnz_l) = sim.newton_cache().sizes().unwrap_or((0, 0, 0));
        let steps = scene.steps as f64;
        let pct = |v: f64| 100.0 * v / total;
        let other = total - asm - fac - sol - ls;
        let (per_step, fact_per_it) = (its as f64 / steps, facts as f64 / its.max(1) as f64);
        let (fact_step, solve_step, inner_step) = (
            facts as f64 / steps,
            solves as f64 / steps,
            inner as f64 / steps,
        );
        let (ms_step, ms_it) = (1e3 * total / steps, 1e3 * total / its.max(1) as f64);
        let shares = [asm, fac, sol, ls, other].map(pct);
        let [p_asm, p_fac, p_sol, p_ls, p_oth] = shares;
        say!(
            "{n:>4} {dofs:>7} {nnz_h:>9} {nnz_l:>10} {per_step:>9.2} {most:>4} {capped:>4} {fact_step:>8.2} {solve_step:>8.2} {inner_step:>8.2} {fact_per_it:>8.2} {ms_step:>9.2} {ms_it:>9.3}  {p_asm:>5.1} {p_fac:>5.1} {p_sol:>5.1} {p_ls:>5.1} {p_oth:>5.1}  {peak:>8.1}"
        );
        rows.push(format!(
            "{n},{dofs},{nnz_h},{nnz_l},{per_step:.3},{most},{capped},{fact_step:.3},{solve_step:.3},{inner_step:.3},{fact_per_it:.3},{ms_step:.3},{ms_it:.4},{p_asm:.2},{p_fac:.2},{p_sol:.2},{p_ls:.2},{p_oth:.2},{peak:.1},{}",
            scene.steps
        ));
    }
    if let Some(path) = &args.csv {
        let mut f = OutputFile::create(path)?;
        writeln!(f, "{header}")?;
        for r in &rows {
            writeln!(f, "{r}")?;
        }
        f.commit()?;
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct ExportArgs {
    /// scene file or built-in scene name
    scene: String,
    /// Matrix Market file to write
    #[arg(long)]
    out: PathBuf,
    /// `symmetric` (standard: lower triangle, header `symmetric`) or `lower` (the lower
    /// triangle under a `general` header, which `../shared/bench/cholmod_factor.py` expects:
    /// scipy's reader mirrors a symmetric file and that script then adds the mirror again)
    #[arg(long, default_value = "symmetric")]
    format: String,
    /// also time faer's numeric factorisation and solve of this matrix over this many repeats
    /// (sequential), to set beside `cholmod_factor.py` on the same file
    #[arg(long, default_value_t = 0)]
    time: usize,
    #[command(flatten)]
    overrides: Overrides,
}

/// Writes the Hessian of the first Newton iteration of step 1 (lower triangle, symmetric).
pub fn export_hessian(args: ExportArgs) -> Result<()> {
    let mut scene = crate::load_scene(&args.scene, &args.overrides)?;
    scene.solver.max_iterations = 1;
    scene.solver.on_unconverged = UnconvergedPolicy::Accept;
    let asked = scene.solver.ordering;
    let mut sim = scene.simulation().map_err(|e| anyhow::anyhow!("{e}"))?;
    if sim.integrator().is_explicit() {
        bail!(
            "--method: {} is explicit: it has no Hessian",
            sim.integrator().name()
        );
    }
    sim.step().map_err(|e| anyhow::anyhow!("{e}"))?;
    let Some((col_ptr, row_idx, values)) = sim.newton_cache().hessian() else {
        bail!("no Hessian was assembled (nothing to solve?)");
    };
    let symmetric = match args.format.as_str() {
        "symmetric" => true,
        "lower" => false,
        f => bail!("--format: unknown format `{f}` (expected symmetric or lower)"),
    };
    write_mtx(&args.out, col_ptr, row_idx, values, symmetric)?;
    say!(
        "wrote {} ({} DOFs, {} stored entries of the lower triangle)",
        args.out.display(),
        col_ptr.len() - 1,
        values.len()
    );
    if args.time > 0 {
        use optistep::solver::linear::{Parallelism, SparseCholesky};
        use std::time::Instant;
        let n = col_ptr.len() - 1;
        let t = Instant::now();
        // The solver's own ordering (the scene's `ordering`), so the figure is of the
        // factorisation the solver runs.
        let order = sim.newton_cache().elimination_order();
        // Named from the order the analysis used: nested dissection falls back to AMD where
        // the free DOFs do not come in node triples.
        let ordering = match order {
            Some(_) => asked,
            None => optistep::solver::ordering::Ordering::Amd,
        };
        let mut chol =
            SparseCholesky::analyse_ordered(n, col_ptr, row_idx, Parallelism::Sequential, order)
                .map_err(|e| anyhow::anyhow!(e))?;
        let analyse = t.elapsed().as_secs_f64() * 1e3;
        // faer's own LLᵀ, the reference; then ours (the solver's) on one and two threads.
        let (median, min) = median_min_ms(args.time, || {
            if !chol.factorize_reference(col_ptr, row_idx, values) {
                bail!("the exported Hessian is not positive definite");
            }
            Ok(())
        })?;
        let mut reference = vec![1.0; n];
        chol.solve_in_place(&mut reference);
        say!(
            "faer's L Lᵀ (supernodal, {}, sequential): analyse {analyse:.2} ms, factor {median:.2}/{min:.2} ms (median/min of {}), nnz(L) {}",
            ordering.name(),
            args.time,
            chol.factor_nnz()
        );
        let scale = reference.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for threads in [1, 2] {
            let mut own = SparseCholesky::analyse_ordered(
                n,
                col_ptr,
                row_idx,
                Parallelism::Threads(threads),
                order,
            )
            .map_err(|e| anyhow::anyhow!(e))?;
            let (median, min) = median_min_ms(args.time, || {
                if !own.factorize(col_ptr, row_idx, values) {
                    bail!("the exported Hessian is not positive definite");
                }
                Ok(())
            })?;
            let mut x = vec![1.0; n];
            let (solve_median, solve_min) = median_min_ms(args.time, || {
                x.fill(1.0);
                own.solve_in_place(&mut x);
                Ok(())
            })?;
            let differs = x
                .iter()
                .zip(&reference)
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
                / scale;
            say!(
                "optistep's L Lᵀ ({threads} thread{}): factor {median:.2}/{min:.2} ms, solve {solve_median:.2}/{solve_min:.2} ms (median/min of {}); the solution differs from faer's by {differs:.1e} (relative, ∞-norm)",
                if threads == 1 { "" } else { "s" },
                args.time
            );
        }
        // The modified L D Lᵀ (`modification = "modified-cholesky"`) on the same matrix,
        // Jacobi-scaled (the solver scales by the inertia; the cost is the same); the Hessian
        // is positive definite, so no pivot moves.
        let scaling: Vec<f64> = (0..n)
            .map(|j| {
                (col_ptr[j]..col_ptr[j + 1])
                    .find(|&k| row_idx[k] == j)
                    .map_or(1.0, |k| values[k].abs().sqrt().recip())
            })
            .collect();
        let (median, min) = median_min_ms(args.time, || {
            if !chol.factorize_modified((col_ptr, row_idx, values), &scaling, 0.0, 1.0) {
                bail!("the modified factorisation of the exported Hessian failed");
            }
            Ok(())
        })?;
        say!(
            "optistep's modified L D Lᵀ (Gill–Murray–Wright bound, 1 thread): factor {median:.2}/{min:.2} ms (median/min of {})",
            args.time
        );
    }
    Ok(())
}

/// The median and the least wall time of `runs ≥ 1` runs of `run`, in milliseconds.
fn median_min_ms(runs: usize, mut run: impl FnMut() -> Result<()>) -> Result<(f64, f64)> {
    let mut times = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t = std::time::Instant::now();
        run()?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    Ok((times[times.len() / 2], times[0]))
}

fn write_mtx(
    path: &Path,
    col_ptr: &[usize],
    row_idx: &[usize],
    values: &[f64],
    symmetric: bool,
) -> Result<()> {
    let n = col_ptr.len() - 1;
    let mut f = OutputFile::create(path)?;
    let w = &mut f;
    writeln!(
        w,
        "%%MatrixMarket matrix coordinate real {}",
        if symmetric { "symmetric" } else { "general" }
    )?;
    writeln!(
        w,
        "% optistep: Hessian M/(c h^2) + d2E of the first Newton iteration, lower triangle"
    )?;
    writeln!(w, "{n} {n} {}", values.len())?;
    for j in 0..n {
        for p in col_ptr[j]..col_ptr[j + 1] {
            writeln!(w, "{} {} {:e}", row_idx[p] + 1, j + 1, values[p])?;
        }
    }
    Ok(f.commit()?)
}
