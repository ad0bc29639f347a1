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

use dualarm_core::control::Observer;
use dualarm_core::external::{External, TorqueSource};
use dualarm_core::model::Scenario;
use dualarm_core::spatial_control::{SpatialMeasurement, SpatialObserver, SpatialScenario};
use dualarm_core::spatial_object::Pose;
use dualarm_core::spatial_plant::SpatialScene;
use dualarm_core::Error;
use numpy::PyArray1;
use pyo3::prelude::*;

/// An exception the Python side must see as itself (Ctrl-C, SystemExit), kept while the run
/// that met it stops, and re-raised by the binding that started the run.
pub type Pending = Arc<Mutex<Option<PyErr>>>;

/// A user's Python controller object as the torque source of an [`External`] controller.
pub struct PySource {
    obj: Py<PyAny>,
    /// The interruption met inside `step`, if any.
    pub pending: Pending,
}

impl PySource {
    /// `obj`, checked to have a callable `step`.
    fn new(py: Python<'_>, obj: Py<PyAny>) -> PyResult<PySource> {
        check_step(py, &obj)?;
        Ok(PySource {
            obj,
            pending: Arc::new(Mutex::new(None)),
        })
    }
}

/// A user's planar controller: its torques from Python, its diagnostics the core's
/// [`Observer`]'s.
pub type PyCallback = External<Observer, PySource>;

/// Wrap `obj` (checked to have a callable `step`) for scenario `s`.
pub fn planar(py: Python<'_>, obj: Py<PyAny>, s: &Scenario) -> PyResult<PyCallback> {
    let n = s.model.arms.iter().map(|a| a.n()).sum();
    let source = PySource::new(py, obj)?;
    Ok(External::new::<dualarm_core::signals::Measurement>(
        Observer::new(s),
        source,
        n,
        s.dt,
    ))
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

impl TorqueSource for PySource {
    fn reset(&mut self) -> Option<String> {
        Python::attach(|py| call_reset(py, &self.obj, &self.pending))
    }

    fn step(
        &mut self,
        t: f64,
        x: &[f64],
        v: &[f64],
        f: &[f64],
        tau: &mut [f64],
    ) -> dualarm_core::error::Result<()> {
        let out =
            Python::attach(|py| call_step(py, &self.obj, &self.pending, (t, x, v, f), tau.len()))?;
        tau.copy_from_slice(&out);
        Ok(())
    }
}

/// Re-raise an interruption kept by a [`PyCallback`] (after its run stopped).
pub fn reraise(pending: &Pending) -> PyResult<()> {
    match pending.lock().ok().and_then(|mut p| p.take()) {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// A user's controller of a 3-D scene, through the same protocol with the scene's sizes:
/// `step(t, x, v, F) -> tau` with `x = [q_1, q_2, p, quat]` (rad; the object frame's origin, m,
/// world; its attitude `w, x, y, z`), `v = [q_dot_1, q_dot_2, v, omega]` (per s; the origin's
/// velocity and the angular velocity, world), `F` each hand's wrench on the object (world, N
/// and N m about the pad origin: 6 values for a point grasp, 12 for a rigid one), `tau` the
/// stacked joint torques; optional `reset()`. The diagnostics are the core's
/// [`SpatialObserver`]'s.
pub type PySpatialCallback = External<SpatialObserver, PySource>;

/// Wrap `obj` (checked to have a callable `step`) for scenario `s` on the model `scene`, the
/// trajectory from `pose0`.
pub fn spatial(
    py: Python<'_>,
    obj: Py<PyAny>,
    scene: &SpatialScene,
    s: &SpatialScenario,
    pose0: Pose,
) -> PyResult<PySpatialCallback> {
    let source = PySource::new(py, obj)?;
    let obs = SpatialObserver::new(scene, s, pose0).map_err(|e| crate::convert::core_err(py, e))?;
    let n = obs.kin.n_total();
    Ok(External::new::<SpatialMeasurement>(obs, source, n, s.dt))
}
