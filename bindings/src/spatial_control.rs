//! `SpatialController`: the core's 3-D controllers (`dualarm_core::spatial_control`) for Python:
//! built on the model of a `SpatialPlant` (its scene) from a scenario's JSON text; one step for
//! a measurement from any plant (MuJoCo's), or a whole closed-loop run on the Rust plant with
//! the GIL released.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

use dualarm_core::geometry::Dim;
use dualarm_core::signals::Stop;
use dualarm_core::spatial_control::{
    controller, SpatialController, SpatialDiagnostics, SpatialMeasurement, SpatialScenario,
};
use dualarm_core::spatial_object::Pose;
use dualarm_core::spatial_plant::SpatialState;
use dualarm_core::spatial_run::{run_scene, RustScene, SpatialTrace};
use dualarm_core::trace::SPATIAL_FIELDS;
use nalgebra::{Quaternion, UnitQuaternion, Vector3, Vector6};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{vec_to_py, IntoPy};
use crate::spatial_plant::PySpatialPlant;

/// A 3-D controller (RAC or impedance, as the scenario says) on the model of `plant`'s scene;
/// the object's trajectory starts at the plant's current object pose. `scenario`: the JSON
/// text (`file` names it in errors; strict keys, `docs/scenes.md`). `python`: a user's own
/// controller object instead (`step(t, x, v, F) -> tau`, the module `callback`), its
/// diagnostics the core's observer's.
#[pyclass(name = "SpatialController", module = "dualarm._core")]
pub struct PySpatialController {
    pub(crate) ctl: Mutex<Box<dyn SpatialController + Send + Sync>>,
    pub(crate) diag: Mutex<SpatialDiagnostics>,
    scenario: SpatialScenario,
    nf: usize,
    /// Whether the last step's row failed the core's divergence test.
    diverged: AtomicBool,
    /// Set for a user's Python controller: the interruption its `step` met, if any.
    pub(crate) pending: Option<crate::callback::Pending>,
}

pub(crate) fn trace_dict<'py>(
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

impl PySpatialController {
    /// Control periods of the run (`round(duration / dt)`).
    pub(crate) fn periods_count(&self) -> usize {
        (self.scenario.duration / self.scenario.dt).round() as usize
    }

    /// Re-raise the interruption (Ctrl-C, `SystemExit`) a user's controller met, if any.
    pub(crate) fn reraise(&self) -> PyResult<()> {
        match &self.pending {
            Some(p) => crate::callback::reraise(p),
            None => Ok(()),
        }
    }
}

#[pymethods]
impl PySpatialController {
    #[new]
    #[pyo3(signature = (plant, scenario, file, python = None))]
    fn new(
        py: Python<'_>,
        plant: PyRef<'_, PySpatialPlant>,
        scenario: &str,
        file: &str,
        python: Option<Py<PyAny>>,
    ) -> PyResult<Self> {
        let s = SpatialScenario::from_json(scenario, file).py_err(py)?;
        let p = plant.plant.lock().unwrap();
        let sc = p.scene();
        s.check_grasp(sc.body.grasp, file).py_err(py)?;
        let n = [sc.arms[0].n(), sc.arms[1].n()];
        let mut st = SpatialState::zeros(n);
        p.state_into(&mut st);
        let (ctl, pending): (Box<dyn SpatialController + Send + Sync>, _) = match python {
            None => (controller(sc, &s, st.pose).py_err(py)?, None),
            Some(obj) => {
                let cb = crate::callback::spatial(py, obj, sc, &s, st.pose)?;
                let pending = cb.source.pending.clone();
                (Box::new(cb), Some(pending))
            }
        };
        let diag = SpatialDiagnostics::zeros(ctl.kinematics());
        Ok(PySpatialController {
            nf: 2 * sc.body.grasp.per_hand(Dim::Space),
            ctl: Mutex::new(ctl),
            diag: Mutex::new(diag),
            diverged: AtomicBool::new(false),
            scenario: s,
            pending,
        })
    }

    /// Control period, s.
    #[getter]
    fn dt(&self) -> f64 {
        self.scenario.dt
    }

    /// Duration, s.
    #[getter]
    fn duration(&self) -> f64 {
        self.scenario.duration
    }

    /// Control periods of the run (`round(duration / dt)`).
    #[getter]
    fn periods(&self) -> usize {
        self.periods_count()
    }

    /// The scenario's name and scene file, as written.
    #[getter]
    fn name(&self) -> String {
        self.scenario.name.clone()
    }

    /// The scene file the scenario names (relative to its folder), or "".
    #[getter]
    fn scene(&self) -> String {
        self.scenario.scene.clone()
    }

