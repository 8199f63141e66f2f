//! Python bindings of optistep: scenes (built-in, files, TOML text) with the command line's
//! overrides as keyword arguments, validated by the same library code, and simulations stepped
//! from Python with states as NumPy arrays. There is no second engine: every call lands in the
//! `optistep` crate.

use engine::energy::{MembraneMaterial, Spring};
use engine::io::Num;
use engine::scene::{Bending, BendingModel};
use engine::scene::{IntegratorKeys, Scene, SolverKeys};
use engine::solver::StepStats;
use engine::study::report;
use engine::Simulation;
use engine::System;
use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The keyword arguments a scene takes, the scene-file key each sets, and what it must be.
const KEYWORDS: [(&str, &str, Kind); 17] = [
    ("dt", "integrator.dt", Kind::Number),
    ("steps", "integrator.steps", Kind::Integer),
    ("method", "integrator.method", Kind::Text),
    ("line_search", "solver.line_search", Kind::Text),
    ("hessian", "solver.hessian", Kind::Text),
    ("tolerance", "solver.tolerance", Kind::Number),
    ("max_iterations", "solver.max_iterations", Kind::Integer),
    (
        "trust_region_after",
        "solver.trust_region_after",
        Kind::Integer,
    ),
    ("nonmonotone", "solver.nonmonotone", Kind::Number),
    ("preconditioner", "solver.preconditioner", Kind::Text),
    (
        "preconditioner_precision",
        "solver.preconditioner_precision",
        Kind::Text,
    ),
    ("tension", "solver.tension", Kind::Text),
    ("modification", "solver.modification", Kind::Text),
    ("fallback", "solver.fallback", Kind::Text),
    ("on_unconverged", "solver.on_unconverged", Kind::Text),
    ("saddles", "solver.saddles", Kind::Text),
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
                        "nonmonotone" => solver.nonmonotone = Some(v),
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
                        "trust_region_after" => solver.trust_region_after = Some(v),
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
                        "preconditioner" => solver.preconditioner = Some(v),
                        "preconditioner_precision" => solver.preconditioner_precision = Some(v),
                        "tension" => solver.tension = Some(v),
                        "modification" => solver.modification = Some(v),
                        "fallback" => solver.fallback = Some(v),
                        "on_unconverged" => solver.on_unconverged = Some(v),
                        "saddles" => solver.saddles = Some(v),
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

/// `obj` as a C-contiguous NumPy array of `dtype` (lists and arrays alike), or a `ValueError`
/// naming the argument.
fn as_array<'py>(obj: &Bound<'py, PyAny>, name: &str, dtype: &str) -> PyResult<Bound<'py, PyAny>> {
    let np = obj.py().import("numpy")?;
    let kw = PyDict::new(obj.py());
    kw.set_item("dtype", dtype)?;
    np.call_method("ascontiguousarray", (obj,), Some(&kw))
        .map_err(|e| value_error(format!("{name}: must be an array of {dtype}: {e}")))
}

/// The flat data of an `(n, cols)` array of `dtype` (`what` says what a row holds, for the
/// error).
fn rows<T: numpy::Element + Copy>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    cols: usize,
    dtype: &str,
    what: &str,
) -> PyResult<Vec<T>> {
    let wrong = || {
        value_error(format!(
            "{name}: must be an (n, {cols}) array{what}, got {}",
            shape(obj)
        ))
    };
    let a = as_array(obj, name, dtype)?;
    let a: PyReadonlyArray2<T> = a.extract().map_err(|_| wrong())?;
    if a.shape()[1] != cols {
        return Err(wrong());
    }
    Ok(a.as_slice()?.to_vec())
}

/// Rows of `cols` finite numbers from an `(n, cols)` array.
fn rows_f64(obj: &Bound<'_, PyAny>, name: &str, cols: usize) -> PyResult<Vec<f64>> {
    let v: Vec<f64> = rows(obj, name, cols, "float64", "")?;
    if let Some(k) = v.iter().position(|c| !c.is_finite()) {
        return Err(value_error(format!(
            "{name}[{}]: must be finite, got {}",
            k / cols,
            v[k]
        )));
    }
    Ok(v)
}

/// Rows of `cols` node indices from an `(m, cols)` integer array, each below `count`.
fn rows_index(
    obj: &Bound<'_, PyAny>,
    name: &str,
    cols: usize,
    count: usize,
) -> PyResult<Vec<usize>> {
    let a: Vec<i64> = rows(obj, name, cols, "int64", " of node indices")?;
    a.iter()
        .enumerate()
        .map(|(k, &i)| {
            if i < 0 || i as usize >= count {
                Err(value_error(format!(
                    "{name}[{}]: node {i} does not exist (there are {count})",
                    k / cols
                )))
            } else {
                Ok(i as usize)
            }
        })
        .collect()
}

/// The data of an `(n,)` array of `dtype` (`what` leads the error's description of it).
fn column<T: numpy::Element + Copy>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    n: usize,
    dtype: &str,
    what: &str,
) -> PyResult<Vec<T>> {
    let wrong = || {
        value_error(format!(
            "{name}: must be {what} ({n},) array, got {}",
            shape(obj)
        ))
    };
    let a = as_array(obj, name, dtype)?;
    let a: PyReadonlyArray1<T> = a.extract().map_err(|_| wrong())?;
    let v = a.as_slice()?.to_vec();
    if v.len() != n {
        return Err(wrong());
    }
    Ok(v)
}

/// One number per row: a scalar broadcast to `m`, or an `(m,)` array.
fn per_row(
    obj: Option<&Bound<'_, PyAny>>,
    name: &str,
    m: usize,
    default: Option<&[f64]>,
) -> PyResult<Vec<f64>> {
    let Some(obj) = obj else {
        return default
            .map(|d| d.to_vec())
            .ok_or_else(|| value_error(format!("{name}: required with springs")));
    };
    if let Ok(x) = obj.extract::<f64>() {
        return Ok(vec![x; m]);
    }
    column(obj, name, m, "float64", "a number or an")
}

