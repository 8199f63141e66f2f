//! Time-integration rules, each reduced to one minimisation.
//!
//! Every implicit rule advances `(xⁿ, vⁿ)` by minimising the incremental potential
//!
//! $$ g(y) = \frac{1}{2 c h^2} \lVert y - \hat y \rVert_M^2 + E(y), $$
//!
//! whose stationarity condition `M (y − ŷ)/(c h²) = f(y)` is the update itself. An integrator is
//! therefore small: it supplies the weight `c h²` and predictor `ŷ` ([`Plan::Implicit`]) and
//! rebuilds `(xⁿ⁺¹, vⁿ⁺¹)` from the minimiser `y*` ([`Integrator::rebuild`]). Explicit rules
//! return the new state directly ([`Plan::Explicit`]) and never cause a Hessian to be assembled.
//!
//! - [`TwoRuleFamily`]: the two-rule family `(β, θ, γ)` with presets forward Euler, symplectic
//!   Euler, backward Euler, trapezoid and implicit midpoint;
//! - [`Bdf2`]: the two-step backward differentiation formula (first step backward Euler);
//! - [`Newmark`]: Newmark-β with user-set `(β_N, γ_N)`.
//!
//! [`Method`] names them all for scene files and the command line.

mod bdf2;
mod family;
mod newmark;

pub use bdf2::Bdf2;
pub use family::TwoRuleFamily;
pub use newmark::Newmark;

use crate::error::ModelError;
use crate::io::Num;

/// What the stepper must do for one step.
#[derive(Clone, Debug, PartialEq)]
pub enum Plan {
    /// An explicit rule computed the new state itself.
    Explicit {
        /// positions xⁿ⁺¹, m
        x: Vec<f64>,
        /// velocities vⁿ⁺¹, m/s
        v: Vec<f64>,
    },
    /// Minimise `g(y) = ‖y − ŷ‖²_M / (2 weight) + E(y)`, then call [`Integrator::rebuild`].
    Implicit {
        /// `c h²`, s²
        weight: f64,
        /// the predictor ŷ (full length; fixed entries ignored), m
        predictor: Vec<f64>,
        /// `∂xⁿ⁺¹/∂y` (1/γ): converts a Newton step on `y` into a step on `xⁿ⁺¹`
        position_scale: f64,
    },
}

/// The state an integrator advances and what it may evaluate.
pub struct StepInput<'a> {
    /// positions xⁿ (full), m
    pub x: &'a [f64],
    /// velocities vⁿ (full), m/s
    pub v: &'a [f64],
    /// step h, s
    pub h: f64,
    /// inverse mass per DOF, 1/kg
    pub inverse_mass: &'a [f64],
}

/// Forces `f(x) = −∇E(x)` (full length), evaluated on demand.
pub type ForceFn<'a> = dyn FnMut(&[f64], &mut [f64]) + 'a;

/// A time-integration rule. See the [module docs](self).
pub trait Integrator: Send {
    /// A human-readable name with parameters.
    fn name(&self) -> String;

    /// Theoretical order of accuracy.
    fn order(&self) -> u32;

    /// Whether the rule is explicit (no minimisation, no Hessian).
    fn is_explicit(&self) -> bool;

    /// Plans the step from `input`; `force` evaluates `f(x)`.
    fn plan(&mut self, input: &StepInput, force: &mut ForceFn) -> Plan;

    /// Rebuilds `(xⁿ⁺¹, vⁿ⁺¹)` from the minimiser `y` (full length) of an implicit plan, writing
    /// into `x_new`, `v_new`; history the rule keeps is staged here and kept only on
    /// [`Integrator::commit`]. Only called after an implicit plan whose minimisation succeeded.
    fn rebuild(&mut self, input: &StepInput, y: &[f64], x_new: &mut [f64], v_new: &mut [f64]);

    /// The step is accepted — every check after the rebuild passed and the state has moved:
    /// history staged by [`Integrator::rebuild`] becomes the rule's. A step that fails after
    /// its rebuild is never committed, so the next attempt plans from the same history.
    /// Rules without history need not implement it.
    fn commit(&mut self) {}
}

/// The smallest time step accepted: the incremental potential's inertia divides by `h²`,
/// which overflows below ~1e-154 s.
pub const MIN_TIME_STEP: f64 = 1e-150;

