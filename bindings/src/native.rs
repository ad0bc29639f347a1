//! The coupled loop in Rust: MuJoCo (the installed `mujoco` package's own library) as a core
//! [`Plant`] (`MujocoPlant`), driven by the core's one loop (`dualarm_core::run::run_for`:
//! the same loop, divergence test and stops as the Rust plant's runs), period by period,
//! with the GIL released. A 3-D scene's MuJoCo model is likewise a core `ScenePlant`
//! (`MujocoScene`) for the core's one 3-D loop (`dualarm_core::spatial_run::run_scene`, the
//! Rust plant's too).
//!
//! Each period does exactly what the Python reference loop (`dualarm.reference.mujoco_plant`) does, in
//! the same order and with the same MuJoCo calls, so the two traces are equal bit for bit
//! (tested on every suite scenario and on a diverging one): read `x`, `v`, the sensor forces
//! `F` on the object (pads: `-site_xmat s` of the pad force sensors, `mju_mulMatVec3`; contact:
//! `mj_contactForce` rotated by `mju_mulMatTVec3`), the penetrations and the connect
//! violation; step the controller; the runner's divergence test; hold the torques over
//! `substeps` RK4 steps (the first with its forward pass split: only the acceleration stage
//! is recomputed for the new torques), then `mj_forward` for the sensors at the new state. A
//! MuJoCo warning stops the run (a typed `signals::Stop`, `RunStop` in Python; the Python side
//! names the warning); a MuJoCo error (`mju_error`) becomes a Python exception, never a
//! process exit (`csrc/mjloop.c`).
//!
//! The C side (`csrc/mjloop.c`, compiled against the package's headers) is the only code that
//! knows the layout of `mjModel`/`mjData`. [`load_mujoco`] takes the library the package
//! loaded (never a second copy) and checks its version against those headers.

use std::ffi::{c_char, c_int, c_void, CStr, CString};

use std::cell::Cell;