fn shape(obj: &Bound<'_, PyAny>) -> String {
    obj.getattr("shape")
        .and_then(|s| s.repr())
        .map(|r| format!("shape {r}"))
        .unwrap_or_else(|_| {
            obj.get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_default()
        })
}

/// The slot where a Python energy keeps the exception of its last failed call, shared with the
/// simulation that raises it.
type ErrorSlot = std::sync::Arc<Mutex<Option<PyErr>>>;

/// An energy written in Python: an object with `energy(x)`, `gradient(x)` and, optionally,
/// `hessian(x)` returning triplets `(rows, cols, values)` (full DOF indices, both triangles;
/// the same `(rows, cols)` at every call) and accepting `projected=True` for the projected
/// strategy. Without `hessian`, central differences of the gradient stand in, with a warning.
/// An exception raised by any of them stops the step and reaches the caller.
struct PyEnergy {
    object: Py<PyAny>,
    name: String,
    has_hessian: bool,
    projected: bool,
    pattern: Mutex<Option<(Vec<i64>, Vec<i64>)>>,
    error: ErrorSlot,
}

impl PyEnergy {
    fn new(object: &Bound<'_, PyAny>) -> PyResult<Self> {
        for m in ["energy", "gradient"] {
            if !object.hasattr(m)? {
                return Err(value_error(format!(
                    "energies: {} has no `{m}(x)` method",
                    object.repr()?
                )));
            }
        }
        let name = object
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_else(|_| "python energy".into());
        let has_hessian = object.hasattr("hessian")?;
        if !has_hessian {
            let warnings = object.py().import("warnings")?;
            warnings.call_method1(
                "warn",
                (format!(
                    "{name} has no hessian(x): a finite-difference Hessian of its gradient is used \
                     (6n gradient calls per Newton iteration, a dense pattern)"
                ),),
            )?;
        }
        // Whether hessian takes `projected`: its signature says.
        let projected = has_hessian
            && object
                .py()
                .import("inspect")?
                .call_method1("signature", (object.getattr("hessian")?,))
                .and_then(|sig| sig.getattr("parameters"))
                .and_then(|p| p.contains("projected"))
                .unwrap_or(false);
        Ok(Self {
            object: object.clone().unbind(),
            name,
            has_hessian,
            projected,
            pattern: Mutex::new(None),
            error: Default::default(),
        })
    }

    fn failed(&self) -> bool {
        self.error.lock().map(|e| e.is_some()).unwrap_or(true)
    }

    /// Runs `f` with the interpreter, keeping its exception (the first one) if it raises.
    fn call<T>(
        &self,
        fallback: T,
        f: impl FnOnce(Python<'_>, &Bound<'_, PyAny>) -> PyResult<T>,
    ) -> T {
        if self.failed() {
            return fallback;
        }
        Python::attach(|py| match f(py, self.object.bind(py)) {
            Ok(v) => v,
            Err(e) => {
                if let Ok(mut slot) = self.error.lock() {
                    slot.get_or_insert(e);
                }
                fallback
            }
        })
    }

    fn gradient_of(&self, py: Python<'_>, obj: &Bound<'_, PyAny>, x: &[f64]) -> PyResult<Vec<f64>> {
        let g = obj.call_method1("gradient", (points(py, x)?,))?;
        let g = rows_f64(
            &g.call_method1("reshape", ((-1i64, 3i64),))?,
            "gradient(x)",
            3,
        )?;
        if g.len() != x.len() {
            return Err(value_error(format!(
                "gradient(x): returned {} values for {} coordinates",
                g.len(),
                x.len()
            )));
        }
        Ok(g)
    }
}

impl engine::energy::Energy for PyEnergy {
    fn name(&self) -> &str {
        &self.name
    }

    fn energy(&self, x: &[f64]) -> f64 {
        self.call(f64::NAN, |py, obj| {
            let e: f64 = obj
                .call_method1("energy", (points(py, x)?,))?
                .extract()
                .map_err(|_| value_error("energy(x): must return a number"))?;
            Ok(e)
        })
    }

    fn add_gradient(&self, x: &[f64], grad: &mut [f64]) {
        let g = self.call(None, |py, obj| Ok(Some(self.gradient_of(py, obj, x)?)));
        match g {
            Some(g) => grad.iter_mut().zip(g).for_each(|(a, b)| *a += b),
            None => grad.fill(f64::NAN),
        }
    }

