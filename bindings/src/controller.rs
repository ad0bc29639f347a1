//! `Controller`: the core's controllers for Python, planar and 3-D in one class, stepped with
//! the protocol user controllers speak (`step(t, x, v, F)`, `dualarm_core::external::Flat`):
//! `x = [q, pose]`, `v = [q_dot, twist]`, `F` the hands' wrenches on the object, world frame,
//! SI units. Planar: `pose = (x, y, theta)` (m, rad), `F` 4 (point grasp) or 6 (rigid) values;
//! 3-D: `pose = (p, quat)` (the object frame's origin, m, and attitude `w, x, y, z`),
//! `twist = [v; omega]`, `F` 6 (point) or 12 (rigid, moments about the pads). RAC (eq. 12) or
//! impedance (eq. 17), as the scenario says, or a user's Python object recorded with the core's
//! observer (module `callback`).

use std::sync::Arc;

use dualarm_core::control::{self, Controller as PlanarController};
use dualarm_core::geometry::{Dim, GraspType};
use dualarm_core::model::{ControllerKind, Scenario};
use dualarm_core::signals::{Diagnostics, DiagnosticsOf, Measurement};
use dualarm_core::spatial_control::{
    controller, SpatialController, SpatialControllerParams, SpatialDiagnostics, SpatialMeasurement,
    SpatialScenario,
};
use dualarm_core::spatial_object::Pose;
use dualarm_core::spatial_plant::SpatialState;
use dualarm_core::spatial_run::{run_scene, RustScene};
use dualarm_core::trace::Trace;
use nalgebra::{Quaternion, UnitQuaternion, Vector3, Vector6};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyReadwriteArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::compiled::{refused, PyControllerLibrary};
use crate::control::PyScenario;
use crate::convert::{read_vec, vec_to_py, IntoPy};
use crate::spatial_plant::{PySpatialGrasp, PySpatialPlant};

/// A planar controller's state: the core controller, its scenario, the last measurement and
/// diagnostics, and the trace it records (`record=True`).
struct Plane {
    inner: Box<dyn PlanarController + Send + Sync>,
    scen: Arc<Scenario>,
    meas: Measurement,
    diag: Diagnostics,
    trace: Option<Trace>,
    aux: Vec<f64>,
    naux: usize,
}

/// A 3-D controller's state: the core controller, its scenario, the last measurement and
/// diagnostics.
struct Space {
    inner: Box<dyn SpatialController + Send + Sync>,
    scen: SpatialScenario,
    meas: SpatialMeasurement,
    diag: SpatialDiagnostics,
    /// The protocol's `x`, `v` and `F` as read, before they are taken (a refused call leaves
    /// the measurement); sized once.
    xvf: (Vec<f64>, Vec<f64>, Vec<f64>),
}

enum Inner {
    Plane(Plane),
    Space(Space),
}

/// A controller of a planar scenario or of a 3-D scenario on a scene (module doc): built by
/// `Controller(scenario, record=False, python=None)` (planar) or `Controller.spatial(plant,
/// scenario, file, python=None)` (3-D). `step(t, x, v, F)` returns the stacked joint torques
/// (N m) and the step's diagnostics; a planar controller with `record=True` keeps each step's
/// inputs, torques and diagnostics in Rust (`trace()`, the fields of `simulate`).
#[pyclass(name = "Controller", module = "dualarm._core")]
pub struct PyController {
    inner: Inner,
    tau: Vec<f64>,
    /// Whether the last accepted step's row failed the core's divergence test.
    diverged: bool,
    /// Set for a user's Python controller: the interruption its `step` met, if any.
    pending: Option<crate::callback::Pending>,
    /// `"python"` or `"compiled"` for a user's controller, None for the scenario's own.
    user: Option<&'static str>,
    /// A compiled controller's own diagnostics (names, rows), or a Python controller object
    /// that may record some (`user_diagnostics()`).
    recorded: Option<crate::compiled::Rows>,
    python_obj: Option<Py<PyAny>>,
}

