//! Desired object motion (quintic between poses, then hold) and the desired internal-force
//! profile, in the plane ([`Quintic`], [`ForceProfile`]) and in space ([`SpatialTrajectory`],
//! [`InternalSetpoint`]); the initial grasp is in [`crate::grasp`].

use nalgebra::{UnitQuaternion, Vector3, Vector6};
use serde::Deserialize;

use crate::model::Scenario;
use crate::spatial_object::Pose;

/// Desired object pose, velocity and acceleration at one time (world frame; m, rad, per s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObjectRef {
    /// `phi_d`.
    pub pose: [f64; 3],
    /// `phi_dot_d`.
    pub vel: [f64; 3],
    /// `phi_dd_d`.
    pub acc: [f64; 3],
}

/// Quintic rest-to-rest motion from `start` to `goal` over `[t0, t0 + duration]`, hold after.
#[derive(Debug, Clone, PartialEq)]
pub struct Quintic {
    /// Start pose.
    pub start: [f64; 3],
    /// Goal pose.
    pub goal: [f64; 3],
    /// Start time, s.
    pub t0: f64,
    /// Duration, s (> 0).
    pub duration: f64,
}

impl Quintic {
    /// Evaluate at time `t`: `s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`, `tau = (t - t0) / T`
    /// clamped to `[0, 1]`; zero velocity and acceleration at both ends.
    pub fn eval(&self, t: f64) -> ObjectRef {
        let tau = ((t - self.t0) / self.duration).clamp(0.0, 1.0);
        let inside = t > self.t0 && t < self.t0 + self.duration;
        let s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
        let (sd, sdd) = if inside {
            let t2 = tau * tau;
            (
                30.0 * t2 * (1.0 - tau) * (1.0 - tau) / self.duration,
                60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (self.duration * self.duration),
            )
        } else {
            (0.0, 0.0)
        };
        let mut r = ObjectRef::default();
        for k in 0..3 {
            let d = self.goal[k] - self.start[k];
            r.pose[k] = self.start[k] + d * s;
            r.vel[k] = d * sd;
            r.acc[k] = d * sdd;
        }
        r
    }
}

/// Desired internal force: from `initial` at t = 0 to `target` by a smooth (quintic) ramp over
/// `ramp` seconds, or a step at t = 0 when `ramp == 0`. Returns `(V_Id, V_Id_dot, V_Id_dd)`
/// for component `k`.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceProfile {
    /// Value before the ramp (the initial squeeze), N.
    pub initial: Vec<f64>,
    /// Target `V_Id`, N (N m for bending).
    pub target: Vec<f64>,
    /// Ramp time, s.
    pub ramp: f64,
}

impl ForceProfile {
    /// `(V_Id, dV_Id/dt, d2V_Id/dt2)` of component `k` at time `t` (step: constant from t = 0).
    pub fn eval(&self, k: usize, t: f64) -> (f64, f64, f64) {
        if self.ramp <= 0.0 {
            return (self.target[k], 0.0, 0.0);
        }
        let q = Quintic {
            start: [self.initial[k], 0.0, 0.0],
            goal: [self.target[k], 0.0, 0.0],
            t0: 0.0,
            duration: self.ramp,
        }
        .eval(t);
        (q.pose[0], q.vel[0], q.acc[0])
    }
}

/// Wrap an angle to `(-pi, pi]`.
pub fn wrap(a: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut x = a % two_pi;
    if x > std::f64::consts::PI {
        x -= two_pi;
    } else if x <= -std::f64::consts::PI {
        x += two_pi;
    }
    x
}

impl Scenario {
    /// The scenario's object trajectory (quintic from the grasp pose to the goal).
    pub fn object_trajectory(&self) -> Quintic {
        Quintic {
            start: self.model.grasp.object_pose,
            goal: self.goal,
            t0: self.move_start,
            duration: self.move_duration,
        }
    }

    /// The scenario's internal-force profile; the ramp starts from the initial squeeze
    /// `K_stiff delta_0` in compression (other components from 0).
    pub fn force_profile(&self) -> ForceProfile {
        let mut initial = vec![0.0; self.v_id.len()];
        initial[0] = self.model.contact.k_stiff * self.model.grasp.delta_0;
        ForceProfile {
            initial,
            target: self.v_id.clone(),
            ramp: self.force_ramp,
        }
    }
}