    fn add_hessian(
        &self,
        x: &[f64],
        mode: engine::energy::HessianMode,
        out: &mut engine::energy::HessianTriplets,
    ) {
        let n = x.len();
        let triplets = self.call(None, |py, obj| {
            if !self.has_hessian {
                // Central differences of the gradient, column by column.
                let step = 1e-6 * x.iter().fold(1.0f64, |m, v| m.max(v.abs()));
                let (mut rows, mut cols, mut values) = (Vec::new(), Vec::new(), Vec::new());
                let mut y = x.to_vec();
                for j in 0..n {
                    y[j] = x[j] + step;
                    let gp = self.gradient_of(py, obj, &y)?;
                    y[j] = x[j] - step;
                    let gm = self.gradient_of(py, obj, &y)?;
                    y[j] = x[j];
                    for i in 0..n {
                        rows.push(i as i64);
                        cols.push(j as i64);
                        values.push((gp[i] - gm[i]) / (2.0 * step));
                    }
                }
                return Ok(Some((rows, cols, values)));
            }
            let h = if self.projected {
                let kw = PyDict::new(py);
                kw.set_item("projected", mode != engine::energy::HessianMode::Exact)?;
                obj.call_method("hessian", (points(py, x)?,), Some(&kw))?
            } else {
                obj.call_method1("hessian", (points(py, x)?,))?
            };
            let (r, c, v): (Bound<'_, PyAny>, Bound<'_, PyAny>, Bound<'_, PyAny>) = h
                .extract()
                .map_err(|_| value_error("hessian(x): must return (rows, cols, values)"))?;
            fn flat<'py>(
                a: &Bound<'py, PyAny>,
                what: &str,
                dtype: &str,
            ) -> PyResult<Bound<'py, PyAny>> {
                as_array(a, what, dtype)?.call_method1("reshape", (-1i64,))
            }
            let rows: Vec<i64> = flat(&r, "hessian(x) rows", "int64")?
                .extract::<PyReadonlyArray1<i64>>()?
                .as_slice()?
                .to_vec();
            let cols: Vec<i64> = flat(&c, "hessian(x) cols", "int64")?
                .extract::<PyReadonlyArray1<i64>>()?
                .as_slice()?
                .to_vec();
            let values: Vec<f64> = flat(&v, "hessian(x) values", "float64")?
                .extract::<PyReadonlyArray1<f64>>()?
                .as_slice()?
                .to_vec();
            if rows.len() != cols.len() || rows.len() != values.len() {
                return Err(value_error(format!(
                    "hessian(x): rows, cols and values differ in length ({}, {}, {})",
                    rows.len(),
                    cols.len(),
                    values.len()
                )));
            }
            if let Some(k) = rows
                .iter()
                .chain(&cols)
                .position(|&i| i < 0 || i as usize >= n)
            {
                let i = rows.iter().chain(&cols).nth(k).copied().unwrap_or(-1);
                return Err(value_error(format!(
                    "hessian(x): index {i} out of range for {n} coordinates"
                )));
            }
            let mut pattern = self.pattern.lock().unwrap_or_else(|e| e.into_inner());
            match &*pattern {
                Some((pr, pc)) if *pr != rows || *pc != cols => return Err(value_error(
                    "hessian(x): (rows, cols) changed between calls; the pattern must stay the \
                         same for a topology",
                )),
                Some(_) => {}
                None => *pattern = Some((rows.clone(), cols.clone())),
            }
            Ok(Some((rows, cols, values)))
        });
        if let Some((rows, cols, values)) = triplets {
            for ((r, c), v) in rows.into_iter().zip(cols).zip(values) {
                // Both triangles are given; the lower one is kept.
                out.push(r as usize, c as usize, v);
            }
        }
    }

    fn begin_step(&mut self, _step: &engine::energy::StepContext) {
        if let Ok(mut e) = self.error.lock() {
            *e = None;
        }
    }

    fn failure(&self) -> Option<String> {
        self.error
            .lock()
            .ok()
            .and_then(|e| e.as_ref().map(|e| format!("{} raised {e}", self.name)))
    }
}

