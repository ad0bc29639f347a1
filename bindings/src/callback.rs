//! A Python object as a core [`Controller`]: the user's own controller, run by the Rust runner
//! on the Rust plant and by the MuJoCo loop exactly as the built-in controllers are.
//!
//! The protocol (documented in the README): an object with `step(t, x, v, F) -> tau`, where
//! `x = [q_1, q_2, phi]` (rad, m), `v = [q_dot_1, q_dot_2, phi_dot]` (per s), `F` the sensor
//! forces on the object (each a new float64 numpy array; world, N: `[f1x, f1y, f2x, f2y]`, a
//! rigid grasp `[f1x, f1y, n1, f2x, f2y, n2]` with the moments, N m), and `tau` the stacked
//! joint torques (N m, any sequence of `n_1 + n_2` floats); optional `reset()` (called before a run). The
//! diagnostics of each step (`V_I`, `e`, `n_dot`, ...) are the core's [`Observer`]'s, so a
//! user's trace has every field of a built-in one. A 3-D scene's controller speaks the same
//! protocol with the scene's sizes ([`PySpatialCallback`]).

use std::sync::{Arc, Mutex};

use dualarm_core::control::{Controller, Observer};
use dualarm_core::model::Scenario;
use dualarm_core::signals::{Diagnostics, Measurement};
use dualarm_core::spatial_control::{
    SpatialController, SpatialDiagnostics, SpatialKinematics, SpatialMeasurement, SpatialObserver,
    SpatialScenario,
};
use dualarm_core::spatial_object::Pose;
use dualarm_core::spatial_plant::SpatialScene;
use dualarm_core::Error;
use numpy::PyArray1;
use pyo3::prelude::*;

/// An exception the Python side must see as itself (Ctrl-C, SystemExit), kept while the run
/// that met it stops, and re-raised by the binding that started the run.
pub type Pending = Arc<Mutex<Option<PyErr>>>;

/// A Python controller object behind the core [`Controller`] trait.
pub struct PyCallback {
    obj: Py<PyAny>,
    obs: Observer,
    dt: f64,
    n: usize,
    x: Vec<f64>,
    v: Vec<f64>,
    /// The interruption met inside `step`, if any.
    pub pending: Pending,
    /// Why the last `reset()` failed: the run's first `step` fails with it (a controller
    /// whose reset raised is not in the state its author meant; it must not run as if reset).
    reset_failure: Option<String>,
}

impl PyCallback {
    /// Wrap `obj` (checked to have a callable `step`) for scenario `s`.
    pub fn new(py: Python<'_>, obj: Py<PyAny>, s: &Scenario) -> PyResult<PyCallback> {
        check_step(py, &obj)?;
        let n = s.model.arms[0].n() + s.model.arms[1].n();
        Ok(PyCallback {
            obj,
            obs: Observer::new(s),
            dt: s.dt,
            n,
            x: vec![0.0; n + 3],
            v: vec![0.0; n + 3],
            pending: Arc::new(Mutex::new(None)),
            reset_failure: None,
        })
    }
}

/// The run's error for exception `e` raised by a user's controller (`what`: where, e.g.
/// `"'s reset()"`); an interruption (Ctrl-C, `SystemExit`) is also kept in `pending` for the
/// binding that started the run to re-raise.
fn user_error(py: Python<'_>, pending: &Pending, e: PyErr, what: &str) -> Error {
    let reason = match e.get_type(py).name() {
        Ok(name) => format!("{name}: {}", e.value(py)),
        Err(_) => e.to_string(),
    };
    if e.is_instance_of::<pyo3::exceptions::PyKeyboardInterrupt>(py)
        || e.is_instance_of::<pyo3::exceptions::PySystemExit>(py)
    {
        if let Ok(mut p) = pending.lock() {
            *p = Some(e);
        }
    }
    Error::External {
        reason: format!("user controller{what} raised {reason}"),
    }
}

/// Check that `obj` has a callable `step` (the message names the protocol).
fn check_step(py: Python<'_>, obj: &Py<PyAny>) -> PyResult<()> {
    let step = obj.bind(py).getattr("step").map_err(|_| {
        pyo3::exceptions::PyTypeError::new_err(
            "a controller needs a method step(t, x, v, F) -> tau (README, 'Bring your own controller')",
        )
    })?;
    if !step.is_callable() {
        return Err(pyo3::exceptions::PyTypeError::new_err(
            "controller.step is not callable",
        ));
    }
    Ok(())
}

/// `obj.reset()` if it has one: the failure message, if it raised.
fn call_reset(py: Python<'_>, obj: &Py<PyAny>, pending: &Pending) -> Option<String> {
    let o = obj.bind(py);
    if o.hasattr("reset").unwrap_or(false) {
        if let Err(e) = o.call_method0("reset") {
            return Some(user_error(py, pending, e, "'s reset()").to_string());
        }
    }
    None
}

/// `obj.step(t, x, v, F)` as floats: `tau` of length `n` (numpy arrays, lists and tuples
/// alike), finite, or the run's error.
fn call_step(
    py: Python<'_>,
    obj: &Py<PyAny>,
    pending: &Pending,
    args: (f64, &[f64], &[f64], &[f64]),
    n: usize,
) -> dualarm_core::error::Result<Vec<f64>> {
    let (t, x, v, f) = args;
    let r = obj
        .bind(py)
        .call_method1(
            "step",
            (
                t,
                PyArray1::from_slice(py, x),
                PyArray1::from_slice(py, v),
                PyArray1::from_slice(py, f),
            ),
        )
        .and_then(|r| {
            let r = if r.hasattr("tolist")? {
                r.call_method0("tolist")?
            } else {
                r
            };
            r.extract::<Vec<f64>>()
        });
    let out = r.map_err(|e| user_error(py, pending, e, ""))?;
    if out.len() != n {
        return Err(Error::Dimension {
            what: "user controller's tau".into(),
            expected: n,
            got: out.len(),
        });
    }
    dualarm_core::error::check_finite("user controller's tau", &out)?;
    Ok(out)
}

