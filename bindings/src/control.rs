//! Python classes over the planar scenario and the Rust plant, and the traces of both
//! dimensions as dicts of arrays.

use std::sync::Arc;

use dualarm_core::geometry::{Dim, GraspType};
use dualarm_core::grasp::initial_grasp;
use dualarm_core::model::{ControllerKind, ControllerParams, Scenario};
use dualarm_core::run::{initial_chain, simulate, simulate_on, simulate_with, ChainPlant};
use dualarm_core::signals::{Measurement, Stop};
use dualarm_core::spatial_run::SpatialTrace;
use dualarm_core::trace::{Field, Shape, Trace, Width, FIELDS, SPATIAL_FIELDS};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{read_vec, vec_to_py, IntoPy};
use crate::model::{Arrays3, PyModel};

/// Two 1-D arrays (q, phi).
type Arrays2<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

/// A scenario: model, run settings, trajectory, desired force and controller (from JSON).
#[pyclass(name = "Scenario", module = "dualarm._core", frozen)]
pub struct PyScenario {
    pub inner: Arc<Scenario>,
}

#[pymethods]
impl PyScenario {
    /// Scenario name.
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }
    /// File it was read from.
    #[getter]
    fn file(&self) -> String {
        self.inner.file.clone()
    }
    /// The physical model.
    #[getter]
    fn model(&self) -> PyModel {
        PyModel {
            inner: self.inner.model.clone(), // shared, not copied
        }
    }
    /// Duration, s.
    #[getter]
    fn t_end(&self) -> f64 {
        self.inner.t_end
    }
    /// Control (and integration) period, s.
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dt
    }
    /// RK4 sub-steps of the Rust plant per period.
    #[getter]
    fn substeps(&self) -> usize {
        self.inner.substeps
    }
    /// The same scenario with `substeps` RK4 steps of the Rust plant per control period (the
    /// harness's step-halving rerun measures the plant's own numerical floor with it).
    fn with_substeps(&self, py: Python<'_>, substeps: usize) -> PyResult<PyScenario> {
        if !(1..=1000).contains(&substeps) {
            return Err(crate::convert::core_err(
                py,
                dualarm_core::Error::Model {
                    file: self.inner.file.clone(),
                    path: "substeps".into(),
                    value: substeps.to_string(),
                    reason: "must be an integer in 1..=1000".into(),
                },
            ));
        }
        let mut s = (*self.inner).clone();
        s.substeps = substeps;
        Ok(PyScenario { inner: Arc::new(s) })
    }
    /// The same scenario with the null-motion gain `kappa` (eq. 10-11; 0 switches the
    /// manipulability-maximising null motion off); named `<name>_kappa<value>` for value 0 as
    /// `<name>_no_null`. The claims level compares a scenario with its `kappa = 0` twin.
    fn with_kappa(&self, kappa: f64) -> PyResult<PyScenario> {
        if !(kappa >= 0.0 && kappa.is_finite()) {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "kappa = {kappa}: must be finite and >= 0"
            )));
        }
        let s = self.inner.with_kappa(kappa);
        Ok(PyScenario { inner: Arc::new(s) })
    }
    /// The same scenario on another physical model (a perturbed `Model.with_value`: the
    /// planted errors in the controller's model), `file` its name in messages; `ModelError`
    /// unless the model has this one's grasp and link counts.
    #[pyo3(signature = (model, file = "<perturbed>"))]
    fn with_model(&self, py: Python<'_>, model: &PyModel, file: &str) -> PyResult<PyScenario> {
        let s = self
            .inner
            .with_model(model.inner.as_ref().clone(), file)
            .py_err(py)?;
        Ok(PyScenario { inner: Arc::new(s) })
    }
    /// Number of control periods.
    #[getter]
    fn steps(&self) -> usize {
        self.inner.steps()
    }
    /// `"rac"` or `"impedance"`.
    #[getter]
    fn controller_kind(&self) -> &'static str {
        match self.inner.controller.kind() {
            ControllerKind::Rac => "rac",
            ControllerKind::Impedance => "impedance",
        }
    }
    /// Desired internal force `V_Id` (N).
    /// The null-motion gain `kappa` of the scenario's controller (eqs. 10-11), 1/(m^2 s):
    /// 0 means no null motion, so the claims of null motion do not apply.
    #[getter]
    fn kappa(&self) -> f64 {
        match &self.inner.controller {
            ControllerParams::Rac(g) => g.kappa,
            ControllerParams::Impedance(g) => g.kappa,
        }
    }
    #[getter]
    fn v_id(&self) -> Vec<f64> {
        self.inner.v_id.clone()
    }
    /// Goal object pose.
    #[getter]
    fn goal(&self) -> Vec<f64> {
        self.inner.goal.to_vec()
    }

    /// Initial state by IK at the model's grasp: `(q, phi)`, `q` stacked for both arms (rad),
    /// `phi` the object pose (m, m, rad); all at rest.
    fn initial_state<'py>(&self, py: Python<'py>) -> PyResult<Arrays2<'py>> {
        let (qs, phi) = initial_grasp(&self.inner.model, &self.inner.model.grasp).py_err(py)?;
        let q: Vec<f64> = qs.concat();
        Ok((vec_to_py(py, &q), vec_to_py(py, &phi)))
    }

    /// The scenario as read, one JSON text with its model inline (what a compiled
    /// controller's `create` is handed: `scenario_json`).
    #[getter]
    fn document(&self) -> String {
        self.inner.document.to_string()
    }

    /// Desired object pose, velocity, acceleration at time `t` (each 3).
    fn object_reference<'py>(&self, py: Python<'py>, t: f64) -> PyResult<Arrays3<'py>> {
        let t = crate::convert::finite(py, "t", t)?;
        let r = self.inner.object_trajectory().eval(t);
        Ok((
            vec_to_py(py, &r.pose),
            vec_to_py(py, &r.vel),
            vec_to_py(py, &r.acc),
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "Scenario({:?}, {} steps of {} s)",
            self.inner.name,
            self.inner.steps(),
            self.inner.dt
        )
    }
}

