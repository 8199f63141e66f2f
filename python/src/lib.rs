//! Python bindings of optistep: scenes (built-in, files, TOML text) with the command line's
//! overrides as keyword arguments, validated by the same library code, and simulations stepped
//! from Python with states as NumPy arrays. There is no second engine: every call lands in the
//! `optistep` crate.

use engine::scene::{IntegratorKeys, Scene, SolverKeys};
use engine::solver::StepStats;
use engine::Simulation;
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::Path;
use std::sync::Mutex;

/// The keyword arguments a scene takes, the scene-file key each sets, and what it must be.
const KEYWORDS: [(&str, &str, Kind); 8] = [
    ("dt", "integrator.dt", Kind::Number),
    ("steps", "integrator.steps", Kind::Integer),
    ("method", "integrator.method", Kind::Text),
    ("line_search", "solver.line_search", Kind::Text),
    ("hessian", "solver.hessian", Kind::Text),
    ("tolerance", "solver.tolerance", Kind::Number),
    ("max_iterations", "solver.max_iterations", Kind::Integer),
    ("resolution", "cloth.resolution", Kind::Integer),
];

#[derive(Clone, Copy)]
enum Kind {
    Number,
    Integer,
    Text,
}

fn value_error(text: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(text.to_string())
}

/// Applies `overrides` (keyword arguments) to `scene` through the library's own override
/// path, so a bad value gets the command line's message with the keyword's name.
fn apply(scene: &mut Scene, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<()> {
    let (mut integrator, mut solver) = (IntegratorKeys::default(), SolverKeys::default());
    let mut resolution = None;
    let mut names = Vec::new();
    if let Some(kw) = overrides {
        for (key, value) in kw.iter() {
            let key: String = key.extract()?;
            let Some(&(name, field, kind)) = KEYWORDS.iter().find(|(k, _, _)| *k == key) else {
                let known: Vec<&str> = KEYWORDS.iter().map(|(k, _, _)| *k).collect();
                return Err(value_error(format!(
                    "{key}: unknown keyword argument (expected one of: {})",
                    known.join(", ")
                )));
            };
            let wrong = |what: &str| {
                let shown = value.repr().map(|r| r.to_string()).unwrap_or_default();
                value_error(format!("{name}: must be {what}, got {shown}"))
            };
            match kind {
                Kind::Number => {
                    let v: f64 = value.extract().map_err(|_| wrong("a number"))?;
                    match name {
                        "dt" => integrator.dt = Some(v),
                        _ => solver.tolerance = Some(v),
                    }
                }
                Kind::Integer => {
                    // A float is not a count (3.0 would hide a typo of 3.5).
                    if value.is_instance_of::<pyo3::types::PyFloat>() {
                        return Err(wrong("an integer"));
                    }
                    let v: i64 = value.extract().map_err(|_| wrong("an integer"))?;
                    match name {
                        "steps" => integrator.steps = Some(v),
                        "max_iterations" => solver.max_iterations = Some(v),
                        _ => {
                            if v < 2 {
                                return Err(value_error(format!(
                                    "resolution: must be at least 2, got {v}"
                                )));
                            }
                            resolution = Some(v as usize);
                        }
                    }
                }
                Kind::Text => {
                    let v: String = value.extract().map_err(|_| wrong("a string"))?;
                    match name {
                        "method" => integrator.method = Some(v),
                        "line_search" => solver.line_search = Some(v),
                        _ => solver.hessian = Some(v),
                    }
                }
            }
            names.push((field, name));
        }
    }
    scene
        .apply_overrides(&integrator, &solver, resolution, &names)
        .map_err(value_error)
}

/// A scene: nodes, energy terms, colliders, integrator and solver settings.
#[pyclass(name = "Scene", module = "optistep")]
#[derive(Clone)]
struct PyScene {
    scene: Scene,
}

#[pymethods]
impl PyScene {
    /// A built-in scene by name (see `optistep.scenes()`) or a TOML scene file by path; files a
    /// scene names (meshes) are relative to its folder. Keyword arguments override its settings
    /// as the command line's flags do: `dt`, `steps`, `method`, `line_search`, `hessian`,
    /// `tolerance`, `max_iterations`, `resolution`.
    #[staticmethod]
    #[pyo3(signature = (spec, **overrides))]
    fn load(spec: &str, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let path = Path::new(spec);
        let parsed = if !path.exists() {
            Scene::builtin(spec).ok_or_else(|| {
                value_error(format!(
                    "{spec}: neither a file nor a built-in scene (see optistep.scenes())"
                ))
            })?
        } else {
            let bytes = std::fs::read(path).map_err(|e| value_error(format!("{spec}: {e}")))?;
            Scene::from_bytes_in(&bytes, path.parent().unwrap_or(Path::new(".")))
        };
        let mut scene = parsed.map_err(|e| value_error(format!("{spec}: {e}")))?;
        apply(&mut scene, overrides)?;
        Ok(Self { scene })
    }

    /// A scene from TOML text; files it names are relative to the working directory.
    #[staticmethod]
    #[pyo3(signature = (text, **overrides))]
    fn from_toml(text: &str, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut scene = Scene::parse(text).map_err(value_error)?;
        apply(&mut scene, overrides)?;
        Ok(Self { scene })
    }

    /// A simulation of the scene, at its initial state.
    fn simulation(&self) -> PyResult<PySimulation> {
        let sim = self.scene.simulation().map_err(value_error)?;
        Ok(PySimulation {
            sim: Mutex::new(sim),
        })
    }

    #[getter]
    fn name(&self) -> String {
        self.scene.name.clone()
    }
    #[getter]
    fn description(&self) -> String {
        self.scene.description.clone()
    }
    /// The step, s.
    #[getter]
    fn dt(&self) -> f64 {
        self.scene.dt
    }
    /// The number of steps a run of the scene takes.
    #[getter]
    fn steps(&self) -> usize {
        self.scene.steps
    }
    #[getter]
    fn method(&self) -> String {
        self.scene.method.name().to_string()
    }

    fn __repr__(&self) -> String {
        format!(
            "Scene({:?}: {} nodes, {}, dt = {} s, {} steps)",
            self.scene.name,
            self.scene.system.positions.len() / 3,
            self.scene.method.name(),
            self.scene.dt,
            self.scene.steps
        )
    }
}

/// A running simulation: `step()`, `run(...)`, and its state as NumPy arrays.
#[pyclass(name = "Simulation", module = "optistep")]
struct PySimulation {
    // Behind a lock: Python objects may be shared between threads, a simulation steps in one.
    sim: Mutex<Simulation>,
}

/// Every field of a step's statistics, times in milliseconds.
fn stats_dict<'py>(py: Python<'py>, s: &StepStats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("step", s.step)?;
    d.set_item("time", s.time)?;
    d.set_item("status", s.status.name())?;
    let message = match &s.status {
        engine::solver::StepStatus::Unconverged(why) => why.as_str(),
        _ => "",
    };
    d.set_item("message", message)?;
    d.set_item("criterion", s.criterion.name())?;
    d.set_item("newton_iterations", s.newton_iterations)?;
    d.set_item("ls_evaluations", s.ls_evaluations)?;
    d.set_item("ls_gradient_evaluations", s.ls_gradient_evaluations)?;
    d.set_item("symbolic_factorizations", s.symbolic_factorizations)?;
    d.set_item("numeric_factorizations", s.numeric_factorizations)?;
    d.set_item("solves", s.solves)?;
    d.set_item("inner_iterations", s.inner_iterations)?;
    d.set_item("warm_start_iterations", s.warm_start_iterations)?;
    d.set_item("regularizations", s.regularizations)?;
    d.set_item("projections", s.projections)?;
    d.set_item("gradient_fallbacks", s.gradient_fallbacks)?;
    d.set_item("non_descent_directions", s.non_descent_directions)?;
    d.set_item("non_finite_trials", s.non_finite_trials)?;
    d.set_item("line_search_failures", s.line_search_failures)?;
    d.set_item("stiffenings", s.stiffenings)?;
    d.set_item("hessian_assembled", s.hessian_assembled)?;
    d.set_item("step_residual", s.step_residual)?;
    d.set_item("gradient_residual", s.gradient_residual)?;
    d.set_item("energy", s.energy)?;
    let t = &s.timings;
    let ms = |d: std::time::Duration| 1e3 * d.as_secs_f64();
    d.set_item("assembly_ms", ms(t.assembly))?;
    d.set_item("factorization_ms", ms(t.factorization))?;
    d.set_item("solve_ms", ms(t.solve))?;
    d.set_item("line_search_ms", ms(t.line_search))?;
    d.set_item("contact_ms", ms(t.contact))?;
    d.set_item("total_ms", ms(t.total))?;
    Ok(d)
}

