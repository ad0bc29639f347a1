//! How a native run stops: the cancel flag and signal poll every loop looks at (every
//! `POLL_PERIODS` periods), and a core `signals::Stop` reported to Python (`RunStop`, an
//! exception, or a dict entry).

use dualarm_core::signals::Stop;
use pyo3::prelude::*;
use pyo3::types::PyDict;

// Periods between two looks at Ctrl-C and `cancel` (about 5-50 ms of MuJoCo): the core's 3-D
// loop's own, one count for every run.

pub(crate) static CANCEL: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Ask every native run going on in this process to stop at its next poll (each raises
/// `KeyboardInterrupt`), or with `False` allow runs again. The harness's thread pool calls it
/// when Ctrl-C reaches the main thread while runs go on in worker threads.
#[pyfunction]
pub fn cancel(on: bool) {
    CANCEL.store(on, std::sync::atomic::Ordering::SeqCst);
}

/// Whether [`cancel`] asked the runs going on to stop (the harness's Python loops poll it).
#[pyfunction]
pub fn cancelled() -> bool {
    CANCEL.load(std::sync::atomic::Ordering::SeqCst)
}

/// Whether the run must stop now: [`cancel`] was called, or (on the main thread) a signal
/// handler raised; the exception is left pending for the binding to raise.
pub(crate) fn interrupted() -> bool {
    if CANCEL.load(std::sync::atomic::Ordering::Relaxed) {
        return true;
    }
    // PyErr_CheckSignals runs the handlers on the main thread only (0 elsewhere).
    Python::attach(|py| match py.check_signals() {
        Ok(()) => false,
        Err(e) => {
            e.restore(py);
            true
        }
    })
}

/// The Python exception of an interrupted run: the one a signal handler raised, else
/// `KeyboardInterrupt` (cancelled).
pub(crate) fn interruption(py: Python<'_>) -> PyErr {
    PyErr::take(py)
        .unwrap_or_else(|| pyo3::exceptions::PyKeyboardInterrupt::new_err("native run cancelled"))
}

/// Raise what a stopped run must raise: the interruption, or the Python exception a MuJoCo
/// error carried (a raising MuJoCo callback); `Ok` for every other stop.
pub(crate) fn raise_stop(py: Python<'_>, stop: Option<&Stop>) -> PyResult<()> {
    match stop {
        Some(Stop::Interrupted) => Err(interruption(py)),
        Some(Stop::Error { .. }) => match PyErr::take(py) {
            Some(e) => Err(e),
            None => Ok(()),
        },
        _ => Ok(()),
    }
}

/// A run's stop as Python sees it (`dualarm._core.RunStop`, the core's `signals::Stop`):
/// `kind` (`controller`, `diverged`, `plant`, `warning`, `error`), `period` (1-based control
/// period; None where the stop has none), `t` (s: the measurement's time, or the time the
/// physics step started from), `message` (the trace's `failure` text; MuJoCo's own for an
/// error), `index` and `info` (a warning's `mjtWarning` index and `lastinfo`).
#[pyclass(name = "RunStop", module = "dualarm._core", frozen, get_all)]
pub struct PyStop {
    kind: &'static str,
    period: Option<usize>,
    t: Option<f64>,
    message: String,
    index: Option<i32>,
    info: Option<i32>,
}

#[pymethods]
impl PyStop {
    pub(crate) fn __repr__(&self) -> String {
        format!("RunStop({:?}, {:?})", self.kind, self.message)
    }
}

impl PyStop {
    pub(crate) fn of(stop: &Stop) -> PyStop {
        let mut out = PyStop {
            kind: stop.kind(),
            period: None,
            t: None,
            message: stop.to_string(),
            index: None,
            info: None,
        };
        match stop {
            Stop::Controller { t, .. } | Stop::Diverged { t } => out.t = Some(*t),
            Stop::Warning {
                index,
                period,
                t,
                info,
            } => {
                (out.period, out.t) = (Some(*period), Some(*t));
                (out.index, out.info) = (Some(*index), Some(*info));
            }
            Stop::Error { period, t, message } => {
                (out.period, out.t) = (Some(*period), Some(*t));
                out.message = message.clone();
            }
            Stop::Plant { .. } | Stop::Interrupted => {}
        }
        out
    }
}

/// Put a stop into the result dict as `stop` (a [`PyStop`]; None when the run went through).
pub(crate) fn record_stop(
    py: Python<'_>,
    out: &Bound<'_, PyDict>,
    stop: Option<&Stop>,
) -> PyResult<()> {
    match stop {
        None | Some(Stop::Interrupted) => out.set_item("stop", py.None()),
        Some(s) => out.set_item("stop", PyStop::of(s)),
    }
}
