//! A 3-D scene's MuJoCo model as a core `ScenePlant` (`MujocoScene`) for the core's one 3-D
//! loop (`dualarm_core::spatial_run::run_scene`, the Rust plant's too), with the GIL released.

use std::ffi::c_int;

use crate::mujoco_abi::{
    address, dm_max_arms, dm_nbody, dm_nq, dm_nv, dm_scene_forward, dm_scene_period, dm_scene_read,
    fill, ints, last_error, loaded, DmScene, TimerGuard, MAXARMS, MAXJ,
};
use crate::stops::interrupted;
use dualarm_core::signals::Plant;
use dualarm_core::signals::Stop;
use dualarm_core::spatial_control::SpatialMeasurement;
use dualarm_core::spatial_object::Pose;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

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
        arms: 0,
        pad: [0; MAXARMS],
        hoff: [[0.0; 9]; MAXARMS],
        slide: [[0; 3]; MAXARMS],
        ball: [0; MAXARMS],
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
    // SAFETY: a constant.
    debug_assert_eq!(unsafe { dm_max_arms() } as usize, MAXARMS);
    let pad = ints(layout, "pad")?;
    let arms = pad.len();
    if !(2..=MAXARMS).contains(&arms) {
        return Err(PyValueError::new_err(format!(
            "native layout: pad: {arms} pads, the native loop holds 2..{MAXARMS}"
        )));
    }
    s.arms = arms as c_int;
    fill(&mut s.pad[..arms], &pad, "pad", nbody)?;
    let slide = ints(layout, "slide")?;
    let ball = ints(layout, "ball")?;
    if slide.len() != 3 * arms || ball.len() != arms {
        return Err(PyValueError::new_err(
            "native layout: slide: 3 per pad, ball: 1 per pad",
        ));
    }
    for (i, sl) in slide.chunks(3).enumerate() {
        fill(&mut s.slide[i], sl, "slide", nv)?;
    }
    fill(&mut s.ball[..arms], &ball, "ball", nv - 2)?;
    let hoff: Vec<f64> = layout
        .get_item("hoff")?
        .ok_or_else(|| PyValueError::new_err("native layout: missing \"hoff\""))?
        .extract()?;
    if hoff.len() != 9 * arms || !hoff.iter().all(|x| x.is_finite()) {
        return Err(PyValueError::new_err(
            "native layout: hoff: one finite 3 x 3 rotation per pad",
        ));
    }
    for (i, h) in hoff.chunks(9).enumerate() {
        s.hoff[i].copy_from_slice(h);
    }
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

impl Plant<SpatialMeasurement> for MujocoScene {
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
                meas.f.as_mut_ptr(),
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

/// Run the 3-D `controller` (a `dualarm._core.Controller` of a scene) on the MuJoCo model of a
/// scene (`m`/`data`, at the scene's initial state; `layout` from `MujocoScene.
/// native_layout()`) for its scenario's periods with the GIL released, in the core's 3-D loop
/// ([`dualarm_core::spatial_run::run_scene`]): the same calls, in
/// the same order, as the Python loop of `dualarm.spatial.scene_control.mujoco_trace` (tested equal
/// to the bit), the trace as a dict of arrays (`spatial_trace_fields()`). A run that stops
/// early (a MuJoCo warning or error, a refused control step, the divergence test) keeps its
/// rows and says why in `failure`; a Python exception a MuJoCo callback raised is raised, and
/// Ctrl-C and `cancel` stop the run (`KeyboardInterrupt`).
#[pyfunction]
pub fn mujoco_spatial_run<'py>(
    py: Python<'py>,
    controller: &Bound<'py, crate::controller::PyController>,
    m: &Bound<'py, PyAny>,
    data: &Bound<'py, PyAny>,
    layout: &Bound<'py, PyDict>,
    clear_timer: bool,
) -> PyResult<Bound<'py, PyDict>> {
    loaded()?;
    let s = scene(m, data, layout)?;
    let mut c = controller.try_borrow_mut()?;
    let periods = c.periods_count();
    let ctl = c.spatial_parts()?;
    let k = ctl.kinematics();
    let n = k.n_total();
    if n != s.n as usize {
        return Err(PyValueError::new_err(format!(
            "native layout: {} arm joints, the controller drives {n}",
            s.n
        )));
    }
    if k.body.n_hands() != s.arms as usize {
        return Err(PyValueError::new_err(format!(
            "native layout: {} pads, the controller holds {} hands",
            s.arms,
            k.body.n_hands()
        )));
    }
    if k.body.grasp.has_moment() != (s.rigid != 0) {
        return Err(PyValueError::new_err(
            "native layout: the scene's grasp and the controller's differ",
        ));
    }
    let result = py.detach(move || {
        let _timer = TimerGuard::new(clear_timer);
        let mut plant = MujocoScene::new(s)?;
        Ok(dualarm_core::spatial_run::run_scene(
            &mut plant,
            ctl,
            periods,
            &mut interrupted,
        ))
    });
    // a user's controller met Ctrl-C or SystemExit: that, not the refused step
    c.reraise()?;
    let (tr, stop) = match result {
        Ok(done) => done,
        Err(stop) => {
            // the model could not be set up: no run to report
            crate::stops::raise_stop(py, Some(&stop))?;
            let reason = stop.to_string();
            let e = dualarm_core::Error::Simulation { t: 0.0, reason };
            return Err(crate::convert::core_err(py, e));
        }
    };
    crate::stops::raise_stop(py, stop.as_ref())?;
    crate::control::spatial_trace_dict(py, &tr, stop.as_ref())
}