/// Checks a time step `h`: finite, positive and at least [`MIN_TIME_STEP`]. The one place
/// this is checked; the error names `integrator.dt`.
///
/// ```
/// assert!(optistep::integrator::check_time_step(0.01).is_ok());
/// assert_eq!(optistep::integrator::check_time_step(-1.0).unwrap_err().to_string(),
///            "integrator.dt: must be finite and > 0 s, got -1");
/// assert_eq!(optistep::integrator::check_time_step(1e-300).unwrap_err().to_string(),
///            "integrator.dt: must be at least 1e-150 s (the inertia divides by h²), got 1e-300");
/// ```
pub fn check_time_step(dt: f64) -> Result<f64, ModelError> {
    let problem = if !(dt.is_finite() && dt > 0.0) {
        "must be finite and > 0 s".to_string()
    } else if dt < MIN_TIME_STEP {
        format!(
            "must be at least {} s (the inertia divides by h²)",
            Num(MIN_TIME_STEP)
        )
    } else {
        return Ok(dt);
    };
    Err(ModelError::Setting {
        setting: "integrator.dt".into(),
        problem: format!("{problem}, got {}", Num(dt)),
    })
}

/// `out = M⁻¹ f(x)` helper.
pub(crate) fn acceleration(
    x: &[f64],
    inverse_mass: &[f64],
    force: &mut ForceFn,
    out: &mut Vec<f64>,
) {
    out.clear();
    out.resize(x.len(), 0.0);
    force(x, out);
    for (a, w) in out.iter_mut().zip(inverse_mass) {
        *a *= w;
    }
}

/// The integration rules by name.
///
/// ```
/// use optistep::integrator::Method;
/// let m = Method::from_name("implicit-midpoint").unwrap();
/// assert_eq!(m.build().order(), 2);
/// assert!(Method::from_name("runge-kutta").is_none());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// `x¹ = x⁰ + h v⁰`, `v¹ = v⁰ + h M⁻¹ f(x⁰)`
    ForwardEuler,
    /// `v¹ = v⁰ + h M⁻¹ f(x⁰)`, `x¹ = x⁰ + h v¹`
    SymplecticEuler,
    /// `(β, θ, γ) = (1, 1, 1)`
    BackwardEuler,
    /// `(β, θ, γ) = (½, ½, 1)`
    Trapezoid,
    /// `(β, θ, γ) = (½, 1, ½)`
    ImplicitMidpoint,
    /// two-step BDF
    Bdf2,
    /// Newmark-β
    Newmark {
        /// β_N ∈ (0, ½]
        beta: f64,
        /// γ_N ∈ [½, 1]
        gamma: f64,
    },
    /// the general two-rule family
    Family {
        /// β ∈ [0, 1]
        beta: f64,
        /// θ ∈ [0, 1]
        theta: f64,
        /// γ ∈ [0, 1]
        gamma: f64,
    },
}

impl Method {
    /// All method names accepted by [`Method::from_name`].
    pub const NAMES: [&'static str; 8] = [
        "forward-euler",
        "symplectic-euler",
        "backward-euler",
        "trapezoid",
        "implicit-midpoint",
        "bdf2",
        "newmark",
        "family",
    ];