/// Checks a Python energy's gradient and Hessian against central differences at `x` (`(n, 3)`):
/// relative errors and whether both are below `tolerance`.
#[pyfunction]
#[pyo3(signature = (term, x, tolerance = 1e-6))]
fn check_derivatives<'py>(
    py: Python<'py>,
    term: &Bound<'py, PyAny>,
    x: &Bound<'py, PyAny>,
    tolerance: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let e = PyEnergy::new(term)?;
    let x = rows_f64(x, "x", 3)?;
    let report = engine::derivative_check::check_energy(&e, &x);
    if let Some(err) = e.error.lock().ok().and_then(|mut s| s.take()) {
        return Err(err);
    }
    let r = report.map_err(value_error)?;
    let d = PyDict::new(py);
    d.set_item("gradient_error", r.gradient_error)?;
    d.set_item("hessian_error", r.hessian_error)?;
    d.set_item("projected_min_eigenvalue", r.projected_min_eigenvalue)?;
    d.set_item("checked_dofs", r.checked_dofs)?;
    d.set_item(
        "ok",
        r.gradient_error < tolerance && r.hessian_error < tolerance,
    )?;
    Ok(d)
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
    /// `tolerance`, `max_iterations`, `trust_region_after`, `nonmonotone`, `preconditioner`,
    /// `preconditioner_precision`, `tension`, `modification`, `fallback`, `on_unconverged`,
    /// `saddles`, `resolution`.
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

    /// A scene from arrays — a mesh from trimesh, meshio or a notebook: `positions` `(n, 3)`
    /// m, `masses` `(n,)` kg, `fixed` `(n,)` bool, `velocities` `(n, 3)` m/s; `springs`
    /// `(m, 2)` node indices with `stiffness` (N/m) and `rest_length` (m; default: their length
    /// at `positions`), each a number or an `(m,)` array; `triangles` `(t, 3)` with the
    /// `[cloth]` material keys — `youngs_modulus`, `poisson_ratio`, `thickness` for a StVK
    /// membrane, `bending_model` (`"dihedral"` or `"quadratic"`) and `bending_stiffness` —
    /// rest shape `positions`. Backward Euler, `dt = 1/60` s and 60 steps unless overridden.
    #[staticmethod]
    #[pyo3(signature = (positions, masses, *, fixed = None, velocities = None, springs = None,
        stiffness = None, rest_length = None, triangles = None, youngs_modulus = None,
        poisson_ratio = 0.3, thickness = 1e-3, bending_model = None, bending_stiffness = None,
        gravity = [0.0, -9.81, 0.0], name = "arrays".to_string(), **overrides))]
    #[allow(clippy::too_many_arguments)]
    fn from_arrays(
        positions: &Bound<'_, PyAny>,
        masses: &Bound<'_, PyAny>,
        fixed: Option<&Bound<'_, PyAny>>,
        velocities: Option<&Bound<'_, PyAny>>,
        springs: Option<&Bound<'_, PyAny>>,
        stiffness: Option<&Bound<'_, PyAny>>,
        rest_length: Option<&Bound<'_, PyAny>>,
        triangles: Option<&Bound<'_, PyAny>>,
        youngs_modulus: Option<f64>,
        poisson_ratio: f64,
        thickness: f64,
        bending_model: Option<String>,
        bending_stiffness: Option<f64>,
        gravity: [f64; 3],
        name: String,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let x = rows_f64(positions, "positions", 3)?;
        let n = x.len() / 3;
        let m = per_row(Some(masses), "masses", n, None)?;
        let fixed: Vec<bool> = match fixed {
            None => vec![false; n],
            Some(f) => column(f, "fixed", n, "bool", "a bool")?,
        };
        let v = match velocities {
            None => vec![0.0; 3 * n],
            Some(v) => {
                let v = rows_f64(v, "velocities", 3)?;
                if v.len() != 3 * n {
                    return Err(value_error(format!(
                        "velocities: must be ({n}, 3) like positions"
                    )));
                }
                v
            }
        };
        let mut system = System::new();
        for i in 0..n {
            let p = [x[3 * i], x[3 * i + 1], x[3 * i + 2]];
            let vi = [v[3 * i], v[3 * i + 1], v[3 * i + 2]];
            system
                .add_node(p, vi, m[i], fixed[i])
                .map_err(|e| value_error(format!("masses[{i}]: {e}")))?;
        }
        let mut spring_list = Vec::new();
        if let Some(sp) = springs {
            let ends = rows_index(sp, "springs", 2, n)?;
            let count = ends.len() / 2;
            let lengths: Vec<f64> = (0..count)
                .map(|k| {
                    let (a, b) = (ends[2 * k], ends[2 * k + 1]);
                    (0..3)
                        .map(|c| (x[3 * a + c] - x[3 * b + c]).powi(2))
                        .sum::<f64>()
                        .sqrt()
                })
                .collect();
            let k = per_row(stiffness, "stiffness", count, None)?;
            let l = per_row(rest_length, "rest_length", count, Some(&lengths))?;
            for s in 0..count {
                if ends[2 * s] == ends[2 * s + 1] {
                    return Err(value_error(format!(
                        "springs[{s}]: joins node {} to itself",
                        ends[2 * s]
                    )));
                }
                if !(k[s].is_finite() && k[s] >= 0.0) {
                    return Err(value_error(format!(
                        "stiffness[{s}]: must be finite and >= 0 N/m, got {}",
                        k[s]
                    )));
                }
                if !(l[s].is_finite() && l[s] >= 0.0) {
                    return Err(value_error(format!(
                        "rest_length[{s}]: must be finite and >= 0 m, got {}",
                        l[s]
                    )));
                }
                spring_list.push(Spring::new(ends[2 * s], ends[2 * s + 1], k[s], l[s]));
            }
        } else if stiffness.is_some() || rest_length.is_some() {
            return Err(value_error("stiffness: given without springs"));
        }
        let tris: Vec<[usize; 3]> = match triangles {
            None => Vec::new(),
            Some(t) => rows_index(t, "triangles", 3, n)?
                .chunks(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect(),
        };
        let needs_triangles = |key: &str| -> PyResult<()> {
            if tris.is_empty() {
                Err(value_error(format!("{key}: needs triangles")))
            } else {
                Ok(())
            }
        };
        let membrane = match youngs_modulus {
            Some(y) => {
                needs_triangles("youngs_modulus")?;
                let mat = MembraneMaterial {
                    youngs_modulus: y,
                    poisson_ratio,
                    thickness,
                };
                mat.validate().map_err(value_error)?;
                Some(mat)
            }
            None => None,
        };
        let bending = match (bending_model.as_deref(), bending_stiffness) {
            (None, None) => None,
            (model, k) => {
                needs_triangles("bending_stiffness")?;
                let model = match model.unwrap_or("dihedral") {
                    "dihedral" => BendingModel::Dihedral,
                    "quadratic" => BendingModel::Quadratic,
                    other => {
                        return Err(value_error(format!(
                            "bending_model: unknown model `{other}` (expected one of: dihedral, quadratic)"
                        )))
                    }
                };
                let k =
                    k.ok_or_else(|| value_error("bending_stiffness: required with bending_model"))?;
                if !(k.is_finite() && k >= 0.0) {
                    return Err(value_error(format!(
                        "bending_stiffness: must be finite and >= 0 J, got {k}"
                    )));
                }
                Some(Bending {
                    model,
                    stiffness: k,
                })
            }
        };
        if gravity.iter().any(|g| !g.is_finite()) {
            return Err(value_error("gravity: must be finite"));
        }
        let rest_positions = if tris.is_empty() {
            Vec::new()
        } else {
            x.clone()
        };
        let mut scene = Scene {
            name: name.clone(),
            description: format!("{name}: a system from arrays ({n} nodes)"),
            gravity,
            method: engine::integrator::Method::parse("backward-euler", "method")
                .map_err(value_error)?,
            dt: 1.0 / 60.0,
            steps: 60,
            solver: Default::default(),
            system,
            springs: spring_list,
            triangles: tris,
            rest_positions,
            cloth: None,
            mesh: None,
            colliders: Vec::new(),
            contact: Default::default(),
            membrane,
            damping: Default::default(),
            bending,
        };
        scene.validate().map_err(value_error)?;
        // Every energy term is built once here, so a bad mesh fails now, not at the first step.
        scene.energy().map_err(value_error)?;
        apply(&mut scene, overrides)?;
        Ok(Self { scene })
    }

    /// Node positions, `(n, 3)`, m.
    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        points(py, &self.scene.system.positions)
    }
    /// Node masses, `(n,)`, kg.
    #[getter]
    fn masses<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.scene.system.masses)
    }
    /// Which nodes are pinned, `(n,)`.
    #[getter]
    fn fixed<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_slice(py, &self.scene.system.fixed)
    }
    /// Springs: `(ends (m, 2), stiffness (m,), rest_length (m,))`.
    #[getter]
    #[allow(clippy::type_complexity)]
    fn springs<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(
        Bound<'py, PyArray2<i64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<f64>>,
    )> {
        let s = &self.scene.springs;
        let ends: Vec<i64> = s.iter().flat_map(|s| [s.a as i64, s.b as i64]).collect();
        let k: Vec<f64> = s.iter().map(|s| s.stiffness).collect();
        let l: Vec<f64> = s.iter().map(|s| s.rest_length).collect();
        Ok((
            PyArray1::from_slice(py, &ends).reshape([s.len(), 2])?,
            PyArray1::from_slice(py, &k),
            PyArray1::from_slice(py, &l),
        ))
    }
    /// Cloth triangles, `(t, 3)` node indices.
    #[getter]
    fn triangles<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let t: Vec<i64> = self
            .scene
            .triangles
            .iter()
            .flatten()
            .map(|&v| v as i64)
            .collect();
        PyArray1::from_slice(py, &t).reshape([self.scene.triangles.len(), 3])
    }
    /// Gravity, m/s².
    #[getter]
    fn gravity(&self) -> [f64; 3] {
        self.scene.gravity
    }
    /// The Newton step tolerance, m/s.
    #[getter]
    fn tolerance(&self) -> f64 {
        self.scene.solver.tolerance
    }
    #[getter]
    fn max_iterations(&self) -> usize {
        self.scene.solver.max_iterations
    }
    #[getter]
    fn line_search(&self) -> &'static str {
        self.scene.solver.line_search.name()
    }
    #[getter]
    fn hessian(&self) -> &'static str {
        self.scene.solver.hessian.name()
    }
    /// Newton iterations after which a step of `adaptive` hands over to the trust region (0:
    /// never; always 0 for the other strategies).
    #[getter]
    fn trust_region_after(&self) -> usize {
        self.scene.solver.handover_after()
    }
    /// The trust region's preconditioner: `projected`, `shifted` or `exact`.
    #[getter]
    fn preconditioner(&self) -> &'static str {
        self.scene.solver.preconditioner.name()
    }
    #[getter]
    fn preconditioner_precision(&self) -> &'static str {
        self.scene.solver.preconditioner_precision.name()
    }
    /// The springs' geometric stiffness: `primal` (the tension at the iterate) or `mixed` (the
    /// tension carried across iterations).
    #[getter]
    fn tension(&self) -> &'static str {
        self.scene.solver.tension.name()
    }
    /// How an indefinite Hessian is made positive definite: `shift` (the μ ladder),
    /// `modified-cholesky` or `project` (the projected Hessian, `adaptive` only).
    #[getter]
    fn modification(&self) -> &'static str {
        self.scene.solver.modification.name()
    }
    /// The strategy a step that does not converge is solved again with (`progressive` by
    /// default), or `none`.
    #[getter]
    fn fallback(&self) -> &'static str {
        self.scene.solver.fallback.map_or("none", |f| f.name())
    }
    /// What a step that does not converge does: `error` (stop, after the fallback), `accept`
    /// (keep the iterate, no fallback) or `fallback-then-accept`.
    #[getter]
    fn on_unconverged(&self) -> &'static str {
        self.scene.solver.on_unconverged.name()
    }
    /// What a trust-region step that converges where its Hessian may be indefinite does:
    /// `escape` (tell a minimiser from a saddle, leave a saddle along negative curvature;
    /// default) or `accept` (end there).
    #[getter]
    fn saddles(&self) -> &'static str {
        self.scene.solver.saddles.name()
    }

    /// A simulation of the scene at its initial state, with `energies` (objects with
    /// `energy(x)`, `gradient(x)` and optionally `hessian(x)`) added to its own terms.
    #[pyo3(signature = (energies = None))]
    fn simulation(&self, energies: Option<Vec<Bound<'_, PyAny>>>) -> PyResult<PySimulation> {
        // The scene's own checks (a rule that suits its contact, a free node).
        let sim = self.scene.simulation().map_err(value_error)?;
        let Some(extra) = energies.filter(|e| !e.is_empty()) else {
            return Ok(PySimulation {
                sim: Mutex::new(sim),
                errors: Vec::new(),
            });
        };
        let mut set = self.scene.energy().map_err(value_error)?;
        let mut errors = Vec::new();
        for obj in &extra {
            let term = PyEnergy::new(obj)?;
            errors.push(term.error.clone());
            set.push(term);
        }
        let sim = Simulation::new(
            self.scene.system.clone(),
            set,
            self.scene.method,
            self.scene.dt,
            self.scene.solver.clone(),
        )
        .map_err(value_error)?;
        Ok(PySimulation {
            sim: Mutex::new(sim),
            errors,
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
    /// where the Python energies among its terms keep their exceptions
    errors: Vec<ErrorSlot>,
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
    for (name, n) in s.counts() {
        d.set_item(name, n)?;
    }
    d.set_item("hessian_assembled", s.hessian_assembled)?;
    d.set_item("step_residual", s.step_residual)?;
    d.set_item("gradient_residual", s.gradient_residual)?;
    d.set_item("energy", s.energy)?;
    for (name, t) in s.timings.stages() {
        d.set_item(format!("{name}_ms"), 1e3 * t.as_secs_f64())?;
    }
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
        let result = py.detach(move || sim.step());
        drop(guard);
        result.map_err(|e| {
            // A Python energy's own exception, as it was raised.
            this.errors
                .iter()
                .find_map(|slot| slot.lock().ok().and_then(|mut s| s.take()))
                .unwrap_or_else(|| PyRuntimeError::new_err(e.to_string()))
        })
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
            if let Some(cb) = &callback {
                if k % every == 0 {
                    cb.call1((stats_dict(py, &stats)?,))?;
                }
            }
            // Ctrl-C during the step is seen here, after the step and its callback.
            py.check_signals()?;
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

/// Masses lumped by area, `(n,)` kg: each vertex gets a third of `density · A_t` of every
/// triangle it is on, areas measured at `positions` `(n, 3)` m; `triangles` `(t, 3)`,
/// `density` kg/m². The masses `Scene.from_arrays` wants for a mesh from trimesh or meshio,
/// and the ones a `[mesh]` scene lumps.
#[pyfunction]
fn lumped_masses<'py>(
    py: Python<'py>,
    positions: &Bound<'py, PyAny>,
    triangles: &Bound<'py, PyAny>,
    density: f64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let x = rows_f64(positions, "positions", 3)?;
    let n = x.len() / 3;
    let t: Vec<[usize; 3]> = rows_index(triangles, "triangles", 3, n)?
        .chunks(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    if !(density.is_finite() && density > 0.0) {
        return Err(value_error(format!(
            "density: must be finite and > 0 kg/m², got {density}"
        )));
    }
    let m = engine::surface::lumped_masses(&t, &x, density);
    Ok(PyArray1::from_slice(py, &m))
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

/// The methods, steps and span of a study: each as the command line defaults it unless given,
/// checked with errors naming the keyword.
struct Plan {
    methods: Vec<engine::integrator::Method>,
    dts: Vec<f64>,
    t_end: f64,
}

fn plan(
    scene: &Scene,
    methods: Option<Vec<String>>,
    default_methods: &str,
    dts: Option<Vec<f64>>,
    t_end: Option<f64>,
) -> PyResult<Plan> {
    let names: Vec<String> = match methods {
        Some(m) => m,
        None => default_methods.split(',').map(str::to_string).collect(),
    };
    let methods = names
        .iter()
        .map(|m| engine::integrator::Method::parse_spec(m, "methods").map_err(value_error))
        .collect::<PyResult<Vec<_>>>()?;
    if methods.is_empty() {
        return Err(value_error("methods: must name at least one method"));
    }
    let dts = match dts {
        Some(d) => d
            .into_iter()
            .map(|h| {
                engine::integrator::check_time_step(h).map_err(|e| {
                    value_error(format!("dts: {}", engine::scene::SceneError::from(e)))
                })
            })
            .collect::<PyResult<Vec<_>>>()?,
        None => engine::study::defaults::dts(scene.dt),
    };
    if dts.is_empty() {
        return Err(value_error("dts: must give at least one step"));
    }
    let t_end = t_end.unwrap_or(scene.dt * scene.steps as f64);
    if !(t_end.is_finite() && t_end > 0.0) {
        return Err(value_error(format!(
            "t_end: must be finite and > 0 s, got {t_end}"
        )));
    }
    for &dt in &dts {
        engine::study::frame_schedule(t_end, dt, 1)
            .map_err(|e| value_error(format!("dts: {e}")))?;
    }
    Ok(Plan {
        methods,
        dts,
        t_end,
    })
}

/// A dict of NumPy arrays: numbers as float64, counts as int64, names as str arrays.
fn table<'py>(
    py: Python<'py>,
    numbers: Vec<(&str, Vec<f64>)>,
    counts: Vec<(&str, Vec<i64>)>,
    names: Vec<(&str, Vec<String>)>,
) -> PyResult<Bound<'py, PyDict>> {
    let np = py.import("numpy")?;
    let d = PyDict::new(py);
    for (k, v) in names {
        d.set_item(k, np.call_method1("array", (v,))?)?;
    }
    for (k, v) in numbers {
        d.set_item(k, PyArray1::from_vec(py, v))?;
    }
    for (k, v) in counts {
        d.set_item(k, PyArray1::from_vec(py, v))?;
    }
    Ok(d)
}

fn label(m: &engine::integrator::Method) -> String {
    report::method_label(m)
}

/// With `out` given, the command line's CSV and figure of a study, written there by `write`
/// (the same code as `optistep study …`); nothing otherwise.
fn write_outputs(
    out: Option<PathBuf>,
    write: impl FnOnce(&Path) -> Result<(), report::ReportError>,
) -> PyResult<()> {
    let Some(dir) = out else {
        return Ok(());
    };
    std::fs::create_dir_all(&dir)
        .map_err(|e| value_error(format!("out: cannot create {}: {e}", dir.display())))?;
    write(&dir).map_err(|e| PyOSError::new_err(format!("out: {e}")))
}

/// Error against run time: every method × step against a reference solution (implicit midpoint
/// at the smallest step over 8, checked against twice that), as `optistep study
/// work-precision` computes it. Returns the columns of its `work_precision.csv` as arrays.
#[pyfunction]
#[pyo3(signature = (scene, methods = None, dts = None, t_end = None, reference_dt = None, repeats = 1, out = None))]
#[allow(clippy::too_many_arguments)]
fn work_precision<'py>(
    py: Python<'py>,
    scene: &PyScene,
    methods: Option<Vec<String>>,
    dts: Option<Vec<f64>>,
    t_end: Option<f64>,
    reference_dt: Option<f64>,
    repeats: usize,
    out: Option<PathBuf>,
) -> PyResult<Bound<'py, PyDict>> {
    use engine::study::{self, defaults, Reference};
    let scene = &scene.scene;
    let p = plan(scene, methods, defaults::WORK_PRECISION_METHODS, dts, t_end)?;
    if repeats == 0 {
        return Err(value_error("repeats: must be > 0, got 0"));
    }
    let dt_ref = reference_dt.unwrap_or_else(|| defaults::work_precision_reference_dt(&p.dts));
    let frames = defaults::work_precision_frames(p.t_end, &p.dts, dt_ref);
    let rows = py
        .detach(|| {
            let build = |m, h, s: &_| scene.simulation_with(m, h, s);
            let r = Reference::compute(&build, p.t_end, dt_ref, frames, &scene.solver)?;
            Ok::<_, study::StudyError>(study::work_precision(
                &build,
                &p.methods,
                &p.dts,
                &scene.solver,
                p.t_end,
                frames,
                &r,
                repeats,
            ))
        })
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    write_outputs(out, |dir| {
        let t = report::work_precision_table(&rows, &engine::study::host_name());
        report::work_precision_outputs(dir, &t, &scene.name, &Num(p.t_end).to_string())
    })?;
    table(
        py,
        vec![
            ("dt", rows.iter().map(|w| w.dt).collect()),
            ("tolerance", rows.iter().map(|w| w.tolerance).collect()),
            (
                "error_final",
                rows.iter().map(|w| w.errors.final_time).collect(),
            ),
            ("error_l2", rows.iter().map(|w| w.errors.l2).collect()),
            ("error_linf", rows.iter().map(|w| w.errors.linf).collect()),
            ("seconds", rows.iter().map(|w| w.seconds).collect()),
        ],
        vec![
            (
                "newton_iterations",
                rows.iter().map(|w| w.newton_iterations as i64).collect(),
            ),
            (
                "ls_evaluations",
                rows.iter().map(|w| w.ls_evaluations as i64).collect(),
            ),
        ],
        vec![
            ("method", rows.iter().map(|w| label(&w.method)).collect()),
            (
                "line_search",
                rows.iter()
                    .map(|w| w.line_search.name().to_string())
                    .collect(),
            ),
            (
                "status",
                rows.iter().map(|w| w.status.to_string()).collect(),
            ),
            ("host", vec![engine::study::host_name(); rows.len()]),
        ],
    )
}