fn diagnostics_dict<'py, const E: usize>(
    py: Python<'py>,
    g: &DiagnosticsOf<E>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("V_I", vec_to_py(py, &g.v_i))?;
    d.set_item("V_Id", vec_to_py(py, &g.v_id))?;
    d.set_item("e", vec_to_py(py, &g.pose_error))?;
    d.set_item("n_dot", vec_to_py(py, &g.n_dot))?;
    d.set_item("n_dot_d", vec_to_py(py, &g.n_dot_d))?;
    d.set_item("w", vec_to_py(py, &g.w))?;
    d.set_item("fallback", g.fallback.to_vec())?;
    Ok(d)
}

/// Which user controller a constructor was given (both: refused).
fn user_kind(
    python: &Option<Py<PyAny>>,
    library: &Option<PyRef<'_, PyControllerLibrary>>,
) -> PyResult<Option<&'static str>> {
    match (python.is_some(), library.is_some()) {
        (true, true) => Err(PyValueError::new_err(
            "python and library: give one controller of your own, not two",
        )),
        (true, false) => Ok(Some("python")),
        (false, true) => Ok(Some("compiled")),
        (false, false) => Ok(None),
    }
}

fn only<T>(what: &str, dim: &str) -> PyResult<T> {
    Err(PyValueError::new_err(format!(
        "{what}: a {dim} controller's (this one is not)"
    )))
}

impl Plane {
    /// The protocol's vectors into the measurement (`F` the sensor forces on the object).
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
}

impl Space {
    /// The protocol's vectors into the measurement (module doc); a refused call leaves it.
    fn read(
        &mut self,
        py: Python<'_>,
        t: f64,
        x: &Bound<'_, PyAny>,
        v: &Bound<'_, PyAny>,
        f: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let n = self.meas.q.len();
        crate::convert::read_protocol(py, x, v, f, &mut self.xvf)?;
        let (xs, vs, fs) = &self.xvf;
        let qq = Quaternion::new(xs[n + 3], xs[n + 4], xs[n + 5], xs[n + 6]);
        if !(qq.norm() - 1.0).abs().lt(&1e-6) {
            return Err(PyValueError::new_err(
                "x: the attitude (the last four values) is not a unit quaternion",
            ));
        }
        self.meas.q.copy_from_slice(&xs[..n]);
        self.meas.qd.copy_from_slice(&vs[..n]);
        self.meas.pose = Pose {
            p: Vector3::new(xs[n], xs[n + 1], xs[n + 2]),
            q: UnitQuaternion::from_quaternion(qq),
        };
        self.meas.twist = Vector6::from_column_slice(&vs[n..]);
        self.meas.f.copy_from_slice(fs);
        self.meas.t = t;
        Ok(())
    }
}

impl PyController {
    fn plane(&mut self, what: &str) -> PyResult<&mut Plane> {
        match &mut self.inner {
            Inner::Plane(p) => Ok(p),
            Inner::Space(_) => only(what, "planar"),
        }
    }

    fn space(&self, what: &str) -> PyResult<&Space> {
        match &self.inner {
            Inner::Space(s) => Ok(s),
            Inner::Plane(_) => only(what, "3-D"),
        }
    }

    /// Step the core controller on the measurement read; the torques in `self.tau`, the
    /// divergence test on the row; a Ctrl-C or `SystemExit` a user's controller met raised.
    fn run_step(&mut self, py: Python<'_>) -> PyResult<()> {
        let (r, diverged) = match &mut self.inner {
            Inner::Plane(p) => {
                let r = p.inner.step(&p.meas, &mut self.tau, &mut p.diag);
                (r, dualarm_core::run::diverged(&p.meas, &p.diag))
            }
            Inner::Space(s) => {
                let r = s.inner.step(&s.meas, &mut self.tau, &mut s.diag);
                (r, dualarm_core::run::diverged(&s.meas, &s.diag))
            }
        };
        self.reraise()?;
        r.py_err(py)?;
        self.diverged = diverged;
        if let Inner::Plane(p) = &mut self.inner {
            if let Some(tr) = p.trace.as_mut() {
                tr.push(&p.meas, &self.tau, &p.diag, &[], 0.0);
            }
        }
        Ok(())
    }

