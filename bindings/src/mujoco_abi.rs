//! The C side of the native MuJoCo loops (`csrc/mjloop.c`, compiled against the `mujoco`
//! package's headers: the only code that knows the layout of `mjModel`/`mjData`): its plant
//! structs mirrored field for field (`DmPlant`, `DmScene`), its functions, the library the
//! package loaded ([`load_mujoco`]: never a second copy, its version checked against those
//! headers), the checked reading of a Python plant's element indices, MuJoCo's last error,
//! and the profiling-timer guard.

use std::ffi::{c_char, c_int, c_void, CStr, CString};

use pyo3::exceptions::{PyImportError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

pub(crate) const MAXJ: usize = 64;
/// `DM_MAXARMS` of `csrc/mjloop.c`: the most arms (pads) a [`DmScene`] holds, the core's
/// most hands.
pub(crate) const MAXARMS: usize = dualarm_core::spatial_object::MAX_HANDS;

pub(crate) const MAXEQ: usize = 64;

/// `DmPlant` of `csrc/mjloop.c`, field for field.
#[repr(C)]
pub(crate) struct DmPlant {
    pub(crate) m: *mut c_void,
    pub(crate) d: *mut c_void,
    pub(crate) n: c_int,
    pub(crate) substeps: c_int,
    pub(crate) qadr: [c_int; MAXJ],
    pub(crate) vadr: [c_int; MAXJ],
    pub(crate) acts: [c_int; MAXJ],
    pub(crate) variant: c_int,
    pub(crate) pad_q: [c_int; MAXARMS],
    pub(crate) sens_adr: [c_int; MAXARMS],
    pub(crate) sens_site: [c_int; MAXARMS],
    pub(crate) neq: c_int,
    pub(crate) eq_rows: [c_int; MAXEQ],
    pub(crate) finger: [c_int; MAXARMS],
    pub(crate) rigid: c_int,
    pub(crate) torque_adr: [c_int; MAXARMS],
    pub(crate) arms: c_int,
}

impl DmPlant {
    /// A plant with no elements bound (every index 0).
    pub(crate) fn empty(m: *mut c_void, d: *mut c_void, substeps: usize) -> DmPlant {
        DmPlant {
            m,
            d,
            n: 0,
            substeps: substeps as c_int,
            qadr: [0; MAXJ],
            vadr: [0; MAXJ],
            acts: [0; MAXJ],
            variant: 0,
            pad_q: [0; MAXARMS],
            sens_adr: [0; MAXARMS],
            sens_site: [0; MAXARMS],
            neq: 0,
            eq_rows: [0; MAXEQ],
            finger: [0; MAXARMS],
            rigid: 0,
            torque_adr: [0; MAXARMS],
            arms: 0,
        }
    }
}

// SAFETY: the pointers are the caller's mjModel/mjData, kept alive by the Python objects the
// binding holds for the whole run; the run is the only user of that mjData (documented).
unsafe impl Send for DmPlant {}

extern "C" {
    pub(crate) fn dm_header_version() -> c_int;
    pub(crate) fn dm_load(path: *const c_char, err: *mut c_char, errlen: c_int) -> c_int;
    pub(crate) fn dm_library_version() -> c_int;
    pub(crate) fn dm_get_timer() -> *mut c_void;
    pub(crate) fn dm_set_timer(f: *mut c_void);
    pub(crate) fn dm_max_joints() -> c_int;
    pub(crate) fn dm_max_eq_rows() -> c_int;
    pub(crate) fn dm_max_arms() -> c_int;
    pub(crate) fn dm_nu(m: *const c_void) -> c_int;
    pub(crate) fn dm_nq(m: *const c_void) -> c_int;
    pub(crate) fn dm_nv(m: *const c_void) -> c_int;
    pub(crate) fn dm_nsensordata(m: *const c_void) -> c_int;
    pub(crate) fn dm_nsite(m: *const c_void) -> c_int;
    pub(crate) fn dm_ngeom(m: *const c_void) -> c_int;
    pub(crate) fn dm_can_split(m: *const c_void) -> c_int;
    pub(crate) fn dm_read(
        p: *const DmPlant,
        x: *mut f64,
        v: *mut f64,
        f: *mut f64,
        delta: *mut f64,
        resid: *mut f64,
        t: *mut f64,
    );
    pub(crate) fn dm_period(
        p: *const DmPlant,
        tau: *const f64,
        split: c_int,
        warn: *mut c_int,
        t_before: *mut f64,
        info: *mut c_int,
    ) -> c_int;
    pub(crate) fn dm_state(p: *const DmPlant, x: *mut f64, v: *mut f64);
    pub(crate) fn dm_error() -> *const c_char;
    pub(crate) fn dm_bare(p: *const DmPlant, steps: std::ffi::c_long) -> c_int;
    pub(crate) fn dm_arm_terms(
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
    pub(crate) fn dm_nbody(m: *const c_void) -> c_int;
}

pub(crate) static LOADED: std::sync::OnceLock<i32> = std::sync::OnceLock::new();

pub(crate) fn loaded() -> PyResult<()> {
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

pub(crate) fn ints(layout: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<c_int>> {
    match layout.get_item(key)? {
        Some(v) => v.extract(),
        None => Err(PyValueError::new_err(format!(
            "native layout: missing {key:?}"
        ))),
    }
}

pub(crate) fn fill(dst: &mut [c_int], src: &[c_int], what: &str, bound: c_int) -> PyResult<()> {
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

pub(crate) fn address(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<*mut c_void> {
    let a: usize = obj
        .getattr("_address")
        .and_then(|a| a.extract())
        .map_err(|_| PyValueError::new_err(format!("{what}: not a mujoco.{what} (no _address)")))?;
    if a == 0 {
        return Err(PyValueError::new_err(format!("{what}: null address")));
    }
    Ok(a as *mut c_void)
}

/// The message of this thread's last MuJoCo error.
pub(crate) fn last_error() -> String {
    // SAFETY: dm_error returns this thread's NUL-terminated message buffer.
    unsafe { CStr::from_ptr(dm_error()) }
        .to_string_lossy()
        .into_owned()
}

/// Clears MuJoCo's profiling-timer callback `mjcb_time` (a process global) while at least one
/// native run that asked for it is going on, and restores it when the last one ends, however
/// it ends (concurrent runs in threads share one count).
pub(crate) struct TimerGuard(bool);

pub(crate) static TIMER: std::sync::Mutex<(usize, usize)> = std::sync::Mutex::new((0, 0));

impl TimerGuard {
    pub(crate) fn new(clear: bool) -> TimerGuard {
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

/// `DmScene` of `csrc/mjloop.c`, field for field.
#[repr(C)]
pub(crate) struct DmScene {
    pub(crate) m: *const c_void,
    pub(crate) d: *mut c_void,
    pub(crate) n: c_int,
    pub(crate) substeps: c_int,
    pub(crate) qadr: [c_int; MAXJ],
    pub(crate) vadr: [c_int; MAXJ],
    pub(crate) free_q: c_int,
    pub(crate) free_v: c_int,
    pub(crate) obj: c_int,
    pub(crate) rigid: c_int,
    pub(crate) arms: c_int,
    pub(crate) pad: [c_int; MAXARMS],
    pub(crate) hoff: [[f64; 9]; MAXARMS],
    pub(crate) slide: [[c_int; 3]; MAXARMS],
    pub(crate) ball: [c_int; MAXARMS],
}

// SAFETY: as DmPlant's: the caller's live objects, one user of that mjData for the run.
unsafe impl Send for DmScene {}

extern "C" {
    pub(crate) fn dm_scene_read(
        s: *const DmScene,
        q: *mut f64,
        qd: *mut f64,
        pos: *mut f64,
        quat: *mut f64,
        twist: *mut f64,
        wrench: *mut f64,
        t: *mut f64,
    );
    pub(crate) fn dm_scene_period(
        s: *const DmScene,
        tau: *const f64,
        warn: *mut c_int,
        t_before: *mut f64,
        info: *mut c_int,
    ) -> c_int;
    pub(crate) fn dm_scene_forward(s: *const DmScene) -> c_int;
}