/// Load and validate a scenario file (and the model file it names).
#[pyfunction]
pub fn load_scenario(py: Python<'_>, path: std::path::PathBuf) -> PyResult<PyScenario> {
    Ok(PyScenario {
        inner: Arc::new(Scenario::load(&path).py_err(py)?),
    })
}

/// Parse a scenario from JSON text; `model` paths resolve against `base_dir`.
#[pyfunction]
#[pyo3(signature = (text, file = "<string>", base_dir = None))]
pub fn scenario_from_json(
    py: Python<'_>,
    text: &str,
    file: &str,
    base_dir: Option<std::path::PathBuf>,
) -> PyResult<PyScenario> {
    let base = base_dir.unwrap_or_else(|| std::path::PathBuf::from("."));
    Ok(PyScenario {
        inner: Arc::new(Scenario::from_json_str(text, file, &base).py_err(py)?),
    })
}

/// A trace as the Python dict: every [`FIELDS`] array, `failure` and `scenario`.
pub(crate) fn trace_dict<'py>(py: Python<'py>, tr: &Trace) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let rows = tr.len;
    for (field, v, w) in tr.columns() {
        if field.scalar() {
            d.set_item(field.name, PyArray1::from_slice(py, &v[..rows]))?;
        } else {
            let a = Array2::from_shape_vec((rows, w), v[..rows * w].to_vec())
                .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?;
            d.set_item(field.name, a.into_pyarray(py))?;
        }
    }
    d.set_item("failure", tr.failure())?;
    d.set_item("scenario", tr.scenario.clone())?;
    Ok(d)
}

/// The fields of `table` in the dimension `dim` as dicts `name, width, units, rigid_units,
/// scalar, doc` (`width` as `docs/traces.md` writes it; `units` one per component, the last
/// repeating; `scalar`: a 1-D array in Python, planar `t` and `residual`: a 3-D trace holds
/// every field as a table).
pub(crate) fn field_dicts<'py>(
    py: Python<'py>,
    table: &[Field],
    dim: Dim,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    table
        .iter()
        .map(|f| {
            let d = PyDict::new(py);
            d.set_item("name", f.name)?;
            d.set_item("width", f.width.label(dim))?;
            d.set_item("units", f.units.to_vec())?;
            d.set_item("rigid_units", f.rigid_units.to_vec())?;
            d.set_item("scalar", dim == Dim::Plane && f.scalar())?;
            d.set_item("doc", f.doc)?;
            Ok(d)
        })
        .collect()
}

/// The planar trace's fields in column order ([`field_dicts`]: the names of the Python dict,
/// the `.npz` file and the CSV header).
#[pyfunction]
pub fn trace_fields<'py>(py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
    field_dicts(py, &FIELDS, Dim::Plane)
}

/// The 3-D trace's fields in column order, as `trace_fields()`'s dicts (every field a table).
#[pyfunction]
pub fn spatial_trace_fields<'py>(py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
    field_dicts(py, &SPATIAL_FIELDS, Dim::Space)
}

