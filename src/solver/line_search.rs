//! Line searches along a Newton direction.
//!
//! `none`, `backtracking`, `more-thuente` and `hager-zhang` are argmin's solvers run as a nested
//! `Executor` (except `none`, the full step); `robust-armijo` is ours: Armijo backtracking that
//! also accepts a step whose energy change is at round-off level when the directional
//! derivative proves progress, which is where stiff problems otherwise stall with
//! `ΔE ≈ 1e-16 |E|`. Every variant shrinks the step on a non-finite trial, and a failed argmin
//! search is retried with robust Armijo (counted in [`StepStats::line_search_failures`]). An
//! argmin search that "succeeds" with a decrease below round-off (`1e-12 |g|`, where backtracking
//! accepts a tiny step by luck and Newton stalls) counts as failed too. Robust Armijo can also
//! measure the sufficient decrease from Zhang and Hager's non-monotone average of earlier
//! iterates' `g` ([`Nonmonotone`]) instead of from the current one.

use super::{IncrementalPotential, StepStats};
use argmin::core::{Executor, State, TerminationReason};
use argmin::solver::linesearch::condition::ArmijoCondition;
use argmin::solver::linesearch::{
    BacktrackingLineSearch, HagerZhangLineSearch, LineSearch, MoreThuenteLineSearch,
};
use nalgebra::DVector;

/// Armijo sufficient-decrease constant.
const ARMIJO_C: f64 = 1e-4;
/// Halvings before a backtracking search gives up (α ≥ 2⁻⁶⁰ ≈ 1e-18).
const MAX_HALVINGS: u64 = 60;
/// Iterations before a Moré–Thuente or Hager–Zhang search gives up.
const MAX_WOLFE_ITERATIONS: u64 = 40;
/// Relative size of an energy change that f64 sums cannot be trusted to resolve.
const ROUND_OFF: f64 = 1e-12;

/// The energy change below which a comparison of `g` values means nothing.
fn noise(a: f64, b: f64) -> f64 {
    ROUND_OFF * a.abs().max(b.abs())
}

/// The line-search variants, by their scene-file names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum LineSearchKind {
    /// `none`: the full (possibly capped) step.
    None,
    /// `backtracking`: Armijo with `c = 1e-4`, halving (argmin).
    Backtracking,
    /// `robust-armijo` (default): Armijo plus round-off-aware acceptance (ours).
    #[default]
    RobustArmijo,
    /// `more-thuente`: strong Wolfe, `c₁ = 1e-4`, `c₂ = 0.9` (argmin).
    MoreThuente,
    /// `hager-zhang`: approximate Wolfe (argmin).
    HagerZhang,
}

impl LineSearchKind {
    /// Every variant.
    pub const ALL: [LineSearchKind; 5] = [
        LineSearchKind::None,
        LineSearchKind::Backtracking,
        LineSearchKind::RobustArmijo,
        LineSearchKind::MoreThuente,
        LineSearchKind::HagerZhang,
    ];

    /// The scene-file name.
    pub fn name(self) -> &'static str {
        match self {
            LineSearchKind::None => "none",
            LineSearchKind::Backtracking => "backtracking",
            LineSearchKind::RobustArmijo => "robust-armijo",
            LineSearchKind::MoreThuente => "more-thuente",
            LineSearchKind::HagerZhang => "hager-zhang",
        }
    }

    /// Parses a scene-file name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// [`LineSearchKind::from_name`], or an error naming `setting` and the choices.
    pub fn parse(name: &str, setting: &str) -> Result<Self, crate::ModelError> {
        Self::from_name(name).ok_or_else(|| {
            crate::error::unknown_name(setting, "line search", name, &Self::ALL.map(Self::name))
        })
    }
}

/// The accepted point of a line search.
pub(crate) struct Accepted {
    pub y: DVector<f64>,
    pub cost: f64,
    pub gradient: Option<DVector<f64>>,
    pub alpha: f64,
}

fn trial(y: &DVector<f64>, d: &DVector<f64>, alpha: f64) -> DVector<f64> {
    let mut t = y.clone();
    t.axpy(alpha, d, 1.0);
    t
}

/// Where a line search starts: the iterate, its cost and gradient, the direction and the
/// largest step length allowed.
pub(crate) struct Start<'a> {
    pub y: &'a DVector<f64>,
    pub cost: f64,
    /// the value robust Armijo's sufficient decrease is measured from: `cost`, or a
    /// non-monotone reference above it ([`Nonmonotone`]); argmin's searches use `cost`
    pub reference: f64,
    pub grad: &'a DVector<f64>,
    pub d: &'a DVector<f64>,
    pub alpha_max: f64,
}