use dualarm_core::model::GraspType;
use dualarm_core::signals::{Measurement, Plant, Stop};
use dualarm_core::spatial_control::SpatialMeasurement;
use dualarm_core::spatial_object::Pose;
use dualarm_core::spatial_run::ScenePlant;
use numpy::{IntoPyArray, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyImportError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::control::PyController;

const MAXJ: usize = 64;
const MAXEQ: usize = 64;

/// `DmPlant` of `csrc/mjloop.c`, field for field.
#[repr(C)]
struct DmPlant {
    m: *mut c_void,
    d: *mut c_void,
    n: c_int,
    substeps: c_int,
    qadr: [c_int; MAXJ],
    vadr: [c_int; MAXJ],
    acts: [c_int; MAXJ],
    variant: c_int,
    pad_q: [c_int; 2],
    sens_adr: [c_int; 2],
    sens_site: [c_int; 2],
    neq: c_int,
    eq_rows: [c_int; MAXEQ],
    finger: [c_int; 2],
    rigid: c_int,
    torque_adr: [c_int; 2],
}

impl DmPlant {
    /// A plant with no elements bound (every index 0).
    fn empty(m: *mut c_void, d: *mut c_void, substeps: usize) -> DmPlant {
        DmPlant {
            m,
            d,
            n: 0,
            substeps: substeps as c_int,
            qadr: [0; MAXJ],
            vadr: [0; MAXJ],
            acts: [0; MAXJ],
            variant: 0,
            pad_q: [0; 2],
            sens_adr: [0; 2],
            sens_site: [0; 2],
            neq: 0,
            eq_rows: [0; MAXEQ],
            finger: [0; 2],
            rigid: 0,
            torque_adr: [0; 2],
        }
    }
}

// SAFETY: the pointers are the caller's mjModel/mjData, kept alive by the Python objects the
// binding holds for the whole run; the run is the only user of that mjData (documented).
unsafe impl Send for DmPlant {}

extern "C" {
    fn dm_header_version() -> c_int;
    fn dm_load(path: *const c_char, err: *mut c_char, errlen: c_int) -> c_int;
    fn dm_library_version() -> c_int;
    fn dm_get_timer() -> *mut c_void;
    fn dm_set_timer(f: *mut c_void);
    fn dm_max_joints() -> c_int;
    fn dm_max_eq_rows() -> c_int;
    fn dm_nu(m: *const c_void) -> c_int;
    fn dm_nq(m: *const c_void) -> c_int;
    fn dm_nv(m: *const c_void) -> c_int;
    fn dm_nsensordata(m: *const c_void) -> c_int;
    fn dm_nsite(m: *const c_void) -> c_int;
    fn dm_ngeom(m: *const c_void) -> c_int;
    fn dm_can_split(m: *const c_void) -> c_int;
    fn dm_read(
        p: *const DmPlant,
        x: *mut f64,
        v: *mut f64,
        f: *mut f64,
        delta: *mut f64,
        resid: *mut f64,
        t: *mut f64,
    );
    fn dm_period(
        p: *const DmPlant,
        tau: *const f64,
        split: c_int,
        warn: *mut c_int,
        t_before: *mut f64,
        info: *mut c_int,
    ) -> c_int;
    fn dm_state(p: *const DmPlant, x: *mut f64, v: *mut f64);
    fn dm_error() -> *const c_char;
    fn dm_bare(p: *const DmPlant, steps: std::ffi::c_long) -> c_int;
    fn dm_arm_terms(
        m: *const c_void,
        d: *mut c_void,
        n: c_int,
        qadr: *const c_int,
        vadr: *const c_int,
        site: c_int,
        body: c_int,
        q: *const f64,
        qd: *const f64,
        nstates: c_int,
        count: std::ffi::c_long,
        mass: *mut f64,
        h: *mut f64,
        jac: *mut f64,
        jd: *mut f64,
        jdq: *mut f64,
    ) -> c_int;
    fn dm_nbody(m: *const c_void) -> c_int;
}

static LOADED: std::sync::OnceLock<i32> = std::sync::OnceLock::new();

fn loaded() -> PyResult<()> {
    if LOADED.get().is_some() {
        Ok(())
    } else {
        Err(PyImportError::new_err(
            "the native MuJoCo loop is not loaded: call dualarm._core.load_mujoco(path) first",
        ))
    }
}

/// Take the MuJoCo library at `path` (the `mujoco` package's `libmujoco.so.*`, which `import
/// mujoco` loaded) for the native loop, once per process. Returns its version number (e.g.
/// 4000001). Raises `ImportError` naming the path and cause when the library is not loaded in
/// this process, lacks a function, its `mj_version()` differs from the headers dualarm was
/// compiled against (`header_version()`), or it is not the library taken before.
#[pyfunction]
pub fn load_mujoco(path: std::path::PathBuf) -> PyResult<i32> {
    let c = CString::new(path.to_string_lossy().as_bytes())
        .map_err(|_| PyValueError::new_err("library path holds a NUL byte"))?;
    let mut err = [0 as c_char; 512];
    // SAFETY: c is NUL-terminated, err is a writable buffer of the length given.
    let rc = unsafe { dm_load(c.as_ptr(), err.as_mut_ptr(), err.len() as c_int) };
    if rc != 0 {
        // SAFETY: dm_load wrote a NUL-terminated message into err.
        let msg = unsafe { CStr::from_ptr(err.as_ptr()) }
            .to_string_lossy()
            .into_owned();
        return Err(PyImportError::new_err(msg));
    }
    // SAFETY: dm_load succeeded, so the version function is resolved.
    let v = unsafe { dm_library_version() };
    Ok(*LOADED.get_or_init(|| v))
}

/// `mjVERSION_HEADER` of the MuJoCo headers this module was compiled against.
#[pyfunction]
pub fn header_version() -> i32 {
    // SAFETY: returns a constant.
    unsafe { dm_header_version() }
}

/// Whether MuJoCo's profiling-timer callback `mjcb_time` is set (`import mujoco` installs one
/// inside the library that `mujoco.get_mjcb_time()` does not report).
#[pyfunction]
pub fn profiling_timer_active() -> PyResult<bool> {
    loaded()?;
    // SAFETY: the library is resolved; reads one global.
    Ok(!unsafe { dm_get_timer() }.is_null())
}

fn ints(layout: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<c_int>> {
    match layout.get_item(key)? {
        Some(v) => v.extract(),
        None => Err(PyValueError::new_err(format!(
            "native layout: missing {key:?}"
        ))),
    }
}

fn fill(dst: &mut [c_int], src: &[c_int], what: &str, bound: c_int) -> PyResult<()> {
    if src.len() > dst.len() {
        return Err(PyValueError::new_err(format!(
            "native layout: {what}: {} entries, at most {}",
            src.len(),
            dst.len()
        )));
    }
    if let Some(x) = src.iter().find(|&&x| x < 0 || x >= bound) {
        return Err(PyValueError::new_err(format!(
            "native layout: {what}: index {x} outside 0..{bound}"
        )));
    }
    dst[..src.len()].copy_from_slice(src);
    Ok(())
}

fn address(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<*mut c_void> {
    let a: usize = obj
        .getattr("_address")
        .and_then(|a| a.extract())
        .map_err(|_| PyValueError::new_err(format!("{what}: not a mujoco.{what} (no _address)")))?;
    if a == 0 {
        return Err(PyValueError::new_err(format!("{what}: null address")));
    }
    Ok(a as *mut c_void)
}

/// Build the C plant from the MuJoCo objects and the Python plant's element indices, every
/// index checked against the model's sizes (a refused call touches nothing).
fn plant(
    m: &Bound<'_, PyAny>,
    d: &Bound<'_, PyAny>,
    layout: &Bound<'_, PyDict>,
    substeps: usize,
    grasp: Option<GraspType>,
) -> PyResult<DmPlant> {
    let mp = address(m, "MjModel")?;
    let dp = address(d, "MjData")?;
    // SAFETY: mp is a live mjModel (held by the caller); these read sizes.
    let (nq, nv, nu, nsd, nsite, ngeom) = unsafe {
        (
            dm_nq(mp),
            dm_nv(mp),
            dm_nu(mp),
            dm_nsensordata(mp),
            dm_nsite(mp),
            dm_ngeom(mp),
        )
    };
    // SAFETY: constants.
    debug_assert_eq!(unsafe { dm_max_joints() } as usize, MAXJ);
    debug_assert_eq!(unsafe { dm_max_eq_rows() } as usize, MAXEQ);
    let qadr = ints(layout, "qadr")?;
    let vadr = ints(layout, "vadr")?;
    let acts = ints(layout, "acts")?;
    let n = acts.len();
    if qadr.len() != n + 3 || vadr.len() != n + 3 {
        return Err(PyValueError::new_err(format!(
            "native layout: {} motors need {} joint addresses, got qadr {} vadr {}",
            n,
            n + 3,
            qadr.len(),
            vadr.len()
        )));
    }
    if substeps == 0 || substeps > 1 << 20 {
        return Err(PyValueError::new_err(format!(
            "substeps = {substeps}: must be 1..{}",
            1 << 20
        )));
    }
    let mut p = DmPlant::empty(mp, dp, substeps);
    p.n = n as c_int;
    fill(&mut p.qadr, &qadr, "qadr", nq)?;
    fill(&mut p.vadr, &vadr, "vadr", nv)?;
    fill(&mut p.acts, &acts, "acts", nu)?;
    let variant: String = layout
        .get_item("variant")?
        .ok_or_else(|| PyValueError::new_err("native layout: missing \"variant\""))?
        .extract()?;
    match variant.as_str() {
        "pads" => {
            p.variant = 0;
            fill(&mut p.pad_q, &ints(layout, "pad_q")?, "pad_q", nq)?;
            let adr = ints(layout, "sens_adr")?;
            fill(&mut p.sens_adr, &adr, "sens_adr", (nsd - 2).max(0))?;
            fill(
                &mut p.sens_site,
                &ints(layout, "sens_site")?,
                "sens_site",
                nsite,
            )?;
            let rows = ints(layout, "eq_rows")?;
            fill(&mut p.eq_rows, &rows, "eq_rows", i32::MAX)?;
            p.neq = rows.len() as c_int;
            // the moments (rigid grasp): the torque sensors on the pad sites; a run that reads
            // no forces (`grasp` None: the replay) reads no moments either
            let torque = layout.get_item("torque_adr")?;
            match (grasp.map(GraspType::has_moment), torque) {
                (Some(true), Some(t)) => {
                    let t: Vec<c_int> = t.extract()?;
                    fill(&mut p.torque_adr, &t, "torque_adr", (nsd - 2).max(0))?;
                    p.rigid = 1;
                }
                (Some(false), None) | (None, _) => {}
                (Some(moment), _) => {
                    return Err(PyValueError::new_err(format!(
                        "native layout: the controller's grasp {} moments, \
                         the plant's layout {} torque sensors",
                        if moment { "reads" } else { "does not read" },
                        if moment { "has no" } else { "names" },
                    )))
                }
            }
        }
        "contact" => {
            p.variant = 1;
            fill(&mut p.finger, &ints(layout, "finger")?, "finger", ngeom)?;
        }
        other => {
            return Err(PyValueError::new_err(format!(
                "native layout: unknown variant {other:?}"
            )))
        }
    }
    Ok(p)
}

// Periods between two looks at Ctrl-C and `cancel` (about 5-50 ms of MuJoCo): the core's 3-D
// loop's own, one count for every run.
use dualarm_core::spatial_run::POLL_PERIODS;

static CANCEL: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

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
fn interruption(py: Python<'_>) -> PyErr {
    PyErr::take(py).unwrap_or_else(|| {
        pyo3::exceptions::PyKeyboardInterrupt::new_err("native MuJoCo run cancelled")
    })
}

/// Run `steps` control periods of `controller` (a `dualarm._core.Controller`, recording) on
/// the MuJoCo model `m`/`data` (`mujoco.MjModel`/`MjData`, reset by the caller and evaluated
/// with `mj_forward`) with the GIL released.
///
/// `layout` holds the element indices the Python plant found (`MujocoPlant.native_layout()`):
/// `qadr`, `vadr` (arm joints, then object x, y, theta), `acts` (motors), `variant` (`"pads"`:
/// `pad_q`, `sens_adr`, `sens_site`, `eq_rows`; `"contact"`: `finger`). `substeps` RK4 steps
/// per period; `split` uses the split first substep (the Python loop's, bit for bit);
/// `clear_timer` clears MuJoCo's profiling-timer callback `mjcb_time` for the run (it only
/// feeds `data.timer`; restored afterwards). Returns a dict: `rows` (periods the controller
/// recorded), `delta` (periods x 2, m), `residual` (m), and `failure` (None, or a string for a
/// controller refusal or divergence), `warning` (None or `(index, period, t, lastinfo)`),
/// `error` (None or `(period, t, message)`). A Python exception raised inside the run (a
/// user's controller interrupted, a MuJoCo callback raising) is re-raised.
///
/// `data` must not be used by another thread during the run.
#[pyfunction]
#[pyo3(signature = (controller, m, data, layout, steps, substeps = 1, split = true, clear_timer = true))]
pub fn mujoco_run<'py>(
    py: Python<'py>,
    controller: &Bound<'py, PyController>,
    m: &Bound<'py, PyAny>,
    data: &Bound<'py, PyAny>,
    layout: &Bound<'py, PyDict>,
    steps: usize,
    substeps: usize,
    split: bool,
    clear_timer: bool,
) -> PyResult<Bound<'py, PyDict>> {
    loaded()?;
    let mut ctrl = controller.try_borrow_mut()?;
    let p = plant(m, data, layout, substeps, Some(ctrl.grasp()))?;
    let n = p.n as usize;
    if ctrl.n_joints() != n {
        return Err(PyValueError::new_err(format!(
            "native layout: {n} motors, the controller drives {} joints",
            ctrl.n_joints()
        )));
    }
    if steps > dualarm_core::model::MAX_STEPS {
        return Err(PyValueError::new_err(format!(
            "steps = {steps}: at most {}",
            dualarm_core::model::MAX_STEPS
        )));
    }
    // SAFETY: p.m is live.
    let split = split && unsafe { dm_can_split(p.m) } != 0;
    let c: &mut PyController = &mut ctrl;
    let trace = py.detach(move || {
        let _timer = TimerGuard::new(clear_timer);
        let mut plant = MujocoPlant {
            p: &p,
            split,
            k: 0,
            delta: Cell::new([0.0; 2]),
            residual: Cell::new(0.0),
        };
        let (scenario, inner) = c.parts();
        dualarm_core::run::run_for(scenario, steps, &mut plant, inner)
    });
    if let Some(pending) = ctrl.pending() {
        crate::callback::reraise(pending)?;
    }
    raise_stop(py, trace.stop.as_ref())?;
    let out = crate::control::trace_dict(py, &trace)?;
    record_stop(py, &out, trace.stop.as_ref())?;
    Ok(out)
}

/// The message of this thread's last MuJoCo error.
fn last_error() -> String {
    // SAFETY: dm_error returns this thread's NUL-terminated message buffer.
    unsafe { CStr::from_ptr(dm_error()) }
        .to_string_lossy()
        .into_owned()
}

/// Raise what a stopped run must raise: the interruption, or the Python exception a MuJoCo
/// error carried (a raising MuJoCo callback); `Ok` for every other stop.
fn raise_stop(py: Python<'_>, stop: Option<&Stop>) -> PyResult<()> {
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
    fn __repr__(&self) -> String {
        format!("RunStop({:?}, {:?})", self.kind, self.message)
    }
}

impl PyStop {
    fn of(stop: &Stop) -> PyStop {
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
fn record_stop(py: Python<'_>, out: &Bound<'_, PyDict>, stop: Option<&Stop>) -> PyResult<()> {
    match stop {
        None | Some(Stop::Interrupted) => out.set_item("stop", py.None()),
        Some(s) => out.set_item("stop", PyStop::of(s)),
    }
}

/// Clears MuJoCo's profiling-timer callback `mjcb_time` (a process global) while at least one
/// native run that asked for it is going on, and restores it when the last one ends, however
/// it ends (concurrent runs in threads share one count).
struct TimerGuard(bool);

static TIMER: std::sync::Mutex<(usize, usize)> = std::sync::Mutex::new((0, 0));

impl TimerGuard {
    fn new(clear: bool) -> TimerGuard {
        if clear {
            let mut g = TIMER.lock().unwrap_or_else(|e| e.into_inner());
            if g.0 == 0 {
                // SAFETY: the library is resolved; a process global, read then cleared.
                g.1 = unsafe { dm_get_timer() } as usize;
                unsafe { dm_set_timer(std::ptr::null_mut()) };
            }
            g.0 += 1;
        }
        TimerGuard(clear)
    }
}

impl Drop for TimerGuard {
    fn drop(&mut self) {
        if self.0 {
            let mut g = TIMER.lock().unwrap_or_else(|e| e.into_inner());
            g.0 -= 1;
            if g.0 == 0 {
                // SAFETY: restores the value read when the first run started.
                unsafe { dm_set_timer(g.1 as *mut c_void) }
            }
        }
    }
}

/// The MuJoCo model as a core [`Plant`], for the core's loop ([`dualarm_core::run::run_for`]):
/// `measure` reads the state, the sensor forces, the penetrations and the connect violation
/// (`dm_read`); `step` holds the torques over one control period (`dm_period`), looking at
/// Ctrl-C and [`cancel`] every [`POLL_PERIODS`] periods.
struct MujocoPlant<'a> {
    p: &'a DmPlant,
    split: bool,
    /// Periods stepped.
    k: usize,
    /// What the last `measure` read beside the measurement.
    delta: Cell<[f64; 2]>,
    residual: Cell<f64>,
}

impl Plant for MujocoPlant<'_> {
    fn measure(&self, meas: &mut Measurement) {
        let n = self.p.n as usize;
        let (mut x, mut v, mut f) = ([0.0; MAXJ + 3], [0.0; MAXJ + 3], [0.0; 6]);
        let (mut dl, mut r, mut t) = ([0.0; 2], 0.0, 0.0);
        // SAFETY: p is a checked plant over live objects; the buffers have the sizes read.
        unsafe {
            dm_read(
                self.p,
                x.as_mut_ptr(),
                v.as_mut_ptr(),
                f.as_mut_ptr(),
                dl.as_mut_ptr(),
                &mut r,
                &mut t,
            )
        };
        meas.t = t;
        meas.q.copy_from_slice(&x[..n]);
        meas.phi.copy_from_slice(&x[n..n + 3]);
        meas.qd.copy_from_slice(&v[..n]);
        meas.phi_dot.copy_from_slice(&v[n..n + 3]);
        let nf = meas.f.len();
        meas.f.copy_from_slice(&f[..nf]);
        self.delta.set(dl);
        self.residual.set(r);
    }

    fn step(&mut self, tau: &[f64]) -> Result<(), Stop> {
        if self.k % POLL_PERIODS == POLL_PERIODS - 1 && interrupted() {
            return Err(Stop::Interrupted);
        }
        self.k += 1;
        period(self.p, tau, self.split, self.k - 1).map_or(Ok(()), Err)
    }

    fn delta(&self) -> [f64; 2] {
        self.delta.get()
    }

    fn residual(&self) -> f64 {
        self.residual.get()
    }
}

/// Hold `tau` over control period `k` (0-based) with `dm_period`; the stop it ends in, if any.
fn period(p: &DmPlant, tau: &[f64], split: bool, k: usize) -> Option<Stop> {
    debug_assert_eq!(tau.len(), p.n as usize);
    let (mut w, mut tb, mut info) = (0, 0.0, 0);
    // SAFETY: p is a checked plant over live objects; tau has its n entries.
    let rc = unsafe { dm_period(p, tau.as_ptr(), split as c_int, &mut w, &mut tb, &mut info) };
    match rc {
        0 => None,
        1 => Some(Stop::Warning {
            index: w,
            period: k + 1,
            t: tb,
            info,
        }),
        _ => Some(Stop::Error {
            period: k + 1,
            t: tb,
            message: last_error(),
        }),
    }
}

/// Play the torque table `tau` (periods x motors, N m) open loop on the MuJoCo model: each
/// period records `x = [q, phi]` (rad, m) and holds that row over `substeps` RK4 steps (the
/// first split when `split`), then `mj_forward`, exactly as the Python plant's `step` does
/// (the L2 open-loop runs). GIL released. Returns a dict: `x` (periods read x (n + 3)),
/// `warning` (None or `(index, period, t, lastinfo)`), `error` (None or `(period, t, message)`);
/// a stop keeps the rows read up to and including the period that stopped.
#[pyfunction]
#[pyo3(signature = (m, data, layout, tau, substeps = 1, split = true, clear_timer = true))]
pub fn mujoco_replay<'py>(
    py: Python<'py>,
    m: &Bound<'py, PyAny>,
    data: &Bound<'py, PyAny>,
    layout: &Bound<'py, PyDict>,
    tau: PyReadonlyArray2<'py, f64>,
    substeps: usize,
    split: bool,
    clear_timer: bool,
) -> PyResult<Bound<'py, PyDict>> {
    loaded()?;
    let p = plant(m, data, layout, substeps, None)?;
    let n = p.n as usize;
    let shape = tau.shape();
    if shape[1] != n {
        return Err(PyValueError::new_err(format!(
            "tau: {} columns, the layout has {n} motors",
            shape[1]
        )));
    }
    let table: Vec<f64> = tau.as_array().iter().copied().collect();
    dualarm_core::error::check_finite("tau", &table)
        .map_err(|e| crate::convert::core_err(py, e))?;
    let steps = shape[0];
    // SAFETY: p.m is live.
    let split = split && unsafe { dm_can_split(p.m) } != 0;
    let (xs, stop) = py.detach(move || {
        let _timer = TimerGuard::new(clear_timer);
        let mut x = [0.0; MAXJ + 3];
        let mut v = [0.0; MAXJ + 3];
        let mut xs = Vec::with_capacity(steps * (n + 3));
        for k in 0..steps {
            if k % POLL_PERIODS == POLL_PERIODS - 1 && interrupted() {
                return (xs, Some(Stop::Interrupted));
            }
            // SAFETY: p is a checked plant over live objects; buffers of n + 3.
            unsafe { dm_state(&p, x.as_mut_ptr(), v.as_mut_ptr()) };
            xs.extend_from_slice(&x[..n + 3]);
            if let Some(stop) = period(&p, &table[k * n..(k + 1) * n], split, k) {
                return (xs, Some(stop));
            }
        }
        (xs, None)
    });
    raise_stop(py, stop.as_ref())?;
    let out = PyDict::new(py);
    let rows = xs.len() / (n + 3);
    out.set_item("x", xs.into_pyarray(py).reshape([rows, n + 3])?)?;
    record_stop(py, &out, stop.as_ref())?;
    Ok(out)
}