    /// Write the torques into `out`: fast for a contiguous writeable float64 array, checked
    /// (rust-numpy borrow) for anything else.
    fn write_any(&self, py: Python<'_>, out: &Bound<'_, PyAny>) -> PyResult<()> {
        if crate::convert::write_contiguous_f64(py, out, &self.tau, "out")? {
            return Ok(());
        }
        let mut out: PyReadwriteArray1<'_, f64> = out.extract()?;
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

    /// Re-raise the interruption (Ctrl-C, `SystemExit`) a user's controller met, if any.
    pub(crate) fn reraise(&self) -> PyResult<()> {
        match &self.pending {
            Some(p) => crate::callback::reraise(p),
            None => Ok(()),
        }
    }

    /// Joints the controller drives (both arms).
    pub(crate) fn n_joints(&self) -> usize {
        self.tau.len()
    }

    /// The grasp of the controller's model.
    pub(crate) fn grasp_type(&self) -> GraspType {
        match &self.inner {
            Inner::Plane(p) => p.scen.model.object.grasp,
            Inner::Space(s) => s.inner.kinematics().body.grasp,
        }
    }

    /// Control periods of the run.
    pub(crate) fn periods_count(&self) -> usize {
        match &self.inner {
            Inner::Plane(p) => p.scen.steps(),
            Inner::Space(s) => (s.scen.duration / s.scen.dt).round() as usize,
        }
    }

    /// The planar scenario and the core controller, for a run of the core's loop (the native
    /// MuJoCo loop; the controller's own trace is not recorded there: the loop records its
    /// own).
    pub(crate) fn planar_parts(
        &mut self,
    ) -> PyResult<(&Scenario, &mut (dyn PlanarController + Send + Sync))> {
        let p = self.plane("the planar MuJoCo loop")?;
        Ok((&p.scen, p.inner.as_mut()))
    }

    /// The 3-D core controller, for a run of the core's loop.
    pub(crate) fn spatial_parts(&mut self) -> PyResult<&mut (dyn SpatialController + Send + Sync)> {
        match &mut self.inner {
            Inner::Space(s) => Ok(s.inner.as_mut()),
            Inner::Plane(_) => only("the 3-D MuJoCo loop", "3-D"),
        }
    }
}

#[pymethods]
impl PyController {
    /// The planar scenario's controller; with `python` (an object with `step(t, x, v, F) ->
    /// tau`, see the module `callback`), that object instead, recorded with the core's
    /// observer; with `library` (a `ControllerLibrary`), a controller that library creates,
    /// called in this process (module `compiled`).
    #[new]
    #[pyo3(signature = (scenario, record = false, python = None, library = None))]
    fn new(
        py: Python<'_>,
        scenario: &PyScenario,
        record: bool,
        python: Option<Py<PyAny>>,
        library: Option<PyRef<'_, PyControllerLibrary>>,
    ) -> PyResult<PyController> {
        let s = scenario.inner.clone();
        let meas = Measurement::zeros(&s.model);
        let diag = Diagnostics::zeros(&s.model);
        let trace = record.then(|| Trace::with_capacity(&s, s.steps(), &diag));
        let user = user_kind(&python, &library)?;
        let python_obj = python.as_ref().map(|o| o.clone_ref(py));
        let mut recorded = None;
        let (inner, pending): (Box<dyn PlanarController + Send + Sync>, _) = match (python, library)
        {
            (Some(obj), _) => {
                let cb = crate::callback::planar(py, obj, &s)?;
                let p = cb.source.pending.clone();
                (Box::new(cb), Some(p))
            }
            (None, Some(lib)) => {
                let c = crate::compiled::planar(lib.lib.clone(), &s).map_err(refused)?;
                recorded = Some(c.source.recorded.clone());
                (Box::new(c), None)
            }
            (None, None) => (control::from_scenario(&s), None),
        };
        Ok(PyController {
            tau: vec![0.0; meas.q.len()],
            diverged: false,
            pending,
            user,
            recorded,
            python_obj,
            inner: Inner::Plane(Plane {
                inner,
                meas,
                diag,
                trace,
                aux: Vec::new(),
                naux: 0,
                scen: s,
            }),
        })
    }