/// `n × 3` from a flat vector.
fn points<'py>(py: Python<'py>, flat: &[f64]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray1::from_slice(py, flat).reshape([flat.len() / 3, 3])
}

impl PySimulation {
    /// One step with the interpreter released (other Python threads run meanwhile).
    fn advance(slf: &Bound<'_, Self>) -> PyResult<StepStats> {
        let py = slf.py();
        let this = slf.borrow();
        let mut guard = this.lock();
        let sim: &mut Simulation = &mut guard;
        py.detach(move || sim.step())
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Simulation> {
        self.sim.lock().unwrap_or_else(|e| e.into_inner())
    }
}

#[pymethods]
impl PySimulation {
    /// Takes one step; returns its statistics (a dict of every `StepStats` field). A step the
    /// solver cannot take raises `RuntimeError` and leaves the state where it was.
    fn step<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyDict>> {
        let stats = Self::advance(slf)?;
        stats_dict(slf.py(), &stats)
    }

    /// Takes `steps` steps, calling `callback(stats)` after every `every`-th (the simulation
    /// may be read inside it). Ctrl-C (KeyboardInterrupt) and an exception raised by the
    /// callback stop the run between steps, the state intact, and reach the caller.
    #[pyo3(signature = (steps, every = 1, callback = None))]
    fn run(
        slf: &Bound<'_, Self>,
        steps: usize,
        every: usize,
        callback: Option<Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        if every == 0 {
            return Err(value_error("every: must be > 0, got 0"));
        }
        let py = slf.py();
        for k in 1..=steps {
            let stats = Self::advance(slf)?;
            py.check_signals()?;
            if let Some(cb) = &callback {
                if k % every == 0 {
                    cb.call1((stats_dict(py, &stats)?,))?;
                }
            }
        }
        Ok(())
    }

    /// Positions, `(n, 3)`, m.
    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        points(py, &self.lock().system().positions)
    }

    /// Velocities, `(n, 3)`, m/s.
    #[getter]
    fn velocities<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        points(py, &self.lock().system().velocities)
    }

    /// Time, s.
    #[getter]
    fn time(&self) -> f64 {
        self.lock().time()
    }

    /// Steps taken.
    #[getter]
    fn steps_taken(&self) -> usize {
        self.lock().steps_taken()
    }

    /// Total energy (kinetic plus potential, dissipation excluded), J.
    fn energy(&self) -> f64 {
        self.lock().total_energy()
    }
}

/// The built-in scenes: `(name, description)` pairs.
#[pyfunction]
fn scenes() -> PyResult<Vec<(String, String)>> {
    engine::scene::BUILTIN
        .iter()
        .map(|(name, _)| {
            let s = Scene::builtin(name)
                .ok_or_else(|| value_error(format!("{name}: not built in")))?
                .map_err(value_error)?;
            Ok((name.to_string(), s.description))
        })
        .collect()
}

#[pymodule]
fn optistep(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScene>()?;
    m.add_class::<PySimulation>()?;
    m.add_function(wrap_pyfunction!(scenes, m)?)?;
    Ok(())
}