/// A 3-D trace as a dict of arrays (rows x width per field, `SPATIAL_FIELDS`), with
/// `failure` when the run stopped early.
pub(crate) fn spatial_trace_dict<'py>(
    py: Python<'py>,
    tr: &SpatialTrace,
    stop: Option<&Stop>,
) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    if let Some(stop) = stop {
        out.set_item("failure", stop.to_string())?;
    }
    for (k, f) in SPATIAL_FIELDS.iter().enumerate() {
        let w = tr.widths[k];
        let a = Array2::from_shape_vec((tr.rows, w), tr.data[k].clone())
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        out.set_item(f.name, a.into_pyarray(py))?;
    }
    Ok(out)
}

/// Write a trace dict (the Rust plant's or the MuJoCo plant's: the [`FIELDS`] arrays, other
/// keys ignored) to `path` as CSV, named columns with units in the header; the format of
/// `Trace::write_csv`, so a CSV from Python and one from the Rust example read the same.
#[pyfunction]
pub fn write_trace_csv(
    py: Python<'_>,
    path: std::path::PathBuf,
    trace: &Bound<'_, PyDict>,
) -> PyResult<()> {
    let mut cols: Vec<(Vec<f64>, usize)> = Vec::with_capacity(FIELDS.len());
    let mut rows = None;
    for f in FIELDS.iter() {
        let item = trace.get_item(f.name)?.ok_or_else(|| {
            pyo3::exceptions::PyKeyError::new_err(format!("trace has no field {:?}", f.name))
        })?;
        let a: numpy::PyReadonlyArrayDyn<'_, f64> = item.extract()?;
        let shape = a.as_array().shape().to_vec();
        let (r, w) = match shape.as_slice() {
            [r] => (*r, 1),
            [r, w] => (*r, *w),
            _ => {
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "trace field {:?}: expected 1 or 2 dimensions, got {}",
                    f.name,
                    shape.len()
                )))
            }
        };
        if *rows.get_or_insert(r) != r {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "trace field {:?}: {r} rows, expected {}",
                f.name,
                rows.unwrap_or(0)
            )));
        }
        cols.push((a.as_array().iter().copied().collect(), w));
    }
    let rows = rows.unwrap_or(0);
    // the sizes from the first field of each width; the grasp from F's (the one place a
    // trace arrives without its model)
    let width_of = |w: Width| {
        FIELDS
            .iter()
            .position(|f| f.width == w)
            .map_or(0, |k| cols[k].1)
    };
    let arms = width_of(Width::Arms);
    let grasp = (arms >= 2 && width_of(Width::Wrench) % arms == 0)
        .then(|| GraspType::from_per_hand(Dim::Plane, width_of(Width::Wrench) / arms))
        .flatten()
        .ok_or_else(|| {
            pyo3::exceptions::PyValueError::new_err(format!(
                "trace field \"F\": {} columns for {arms} arms, expected 2 (point grasp) or 3 \
                 (rigid) per arm",
                width_of(Width::Wrench)
            ))
        })?;
    let shape = Shape {
        dim: Dim::Plane,
        grasp,
        joints: width_of(Width::Joints),
        arms,
        internal: width_of(Width::Internal),
        nr: width_of(Width::Null),
    };
    let mut tr = Trace::empty("", shape, 0);
    tr.len = rows;
    for (slot, (v, _)) in tr.values_mut().into_iter().zip(cols) {
        *slot = v;
    }
    if tr
        .columns()
        .iter()
        .any(|(f, v, w)| v.len() != rows * w && !(f.scalar() && v.len() == rows))
    {
        return Err(pyo3::exceptions::PyValueError::new_err(
            "trace fields of inconsistent widths",
        ));
    }
    py.detach(|| {
        let file = std::fs::File::create(&path)?;
        let mut out = std::io::BufWriter::new(file);
        tr.write_csv(&mut out)?;
        std::io::Write::flush(&mut out)
    })
    .map_err(|e| {
        pyo3::exceptions::PyOSError::new_err((
            e.raw_os_error().unwrap_or(5),
            e.to_string(),
            path.display().to_string(),
        ))
    })
}

/// Run a scenario on the Rust closed-chain plant with its controller. Returns the trace as a
/// dict of numpy arrays (one row per control period): `t, q, qd, tau, phi, phi_dot, F, V_I,
/// V_Id, delta, e, n_dot, n_dot_d, w, fallback, residual`, plus `failure` (None or the reason
/// the run stopped early) and `scenario`. The GIL is released while Rust runs.
/// With `controller` (an object with `step(t, x, v, F) -> tau`) that controller runs instead
/// of the scenario's, recorded with the core's observer; an exception it raises ends the run
/// with `failure` naming it (Ctrl-C is re-raised).
#[pyfunction]
#[pyo3(signature = (scenario, plant_model = None, controller = None))]
pub fn simulate_trace<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    plant_model: Option<&PyModel>,
    controller: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = scenario.inner.clone();
    let pm = plant_model.map(|m| m.inner.clone());
    let tr = match controller {
        None => py
            .detach(move || match pm {
                Some(m) => simulate_on(&s, &m),
                None => simulate(&s),
            })
            .py_err(py)?,
        Some(obj) => {
            let mut cb = crate::callback::planar(py, obj, &s)?;
            let pending = cb.source.pending.clone();
            let r = py.detach(|| {
                let m: &dualarm_core::model::Model = pm.as_deref().unwrap_or(&s.model);
                simulate_with(&s, m, &mut cb)
            });
            crate::callback::reraise(&pending)?;
            r.py_err(py)?
        }
    };
    trace_dict(py, &tr)
}

