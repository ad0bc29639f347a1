//! The planar coupled loop in Rust: MuJoCo (the installed `mujoco` package's own library) as
//! a core [`Plant`] (`MujocoPlant`), driven by the core's one loop (`dualarm_core::run::run_for`:
//! the same loop, divergence test and stops as the Rust plant's runs), period by period, with
//! the GIL released.
//!
//! Each period does exactly what the Python reference loop (`dualarm.reference.mujoco_plant`)
//! does, in the same order and with the same MuJoCo calls, so the two traces are equal bit for
//! bit (tested on every suite scenario and on a diverging one): read `x`, `v`, the sensor
//! forces `F` on the object (pads: `-site_xmat s` of the pad force sensors, `mju_mulMatVec3`;
//! contact: `mj_contactForce` rotated by `mju_mulMatTVec3`), the penetrations and the connect
//! violation; step the controller; the runner's divergence test; hold the torques over
//! `substeps` RK4 steps (the first with its forward pass split: only the acceleration stage
//! is recomputed for the new torques), then `mj_forward` for the sensors at the new state. A
//! MuJoCo warning stops the run (a typed `signals::Stop`, `RunStop` in Python; the Python side
//! names the warning); a MuJoCo error (`mju_error`) becomes a Python exception, never a
//! process exit (`csrc/mjloop.c`).

use std::ffi::c_int;

use std::cell::Cell;

use crate::mujoco_abi::{
    address, dm_can_split, dm_max_arms, dm_max_eq_rows, dm_max_joints, dm_ngeom, dm_nq,
    dm_nsensordata, dm_nsite, dm_nu, dm_nv, dm_period, dm_read, dm_state, fill, ints, last_error,
    loaded, DmPlant, TimerGuard, MAXARMS, MAXEQ, MAXJ,
};
use crate::stops::{interrupted, raise_stop, record_stop};
use dualarm_core::geometry::GraspType;
use dualarm_core::signals::{Measurement, Plant, Stop};
use numpy::{IntoPyArray, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::controller::PyController;
use dualarm_core::run::POLL_PERIODS;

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
    debug_assert_eq!(unsafe { dm_max_arms() } as usize, MAXARMS);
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
            let pads = ints(layout, "pad_q")?;
            p.arms = arms_of(pads.len(), "pad_q")?;
            fill(&mut p.pad_q, &pads, "pad_q", nq)?;
            let adr = ints(layout, "sens_adr")?;
            same_count(adr.len(), pads.len(), "sens_adr")?;
            fill(&mut p.sens_adr, &adr, "sens_adr", (nsd - 2).max(0))?;
            let sites = ints(layout, "sens_site")?;
            same_count(sites.len(), pads.len(), "sens_site")?;
            fill(&mut p.sens_site, &sites, "sens_site", nsite)?;
            let rows = ints(layout, "eq_rows")?;
            fill(&mut p.eq_rows, &rows, "eq_rows", i32::MAX)?;
            p.neq = rows.len() as c_int;
            // the moments (rigid grasp): the torque sensors on the pad sites; a run that reads
            // no forces (`grasp` None: the replay) reads no moments either
            let torque = layout.get_item("torque_adr")?;
            match (grasp.map(GraspType::has_moment), torque) {
                (Some(true), Some(t)) => {
                    let t: Vec<c_int> = t.extract()?;
                    same_count(t.len(), pads.len(), "torque_adr")?;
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
            let fingers = ints(layout, "finger")?;
            p.arms = arms_of(fingers.len(), "finger")?;
            fill(&mut p.finger, &fingers, "finger", ngeom)?;
        }
        other => {
            return Err(PyValueError::new_err(format!(
                "native layout: unknown variant {other:?}"
            )))
        }
    }
    Ok(p)
}

/// The arms a layout's `what` (one entry per contact) says: 2..=[`MAXARMS`], else a named error.
fn arms_of(len: usize, what: &str) -> PyResult<c_int> {
    if (2..=MAXARMS).contains(&len) {
        Ok(len as c_int)
    } else {
        Err(PyValueError::new_err(format!(
            "native layout: {what}: {len} contacts, expected 2..={MAXARMS}"
        )))
    }
}

/// A layout field with one entry per contact: `len` must be the pads' count.
fn same_count(len: usize, pads: usize, what: &str) -> PyResult<()> {
    if len == pads {
        Ok(())
    } else {
        Err(PyValueError::new_err(format!(
            "native layout: {what}: {len} entries for {pads} pads"
        )))
    }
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
/// recorded), `delta` (periods x contacts, m), `residual` (m), and `failure` (None, or a string for a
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
    let p = plant(m, data, layout, substeps, Some(ctrl.grasp_type()))?;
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
    let parts = c.planar_parts()?;
    let trace = py.detach(move || {
        let _timer = TimerGuard::new(clear_timer);
        let mut plant = MujocoPlant {
            p: &p,
            split,
            k: 0,
            delta: Cell::new([0.0; MAXARMS]),
            residual: Cell::new(0.0),
        };
        let (scenario, inner) = parts;
        dualarm_core::run::run_for(scenario, steps, &mut plant, inner, &mut interrupted)
    });
    ctrl.reraise()?;
    raise_stop(py, trace.stop.as_ref())?;
    let out = crate::control::trace_dict(py, &trace)?;
    record_stop(py, &out, trace.stop.as_ref())?;
    Ok(out)
}

/// The MuJoCo model as a core [`Plant`], for the core's loop ([`dualarm_core::run::run_for`]):
/// `measure` reads the state, the sensor forces, the penetrations and the connect violation
/// (`dm_read`); `step` holds the torques over one control period (`dm_period`). The loop
/// looks at Ctrl-C and [`cancel`] ([`interrupted`]) every [`POLL_PERIODS`] periods.
struct MujocoPlant<'a> {
    p: &'a DmPlant,
    split: bool,
    /// Periods stepped.
    k: usize,
    /// What the last `measure` read beside the measurement (one penetration per contact).
    delta: Cell<[f64; MAXARMS]>,
    residual: Cell<f64>,
}

impl Plant for MujocoPlant<'_> {
    fn measure(&mut self, meas: &mut Measurement) -> Result<(), Stop> {
        let n = self.p.n as usize;
        let (mut x, mut v, mut f) = ([0.0; MAXJ + 3], [0.0; MAXJ + 3], [0.0; 3 * MAXARMS]);
        let (mut dl, mut r, mut t) = ([0.0; MAXARMS], 0.0, 0.0);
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
        meas.pose.copy_from_slice(&x[n..n + 3]);
        meas.qd.copy_from_slice(&v[..n]);
        meas.twist.copy_from_slice(&v[n..n + 3]);
        let nf = meas.f.len();
        meas.f.copy_from_slice(&f[..nf]);
        self.delta.set(dl);
        self.residual.set(r);
        Ok(())
    }

    fn step(&mut self, tau: &[f64]) -> Result<(), Stop> {
        self.k += 1;
        period(self.p, tau, self.split, self.k - 1).map_or(Ok(()), Err)
    }

    fn delta(&self) -> Vec<f64> {
        self.delta.get()[..self.p.arms as usize].to_vec()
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
