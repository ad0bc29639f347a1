//! The bench's native kernels: bare MuJoCo steps and one arm's terms through the C side, to
//! time them against the Rust core (`dualarm bench`).

use std::ffi::{c_int, c_void};

use crate::mujoco_abi::{
    address, dm_arm_terms, dm_bare, dm_nbody, dm_nq, dm_nsite, dm_nv, last_error, loaded, DmPlant,
    TimerGuard,
};
use numpy::{IntoPyArray, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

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
