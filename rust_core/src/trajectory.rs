//! Desired object motion (quintic between poses, then hold) and the desired internal-force
//! profile; the initial grasp is in [`crate::grasp`].

use crate::model::Scenario;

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