/// Convergence order: final-time error against the step for each method (reference at the
/// smallest step over 16), as `optistep study order` computes it. Returns the columns of its
/// `order.csv` and of its `order_slopes.csv`, as two dicts of arrays.
#[pyfunction]
#[pyo3(signature = (scene, methods = None, dts = None, t_end = None, reference_dt = None, out = None))]
fn order<'py>(
    py: Python<'py>,
    scene: &PyScene,
    methods: Option<Vec<String>>,
    dts: Option<Vec<f64>>,
    t_end: Option<f64>,
    reference_dt: Option<f64>,
    out: Option<PathBuf>,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
    use engine::study::{self, defaults, Reference};
    let scene = &scene.scene;
    let p = plan(scene, methods, defaults::ORDER_METHODS, dts, t_end)?;
    let dt_ref = reference_dt.unwrap_or_else(|| defaults::order_reference_dt(&p.dts));
    let (rows, fits) = py
        .detach(|| {
            let build = |m, h, s: &_| scene.simulation_with(m, h, s);
            let r = Reference::compute(&build, p.t_end, dt_ref, 1, &scene.solver)?;
            Ok::<_, study::StudyError>(study::order(
                &build,
                &p.methods,
                &p.dts,
                &scene.solver,
                p.t_end,
                &r,
            ))
        })
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    write_outputs(out, |dir| {
        let t = report::order_table(&rows, &engine::study::host_name());
        report::order_outputs(dir, &t, &p.methods, &scene.name, &Num(p.t_end).to_string())
            .map(|_| ())
    })?;
    let points = table(
        py,
        vec![
            ("dt", rows.iter().map(|o| o.dt).collect()),
            ("error_final", rows.iter().map(|o| o.error_final).collect()),
        ],
        vec![],
        vec![
            ("method", rows.iter().map(|o| label(&o.method)).collect()),
            ("host", vec![engine::study::host_name(); rows.len()]),
        ],
    )?;
    let slopes = table(
        py,
        vec![(
            "fitted_slope",
            fits.iter().map(|f| f.fitted.unwrap_or(f64::NAN)).collect(),
        )],
        vec![(
            "theoretical_order",
            fits.iter().map(|f| f.theoretical as i64).collect(),
        )],
        vec![("method", fits.iter().map(|f| label(&f.method)).collect())],
    )?;
    Ok((points, slopes))
}