/// Thread CPU time is measured by the caller; this runs `steps` bare `mj_step` calls of `m`/
/// `data` (controls as they are) with the GIL released, `mjcb_time` cleared when
/// `clear_timer`: the C-level floor of any loop that calls `mj_step` (`dualarm bench`).
#[pyfunction]
#[pyo3(signature = (m, data, steps, clear_timer = true))]
pub fn mujoco_bare_steps(
    py: Python<'_>,
    m: &Bound<'_, PyAny>,
    data: &Bound<'_, PyAny>,
    steps: usize,
    clear_timer: bool,
) -> PyResult<()> {
    loaded()?;
    let p = DmPlant::empty(address(m, "MjModel")?, address(data, "MjData")?, 1);
    let rc = py.detach(move || {
        let _timer = TimerGuard::new(clear_timer);
        // SAFETY: p is a checked plant over live objects.
        unsafe { dm_bare(&p, steps as std::ffi::c_long) }
    });
    if rc != 0 {
        if let Some(e) = PyErr::take(py) {
            return Err(e);
        }
        let msg = last_error();
        return Err(pyo3::exceptions::PyRuntimeError::new_err(format!(
            "MuJoCo error: {msg}"
        )));
    }
    Ok(())
}

/// The bench's MuJoCo side for one arm (`dualarm.tools.bench`): `passes` passes over the rows of `q`
/// and `qd` (`(k, n)`, the arm's joints at `qadr` / `vadr` in `qpos` / `qvel`), each computing
/// with MuJoCo's own functions what `SpatialArm.terms` computes (`mj_kinematics`, `mj_comPos`,
/// `mj_makeM`, `mj_fullM`, `mj_comVel`, `mj_rne` without acceleration, `mj_jacSite` for
/// `site >= 0` else `mj_jacBody` of `body`, `mj_jacDot` at the hand times `qd`), with the GIL
/// released; timed by the caller in thread CPU time. Returns the last row's `M` (nv x nv),
/// `h` (nv), `J` (6 x nv: jacp over jacr) and `Jdot_qd` (6), for the check that both sides
/// computed the same thing. Every index is checked first (a refused call touches nothing).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
pub fn mujoco_arm_terms<'py>(
    py: Python<'py>,
    m: &Bound<'py, PyAny>,
    data: &Bound<'py, PyAny>,
    qadr: Vec<i32>,
    vadr: Vec<i32>,
    site: i32,
    body: i32,
    q: PyReadonlyArray2<'py, f64>,
    qd: PyReadonlyArray2<'py, f64>,
    passes: usize,
) -> PyResult<Bound<'py, PyDict>> {
    loaded()?;
    let mp = address(m, "MjModel")?;
    let dp = address(data, "MjData")?;
    // SAFETY: mp is a live mjModel held by the caller; these read sizes.
    let (nq, nv, nsite, nbody) = unsafe { (dm_nq(mp), dm_nv(mp), dm_nsite(mp), dm_nbody(mp)) };
    let n = qadr.len();
    let bad = |what: String| Err(PyValueError::new_err(what));
    if n == 0 || vadr.len() != n {
        return bad(format!("qadr, vadr: {n} and {} addresses", vadr.len()));
    }
    if let Some(a) = qadr.iter().find(|&&a| a < 0 || a >= nq) {
        return bad(format!("qadr: {a} outside qpos (nq = {nq})"));
    }
    if let Some(a) = vadr.iter().find(|&&a| a < 0 || a >= nv) {
        return bad(format!("vadr: {a} outside qvel (nv = {nv})"));
    }
    if site >= nsite || body < 0 || body >= nbody {
        return bad(format!(
            "site {site} / body {body}: outside the model ({nsite} sites, {nbody} bodies)"
        ));
    }
    let (qa, qda) = (q.as_array(), qd.as_array());
    if qa.shape() != qda.shape() || qa.shape()[1] != n || qa.shape()[0] == 0 || passes == 0 {
        return bad(format!(
            "q, qd: shapes {:?} and {:?}, expected (k >= 1, {n}); passes >= 1",
            qa.shape(),
            qda.shape()
        ));
    }
    let qs: Vec<f64> = qa.iter().copied().collect();
    let qds: Vec<f64> = qda.iter().copied().collect();
    if !qs.iter().chain(&qds).all(|x| x.is_finite()) {
        return bad("q, qd: not finite".into());
    }
    let nvu = nv as usize;
    let (mut mass, mut h) = (vec![0.0; nvu * nvu], vec![0.0; nvu]);
    let (mut jac, mut jd, mut jdq) = (vec![0.0; 6 * nvu], vec![0.0; 6 * nvu], [0.0; 6]);
    let nstates = (qs.len() / n) as c_int;
    struct Ptr(*mut c_void, *mut c_void);
    // SAFETY: the caller's live objects (held for the call); the call is the only user of
    // that mjData.
    unsafe impl Send for Ptr {}
    let ptrs = Ptr(mp, dp);
    let (rc, mass, h, jac, jdq) = py.detach(move || {
        let p = ptrs;
        // SAFETY: every index was checked above, the buffers have the sizes the C side writes.
        let rc = unsafe {
            dm_arm_terms(
                p.0,
                p.1,
                n as c_int,
                qadr.as_ptr(),
                vadr.as_ptr(),
                site,
                body,
                qs.as_ptr(),
                qds.as_ptr(),
                nstates,
                passes as std::ffi::c_long,
                mass.as_mut_ptr(),
                h.as_mut_ptr(),
                jac.as_mut_ptr(),
                jd.as_mut_ptr(),
                jdq.as_mut_ptr(),
            )
        };
        (rc, mass, h, jac, jdq)
    });
    if rc != 0 {
        return Err(pyo3::exceptions::PyRuntimeError::new_err(format!(
            "MuJoCo error: {}",
            last_error()
        )));
    }
    let out = PyDict::new(py);
    out.set_item(
        "M",
        numpy::ndarray::Array2::from_shape_vec((nvu, nvu), mass)
            .unwrap()
            .into_pyarray(py),
    )?;
    out.set_item("h", h.into_pyarray(py))?;
    out.set_item(
        "J",
        numpy::ndarray::Array2::from_shape_vec((6, nvu), jac)
            .unwrap()
            .into_pyarray(py),
    )?;
    out.set_item("Jdot_qd", jdq.to_vec().into_pyarray(py))?;
    Ok(out)
}