/// Per-period wall time of the Rust plant alone, the controller alone and the full Rust loop
/// on a scenario (seconds, medians over `repeats` replays), for `dualarm bench`.
#[pyfunction]
#[pyo3(signature = (scenario, repeats = 5))]
pub fn time_rust_split<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    repeats: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let s = scenario.inner.clone();
    let t = py
        .detach(move || dualarm_core::timing::time_split(&s, repeats))
        .py_err(py)?;
    let d = PyDict::new(py);
    d.set_item("plant_step_s", t.plant_step)?;
    d.set_item("controller_step_s", t.controller_step)?;
    d.set_item("loop_step_s", t.loop_step)?;
    Ok(d)
}

/// The Rust plant for open-loop use from Python: the closed chain of the scenario's grasp
/// (`sim::ClosedChain` for a point grasp, `sim_rigid::RigidChain` for a rigid one).
#[pyclass(name = "RustPlant", module = "dualarm._core")]
pub struct PyRustPlant {
    plant: Box<dyn ChainPlant>,
    meas: Measurement,
    n: usize,
}

#[pymethods]
impl PyRustPlant {
    /// A plant at the scenario's initial grasp, at rest; `plant_model` builds it from another
    /// physical model than the scenario's (at that model's grasp).
    #[new]
    #[pyo3(signature = (scenario, plant_model = None))]
    fn new(
        py: Python<'_>,
        scenario: &PyScenario,
        plant_model: Option<&PyModel>,
    ) -> PyResult<PyRustPlant> {
        let s = &scenario.inner;
        let pm = plant_model.map_or(&s.model, |m| &m.inner);
        let plant = initial_chain(s, pm).py_err(py)?;
        let meas = Measurement::zeros(&scenario.inner.model);
        let n = meas.q.len();
        Ok(PyRustPlant { plant, meas, n })
    }

    /// Set the state (`x = [q; phi]`, `v = [q_dot; phi_dot]`); velocities are projected onto
    /// the constraints. Time resets to 0.
    fn reset(
        &mut self,
        py: Python<'_>,
        x: &Bound<'_, PyAny>,
        v: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let n = self.n;
        let mut xb = vec![0.0; n + 3];
        let mut vb = vec![0.0; n + 3];
        read_vec(py, x, "x", &mut xb)?;
        read_vec(py, v, "v", &mut vb)?;
        self.plant
            .reset(
                &xb[..n],
                &vb[..n],
                [xb[n], xb[n + 1], xb[n + 2]],
                [vb[n], vb[n + 1], vb[n + 2]],
            )
            .py_err(py)
    }

    /// Advance one control period under the stacked torque `tau` (held).
    fn step(&mut self, py: Python<'_>, tau: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut t = vec![0.0; self.n];
        read_vec(py, tau, "tau", &mut t)?;
        self.plant.advance(&t).py_err(py)
    }

    /// Current state: dict with `t, x, v, F, delta, residual, energy`.
    fn state<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        // the Rust chains' measurement never fails; a stop would be a bug named here
        if let Err(stop) = self.plant.measure(&mut self.meas) {
            return Err(pyo3::exceptions::PyRuntimeError::new_err(stop.to_string()));
        }
        let d = PyDict::new(py);
        let x: Vec<f64> = self
            .meas
            .q
            .iter()
            .chain(self.meas.pose.iter())
            .copied()
            .collect();
        let v: Vec<f64> = self
            .meas
            .qd
            .iter()
            .chain(self.meas.twist.iter())
            .copied()
            .collect();
        d.set_item("t", self.meas.t)?;
        d.set_item("x", vec_to_py(py, &x))?;
        d.set_item("v", vec_to_py(py, &v))?;
        d.set_item("F", vec_to_py(py, &self.meas.f))?;
        d.set_item("delta", vec_to_py(py, &self.plant.delta()))?;
        d.set_item("residual", self.plant.residual())?;
        d.set_item("energy", self.plant.energy())?;
        Ok(d)
    }
}