    /// Parses a method name; `newmark` gets `(¼, ½)` and `family` backward Euler's parameters,
    /// to be changed with [`Method::with_parameters`].
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "forward-euler" => Method::ForwardEuler,
            "symplectic-euler" => Method::SymplecticEuler,
            "backward-euler" => Method::BackwardEuler,
            "trapezoid" => Method::Trapezoid,
            "implicit-midpoint" => Method::ImplicitMidpoint,
            "bdf2" => Method::Bdf2,
            "newmark" => Method::Newmark {
                beta: 0.25,
                gamma: 0.5,
            },
            "family" => Method::Family {
                beta: 1.0,
                theta: 1.0,
                gamma: 1.0,
            },
            _ => return None,
        })
    }

    /// [`Method::from_name`], or an error naming `setting` and the choices.
    pub fn parse(name: &str, setting: &str) -> Result<Self, ModelError> {
        Self::from_name(name)
            .ok_or_else(|| crate::error::unknown_name(setting, "method", name, &Self::NAMES))
    }

    /// A method as a study lists it: a name, or `newmark:β:γ` / `family:β:θ:γ` with its
    /// parameters; the error names `setting`.
    pub fn parse_spec(spec: &str, setting: &str) -> Result<Self, ModelError> {
        let mut parts = spec.trim().split(':');
        let name = parts.next().unwrap_or_default();
        let bad = |problem: String| ModelError::Setting {
            setting: setting.into(),
            problem,
        };
        let nums: Vec<f64> = parts
            .map(|p| {
                p.parse::<f64>()
                    .map_err(|_| bad(format!("`{spec}`: `{p}` is not a number")))
            })
            .collect::<Result<_, _>>()?;
        let (b, t, g) = match (name, nums.as_slice()) {
            (_, []) => (None, None, None),
            ("newmark", [b, g]) => (Some(*b), None, Some(*g)),
            ("family", [b, t, g]) => (Some(*b), Some(*t), Some(*g)),
            _ => {
                return Err(bad(format!(
                    "`{spec}`: parameters are newmark:β:γ or family:β:θ:γ"
                )))
            }
        };
        Self::parse(name, setting)?.with_parameters(b, t, g)
    }

    /// The name of the method (without parameters).
    pub fn name(&self) -> &'static str {
        match self {
            Method::ForwardEuler => "forward-euler",
            Method::SymplecticEuler => "symplectic-euler",
            Method::BackwardEuler => "backward-euler",
            Method::Trapezoid => "trapezoid",
            Method::ImplicitMidpoint => "implicit-midpoint",
            Method::Bdf2 => "bdf2",
            Method::Newmark { .. } => "newmark",
            Method::Family { .. } => "family",
        }
    }

    /// Sets the parameters of `newmark` (`beta`, `gamma`) or `family` (`beta`, `theta`,
    /// `gamma`); `None` keeps the current value. Validates ranges.
    pub fn with_parameters(
        self,
        beta: Option<f64>,
        theta: Option<f64>,
        gamma: Option<f64>,
    ) -> Result<Self, ModelError> {
        let check = |setting: &str, v: f64, lo: f64, hi: f64, open_lo: bool| {
            let ok = v.is_finite() && v <= hi && if open_lo { v > lo } else { v >= lo };
            if ok {
                Ok(v)
            } else {
                let bracket = if open_lo { "(" } else { "[" };
                Err(ModelError::Setting {
                    setting: setting.into(),
                    problem: format!(
                        "must be in {bracket}{}, {}], got {}",
                        Num(lo),
                        Num(hi),
                        Num(v)
                    ),
                })
            }
        };
        match self {
            Method::Newmark { beta: b, gamma: g } => Ok(Method::Newmark {
                beta: check("integrator.beta", beta.unwrap_or(b), 0.0, 0.5, true)?,
                gamma: check("integrator.gamma", gamma.unwrap_or(g), 0.5, 1.0, false)?,
            }),
            Method::Family {
                beta: b,
                theta: t,
                gamma: g,
            } => Ok(Method::Family {
                beta: check("integrator.beta", beta.unwrap_or(b), 0.0, 1.0, false)?,
                theta: check("integrator.theta", theta.unwrap_or(t), 0.0, 1.0, false)?,
                gamma: check("integrator.gamma", gamma.unwrap_or(g), 0.0, 1.0, false)?,
            }),
            other => {
                let given = [("beta", beta), ("theta", theta), ("gamma", gamma)]
                    .into_iter()
                    .find(|(_, v)| v.is_some());
                match given {
                    Some((key, _)) => Err(ModelError::Setting {
                        setting: format!("integrator.{key}"),
                        problem: format!(
                            "beta/theta/gamma apply only to newmark and family, not {}",
                            other.name()
                        ),
                    }),
                    None => Ok(other),
                }
            }
        }
    }

    /// A fresh integrator for this method.
    pub fn build(&self) -> Box<dyn Integrator> {
        match *self {
            Method::ForwardEuler => Box::new(TwoRuleFamily::forward_euler()),
            Method::SymplecticEuler => Box::new(TwoRuleFamily::symplectic_euler()),
            Method::BackwardEuler => Box::new(TwoRuleFamily::backward_euler()),
            Method::Trapezoid => Box::new(TwoRuleFamily::trapezoid()),
            Method::ImplicitMidpoint => Box::new(TwoRuleFamily::implicit_midpoint()),
            Method::Bdf2 => Box::new(Bdf2::new()),
            Method::Newmark { beta, gamma } => Box::new(Newmark::new(beta, gamma)),
            Method::Family { beta, theta, gamma } => {
                Box::new(TwoRuleFamily::new(beta, theta, gamma))
            }
        }
    }

    /// Whether the method is explicit.
    pub fn is_explicit(&self) -> bool {
        self.build().is_explicit()
    }

    /// Whether the step's unknown is `xⁿ⁺¹` itself, so that a barrier and its line-search
    /// filter on the unknown keep the end positions outside every collider. Not so for explicit
    /// rules (no solve) or for rules that extrapolate `xⁿ⁺¹ = xⁿ + (y − xⁿ)/γ` from a solved
    /// point `y` with `γ < 1` (implicit midpoint), whose end positions can cross a collider.
    pub fn solves_for_end_positions(&self) -> bool {
        match *self {
            Method::ForwardEuler | Method::SymplecticEuler | Method::ImplicitMidpoint => false,
            Method::Family { gamma, .. } => gamma >= 1.0,
            Method::BackwardEuler | Method::Trapezoid | Method::Bdf2 | Method::Newmark { .. } => {
                true
            }
        }
    }

    /// Whether the method damps stiff modes (backward Euler, BDF2, Newmark with `γ > ½`, the
    /// family with `β = 1`): the robust choice with barrier contact, whose stiff, changing
    /// barrier makes energy-conserving rules gain energy.
    pub fn damps_stiff_modes(&self) -> bool {
        match *self {
            Method::BackwardEuler | Method::Bdf2 => true,
            Method::Newmark { gamma, .. } => gamma > 0.5,
            Method::Family { beta, .. } => beta >= 1.0,
            _ => false,
        }
    }
}