// ------------------------------------------------------------------------------ the 3-D scene

/// `DmScene` of `csrc/mjloop.c`, field for field.
#[repr(C)]
struct DmScene {
    m: *const c_void,
    d: *mut c_void,
    n: c_int,
    substeps: c_int,
    qadr: [c_int; MAXJ],
    vadr: [c_int; MAXJ],
    free_q: c_int,
    free_v: c_int,
    obj: c_int,
    rigid: c_int,
    pad: [c_int; 2],
    hoff: [[f64; 9]; 2],
    slide: [[c_int; 3]; 2],
    ball: [c_int; 2],
}

// SAFETY: as DmPlant's: the caller's live objects, one user of that mjData for the run.
unsafe impl Send for DmScene {}

extern "C" {
    fn dm_scene_read(
        s: *const DmScene,
        q: *mut f64,
        qd: *mut f64,
        pos: *mut f64,
        quat: *mut f64,
        twist: *mut f64,
        wrench: *mut f64,
        t: *mut f64,
    );
    fn dm_scene_period(
        s: *const DmScene,
        tau: *const f64,
        warn: *mut c_int,
        t_before: *mut f64,
        info: *mut c_int,
    ) -> c_int;
    fn dm_scene_forward(s: *const DmScene) -> c_int;
}