/// Distance from the fully converged solution of the same rule (tolerance 1e-11 m/s) as the
/// Newton tolerance sweeps 1e-1 … 1e-9 m/s and, with no tolerance, the iteration cap 1, 2, 3,
/// 5, 8 — at the scene's `h` to `t_end` (default: its first 60 steps), for each method
/// (default the scene's), as `optistep study tolerance` computes it. Returns the columns of its
/// `tolerance.csv` as arrays (`tolerance` NaN for the capped rows, which the CSV leaves empty).
#[pyfunction]
#[pyo3(signature = (scene, methods = None, t_end = None, repeats = 1, out = None))]
fn tolerance<'py>(
    py: Python<'py>,
    scene: &PyScene,
    methods: Option<Vec<String>>,
    t_end: Option<f64>,
    repeats: usize,
    out: Option<PathBuf>,
) -> PyResult<Bound<'py, PyDict>> {
    use engine::study::{self, defaults};
    let scene = &scene.scene;
    let t_end = t_end.unwrap_or_else(|| defaults::tolerance_t_end(scene.dt, scene.steps));
    let methods = match methods {
        Some(m) => plan(scene, Some(m), "", Some(vec![scene.dt]), Some(t_end))?.methods,
        None => {
            if !(t_end.is_finite() && t_end > 0.0) {
                return Err(value_error(format!(
                    "t_end: must be finite and > 0 s, got {t_end}"
                )));
            }
            vec![scene.method]
        }
    };
    if repeats == 0 {
        return Err(value_error("repeats: must be > 0, got 0"));
    }
    let tolerances = defaults::tolerances();
    let rows = py
        .detach(|| {
            let build = |m, h, s: &_| scene.simulation_with(m, h, s);
            methods
                .iter()
                .map(|&m| {
                    study::tolerance(
                        &build,
                        m,
                        scene.dt,
                        &scene.solver,
                        t_end,
                        &tolerances,
                        &defaults::ITERATION_CAPS,
                        repeats,
                    )
                    .map(|(rows, _)| rows.into_iter().map(move |r| (m, r)))
                })
                .collect::<Result<Vec<_>, _>>()
                .map(|v| v.into_iter().flatten().collect::<Vec<_>>())
        })
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    write_outputs(out, |dir| {
        report::tolerance_outputs(dir, &report::tolerance_table(&rows, scene.dt), &scene.name)
    })?;
    table(
        py,
        vec![
            ("dt", vec![scene.dt; rows.len()]),
            (
                "tolerance",
                rows.iter()
                    .map(|(_, r)| r.tolerance.unwrap_or(f64::NAN))
                    .collect(),
            ),
            (
                "error_final",
                rows.iter().map(|(_, r)| r.error_final).collect(),
            ),
            ("seconds", rows.iter().map(|(_, r)| r.seconds).collect()),
        ],
        vec![
            (
                "max_iterations",
                rows.iter().map(|(_, r)| r.max_iterations as i64).collect(),
            ),
            (
                "newton_iterations",
                rows.iter()
                    .map(|(_, r)| r.newton_iterations as i64)
                    .collect(),
            ),
        ],
        vec![
            ("method", rows.iter().map(|(m, _)| label(m)).collect()),
            (
                "status",
                rows.iter().map(|(_, r)| r.status.to_string()).collect(),
            ),
        ],
    )
}