    /// The 3-D controller of `scenario` (JSON text; `file` names it in errors; strict keys,
    /// `docs/scenes.md`) on the model of `plant`'s scene, the object's trajectory starting at
    /// the plant's current object pose; `python`: a user's own controller object instead;
    /// `library` (a `ControllerLibrary`): a controller it creates, in this process, given the
    /// scene file's text `scene` and path `scene_file` (module `compiled`).
    #[staticmethod]
    #[pyo3(signature = (plant, scenario, file, python = None, library = None, scene = None, scene_file = None))]
    fn spatial(
        py: Python<'_>,
        plant: PyRef<'_, PySpatialPlant>,
        scenario: &str,
        file: &str,
        python: Option<Py<PyAny>>,
        library: Option<PyRef<'_, PyControllerLibrary>>,
        scene: Option<&str>,
        scene_file: Option<&str>,
    ) -> PyResult<PyController> {
        let s = SpatialScenario::from_json(scenario, file).py_err(py)?;
        let p = plant.plant.lock().unwrap();
        let sc = p.scene();
        s.check_grasp(&sc.body, file).py_err(py)?;
        let n: Vec<usize> = sc.arms.iter().map(|a| a.n()).collect();
        let mut st = SpatialState::zeros(&n);
        p.state_into(&mut st);
        let user = user_kind(&python, &library)?;
        let python_obj = python.as_ref().map(|o| o.clone_ref(py));
        let mut recorded = None;
        let (inner, pending): (Box<dyn SpatialController + Send + Sync>, _) =
            match (python, library) {
                (None, None) => (controller(sc, &s, st.pose).py_err(py)?, None),
                (Some(obj), _) => {
                    let cb = crate::callback::spatial(py, obj, sc, &s, st.pose)?;
                    let pending = cb.source.pending.clone();
                    (Box::new(cb), Some(pending))
                }
                (None, Some(lib)) => {
                    let doc = (scene, scene_file);
                    let c =
                        crate::compiled::spatial(lib.lib.clone(), sc, &s, scenario, st.pose, doc)
                            .map_err(refused)?;
                    recorded = Some(c.source.recorded.clone());
                    (Box::new(c), None)
                }
            };
        let diag = SpatialDiagnostics::zeros(inner.kinematics());
        let nf = sc.body.wrench_len();
        let nt: usize = n.iter().sum();
        Ok(PyController {
            tau: vec![0.0; nt],
            diverged: false,
            pending,
            user,
            recorded,
            python_obj,
            inner: Inner::Space(Space {
                inner,
                meas: SpatialMeasurement::zeros(nt, nf),
                diag,
                xvf: (vec![0.0; nt + 7], vec![0.0; nt + 6], vec![0.0; nf]),
                scen: s,
            }),
        })
    }

    /// Your controller's own diagnostics of the last run, its first `rows` steps: `(names,
    /// values)` (`rows x names`) for a compiled controller that records some, what a Python
    /// controller object's `user_diagnostics(rows)` returns (the isolation host's stand-in for
    /// a compiled one has it), else None.
    fn user_diagnostics<'py>(
        &self,
        py: Python<'py>,
        rows: usize,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        if let Some(rec) = &self.recorded {
            return match crate::compiled::recorded_table(rec, rows) {
                Some((names, m)) => Ok(Some(
                    (names, crate::convert::mat_to_py(py, &m))
                        .into_pyobject(py)?
                        .into_any(),
                )),
                None => Ok(None),
            };
        }
        if let Some(obj) = &self.python_obj {
            let o = obj.bind(py);
            if o.hasattr("user_diagnostics")? {
                let r = o.call_method1("user_diagnostics", (rows,))?;
                return Ok((!r.is_none()).then_some(r));
            }
        }
        Ok(None)
    }

    /// 2 (planar) or 3.
    #[getter]
    fn dim(&self) -> usize {
        match self.inner {
            Inner::Plane(_) => 2,
            Inner::Space(_) => 3,
        }
    }