/// The C scene from the MuJoCo objects and `layout` (`dualarm.spatial.scene_control.MujocoScene.
/// native_layout()`), every index checked against the model's sizes.
fn scene(
    m: &Bound<'_, PyAny>,
    d: &Bound<'_, PyAny>,
    layout: &Bound<'_, PyDict>,
) -> PyResult<DmScene> {
    let (mp, dp) = (address(m, "MjModel")?, address(d, "MjData")?);
    // SAFETY: mp is a live mjModel (address() checked the object).
    let (nq, nv, nbody) = unsafe { (dm_nq(mp), dm_nv(mp), dm_nbody(mp)) };
    let qadr = ints(layout, "qadr")?;
    let vadr = ints(layout, "vadr")?;
    if qadr.len() != vadr.len() || qadr.is_empty() {
        return Err(PyValueError::new_err(
            "native layout: qadr and vadr: one address per arm joint each",
        ));
    }
    let substeps = ints(layout, "substeps")?;
    let substeps = *substeps.first().unwrap_or(&0);
    if !(1..=1 << 20).contains(&substeps) {
        return Err(PyValueError::new_err(format!(
            "native layout: substeps = {substeps}: must be 1..{}",
            1 << 20
        )));
    }
    let mut s = DmScene {
        m: mp,
        d: dp,
        n: qadr.len() as c_int,
        substeps,
        qadr: [0; MAXJ],
        vadr: [0; MAXJ],
        free_q: 0,
        free_v: 0,
        obj: 0,
        rigid: 0,
        pad: [0; 2],
        hoff: [[0.0; 9]; 2],
        slide: [[0; 3]; 2],
        ball: [0; 2],
    };
    fill(&mut s.qadr, &qadr, "qadr", nq)?;
    fill(&mut s.vadr, &vadr, "vadr", nv)?;
    let one = |key: &str, bound: c_int| -> PyResult<c_int> {
        let v = ints(layout, key)?;
        let mut out = [0];
        if v.len() != 1 {
            return Err(PyValueError::new_err(format!(
                "native layout: {key}: one index"
            )));
        }
        fill(&mut out, &v, key, bound)?;
        Ok(out[0])
    };
    s.free_q = one("free_q", nq - 6)?;
    s.free_v = one("free_v", nv - 5)?;
    s.obj = one("obj", nbody)?;
    let grasp = layout
        .get_item("grasp")?
        .ok_or_else(|| PyValueError::new_err("native layout: missing \"grasp\""))?;
    let grasp = grasp
        .cast::<crate::spatial_plant::PySpatialGrasp>()
        .map_err(|_| PyValueError::new_err("native layout: grasp: not a SpatialGrasp"))?
        .get()
        .inner;
    s.rigid = c_int::from(grasp.has_moment());
    fill(&mut s.pad, &ints(layout, "pad")?, "pad", nbody)?;
    let slide = ints(layout, "slide")?;
    if slide.len() != 6 {
        return Err(PyValueError::new_err("native layout: slide: 3 per pad"));
    }
    fill(&mut s.slide[0], &slide[..3], "slide", nv)?;
    fill(&mut s.slide[1], &slide[3..], "slide", nv)?;
    fill(&mut s.ball, &ints(layout, "ball")?, "ball", nv - 2)?;
    let hoff: Vec<f64> = layout
        .get_item("hoff")?
        .ok_or_else(|| PyValueError::new_err("native layout: missing \"hoff\""))?
        .extract()?;
    if hoff.len() != 18 || !hoff.iter().all(|x| x.is_finite()) {
        return Err(PyValueError::new_err(
            "native layout: hoff: two finite 3 x 3 rotations",
        ));
    }
    s.hoff[0].copy_from_slice(&hoff[..9]);
    s.hoff[1].copy_from_slice(&hoff[9..]);
    Ok(s)
}

