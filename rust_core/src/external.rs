//! A controller whose torques come from outside the core (a user's Python object through the
//! bindings; a compiled library): [`External`], one wrapper for the plane and for space.
//!
//! Each period it records the diagnostics of the measurement with the core's observer
//! ([`crate::control::Observer`], [`crate::spatial_control::SpatialObserver`]), so that the
//! trace of a controller the core does not own has every field of a built-in one, then hands
//! the measurement to the [`TorqueSource`] as the controller protocol's flat vectors
//! ([`Flat`]): `x = [q, pose]`, `v = [q_dot, twist]` and the hands' wrenches `F` (world
//! frame, SI: rad or m, m, the attitude as a unit quaternion `w, x, y, z` in 3-D; per s;
//! N and N m).

use nalgebra::Vector6;

use crate::control::Observer;
use crate::error::{check_len, Error, Result};
use crate::signals::{Controller, Diagnostics, Measurement, MeasurementOf};
use crate::spatial_control::{
    SpatialController, SpatialDiagnostics, SpatialKinematics, SpatialMeasurement, SpatialObserver,
};
use crate::spatial_object::Pose;

/// A measurement as the controller protocol's vectors: `x = [q, pose]` and `v = [q_dot,
/// twist]`, planar `pose = (x, y, theta)` (m, rad) and `twist` its rate; 3-D `pose = (p,
/// quat)` (the object frame's origin, m, and attitude `w, x, y, z`, world) and `twist = [v;
/// omega]` (m/s, rad/s, world).
pub trait Flat {
    /// Values of the pose in `x` (3 planar, 7 in 3-D).
    const POSE: usize;
    /// Values of the twist in `v` (3 planar, 6 in 3-D).
    const TWIST: usize;
    /// The pose into `out` (`POSE` values).
    fn pose_into(&self, out: &mut [f64]);
    /// The twist into `out` (`TWIST` values).
    fn twist_into(&self, out: &mut [f64]);
}

impl Flat for MeasurementOf<[f64; 3], [f64; 3]> {
    const POSE: usize = 3;
    const TWIST: usize = 3;
    fn pose_into(&self, out: &mut [f64]) {
        out.copy_from_slice(&self.pose);
    }
    fn twist_into(&self, out: &mut [f64]) {
        out.copy_from_slice(&self.twist);
    }
}

impl Flat for MeasurementOf<Pose, Vector6<f64>> {
    const POSE: usize = 7;
    const TWIST: usize = 6;
    fn pose_into(&self, out: &mut [f64]) {
        let q = self.pose.q.quaternion();
        out[..3].copy_from_slice(self.pose.p.as_slice());
        out[3..].copy_from_slice(&[q.w, q.i, q.j, q.k]);
    }
    fn twist_into(&self, out: &mut [f64]) {
        out.copy_from_slice(self.twist.as_slice());
    }
}

/// The diagnostics of a measurement from the measurement and the scenario alone (no controller
/// state): the core's observers, equal to what the built-in controllers record.
pub trait Observe<M, D> {
    /// The diagnostics at `meas` into `diag`; an error for a measurement of the wrong size or
    /// not finite (as a controller's `step`), `diag` then unchanged.
    fn observe(&mut self, meas: &M, diag: &mut D) -> Result<()>;
}

impl Observe<Measurement, Diagnostics> for Observer {
    fn observe(&mut self, meas: &Measurement, diag: &mut Diagnostics) -> Result<()> {
        Observer::observe(self, meas, diag)
    }
}

impl Observe<SpatialMeasurement, SpatialDiagnostics> for SpatialObserver {
    fn observe(&mut self, meas: &SpatialMeasurement, diag: &mut SpatialDiagnostics) -> Result<()> {
        SpatialObserver::observe(self, meas, diag)
    }
}

/// Where an [`External`] controller's torques come from.
pub trait TorqueSource {
    /// Called before a run; the reason, if the source's reset failed.
    fn reset(&mut self) -> Option<String>;
    /// The stacked joint torques (N m, `tau.len()` of them, finite) at time `t` (s) for the
    /// protocol's `x`, `v` and `f` ([`Flat`]) into `tau`, or the run's error (`tau` then
    /// unchanged).
    fn step(&mut self, t: f64, x: &[f64], v: &[f64], f: &[f64], tau: &mut [f64]) -> Result<()>;
}

/// A controller the core does not own: the observer `O` records the diagnostics, the
/// [`TorqueSource`] `S` gives the torques (module doc).
pub struct External<O, S> {
    /// The observer (its workspace: the sizes, the object model).
    pub obs: O,
    /// The torques' source.
    pub source: S,
    dt: f64,
    n: usize,
    x: Vec<f64>,
    v: Vec<f64>,
    /// Why the last `reset()` failed: the run's first `step` fails with it (a controller whose
    /// reset failed is not in the state its author meant; it must not run as if reset).
    reset_failure: Option<String>,
}

impl<O, S> External<O, S> {
    /// `source` observed by `obs` for `n` joints in all and a control period of `dt` (s); the
    /// protocol's vectors sized for the measurement type `M`.
    pub fn new<M: Flat>(obs: O, source: S, n: usize, dt: f64) -> External<O, S> {
        External {
            obs,
            source,
            dt,
            n,
            x: vec![0.0; n + M::POSE],
            v: vec![0.0; n + M::TWIST],
            reset_failure: None,
        }
    }
}

impl<O, S, P, V, D> Controller<MeasurementOf<P, V>, D> for External<O, S>
where
    MeasurementOf<P, V>: Flat,
    O: Observe<MeasurementOf<P, V>, D>,
    S: TorqueSource,
    D: Clone,
{
    fn reset(&mut self) {
        self.reset_failure = self.source.reset();
    }

    fn step(&mut self, meas: &MeasurementOf<P, V>, tau: &mut [f64], diag: &mut D) -> Result<()> {
        let n = self.n;
        check_len("tau", tau, n)?;
        if let Some(reason) = &self.reset_failure {
            return Err(Error::External {
                reason: reason.clone(),
            });
        }
        let mut d = diag.clone();
        self.obs.observe(meas, &mut d)?;
        self.x[..n].copy_from_slice(&meas.q);
        meas.pose_into(&mut self.x[n..]);
        self.v[..n].copy_from_slice(&meas.qd);
        meas.twist_into(&mut self.v[n..]);
        self.source.step(meas.t, &self.x, &self.v, &meas.f, tau)?;
        *diag = d;
        Ok(())
    }

    fn dt(&self) -> f64 {
        self.dt
    }
}

/// An external controller of a 3-D scene shares its observer's workspace.
impl<S: TorqueSource> SpatialController for External<SpatialObserver, S> {
    fn kinematics(&self) -> &SpatialKinematics {
        &self.obs.kin
    }
}