impl Controller for PyCallback {
    fn reset(&mut self) {
        self.reset_failure = Python::attach(|py| call_reset(py, &self.obj, &self.pending))
    }

    fn step(
        &mut self,
        meas: &Measurement,
        tau: &mut [f64],
        diag: &mut Diagnostics,
    ) -> dualarm_core::error::Result<()> {
        dualarm_core::error::check_len("tau", tau, self.n)?;
        if let Some(reason) = &self.reset_failure {
            return Err(Error::External {
                reason: reason.clone(),
            });
        }
        let mut d = diag.clone();
        self.obs.observe(meas, &mut d)?;
        let n = self.n;
        self.x[..n].copy_from_slice(&meas.q);
        self.x[n..].copy_from_slice(&meas.pose);
        self.v[..n].copy_from_slice(&meas.qd);
        self.v[n..].copy_from_slice(&meas.twist);
        let out = Python::attach(|py| {
            call_step(
                py,
                &self.obj,
                &self.pending,
                (meas.t, &self.x, &self.v, &meas.f),
                n,
            )
        })?;
        tau.copy_from_slice(&out);
        *diag = d;
        Ok(())
    }

    fn dt(&self) -> f64 {
        self.dt
    }
}

/// Re-raise an interruption kept by a [`PyCallback`] (after its run stopped).
pub fn reraise(pending: &Pending) -> PyResult<()> {
    match pending.lock().ok().and_then(|mut p| p.take()) {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// A Python object as a core [`SpatialController`]: a user's own controller of a 3-D scene,
/// through the same protocol with the scene's sizes: `step(t, x, v, F) -> tau` with `x = [q_1,
/// q_2, p, quat]` (rad; the object frame's origin, m, world; its attitude `w, x, y, z`), `v =
/// [q_dot_1, q_dot_2, v, omega]` (per s; the origin's velocity and the angular velocity, world),
/// `F` each hand's wrench on the object (world, N and N m about the pad origin: 6 values for a
/// point grasp, 12 for a rigid one), `tau` the stacked joint torques; optional `reset()`. The
/// diagnostics are the core's [`SpatialObserver`]'s.
pub struct PySpatialCallback {
    obj: Py<PyAny>,
    obs: SpatialObserver,
    dt: f64,
    x: Vec<f64>,
    v: Vec<f64>,
    /// The interruption met inside `step`, if any.
    pub pending: Pending,
    reset_failure: Option<String>,
}

impl PySpatialCallback {
    /// Wrap `obj` (checked to have a callable `step`) for scenario `s` on the model `scene`,
    /// the trajectory from `pose0`.
    pub fn new(
        py: Python<'_>,
        obj: Py<PyAny>,
        scene: &SpatialScene,
        s: &SpatialScenario,
        pose0: Pose,
    ) -> PyResult<PySpatialCallback> {
        check_step(py, &obj)?;
        let obs =
            SpatialObserver::new(scene, s, pose0).map_err(|e| crate::convert::core_err(py, e))?;
        let n = obs.kin.n_total();
        Ok(PySpatialCallback {
            obj,
            obs,
            dt: s.dt,
            x: vec![0.0; n + 7],
            v: vec![0.0; n + 6],
            pending: Arc::new(Mutex::new(None)),
            reset_failure: None,
        })
    }
}

impl Controller<SpatialMeasurement, SpatialDiagnostics> for PySpatialCallback {
    fn reset(&mut self) {
        self.reset_failure = Python::attach(|py| call_reset(py, &self.obj, &self.pending))
    }

    fn step(
        &mut self,
        meas: &SpatialMeasurement,
        tau: &mut [f64],
        diag: &mut SpatialDiagnostics,
    ) -> dualarm_core::error::Result<()> {
        let n = self.obs.kin.n_total();
        dualarm_core::error::check_len("tau", tau, n)?;
        if let Some(reason) = &self.reset_failure {
            return Err(Error::External {
                reason: reason.clone(),
            });
        }
        let mut d = diag.clone();
        self.obs.observe(meas, &mut d)?;
        let (p, q) = (meas.pose.p, meas.pose.q.quaternion());
        self.x[..n].copy_from_slice(&meas.q);
        self.x[n..n + 3].copy_from_slice(p.as_slice());
        self.x[n + 3..].copy_from_slice(&[q.w, q.i, q.j, q.k]);
        self.v[..n].copy_from_slice(&meas.qd);
        self.v[n..].copy_from_slice(meas.twist.as_slice());
        let out = Python::attach(|py| {
            call_step(
                py,
                &self.obj,
                &self.pending,
                (meas.t, &self.x, &self.v, &meas.f),
                n,
            )
        })?;
        tau.copy_from_slice(&out);
        *diag = d;
        Ok(())
    }

    fn dt(&self) -> f64 {
        self.dt
    }
}

impl SpatialController for PySpatialCallback {
    fn kinematics(&self) -> &SpatialKinematics {
        &self.obs.kin
    }
}