/// The MuJoCo model of a scene as a core [`ScenePlant`], for the core's one 3-D loop
/// ([`dualarm_core::spatial_run::run_scene`]): each period `dm_scene_read` (state and the
/// pads' wrenches), then `dm_scene_period` (the scene's substeps under the held torques and
/// `mj_forward` for the sensors at the new state).
struct MujocoScene {
    s: DmScene,
    /// Control periods stepped so far.
    k: usize,
    /// The attitude last read, `(w, x, y, z)` as MuJoCo holds it.
    quat: [f64; 4],
}

impl MujocoScene {
    /// The plant of the checked scene `s`, after the `mj_forward` that gives the sensors at
    /// the initial state (a MuJoCo error there stops the run in period 0).
    fn new(s: DmScene) -> Result<MujocoScene, Stop> {
        // SAFETY: s is a checked scene over live objects.
        if unsafe { dm_scene_forward(&s) } != 0 {
            return Err(Stop::Error {
                period: 0,
                t: 0.0,
                message: last_error(),
            });
        }
        Ok(MujocoScene {
            s,
            k: 0,
            quat: [0.0; 4],
        })
    }
}

impl ScenePlant for MujocoScene {
    fn measure(&mut self, meas: &mut SpatialMeasurement) -> Result<(), Stop> {
        use nalgebra::{Quaternion, UnitQuaternion, Vector3, Vector6};
        let (mut pos, mut twist, mut t) = ([0.0; 3], [0.0; 6], 0.0);
        // SAFETY: a checked scene over live objects; the buffers are sized for it.
        unsafe {
            dm_scene_read(
                &self.s,
                meas.q.as_mut_ptr(),
                meas.qd.as_mut_ptr(),
                pos.as_mut_ptr(),
                self.quat.as_mut_ptr(),
                twist.as_mut_ptr(),
                meas.wrench.as_mut_ptr(),
                &mut t,
            )
        };
        let q = self.quat;
        meas.pose = Pose {
            p: Vector3::from(pos),
            q: UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3])),
        };
        meas.twist = Vector6::from_column_slice(&twist);
        meas.t = t;
        Ok(())
    }

    fn step(&mut self, tau: &[f64]) -> Result<(), Stop> {
        let (mut warn, mut info, mut t_before) = (0, 0, 0.0);
        // SAFETY: a checked scene over live objects; tau holds its n torques.
        let rc =
            unsafe { dm_scene_period(&self.s, tau.as_ptr(), &mut warn, &mut t_before, &mut info) };
        self.k += 1;
        match rc {
            0 => Ok(()),
            1 => Err(Stop::Warning {
                index: warn,
                period: self.k,
                t: t_before,
                info,
            }),
            _ => Err(Stop::Error {
                period: self.k,
                t: t_before,
                message: last_error(),
            }),
        }
    }

    /// The attitude as MuJoCo holds it (the measurement's is renormalised).
    fn attitude(&self) -> Option<[f64; 4]> {
        Some(self.quat)
    }
}