/// Zhang and Hager's non-monotone reference for the Armijo test (*A nonmonotone line search
/// technique and its application to unconstrained optimization*, SIAM J. Optim. 14(4), 2004):
/// a weighted average of the `g` values accepted so far,
///
/// `C₀ = g₀, Q₀ = 1;  Q_{k+1} = η Q_k + 1,  C_{k+1} = (η Q_k C_k + g_{k+1}) / Q_{k+1}`,
///
/// so `η = 0` is the monotone test and `η = 1` compares with the mean of every accepted value.
/// Each accepted `g_{k+1} ≤ C_k` keeps `g_{k+1} ≤ C_{k+1} ≤ C_k`: the reference never rises.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Nonmonotone {
    c: f64,
    q: f64,
}

impl Nonmonotone {
    /// The reference at the first iterate, `g₀`.
    pub fn new(cost: f64) -> Self {
        Self { c: cost, q: 1.0 }
    }

    /// `C_k`, the value the Armijo test compares with.
    pub fn value(&self) -> f64 {
        self.c
    }

    /// Takes in the accepted iterate's `g`, weighting the history by `eta`.
    pub fn update(&mut self, cost: f64, eta: f64) {
        let q = eta * self.q + 1.0;
        self.c = (eta * self.q * self.c + cost) / q;
        self.q = q;
    }
}

/// Searches along `d` from `y`, first trying `alpha_max`.
pub(crate) fn search(
    kind: LineSearchKind,
    ip: &IncrementalPotential,
    start: Start,
    stats: &mut StepStats,
) -> Result<Accepted, String> {
    let Start {
        y,
        cost,
        reference,
        grad,
        d,
        alpha_max,
    } = start;
    let before = ip.counters();
    let result = match kind {
        LineSearchKind::None => full_step(ip, y, d, alpha_max),
        LineSearchKind::RobustArmijo => robust_armijo(ip, y, cost, reference, grad, d, alpha_max),
        LineSearchKind::Backtracking | LineSearchKind::MoreThuente | LineSearchKind::HagerZhang => {
            match argmin_search(kind, ip, y, cost, grad, d, alpha_max) {
                // A decrease below round-off is luck, not progress: treat it as a failure.
                Some(a) if a.cost.is_finite() && cost - a.cost > noise(cost, a.cost) => Ok(a),
                _ => {
                    stats.line_search_failures += 1;
                    robust_armijo(ip, y, cost, cost, grad, d, alpha_max)
                }
            }
        }
    };
    let after = ip.counters();
    stats.ls_evaluations += after.0 - before.0;
    stats.ls_gradient_evaluations += after.1 - before.1;
    stats.non_finite_trials += after.2 - before.2;
    result
}

fn evaluate(ip: &IncrementalPotential, t: &DVector<f64>) -> f64 {
    let c = ip.value(t.as_slice());
    if c.is_finite() {
        c
    } else {
        f64::INFINITY
    }
}

fn full_step(
    ip: &IncrementalPotential,
    y: &DVector<f64>,
    d: &DVector<f64>,
    alpha_max: f64,
) -> Result<Accepted, String> {
    let mut alpha = alpha_max;
    for _ in 0..MAX_HALVINGS {
        let t = trial(y, d, alpha);
        let c = evaluate(ip, &t);
        if c.is_finite() {
            return Ok(Accepted {
                y: t,
                cost: c,
                gradient: None,
                alpha,
            });
        }
        alpha *= 0.5;
    }
    Err("every trial point had a non-finite energy".into())
}

/// Armijo backtracking by halvings from `alpha_max`: accepts `g(y + αd) ≤ reference + c α
/// ∇gᵀd` when that is resolved against `reference` (the monotone test at `reference = cost`),
/// or a change below round-off that the directional derivative proves a decrease from `cost`.
fn robust_armijo(
    ip: &IncrementalPotential,
    y: &DVector<f64>,
    cost: f64,
    reference: f64,
    grad: &DVector<f64>,
    d: &DVector<f64>,
    alpha_max: f64,
) -> Result<Accepted, String> {
    let slope = grad.dot(d);
    let mut alpha = alpha_max;
    for _ in 0..MAX_HALVINGS {
        let t = trial(y, d, alpha);
        let c = evaluate(ip, &t);
        if c.is_finite() {
            let resolved = reference - c > noise(reference, c);
            if resolved && c <= reference + ARMIJO_C * alpha * slope {
                return Ok(Accepted {
                    y: t,
                    cost: c,
                    gradient: None,
                    alpha,
                });
            }
            // An energy change below what f64 can resolve: let the directional derivative
            // decide. Along a quadratic g(α) = g₀ + sα + ½κα², |g'(α)| < |s| holds exactly when
            // 0 < α < 2|s|/κ, i.e. exactly when g(α) < g₀: a decrease proven by the gradient.
            if (c - cost).abs() <= noise(cost, c) {
                let mut g = DVector::zeros(t.len());
                ip.gradient_into(t.as_slice(), g.as_mut_slice());
                let slope_t = g.dot(d);
                if slope_t.is_finite() && slope_t.abs() < slope.abs() {
                    return Ok(Accepted {
                        y: t,
                        cost: c,
                        gradient: Some(g),
                        alpha,
                    });
                }
            }
        }
        alpha *= 0.5;
    }
    Err(format!(
        "no step along the Newton direction decreases the energy (slope {slope:.3e})"
    ))
}