    /// `"rac"` or `"impedance"` (the scenario's), or `"python"` or `"compiled"` for a user's
    /// controller.
    #[getter]
    fn kind(&self) -> &'static str {
        if let Some(k) = self.user {
            return k;
        }
        let rac = match &self.inner {
            Inner::Plane(p) => p.scen.controller.kind() == ControllerKind::Rac,
            Inner::Space(s) => matches!(s.scen.controller, SpatialControllerParams::Rac(_)),
        };
        if rac {
            "rac"
        } else {
            "impedance"
        }
    }

    /// Control period, s.
    #[getter]
    fn dt(&self) -> f64 {
        match &self.inner {
            Inner::Plane(p) => p.scen.dt,
            Inner::Space(s) => s.scen.dt,
        }
    }

    /// Control periods of the run (planar: the scenario's steps; 3-D: `round(duration / dt)`).
    #[getter]
    fn periods(&self) -> usize {
        self.periods_count()
    }

    /// The scenario's name.
    #[getter]
    fn name(&self) -> String {
        match &self.inner {
            Inner::Plane(p) => p.scen.name.clone(),
            Inner::Space(s) => s.scen.name.clone(),
        }
    }

    /// The internal components' names (the trace's `V_I` columns): the paper's pair in the
    /// plane, in 3-D the scene's (two hands: the grasp type's; more: the virtual linkage's,
    /// `compression 1-2`, ...).
    #[getter]
    fn internal_names(&self) -> Vec<String> {
        match &self.inner {
            Inner::Plane(_) => self
                .grasp_type()
                .internal_names(Dim::Plane)
                .iter()
                .map(|s| s.to_string())
                .collect(),
            Inner::Space(s) => s.inner.kinematics().body.internal_names(),
        }
    }

    /// 3-D: the duration, s.
    #[getter]
    fn duration(&self) -> PyResult<f64> {
        Ok(self.space("duration")?.scen.duration)
    }

    /// 3-D: the scene file the scenario names (relative to its folder), or "".
    #[getter]
    fn scene(&self) -> PyResult<String> {
        Ok(self.space("scene")?.scen.scene.clone())
    }

    /// 3-D: the grasp the controller was built for (its sizes and basis follow from it).
    #[getter]
    fn grasp(&self) -> PyResult<PySpatialGrasp> {
        self.space("grasp")?;
        Ok(PySpatialGrasp {
            inner: self.grasp_type(),
        })
    }

    /// 3-D: the uncontrolled axis of a point grasp at the last measurement (unit, world), or
    /// None.
    fn uncontrolled(&self) -> PyResult<Option<[f64; 3]>> {
        let k = self.space("uncontrolled")?.inner.kinematics();
        Ok(k.uncontrolled().map(|a| [a[0], a[1], a[2]]))
    }

    /// Clear the integral states (and a planar controller's recorded trace).
    fn reset(&mut self) {
        match &mut self.inner {
            Inner::Plane(p) => {
                p.inner.reset();
                if let Some(tr) = p.trace.as_mut() {
                    *tr = Trace::with_capacity(&p.scen, p.scen.steps(), &p.diag);
                }
                p.aux.clear();
                p.naux = 0;
            }
            Inner::Space(s) => s.inner.reset(),
        }
    }

    /// One control step (module doc): returns `(tau, diagnostics)`, the stacked torques (N m,
    /// a new array) and the dict of `diagnostics()`. Raises `NonFiniteError` for a NaN/inf
    /// input and `DimensionError` for a wrong length (torques are then not produced).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        x: &Bound<'py, PyAny>,
        v: &Bound<'py, PyAny>,
        f: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyDict>)> {
        match &mut self.inner {
            Inner::Plane(p) => p.read(py, t, x, v, f)?,
            Inner::Space(s) => s.read(py, t, x, v, f)?,
        }
        self.run_step(py)?;
        Ok((vec_to_py(py, &self.tau), self.diagnostics(py)?))
    }

    /// Planar: like `step`, writing the torques into the float64 array `out` (e.g. MuJoCo's
    /// `ctrl`).
    fn step_into(
        &mut self,
        py: Python<'_>,
        t: f64,
        x: &Bound<'_, PyAny>,
        v: &Bound<'_, PyAny>,
        f: &Bound<'_, PyAny>,
        out: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        self.plane("step_into")?.read(py, t, x, v, f)?;
        self.run_step(py)?;
        self.write_any(py, out)
    }

    /// Planar: like `step_into`, with the sensor forces given as per-contact force rows:
    /// `rows` holds `k` floats per contact (e.g. MuJoCo's connect rows of `efc_force`, k = 3)
    /// and `F_i = sign * rows[k i .. k i + 2]`. Saves building `F` in Python on the hot path.
    ///
    /// `aux` (optional) is a list of float arrays whose values are recorded with the step (when
    /// `record=True`) and returned by `trace()` as `aux` (one row per step): the harness keeps
    /// plant-side signals (pad penetrations, connect violations) there without a Python copy.
    #[pyo3(signature = (t, x, v, rows, out, sign = -1.0, aux = None))]
    #[allow(clippy::too_many_arguments)]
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
        let p = self.plane("step_rows")?;
        let mut rbuf = [0.0; 16];
        let r: &[f64] = match crate::convert::contiguous_f64(rows) {
            Some(r) => r,
            None => {
                let n = rows.len()?.min(16);
                read_vec(py, rows, "rows", &mut rbuf[..n])?;
                &rbuf[..n]
            }
        };
        let m = p.meas.f.len() / 2;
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
        p.read_xv(py, t, x, v)?;
        for i in 0..2 {
            for c in 0..m {
                p.meas.f[i * m + c] = sign * r[i * k + c];
            }
        }
        dualarm_core::error::check_finite("rows", &p.meas.f).py_err(py)?;
        if let (Some(a), true) = (&aux, p.naux != 0 && p.trace.is_some()) {
            // refuse a changed aux width before stepping (a refused call changes nothing)
            let mut width = 0;
            for x in a {
                width += x.len()?;
            }
            if width != p.naux {
                return Err(crate::convert::core_err(
                    py,
                    dualarm_core::Error::Dimension {
                        what: "aux".into(),
                        expected: p.naux,
                        got: width,
                    },
                ));
            }
        }
        self.run_step(py)?;
        self.plane("step_rows")?.record_aux(aux)?;
        self.write_any(py, out)
    }

    /// Diagnostics of the last step: `V_I, V_Id, e, n_dot, n_dot_d, w, fallback` (the trace's
    /// fields of the same names).
    fn diagnostics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        match &self.inner {
            Inner::Plane(p) => diagnostics_dict(py, &p.diag),
            Inner::Space(s) => diagnostics_dict(py, &s.diag),
        }
    }

    /// Whether the last step's row fails the core's divergence test
    /// (`dualarm_core::run::diverged`: the object pose error the grasp holds above
    /// `DIVERGED_POSE_ERROR`, m or rad, or a joint rate above `DIVERGED_JOINT_RATE`, rad/s):
    /// the core loop's test, for a loop written in Python.
    fn diverged(&self) -> bool {
        self.diverged
    }

    /// Planar: the recorded steps (needs `record=True`), as `simulate` returns them; `delta`
    /// and `residual` are zeros here (the plant records those).
    fn trace<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let p = self.plane("trace")?;
        match &p.trace {
            Some(tr) => {
                let d = crate::control::trace_dict(py, tr)?;
                if let Some(rows) = p.aux.len().checked_div(p.naux) {
                    let a = Array2::from_shape_vec((rows, p.naux), p.aux.clone())
                        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?;
                    d.set_item("aux", a.into_pyarray(py))?;
                }
                Ok(d)
            }
            None => Err(PyValueError::new_err(
                "trace(): the controller was created with record=False",
            )),
        }
    }

    /// 3-D: the whole scenario in closed loop on the Rust plant `plant` (`substeps` RK4 steps
    /// per control period), the GIL released, in the core's one loop: the trace as a dict of
    /// arrays (rows x width per field, `spatial_trace_fields()`); a run that stops early (a
    /// refused step, a plant error, the divergence test) keeps its rows and says why in
    /// `failure`.
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        plant: PyRef<'_, PySpatialPlant>,
        substeps: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let periods = self.periods_count();
        let c = self.spatial_parts()?;
        let pl = &plant.plant;
        let r = py.detach(|| {
            let mut p = pl.lock().unwrap();
            let dt = c.dt();
            let mut scene = RustScene::new(&mut p, dt, substeps)?;
            let poll = &mut crate::stops::interrupted;
            Ok::<_, dualarm_core::Error>(run_scene(&mut scene, c, periods, poll))
        });
        self.reraise()?;
        let (tr, stop) = r.py_err(py)?;
        crate::stops::raise_stop(py, stop.as_ref())?;
        crate::control::spatial_trace_dict(py, &tr, stop.as_ref())
    }
}
