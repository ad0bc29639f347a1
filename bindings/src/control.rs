//! Python classes over the scenario, the controllers and the Rust plant.

use std::sync::Arc;

use dualarm_core::control::{self, Controller};
use dualarm_core::geometry::{Dim, GraspType};
use dualarm_core::grasp::initial_grasp;
use dualarm_core::model::{ControllerKind, ControllerParams, Scenario};
use dualarm_core::run::{initial_chain, simulate, simulate_on, simulate_with, ChainPlant};
use dualarm_core::signals::{Diagnostics, Measurement};
use dualarm_core::trace::{Field, Shape, Trace, Width, FIELDS};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyReadwriteArray1};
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
        let q: Vec<f64> = qs[0].iter().chain(qs[1].iter()).copied().collect();
        Ok((vec_to_py(py, &q), vec_to_py(py, &phi)))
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
    let grasp =
        GraspType::from_per_hand(Dim::Plane, width_of(Width::Wrench) / 2).ok_or_else(|| {
            pyo3::exceptions::PyValueError::new_err(format!(
                "trace field \"F\": {} columns, expected 4 (point grasp) or 6 (rigid)",
                width_of(Width::Wrench)
            ))
        })?;
    let shape = Shape {
        dim: Dim::Plane,
        grasp,
        ns: [width_of(Width::Joints), 0],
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

/// A controller of a scenario (RAC, eq. 12, or impedance, eq. 17, as the scenario says).
///
/// `step(t, x, v, F)` takes the stacked state `x = [q_1, q_2, phi]`, `v = [q_dot_1, q_dot_2,
/// phi_dot]` (rad, m; per s) and the sensor forces on the object `F` (world, N) and returns the
/// stacked joint torques (N m). With `record=True` each step's inputs, torques and diagnostics
/// are kept in Rust; `trace()` returns them as arrays (the same fields as `simulate`).
#[pyclass(name = "Controller", module = "dualarm._core")]
pub struct PyController {
    inner: Box<dyn Controller + Send + Sync>,
    scen: Arc<Scenario>,
    meas: Measurement,
    diag: Diagnostics,
    tau: Vec<f64>,
    trace: Option<Trace>,
    aux: Vec<f64>,
    naux: usize,
    /// Set for a user's Python controller: the interruption its `step` met, if any.
    pending: Option<crate::callback::Pending>,
}

impl PyController {
    fn read(
        &mut self,
        py: Python<'_>,
        t: f64,
        x: &Bound<'_, PyAny>,
        v: &Bound<'_, PyAny>,
        f: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        self.read_xv(py, t, x, v)?;
        read_vec(py, f, "F", &mut self.meas.f)
    }

    fn read_xv(
        &mut self,
        py: Python<'_>,
        t: f64,
        x: &Bound<'_, PyAny>,
        v: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let n = self.meas.q.len();
        let mut buf = [0.0; 2 * dualarm_core::model::MAX_LINKS + 3];
        read_vec(py, x, "x", &mut buf[..n + 3])?;
        self.meas.q.copy_from_slice(&buf[..n]);
        self.meas.pose.copy_from_slice(&buf[n..n + 3]);
        read_vec(py, v, "v", &mut buf[..n + 3])?;
        self.meas.qd.copy_from_slice(&buf[..n]);
        self.meas.twist.copy_from_slice(&buf[n..n + 3]);
        self.meas.t = t;
        Ok(())
    }

    /// Write the torques into `out`: fast for a contiguous writeable float64 array, checked
    /// (rust-numpy borrow) for anything else.
    fn write_any(&self, py: Python<'_>, out: &Bound<'_, PyAny>) -> PyResult<()> {
        if crate::convert::write_contiguous_f64(py, out, &self.tau, "out")? {
            return Ok(());
        }
        let out: PyReadwriteArray1<'_, f64> = out.extract()?;
        self.write_out(py, out)
    }

    fn write_out(&self, py: Python<'_>, mut out: PyReadwriteArray1<'_, f64>) -> PyResult<()> {
        let mut o = out.as_array_mut();
        if o.len() != self.tau.len() {
            return Err(crate::convert::core_err(
                py,
                dualarm_core::Error::Dimension {
                    what: "out".into(),
                    expected: self.tau.len(),
                    got: o.len(),
                },
            ));
        }
        for (a, b) in o.iter_mut().zip(&self.tau) {
            *a = *b;
        }
        Ok(())
    }

    fn record_aux(&mut self, aux: Option<Vec<Bound<'_, PyAny>>>) -> PyResult<()> {
        if let (Some(aux), true) = (aux, self.trace.is_some()) {
            let start = self.aux.len();
            for a in &aux {
                match crate::convert::contiguous_f64(a) {
                    Some(sl) => self.aux.extend_from_slice(sl),
                    None => {
                        let v: Vec<f64> = a.extract()?;
                        self.aux.extend_from_slice(&v);
                    }
                }
            }
            // the width was checked against the first call's before stepping (step_rows)
            if self.naux == 0 {
                self.naux = self.aux.len() - start;
            }
        }
        Ok(())
    }

    fn run_step(&mut self, py: Python<'_>) -> PyResult<()> {
        let r = self.inner.step(&self.meas, &mut self.tau, &mut self.diag);
        if let Some(p) = &self.pending {
            crate::callback::reraise(p)?;
        }
        r.py_err(py)?;
        if let Some(tr) = self.trace.as_mut() {
            tr.push(&self.meas, &self.tau, &self.diag, [0.0; 2], 0.0);
        }
        Ok(())
    }
}

impl PyController {
    /// Joints the controller drives (both arms).
    pub(crate) fn n_joints(&self) -> usize {
        self.meas.q.len()
    }

    /// The grasp of the controller's model.
    pub(crate) fn grasp(&self) -> GraspType {
        self.scen.model.object.grasp
    }

    /// The scenario and the core controller, for a run of the core's loop (the native MuJoCo
    /// loop; the controller's own trace is not recorded there: the loop records its own).
    pub(crate) fn parts(&mut self) -> (&Scenario, &mut (dyn Controller + Send + Sync)) {
        (&self.scen, self.inner.as_mut())
    }

    /// The interruption a user's Python controller met, if it is one.
    pub(crate) fn pending(&self) -> Option<&crate::callback::Pending> {
        self.pending.as_ref()
    }
}

#[pymethods]
impl PyController {
    /// The scenario's controller; with `python` (an object with `step(t, x, v, F) -> tau`,
    /// see the module `callback`), that object instead, recorded with the core's observer.
    #[new]
    #[pyo3(signature = (scenario, record = false, python = None))]
    fn new(
        py: Python<'_>,
        scenario: &PyScenario,
        record: bool,
        python: Option<Py<PyAny>>,
    ) -> PyResult<PyController> {
        let s = scenario.inner.clone();
        let meas = Measurement::zeros(&s.model);
        let diag = Diagnostics::zeros(&s.model);
        let trace = record.then(|| Trace::with_capacity(&s, s.steps(), &diag));
        let (inner, pending): (Box<dyn Controller + Send + Sync>, _) = match python {
            Some(obj) => {
                let cb = crate::callback::planar(py, obj, &s)?;
                let p = cb.source.pending.clone();
                (Box::new(cb), Some(p))
            }
            None => (control::from_scenario(&s), None),
        };
        Ok(PyController {
            inner,
            pending,
            tau: vec![0.0; meas.q.len()],
            meas,
            diag,
            trace,
            aux: Vec::new(),
            naux: 0,
            scen: s,
        })
    }

    /// `"rac"` or `"impedance"` (the scenario's), or `"python"` for a user's controller.
    #[getter]
    fn kind(&self) -> &'static str {
        if self.pending.is_some() {
            return "python";
        }
        match self.scen.controller.kind() {
            ControllerKind::Rac => "rac",
            ControllerKind::Impedance => "impedance",
        }
    }

    /// Clear integral states and the recorded trace.
    fn reset(&mut self) {
        self.inner.reset();
        if let Some(tr) = self.trace.as_mut() {
            *tr = Trace::with_capacity(&self.scen, self.scen.steps(), &self.diag);
        }
        self.aux.clear();
        self.naux = 0;
    }

    /// One control step: returns `(tau, diagnostics)`, the stacked torques (N m, a new array)
    /// and the dict of `diagnostics()`. Raises `NonFiniteError` for a NaN/inf input and
    /// `DimensionError` for a wrong length (torques are then not produced).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        x: &Bound<'py, PyAny>,
        v: &Bound<'py, PyAny>,
        f: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyDict>)> {
        self.read(py, t, x, v, f)?;
        self.run_step(py)?;
        Ok((vec_to_py(py, &self.tau), self.diagnostics(py)?))
    }

    /// Like `step`, writing the torques into the float64 array `out` (e.g. MuJoCo's `ctrl`).
    fn step_into(
        &mut self,
        py: Python<'_>,
        t: f64,
        x: &Bound<'_, PyAny>,
        v: &Bound<'_, PyAny>,
        f: &Bound<'_, PyAny>,
        out: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        self.read(py, t, x, v, f)?;
        self.run_step(py)?;
        self.write_any(py, out)
    }

    /// Like `step_into`, with the sensor forces given as per-contact force rows: `rows` holds
    /// `k` floats per contact (e.g. MuJoCo's connect rows of `efc_force`, k = 3) and
    /// `F_i = sign * rows[k i .. k i + 2]`. Saves building `F` in Python on the hot path.
    ///
    /// `aux` (optional) is a list of float arrays whose values are recorded with the step (when
    /// `record=True`) and returned by `trace()` as `aux` (one row per step): the harness keeps
    /// plant-side signals (pad penetrations, connect violations) there without a Python copy.
    #[pyo3(signature = (t, x, v, rows, out, sign = -1.0, aux = None))]
    fn step_rows(
        &mut self,
        py: Python<'_>,
        t: f64,
        x: &Bound<'_, PyAny>,
        v: &Bound<'_, PyAny>,
        rows: &Bound<'_, PyAny>,
        out: &Bound<'_, PyAny>,
        sign: f64,
        aux: Option<Vec<Bound<'_, PyAny>>>,
    ) -> PyResult<()> {
        let mut rbuf = [0.0; 16];
        let r: &[f64] = match crate::convert::contiguous_f64(rows) {
            Some(r) => r,
            None => {
                let n = rows.len()?.min(16);
                read_vec(py, rows, "rows", &mut rbuf[..n])?;
                &rbuf[..n]
            }
        };
        let m = self.meas.f.len() / 2;
        if r.len() < 2 * m || r.len() % 2 != 0 {
            return Err(crate::convert::core_err(
                py,
                dualarm_core::Error::Dimension {
                    what: "rows".into(),
                    expected: 2 * m,
                    got: r.len(),
                },
            ));
        }
        let k = r.len() / 2;
        self.read_xv(py, t, x, v)?;
        for i in 0..2 {
            for c in 0..m {
                self.meas.f[i * m + c] = sign * r[i * k + c];
            }
        }
        dualarm_core::error::check_finite("rows", &self.meas.f).py_err(py)?;
        if let (Some(a), true) = (&aux, self.naux != 0 && self.trace.is_some()) {
            // refuse a changed aux width before stepping (a refused call changes nothing)
            let mut width = 0;
            for x in a {
                width += x.len()?;
            }
            if width != self.naux {
                return Err(crate::convert::core_err(
                    py,
                    dualarm_core::Error::Dimension {
                        what: "aux".into(),
                        expected: self.naux,
                        got: width,
                    },
                ));
            }
        }
        self.run_step(py)?;
        self.record_aux(aux)?;
        self.write_any(py, out)
    }

    /// Diagnostics of the last step: `V_I, V_Id, e, n_dot, n_dot_d, w, fallback`.
    fn diagnostics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let g = &self.diag;
        d.set_item("V_I", vec_to_py(py, &g.v_i))?;
        d.set_item("V_Id", vec_to_py(py, &g.v_id))?;
        d.set_item("e", vec_to_py(py, &g.pose_error))?;
        d.set_item("n_dot", vec_to_py(py, &g.n_dot))?;
        d.set_item("n_dot_d", vec_to_py(py, &g.n_dot_d))?;
        d.set_item("w", vec_to_py(py, &g.w))?;
        d.set_item("fallback", g.fallback.to_vec())?;
        Ok(d)
    }

    /// Whether the last step's row fails the core's divergence test
    /// (`dualarm_core::run::diverged`: an object pose error above `DIVERGED_POSE_ERROR`, m or
    /// rad, or a joint rate above `DIVERGED_JOINT_RATE`, rad/s): the core loop's test, for a
    /// loop written in Python.
    fn diverged(&self) -> bool {
        dualarm_core::run::diverged(&self.meas, &self.diag)
    }

    /// The recorded steps (needs `record=True`), as `simulate` returns them; `delta` and
    /// `residual` are zeros here (the plant records those).
    fn trace<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        match &self.trace {
            Some(tr) => {
                let d = trace_dict(py, tr)?;
                if let Some(rows) = self.aux.len().checked_div(self.naux) {
                    let a = Array2::from_shape_vec((rows, self.naux), self.aux.clone())
                        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?;
                    d.set_item("aux", a.into_pyarray(py))?;
                }
                Ok(d)
            }
            None => Err(pyo3::exceptions::PyValueError::new_err(
                "trace(): the controller was created with record=False",
            )),
        }
    }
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