    /// `"rac"` or `"impedance"` (the scenario's), or `"python"` for a user's controller.
    #[getter]
    fn kind(&self) -> &'static str {
        if self.pending.is_some() {
            return "python";
        }
        match self.scenario.controller {
            dualarm_core::spatial_control::SpatialControllerParams::Rac(_) => "rac",
            dualarm_core::spatial_control::SpatialControllerParams::Impedance(_) => "impedance",
        }
    }

    /// The grasp the controller was built for (its sizes and basis follow from it).
    #[getter]
    fn grasp(&self) -> crate::spatial_plant::PySpatialGrasp {
        crate::spatial_plant::PySpatialGrasp {
            inner: self.ctl.lock().unwrap().kinematics().body.grasp,
        }
    }

    /// The internal components' names (the trace's `v_i` columns).
    #[getter]
    fn internal_names(&self) -> Vec<&'static str> {
        self.ctl
            .lock()
            .unwrap()
            .kinematics()
            .body
            .grasp
            .internal_names(Dim::Space)
            .to_vec()
    }

    /// The uncontrolled axis of a point grasp at the last measurement (unit, world), or None.
    fn uncontrolled(&self) -> Option<[f64; 3]> {
        let c = self.ctl.lock().unwrap();
        c.kinematics().uncontrolled().map(|a| [a[0], a[1], a[2]])
    }

    /// Clear the integral states.
    fn reset(&self) {
        self.ctl.lock().unwrap().reset();
    }

    /// One control step at a measurement: joints `q`, `qd` (both arms stacked), the object
    /// frame's `pos` (m), `quat` (w, x, y, z) and `twist` `[v; omega]` (world), the wrench
    /// each hand applies on the object `wrench` (6 point, 12 rigid: N, N m, world, about the
    /// pad origin) at time `t` (s). Returns the stacked torques; the diagnostics of the step
    /// are then `diagnostics()`.
    #[allow(clippy::too_many_arguments)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        q: Vec<f64>,
        qd: Vec<f64>,
        pos: [f64; 3],
        quat: [f64; 4],
        twist: [f64; 6],
        wrench: Vec<f64>,
        t: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let qq = Quaternion::new(quat[0], quat[1], quat[2], quat[3]);
        if !(qq.norm() - 1.0).abs().lt(&1e-6) {
            return Err(PyValueError::new_err("quat: not a unit quaternion"));
        }
        if wrench.len() != self.nf {
            return Err(PyValueError::new_err(format!(
                "wrench: expected {} values, got {}",
                self.nf,
                wrench.len()
            )));
        }
        let meas = SpatialMeasurement {
            q,
            qd,
            pose: Pose {
                p: Vector3::from(pos),
                q: UnitQuaternion::from_quaternion(qq),
            },
            twist: Vector6::from_column_slice(&twist),
            f: wrench,
            t,
        };
        let mut c = self.ctl.lock().unwrap();
        let mut d = self.diag.lock().unwrap();
        let mut tau = vec![0.0; c.kinematics().n_total()];
        let r = c.step(&meas, &mut tau, &mut d);
        self.reraise()?;
        r.py_err(py)?;
        let diverged = dualarm_core::run::diverged(&meas, &*d);
        self.diverged.store(diverged, Ordering::Relaxed);
        Ok(vec_to_py(py, &tau))
    }

    /// Whether the last step's row fails the core's divergence test
    /// (`dualarm_core::run::diverged`: the pose error the grasp holds above
    /// `DIVERGED_POSE_ERROR`, m or rad, or a joint rate above `DIVERGED_JOINT_RATE`): the core
    /// loop's test, for a loop written in Python.
    fn diverged(&self) -> bool {
        self.diverged.load(Ordering::Relaxed)
    }

    /// The last step's diagnostics: `V_I`, `V_Id`, `e`, `n_dot`, `n_dot_d`, `w`,
    /// `fallback` (the trace's fields of the same names).
    fn diagnostics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = self.diag.lock().unwrap();
        let out = PyDict::new(py);
        out.set_item("V_I", vec_to_py(py, &d.v_i))?;
        out.set_item("V_Id", vec_to_py(py, &d.v_id))?;
        out.set_item("e", vec_to_py(py, &d.pose_error))?;
        out.set_item("n_dot", vec_to_py(py, &d.n_dot))?;
        out.set_item("n_dot_d", vec_to_py(py, &d.n_dot_d))?;
        out.set_item("w", vec_to_py(py, &d.w))?;
        out.set_item(
            "fallback",
            vec_to_py(py, &d.fallback.map(|b| b as u8 as f64)),
        )?;
        Ok(out)
    }

    /// The whole scenario in closed loop on the Rust plant `plant` (`substeps` RK4 steps per
    /// control period), the GIL released, in the core's one loop: the trace as a dict of arrays
    /// (rows x width per field, `spatial_trace_fields()`); a run that stops early (a refused
    /// step, a plant error, the divergence test) keeps its rows and says why in `failure`.
    fn run<'py>(
        &self,
        py: Python<'py>,
        plant: PyRef<'_, PySpatialPlant>,
        substeps: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let periods = self.periods_count();
        let ctl = &self.ctl;
        let pl = &plant.plant;
        let r = py.detach(|| {
            let mut c = ctl.lock().unwrap();
            let mut p = pl.lock().unwrap();
            let dt = c.dt();
            let mut scene = RustScene::new(&mut p, dt, substeps)?;
            let poll = &mut crate::stops::interrupted;
            Ok::<_, dualarm_core::Error>(run_scene(&mut scene, c.as_mut(), periods, poll))
        });
        self.reraise()?;
        let (tr, stop) = r.py_err(py)?;
        crate::stops::raise_stop(py, stop.as_ref())?;
        trace_dict(py, &tr, stop.as_ref())
    }
}

/// The 3-D trace's fields in column order, as `trace_fields()`'s dicts (every field a table).
#[pyfunction]
pub fn spatial_trace_fields<'py>(py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
    crate::control::field_dicts(py, &SPATIAL_FIELDS, Dim::Space)
}
