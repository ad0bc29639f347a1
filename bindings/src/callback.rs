//! A Python object as a core [`Controller`]: the user's own controller, run by the Rust runner
//! on the Rust plant and by the MuJoCo loop exactly as the built-in controllers are.
//!
//! The protocol (documented in the README): an object with `step(t, x, v, F) -> tau`, where
//! `x = [q_1, q_2, phi]` (rad, m), `v = [q_dot_1, q_dot_2, phi_dot]` (per s), `F` the sensor
//! forces on the object (each a new float64 numpy array) (world, N, `[f1x, f1y, f2x, f2y]`), and `tau` the stacked joint torques
//! (N m, any sequence of `n_1 + n_2` floats); optional `reset()` (called before a run). The
//! diagnostics of each step (`V_I`, `e`, `n_dot`, ...) are the core's [`Observer`]'s, so a
//! user's trace has every field of a built-in one.

use std::sync::{Arc, Mutex};

use dualarm_core::control::{Controller, Observer};
use dualarm_core::model::Scenario;
use dualarm_core::signals::{Diagnostics, Measurement};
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

    fn fail(&self, py: Python<'_>, e: PyErr) -> Error {
        self.fail_in(py, e, "")
    }

    fn fail_in(&self, py: Python<'_>, e: PyErr, what: &str) -> Error {
        let reason = match e.get_type(py).name() {
            Ok(name) => format!("{name}: {}", e.value(py)),
            Err(_) => e.to_string(),
        };
        if e.is_instance_of::<pyo3::exceptions::PyKeyboardInterrupt>(py)
            || e.is_instance_of::<pyo3::exceptions::PySystemExit>(py)
        {
            if let Ok(mut p) = self.pending.lock() {
                *p = Some(e);
            }
        }
        Error::External {
            reason: format!("user controller{what} raised {reason}"),
        }
    }
}

impl Controller for PyCallback {
    fn reset(&mut self) {
        self.reset_failure = Python::attach(|py| {
            let o = self.obj.bind(py);
            if o.hasattr("reset").unwrap_or(false) {
                if let Err(e) = o.call_method0("reset") {
                    return Some(self.fail_in(py, e, "'s reset()").to_string());
                }
            }
            None
        })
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
        self.x[n..].copy_from_slice(&meas.phi);
        self.v[..n].copy_from_slice(&meas.qd);
        self.v[n..].copy_from_slice(&meas.phi_dot);
        let out: Vec<f64> = Python::attach(|py| {
            let r = self
                .obj
                .bind(py)
                .call_method1(
                    "step",
                    (
                        meas.t,
                        PyArray1::from_slice(py, &self.x),
                        PyArray1::from_slice(py, &self.v),
                        PyArray1::from_slice(py, &meas.f),
                    ),
                )
                .and_then(|r| {
                    // numpy arrays, lists and tuples alike
                    let r = if r.hasattr("tolist")? {
                        r.call_method0("tolist")?
                    } else {
                        r
                    };
                    r.extract::<Vec<f64>>()
                });
            r.map_err(|e| self.fail(py, e))
        })?;
        if out.len() != n {
            return Err(Error::Dimension {
                what: "user controller's tau".into(),
                expected: n,
                got: out.len(),
            });
        }
        dualarm_core::error::check_finite("user controller's tau", &out)?;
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