/// Line searches × Hessian strategies on the first `steps` steps (default min(scene's, 20)) of
/// each method (default the scene's), as `optistep study line-search` computes them. Returns
/// the columns of its `line_search.csv` (one row per Newton iteration) and of its per-step
/// table, as two dicts of arrays.
#[pyfunction]
#[pyo3(signature = (scene, methods = None, line_searches = None, hessians = None, steps = None))]
#[allow(clippy::type_complexity)]
fn line_search<'py>(
    py: Python<'py>,
    scene: &PyScene,
    methods: Option<Vec<String>>,
    line_searches: Option<Vec<String>>,
    hessians: Option<Vec<String>>,
    steps: Option<usize>,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
    use engine::solver::{HessianStrategy, LineSearchKind};
    let scene = &scene.scene;
    let methods = match methods {
        Some(m) => plan(scene, Some(m), "", None, None)?.methods,
        None => vec![scene.method],
    };
    let line_searches = match line_searches {
        Some(l) => l
            .iter()
            .map(|n| LineSearchKind::parse(n, "line_searches").map_err(value_error))
            .collect::<PyResult<Vec<_>>>()?,
        None => LineSearchKind::ALL.to_vec(),
    };
    let hessians = match hessians {
        Some(l) => l
            .iter()
            .map(|n| HessianStrategy::parse(n, "hessians").map_err(value_error))
            .collect::<PyResult<Vec<_>>>()?,
        None => HessianStrategy::ALL.to_vec(),
    };
    let steps = steps.unwrap_or(scene.steps.min(20));
    if steps == 0 {
        return Err(value_error("steps: must be > 0, got 0"));
    }
    let runs: Vec<_> = py.detach(|| {
        let build = |m, h, s: &_| scene.simulation_with(m, h, s);
        methods
            .iter()
            .flat_map(|&m| {
                engine::study::line_search(
                    &build,
                    m,
                    scene.dt,
                    steps,
                    &scene.solver,
                    &line_searches,
                    &hessians,
                )
            })
            .collect()
    });
    // Per iteration: elapsed time counts from the start of each run.
    let (mut im, mut ils, mut ih) = (Vec::new(), Vec::new(), Vec::new());
    let (mut istep, mut iter) = (Vec::new(), Vec::new());
    let (mut gn, mut sr, mut sl, mut en, mut el) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut ifact, mut shift, mut bound, mut inner, mut exit, mut radius) = (
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
    );
    let mut estimate = Vec::new();
    let (mut sm, mut sls, mut sh, mut sstep) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut snewton, mut sfact, mut sevals, mut ssecs, mut scrit, mut sstatus) = (
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
    );
    for r in &runs {
        let mut t0 = 0.0;
        for st in &r.steps {
            for (i, h) in st.history.iter().enumerate() {
                im.push(label(&r.method));
                ils.push(r.line_search.name().to_string());
                ih.push(r.hessian.name().to_string());
                istep.push(st.step as i64);
                iter.push(i as i64 + 1);
                gn.push(h.gradient_norm);
                sr.push(h.step_residual);
                sl.push(h.step_length);
                en.push(h.energy);
                el.push(t0 + h.elapsed);
                ifact.push(h.factorizations as i64);
                shift.push(h.shift);
                bound.push(h.step_bound);
                inner.push(h.inner_iterations as i64);
                exit.push(h.trust_region_exit().to_string());
                radius.push(h.trust_region_radius());
                estimate.push(h.newton_estimate.unwrap_or(f64::NAN));
            }
            let secs = st.timings.total.as_secs_f64();
            t0 += secs;
            sm.push(label(&r.method));
            sls.push(r.line_search.name().to_string());
            sh.push(r.hessian.name().to_string());
            sstep.push(st.step as i64);
            snewton.push(st.newton_iterations as i64);
            sfact.push(st.numeric_factorizations as i64);
            sevals.push(st.ls_evaluations as i64);
            ssecs.push(secs);
            scrit.push(st.criterion.name().to_string());
            sstatus.push(st.status.name().to_string());
        }
    }
    let per_iteration = table(
        py,
        vec![
            ("gradient_norm", gn),
            ("step_residual", sr),
            ("step_length", sl),
            ("energy", en),
            ("elapsed_s", el),
            ("shift", shift),
            ("step_bound", bound),
            ("radius", radius),
            ("newton_estimate", estimate),
        ],
        vec![
            ("step", istep),
            ("iteration", iter),
            ("factorizations", ifact),
            ("inner_iterations", inner),
        ],
        vec![
            ("method", im),
            ("line_search", ils),
            ("hessian", ih),
            ("trust_region_exit", exit),
        ],
    )?;
    let per_step = table(
        py,
        vec![("seconds", ssecs)],
        vec![
            ("step", sstep),
            ("newton_iterations", snewton),
            ("factorizations", sfact),
            ("ls_evaluations", sevals),
        ],
        vec![
            ("method", sm),
            ("line_search", sls),
            ("hessian", sh),
            ("criterion", scrit),
            ("status", sstatus),
        ],
    )?;
    Ok((per_iteration, per_step))
}

#[pymodule]
fn optistep(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScene>()?;
    m.add_class::<PySimulation>()?;
    m.add_function(wrap_pyfunction!(scenes, m)?)?;
    m.add_function(wrap_pyfunction!(check_derivatives, m)?)?;
    m.add_function(wrap_pyfunction!(lumped_masses, m)?)?;
    let py = m.py();
    let study = PyModule::new(py, "study")?;
    study.add_function(wrap_pyfunction!(work_precision, &study)?)?;
    study.add_function(wrap_pyfunction!(order, &study)?)?;
    study.add_function(wrap_pyfunction!(line_search, &study)?)?;
    study.add_function(wrap_pyfunction!(tolerance, &study)?)?;
    m.add_submodule(&study)?;
    // `import optistep.study` finds it too.
    py.import("sys")?
        .getattr("modules")?
        .set_item("optistep.study", &study)?;
    Ok(())
}