/// Run the 3-D `controller` (a `dualarm._core.SpatialController`) on the MuJoCo model of a
/// scene (`m`/`data`, at the scene's initial state; `layout` from `MujocoScene.
/// native_layout()`) for its scenario's periods with the GIL released, in the core's 3-D loop
/// ([`dualarm_core::spatial_run::run_scene`]): the same calls, in
/// the same order, as the Python loop of `dualarm.spatial.scene_control.mujoco_trace` (tested equal
/// to the bit), the trace as a dict of arrays (`spatial_trace_fields()`). A MuJoCo warning
/// or error, or a refused control step, raises `SimulationError` naming the time; Ctrl-C and
/// `cancel` stop the run (`KeyboardInterrupt`).
#[pyfunction]
pub fn mujoco_spatial_run<'py>(
    py: Python<'py>,
    controller: &Bound<'py, crate::spatial_control::PySpatialController>,
    m: &Bound<'py, PyAny>,
    data: &Bound<'py, PyAny>,
    layout: &Bound<'py, PyDict>,
    clear_timer: bool,
) -> PyResult<Bound<'py, PyDict>> {
    loaded()?;
    let s = scene(m, data, layout)?;
    let c = controller.borrow();
    let periods = c.periods_count();
    let mut ctl = c.ctl.lock().unwrap();
    let k = ctl.kinematics();
    let n = k.n_total();
    if n != s.n as usize {
        return Err(PyValueError::new_err(format!(
            "native layout: {} arm joints, the controller drives {n}",
            s.n
        )));
    }
    if k.body.grasp.has_moment() != (s.rigid != 0) {
        return Err(PyValueError::new_err(
            "native layout: the scene's grasp and the controller's differ",
        ));
    }
    let ctl: &mut (dyn dualarm_core::spatial_control::SpatialController + Send + Sync) =
        ctl.as_mut();
    let result = py.detach(move || {
        let _timer = TimerGuard::new(clear_timer);
        let mut plant = MujocoScene::new(s)?;
        dualarm_core::spatial_run::run_scene(&mut plant, ctl, periods, &mut interrupted)
    });
    // a user's controller met Ctrl-C or SystemExit: that, not the refused step
    c.reraise()?;
    match result {
        Ok(tr) => crate::spatial_control::trace_dict(py, &tr),
        Err(Stop::Interrupted) => Err(interruption(py)),
        Err(stop) => {
            if let Stop::Error { .. } = stop {
                if let Some(e) = PyErr::take(py) {
                    return Err(e);
                }
            }
            let msg = match stop {
                Stop::Controller { message, .. } => {
                    format!("controller refused the step: {message}")
                }
                Stop::Warning {
                    index,
                    period,
                    t,
                    info,
                } => {
                    format!("MuJoCo warning {index} (info {info}) at period {period}, t = {t:.4} s")
                }
                Stop::Error { period, t, message } => {
                    format!("MuJoCo error at period {period}, t = {t:.4} s: {message}")
                }
                Stop::Diverged { t } => format!("diverged at t = {t:.4} s"),
                Stop::Plant { message } => format!("plant: {message}"),
                Stop::Interrupted => unreachable!(),
            };
            Err(crate::convert::core_err(
                py,
                dualarm_core::Error::Simulation {
                    t: 0.0,
                    reason: msg,
                },
            ))
        }
    }
}