fn argmin_search(
    kind: LineSearchKind,
    ip: &IncrementalPotential,
    y: &DVector<f64>,
    cost: f64,
    grad: &DVector<f64>,
    d: &DVector<f64>,
    alpha_max: f64,
) -> Option<Accepted> {
    type P = DVector<f64>;
    macro_rules! run {
        ($ls:expr, $iters:expr) => {{
            let mut ls = $ls;
            ls.search_direction(d.clone());
            ls.initial_step_length(alpha_max).ok()?;
            let res = Executor::new(ip, ls)
                .configure(|s| {
                    s.param(y.clone())
                        .gradient(grad.clone())
                        .cost(cost)
                        .max_iters($iters)
                })
                .ctrlc(false)
                .timer(false)
                .run()
                .ok()?;
            let mut state = res.state;
            if state.get_termination_reason() != Some(&TerminationReason::SolverConverged) {
                return None;
            }
            let cost = state.get_cost();
            let gradient = state.take_gradient();
            let t = state.take_param()?;
            let alpha = (&t - y).dot(d) / d.dot(d);
            Some(Accepted {
                y: t,
                cost,
                gradient,
                alpha,
            })
        }};
    }
    match kind {
        LineSearchKind::Backtracking => {
            let ls: BacktrackingLineSearch<P, P, ArmijoCondition<f64>, f64> =
                BacktrackingLineSearch::new(ArmijoCondition::new(ARMIJO_C).ok()?)
                    .rho(0.5)
                    .ok()?;
            let mut a = run!(ls, MAX_HALVINGS)?;
            // Armijo needs no gradient; argmin's state may still carry the initial one.
            a.gradient = None;
            Some(a)
        }
        LineSearchKind::MoreThuente => {
            let ls: MoreThuenteLineSearch<P, P, f64> = MoreThuenteLineSearch::new()
                .with_c(ARMIJO_C, 0.9)
                .ok()?
                .with_bounds(f64::EPSILON * alpha_max, alpha_max)
                .ok()?;
            run!(ls, MAX_WOLFE_ITERATIONS)
        }
        LineSearchKind::HagerZhang => {
            let ls: HagerZhangLineSearch<P, P, f64> = HagerZhangLineSearch::new()
                .with_bounds(f64::EPSILON * alpha_max, alpha_max)
                .ok()?;
            run!(ls, MAX_WOLFE_ITERATIONS)
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::{Energy, HessianMode, HessianTriplets};
    use crate::model::DofMap;

    /// `E = C + a x₀ + ½ κ x₀²` with a huge constant `C`: energy changes along `x₀` are far
    /// below what f64 resolves at `|E| ≈ C`, so only the gradient can tell up from down.
    struct Offset {
        c: f64,
        a: f64,
        kappa: f64,
    }

    impl Energy for Offset {
        fn name(&self) -> &str {
            "offset"
        }
        fn energy(&self, x: &[f64]) -> f64 {
            self.c + self.a * x[0] + 0.5 * self.kappa * x[0] * x[0]
        }
        fn add_gradient(&self, x: &[f64], grad: &mut [f64]) {
            grad[0] += self.a + self.kappa * x[0];
        }
        fn add_hessian(&self, _x: &[f64], _mode: HessianMode, out: &mut HessianTriplets) {
            out.push(0, 0, self.kappa);
        }
    }

    /// Below round-off, robust Armijo accepts a step only where the slope proves a decrease:
    /// along `g(α) = C + sα + ½κα²` that is `|s + κα| < |s|`, i.e. `α < 2|s|/κ`. A full step
    /// with `κ = 10|s|` goes uphill (`g(1) − g(0) = 4|s|`, unresolvable next to `C = 1e6`) and
    /// must be rejected; the first halving inside `α < 0.2` is taken.
    #[test]
    #[allow(clippy::float_cmp)] // α is a power of two, exactly
    fn an_unresolved_uphill_step_is_rejected() {
        let (a, kappa) = (-1e-8, 1e-7);
        let e = Offset { c: 1e6, a, kappa };
        along_the_first_axis(&e, |ip, y, cost, grad, d| {
            assert!(grad.dot(d) < 0.0, "a descent direction");
            // The full step is uphill in exact arithmetic but invisible in f64.
            let up = 0.5 * kappa + a;
            assert!(up > 0.0 && up < noise(cost, cost));
            let accepted = robust_armijo(ip, y, cost, cost, grad, d, 1.0).unwrap();
            assert!(
                accepted.alpha < 2.0 * a.abs() / kappa,
                "accepted α = {}",
                accepted.alpha
            );
            assert_eq!(accepted.alpha, 0.125);
            // And the accepted point is lower in exact arithmetic.
            let t = accepted.alpha;
            assert!(a * t + 0.5 * kappa * t * t < 0.0);
        });
    }

    /// Runs `check(ip, y, g(y), ∇g(y), d)` at `y = 0` along `d = e₀`, under a negligible
    /// inertia (weight 1e30 s²): `g` is the energy alone.
    fn along_the_first_axis(
        e: &Offset,
        check: impl FnOnce(&IncrementalPotential, &DVector<f64>, f64, &DVector<f64>, &DVector<f64>),
    ) {
        let map = DofMap::new(&[false]);
        let x0 = [0.0; 3];
        let ip = IncrementalPotential::new(e, &map, &x0, &x0, &[1.0; 3], 1e30);
        let y = DVector::zeros(3);
        let mut grad = DVector::zeros(3);
        ip.gradient_into(y.as_slice(), grad.as_mut_slice());
        let cost = ip.value(y.as_slice());
        let d = DVector::from_vec(vec![1.0, 0.0, 0.0]);
        check(&ip, &y, cost, &grad, &d);
    }

    /// Zhang and Hager's average by hand: `η = 1` is the running mean, `η = 0` the last value,
    /// and values that each stay below the reference keep it falling and above them.
    #[test]
    fn the_nonmonotone_reference_is_zhang_and_hagers_average() {
        let mut mean = Nonmonotone::new(4.0);
        mean.update(2.0, 1.0);
        approx::assert_relative_eq!(mean.value(), 3.0, max_relative = 1e-15);
        mean.update(0.0, 1.0);
        approx::assert_relative_eq!(mean.value(), 2.0, max_relative = 1e-15);
        let mut last = Nonmonotone::new(4.0);
        last.update(2.5, 0.0);
        approx::assert_relative_eq!(last.value(), 2.5, max_relative = 1e-15);
        // η = 0.85: C₁ = (0.85·4 + 3)/1.85, then Q₁ = 1.85.
        let mut r = Nonmonotone::new(4.0);
        r.update(3.0, 0.85);
        approx::assert_relative_eq!(r.value(), 6.4 / 1.85, max_relative = 1e-15);
        // A sequence that rises between iterates but stays below the reference each time.
        let mut r = Nonmonotone::new(10.0);
        for g in [6.0, 7.0, 5.0, 5.9, 4.0, 4.5] {
            let before = r.value();
            assert!(g < before, "the sequence stays below its reference");
            r.update(g, 0.85);
            assert!(
                g <= r.value() && r.value() <= before,
                "{g}: {} after {before}",
                r.value()
            );
        }
    }

    /// Against a reference above `g(y)`, robust Armijo takes a full step that rises from `g(y)`
    /// but stays below the reference by the sufficient decrease; against `g(y)` itself (the
    /// monotone test) it halves to a lower point.
    #[test]
    #[allow(clippy::float_cmp)] // α is a power of two, exactly
    fn a_nonmonotone_reference_accepts_a_full_step_slightly_uphill() {
        // g(α) = sα + ½κα² with κ = 2.2|s|: g(1) = 0.1|s| above g(0), g(½) = −0.225|s| below.
        let (a, kappa) = (-1.0, 2.2);
        let e = Offset { c: 0.0, a, kappa };
        along_the_first_axis(&e, |ip, y, cost, grad, d| {
            let up = a + 0.5 * kappa;
            assert!(up > 0.0);
            let monotone = robust_armijo(ip, y, cost, cost, grad, d, 1.0).unwrap();
            assert_eq!(monotone.alpha, 0.5);
            assert!(monotone.cost < cost);
            // A reference 0.2|s| above g(0): the full step passes, 0.1|s| up.
            let relaxed = robust_armijo(ip, y, cost, cost + 0.2, grad, d, 1.0).unwrap();
            assert_eq!(relaxed.alpha, 1.0);
            approx::assert_relative_eq!(relaxed.cost - cost, up, max_relative = 1e-12);
            // A reference only 0.1|s| above: g(1) is not below it by c|s|, so it halves again.
            let tight = robust_armijo(ip, y, cost, cost + up, grad, d, 1.0).unwrap();
            assert_eq!(tight.alpha, 0.5);
        });
    }
}