// ---------------------------------------------------------------------------------------
// In 3-D (the scenario file's `trajectory` and `internal`, docs/scenes.md). Its quintic keeps
// its own association order: merged with [`Quintic::eval`]'s, one dimension's traces would
// move by an ulp (`30 tau tau` against `30 tau^2`).

/// The object's desired motion: from its initial pose, a rest-to-rest quintic over `[start,
/// end]` (s) by `lift` (m, world) and a rotation by the rotation vector `turn` (rad, world
/// axes, about the object frame's origin), held after.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SpatialTrajectory {
    /// Translation of the object frame's origin, m, world.
    pub lift: [f64; 3],
    /// Rotation vector, rad, world.
    pub turn: [f64; 3],
    /// Start of the motion, s.
    pub start: f64,
    /// End of the motion, s (> start).
    pub end: f64,
}

/// The desired internal wrench: its components (as [`crate::geometry::GraspType::internal_names`]: N, N m),
/// reached from zero by a quintic ramp over `[0, ramp]` s (a step when `ramp == 0`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct InternalSetpoint {
    /// Target per component.
    pub setpoint: Vec<f64>,
    /// Ramp duration, s.
    pub ramp: f64,
}

/// `s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5` over `[t0, t1]` (clamped), with its first and
/// second time derivatives (1/s, 1/s^2): zero rate and acceleration at both ends.
pub fn quintic(t: f64, t0: f64, t1: f64) -> (f64, f64, f64) {
    let d = t1 - t0;
    if d <= 0.0 {
        return (if t >= t0 { 1.0 } else { 0.0 }, 0.0, 0.0);
    }
    let tau = ((t - t0) / d).clamp(0.0, 1.0);
    let s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
    if t <= t0 || t >= t1 {
        return (s, 0.0, 0.0);
    }
    let sd = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / d;
    let sdd = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (d * d);
    (s, sd, sdd)
}

/// The desired motion of the object frame at one time: pose, twist `[v; omega]` and its rate
/// (world; `v` of the frame's origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpatialRef {
    /// Desired pose of the object frame.
    pub pose: Pose,
    /// Desired twist, m/s and rad/s.
    pub twist: Vector6<f64>,
    /// Desired twist rate, m/s^2 and rad/s^2.
    pub acc: Vector6<f64>,
}

impl SpatialTrajectory {
    /// The reference at `t` from the initial pose `pose0`: `p = p_0 + s lift`, `q =
    /// exp(s turn) q_0` (a fixed world axis: `omega = s_dot turn`, `alpha = s_dd turn`).
    pub fn eval(&self, pose0: &Pose, t: f64) -> SpatialRef {
        let (s, sd, sdd) = quintic(t, self.start, self.end);
        let lift = Vector3::from(self.lift);
        let turn = Vector3::from(self.turn);
        let q = UnitQuaternion::from_scaled_axis(turn * s) * pose0.q;
        let (v, w) = (lift * sd, turn * sd);
        let (a, al) = (lift * sdd, turn * sdd);
        SpatialRef {
            pose: Pose {
                p: pose0.p + lift * s,
                q,
            },
            twist: Vector6::new(v[0], v[1], v[2], w[0], w[1], w[2]),
            acc: Vector6::new(a[0], a[1], a[2], al[0], al[1], al[2]),
        }
    }
}

impl InternalSetpoint {
    /// `V_Id` of component `k` at `t`.
    pub fn eval(&self, k: usize, t: f64) -> f64 {
        self.setpoint[k] * quintic(t, 0.0, self.ramp).0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn quintic_ends_and_derivatives() {
        let q = Quintic {
            start: [0.0, 0.35, 0.0],
            goal: [0.04, 0.38, 0.1],
            t0: 0.0,
            duration: 2.0,
        };
        assert_eq!(q.eval(0.0).pose, [0.0, 0.35, 0.0]);
        assert_eq!(q.eval(2.5).pose, [0.04, 0.38, 0.1]);
        assert_eq!(q.eval(2.5).vel, [0.0; 3]);
        let h = 1e-6;
        for t in [0.3, 1.0, 1.7] {
            let (a, b, c) = (q.eval(t - h), q.eval(t), q.eval(t + h));
            for k in 0..3 {
                assert_abs_diff_eq!(
                    b.vel[k],
                    (c.pose[k] - a.pose[k]) / (2.0 * h),
                    epsilon = 1e-8
                );
                assert_abs_diff_eq!(b.acc[k], (c.vel[k] - a.vel[k]) / (2.0 * h), epsilon = 1e-7);
            }
        }
    }
}
