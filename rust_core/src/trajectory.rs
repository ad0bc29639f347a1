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

/// The planar object's desired path: one quintic (a scenario's `goal` and `duration`), or a
/// [`Spline`] through waypoints of `(x, y, theta)`.
#[derive(Debug, Clone, PartialEq)]
pub enum ObjectPath {
    /// Rest-to-rest quintic between two poses.
    Quintic(Quintic),
    /// Through waypoints, from rest at the first knot to rest at the last.
    Waypoints(Spline),
}

impl ObjectPath {
    /// Desired pose, velocity and acceleration at `t` (world; m, rad, per s).
    pub fn eval(&self, t: f64) -> ObjectRef {
        match self {
            ObjectPath::Quintic(q) => q.eval(t),
            ObjectPath::Waypoints(s) => {
                let [y, yd, ydd] = s.eval(t);
                ObjectRef {
                    pose: y.into(),
                    vel: yd.into(),
                    acc: ydd.into(),
                }
            }
        }
    }
}

impl Scenario {
    /// The scenario's object trajectory: from the grasp pose at `move_start`, the quintic to
    /// the goal, or the spline through the waypoints. Panics for waypoints built in code whose
    /// times do not increase after `move_start` (the reader refuses them in a file).
    pub fn object_trajectory(&self) -> ObjectPath {
        let start = self.model.grasp.object_pose;
        if self.waypoints.is_empty() {
            return ObjectPath::Quintic(Quintic {
                start,
                goal: self.goal,
                t0: self.move_start,
                duration: self.move_duration,
            });
        }
        let mut knots = vec![(self.move_start, Vector3::from(start))];
        knots.extend(self.waypoints.iter().map(|(t, p)| (*t, Vector3::from(*p))));
        ObjectPath::Waypoints(
            Spline::new(&knots).expect("the reader checks waypoint times and numbers"),
        )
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

/// The object's desired motion from its initial pose, held after its end: either the
/// shorthand `lift` (m, world) and `turn` (a rotation vector, rad, world axes, about the
/// object frame's origin) reached by one rest-to-rest quintic over `[start, end]` (s), or
/// `waypoints`: from rest at the initial pose at `start`, through each waypoint's `lift` and
/// `turn` at its time `t`, at rest at the last ([`Spline`], continuous in acceleration).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SpatialTrajectory {
    /// Translation of the object frame's origin, m, world (the shorthand).
    #[serde(default)]
    pub lift: Option<[f64; 3]>,
    /// Rotation vector, rad, world (the shorthand).
    #[serde(default)]
    pub turn: Option<[f64; 3]>,
    /// Start of the motion, s (the path is at rest at the initial pose until then).
    pub start: f64,
    /// End of the motion, s (> start; the shorthand).
    #[serde(default)]
    pub end: Option<f64>,
    /// The poses to pass through (instead of `lift`, `turn`, `end`), times increasing after
    /// `start`.
    #[serde(default)]
    pub waypoints: Option<Vec<SpatialWaypoint>>,
}

/// One waypoint of a 3-D path: the object frame's pose at time `t` (s), as the shorthand
/// writes it: `p_0 + lift` (m, world) and `exp(turn) q_0` (`turn` a rotation vector, rad,
/// world axes), both from the initial pose.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SpatialWaypoint {
    /// Time, s.
    pub t: f64,
    /// Translation from the initial pose, m, world.
    pub lift: [f64; 3],
    /// Rotation vector from the initial attitude, rad, world axes.
    pub turn: [f64; 3],
}

/// A [`SpatialTrajectory`] ready to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub enum SpatialPath {
    /// The shorthand's rest-to-rest quintic (`lift`, `turn`, `start`, `end`).
    Quintic {
        /// m, world.
        lift: Vector3<f64>,
        /// Rotation vector, rad, world.
        turn: Vector3<f64>,
        /// s.
        start: f64,
        /// s.
        end: f64,
    },
    /// Through waypoints: the translation and the rotation vector each a [`Spline`].
    Waypoints {
        /// `lift(t)`, m.
        lift: Spline,
        /// `turn(t)`, rad: the attitude `exp(turn(t)) q_0`.
        turn: Spline,
    },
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
    /// The path this trajectory describes, or the key that is wrong and why: the shorthand
    /// needs `lift`, `turn` and `end > start`, waypoints `t` increasing after `start` and
    /// no shorthand key beside them; every number finite, `start >= 0`.
    pub fn path(&self) -> std::result::Result<SpatialPath, (String, String, String)> {
        let bad =
            |key: &str, value: String, why: &str| Err((key.to_string(), value, why.to_string()));
        if !(self.start.is_finite() && self.start >= 0.0) {
            return bad("start", self.start.to_string(), "finite, >= 0");
        }
        let Some(points) = &self.waypoints else {
            let (Some(lift), Some(turn), Some(end)) = (self.lift, self.turn, self.end) else {
                return bad(
                    "",
                    format!("{self:?}"),
                    "lift, turn and end, or waypoints, are required",
                );
            };
            if !(lift.iter().chain(&turn).all(|x| x.is_finite()) && end.is_finite()) {
                return bad("", format!("{self:?}"), "finite numbers");
            }
            if !(end > self.start) {
                return bad("end", end.to_string(), "must be after start");
            }
            return Ok(SpatialPath::Quintic {
                lift: Vector3::from(lift),
                turn: Vector3::from(turn),
                start: self.start,
                end,
            });
        };
        if self.lift.is_some() || self.turn.is_some() || self.end.is_some() {
            return bad(
                "waypoints",
                format!("{self:?}"),
                "lift, turn and end are the shorthand; with waypoints, each waypoint has them",
            );
        }
        if points.is_empty() {
            return bad("waypoints", "[]".into(), "at least one waypoint");
        }
        let mut prev = self.start;
        for (k, w) in points.iter().enumerate() {
            if !(w.t.is_finite() && w.lift.iter().chain(&w.turn).all(|x| x.is_finite())) {
                return bad(
                    &format!("waypoints[{k}]"),
                    format!("{w:?}"),
                    "finite numbers",
                );
            }
            if !(w.t > prev) {
                return bad(
                    &format!("waypoints[{k}].t"),
                    w.t.to_string(),
                    "times must increase, the first after start",
                );
            }
            prev = w.t;
        }
        let knots = |f: &dyn Fn(&SpatialWaypoint) -> [f64; 3]| {
            let mut k = vec![(self.start, Vector3::zeros())];
            k.extend(points.iter().map(|w| (w.t, Vector3::from(f(w)))));
            Spline::new(&k).expect("knots checked above")
        };
        Ok(SpatialPath::Waypoints {
            lift: knots(&|w| w.lift),
            turn: knots(&|w| w.turn),
        })
    }
}

impl SpatialPath {
    /// The reference at `t` from the initial pose `pose0`. The shorthand: `p = p_0 + s lift`,
    /// `q = exp(s turn) q_0` (a fixed world axis: `omega = s_dot turn`, `alpha = s_dd turn`).
    /// Waypoints: `p = p_0 + lift(t)`, `q = exp(phi(t)) q_0` with `phi = turn(t)`, so `omega =
    /// J_l(phi) phi_dot` and `alpha = J_l(phi) phi_dd + J_l_dot phi_dot` (`J_l` the left
    /// Jacobian of SO(3)).
    pub fn eval(&self, pose0: &Pose, t: f64) -> SpatialRef {
        let (p, q, v, w, a, al) = match self {
            SpatialPath::Quintic {
                lift,
                turn,
                start,
                end,
            } => {
                let (s, sd, sdd) = quintic(t, *start, *end);
                let q = UnitQuaternion::from_scaled_axis(turn * s) * pose0.q;
                (
                    pose0.p + lift * s,
                    q,
                    lift * sd,
                    turn * sd,
                    lift * sdd,
                    turn * sdd,
                )
            }
            SpatialPath::Waypoints { lift, turn } => {
                let [x, xd, xdd] = lift.eval(t);
                let [phi, phid, phidd] = turn.eval(t);
                let q = UnitQuaternion::from_scaled_axis(phi) * pose0.q;
                let (w, al) = exp_rates(&phi, &phid, &phidd);
                (pose0.p + x, q, xd, w, xdd, al)
            }
        };
        SpatialRef {
            pose: Pose { p, q },
            twist: Vector6::new(v[0], v[1], v[2], w[0], w[1], w[2]),
            acc: Vector6::new(a[0], a[1], a[2], al[0], al[1], al[2]),
        }
    }

    /// The end of the motion, s.
    pub fn end(&self) -> f64 {
        match self {
            SpatialPath::Quintic { end, .. } => *end,
            SpatialPath::Waypoints { lift, .. } => lift.end(),
        }
    }
}

/// The angular velocity and acceleration (world, rad/s, rad/s^2) of `R(t) = exp(phi(t)) R_0`
/// from the rotation vector `phi` and its first two rates: `omega = J_l phi_dot`, `alpha =
/// J_l phi_dd + J_l_dot phi_dot`, `J_l = I + A [phi] + B [phi]^2`, `A = (1 - cos th) / th^2`,
/// `B = (th - sin th) / th^3`, `th = |phi|` (series below `th = 0.05`).
pub fn exp_rates(
    phi: &Vector3<f64>,
    phid: &Vector3<f64>,
    phidd: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let th2 = phi.norm_squared();
    let (a, b, a1, b1) = if th2 < 0.0025 {
        exp_series(th2)
    } else {
        exp_closed(th2)
    };
    let jl = |x: &Vector3<f64>| x + phi.cross(x) * a + phi.cross(&phi.cross(x)) * b;
    let dot = phi.dot(phid);
    let pxd = phi.cross(phid);
    let jl_dot_phid = pxd * (a1 * dot) + phi.cross(&pxd) * (b1 * dot) + phid.cross(&pxd) * b;
    (jl(phid), jl(phidd) + jl_dot_phid)
}

/// `A`, `B`, `(dA/dth) / th`, `(dB/dth) / th` of [`exp_rates`] by their Taylor series in
/// `th^2` (four terms: below `th = 0.05` the first left out is under 1e-16).
fn exp_series(th2: f64) -> (f64, f64, f64, f64) {
    let t4 = th2 * th2;
    let t6 = t4 * th2;
    (
        0.5 - th2 / 24.0 + t4 / 720.0 - t6 / 40320.0,
        1.0 / 6.0 - th2 / 120.0 + t4 / 5040.0 - t6 / 362880.0,
        -1.0 / 12.0 + th2 / 180.0 - t4 / 6720.0 + t6 / 453600.0,
        -1.0 / 60.0 + th2 / 1260.0 - t4 / 60480.0 + t6 / 4989600.0,
    )
}

/// The same four by their closed forms (cancellation: about 1e-11 at `th = 0.05`).
fn exp_closed(th2: f64) -> (f64, f64, f64, f64) {
    let th = th2.sqrt();
    let (s, c) = th.sin_cos();
    (
        (1.0 - c) / th2,
        (th - s) / (th2 * th),
        (th * s - 2.0 * (1.0 - c)) / (th2 * th2),
        (1.0 - c) / (th2 * th2) - 3.0 * (th - s) / (th2 * th2 * th),
    )
}

impl InternalSetpoint {
    /// `V_Id` of component `k` at `t`.
    pub fn eval(&self, k: usize, t: f64) -> f64 {
        self.setpoint[k] * quintic(t, 0.0, self.ramp).0
    }
}

// ---------------------------------------------------------------------------------------
// Waypoints, in the plane and in 3-D: one spline through knots of three numbers each.

/// A smooth path through knots `(t_k, y_k)` (`y` three numbers: the planar pose `(x, y,
/// theta)`, or a 3-D offset or rotation vector), at rest at the first and the last knot and
/// held after the last: on each interval the quintic that matches value, rate and
/// acceleration at both knots, so the path is continuous in value, velocity and acceleration.
/// The knots' rates and accelerations are those of the cubic spline through the knots with
/// zero end rates (a tridiagonal solve), the accelerations at the two ends set to zero (rest).
/// With two knots this is the rest-to-rest quintic `10 tau^3 - 15 tau^4 + 6 tau^5`.
#[derive(Debug, Clone, PartialEq)]
pub struct Spline {
    /// Knot times, s, strictly increasing (at least two).
    pub times: Vec<f64>,
    /// Knot values.
    pub values: Vec<Vector3<f64>>,
    /// Knot rates (per s), zero at both ends.
    pub rates: Vec<Vector3<f64>>,
    /// Knot accelerations (per s^2), zero at both ends.
    pub accels: Vec<Vector3<f64>>,
}

impl Spline {
    /// The spline through `knots` (`(t, y)`, times strictly increasing, at least two): `None`
    /// if there are fewer than two knots or a time does not increase or a number is not
    /// finite (the scenario readers name the key).
    pub fn new(knots: &[(f64, Vector3<f64>)]) -> Option<Spline> {
        let m = knots.len();
        let finite = knots
            .iter()
            .all(|(t, y)| t.is_finite() && y.iter().all(|x| x.is_finite()));
        if m < 2 || !finite || knots.windows(2).any(|w| !(w[1].0 > w[0].0)) {
            return None;
        }
        let times: Vec<f64> = knots.iter().map(|k| k.0).collect();
        let values: Vec<Vector3<f64>> = knots.iter().map(|k| k.1).collect();
        let h: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
        let slope: Vec<Vector3<f64>> = (0..m - 1)
            .map(|k| (values[k + 1] - values[k]) / h[k])
            .collect();
        // the clamped cubic spline's second derivatives M: A M = r, A tridiagonal (sub a,
        // diagonal b, super c), solved by the Thomas algorithm
        let (mut a, mut b, mut c) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
        let mut r = vec![Vector3::zeros(); m];
        b[0] = 2.0 * h[0];
        c[0] = h[0];
        r[0] = slope[0] * 6.0;
        for k in 1..m - 1 {
            a[k] = h[k - 1];
            b[k] = 2.0 * (h[k - 1] + h[k]);
            c[k] = h[k];
            r[k] = (slope[k] - slope[k - 1]) * 6.0;
        }
        a[m - 1] = h[m - 2];
        b[m - 1] = 2.0 * h[m - 2];
        r[m - 1] = -slope[m - 2] * 6.0;
        for k in 1..m {
            let w = a[k] / b[k - 1];
            b[k] -= w * c[k - 1];
            let rk = r[k - 1] * w;
            r[k] -= rk;
        }
        let mut acc = vec![Vector3::zeros(); m];
        acc[m - 1] = r[m - 1] / b[m - 1];
        for k in (0..m - 1).rev() {
            acc[k] = (r[k] - acc[k + 1] * c[k]) / b[k];
        }
        let mut rates: Vec<Vector3<f64>> = (0..m - 1)
            .map(|k| slope[k] - (acc[k] * 2.0 + acc[k + 1]) * (h[k] / 6.0))
            .collect();
        rates[0] = Vector3::zeros();
        rates.push(Vector3::zeros());
        acc[0] = Vector3::zeros();
        acc[m - 1] = Vector3::zeros();
        Some(Spline {
            times,
            values,
            rates,
            accels: acc,
        })
    }

    /// Value, rate (per s) and acceleration (per s^2) at `t`: the first knot's value before
    /// it, the last's after it, at rest.
    pub fn eval(&self, t: f64) -> [Vector3<f64>; 3] {
        let m = self.times.len();
        let zero = Vector3::zeros();
        if !(t > self.times[0]) {
            return [self.values[0], zero, zero];
        }
        if t >= self.times[m - 1] {
            return [self.values[m - 1], zero, zero];
        }
        let k = self.times.partition_point(|&x| x <= t) - 1;
        let h = self.times[k + 1] - self.times[k];
        let s = (t - self.times[k]) / h;
        let (p0, p1) = (self.values[k], self.values[k + 1]);
        let (v0, v1) = (self.rates[k] * h, self.rates[k + 1] * h);
        let (a0, a1) = (self.accels[k] * (h * h), self.accels[k + 1] * (h * h));
        let d = p1 - p0;
        let c = [
            p0,
            v0,
            a0 * 0.5,
            d * 10.0 - v0 * 6.0 - v1 * 4.0 - a0 * 1.5 + a1 * 0.5,
            d * -15.0 + v0 * 8.0 + v1 * 7.0 + a0 * 1.5 - a1,
            d * 6.0 - (v0 + v1) * 3.0 - (a0 - a1) * 0.5,
        ];
        let y = c[0] + (c[1] + (c[2] + (c[3] + (c[4] + c[5] * s) * s) * s) * s) * s;
        let yd = c[1] + (c[2] * 2.0 + (c[3] * 3.0 + (c[4] * 4.0 + c[5] * (5.0 * s)) * s) * s) * s;
        let ydd = c[2] * 2.0 + (c[3] * 6.0 + (c[4] * 12.0 + c[5] * (20.0 * s)) * s) * s;
        [y, yd / h, ydd / (h * h)]
    }

    /// The time of the last knot, s (the path holds after it).
    pub fn end(&self) -> f64 {
        self.times[self.times.len() - 1]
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

    fn path() -> Spline {
        let k = |t: f64, a: f64, b: f64, c: f64| (t, Vector3::new(a, b, c));
        Spline::new(&[
            k(0.5, 0.0, 0.35, 0.0),
            k(1.2, 0.03, 0.37, 0.2),
            k(1.5, 0.05, 0.36, 0.1),
            k(2.6, -0.02, 0.40, -0.3),
        ])
        .unwrap()
    }

    #[test]
    fn spline_passes_knots_at_rest_at_both_ends() {
        let s = path();
        for (t, y) in s.times.iter().zip(&s.values) {
            assert_abs_diff_eq!(s.eval(*t)[0], *y, epsilon = 1e-15);
        }
        for t in [0.0, 0.5, 2.6, 9.0] {
            let [_, v, a] = s.eval(t);
            assert_eq!((v, a), (Vector3::zeros(), Vector3::zeros()));
        }
        // the interior knots keep the cubic spline's (non-zero) rates
        assert!(s.rates[1].norm() > 0.01 && s.rates[2].norm() > 0.01);
        assert!(Spline::new(&[(0.0, Vector3::zeros())]).is_none());
        assert!(Spline::new(&[(1.0, Vector3::zeros()), (1.0, Vector3::zeros())]).is_none());
        assert!(Spline::new(&[(0.0, Vector3::zeros()), (1.0, Vector3::x() * f64::NAN)]).is_none());
    }

    #[test]
    fn spline_is_continuous_in_acceleration_and_its_rates_are_derivatives() {
        let s = path();
        // across every knot, from both sides: value, rate and acceleration meet
        for t in &s.times {
            let (l, r) = (s.eval(t - 1e-9), s.eval(t + 1e-9));
            assert_abs_diff_eq!(l[0], r[0], epsilon = 1e-9);
            assert_abs_diff_eq!(l[1], r[1], epsilon = 1e-7);
            assert_abs_diff_eq!(l[2], r[2], epsilon = 1e-5);
        }
        let h = 1e-6;
        for t in [0.51, 0.9, 1.3, 1.49, 2.0, 2.59] {
            let (a, b, c) = (s.eval(t - h), s.eval(t), s.eval(t + h));
            assert_abs_diff_eq!(b[1], (c[0] - a[0]) / (2.0 * h), epsilon = 1e-8);
            assert_abs_diff_eq!(b[2], (c[1] - a[1]) / (2.0 * h), epsilon = 1e-6);
        }
    }

    #[test]
    fn two_knots_are_the_quintic() {
        let q = Quintic {
            start: [0.0, 0.35, 0.0],
            goal: [0.04, 0.38, 0.1],
            t0: 0.3,
            duration: 2.0,
        };
        let s =
            Spline::new(&[(0.3, Vector3::from(q.start)), (2.3, Vector3::from(q.goal))]).unwrap();
        for t in [0.0, 0.4, 1.0, 1.3, 2.2, 3.0] {
            let (a, b) = (q.eval(t), s.eval(t));
            assert_abs_diff_eq!(Vector3::from(a.pose), b[0], epsilon = 1e-15);
            assert_abs_diff_eq!(Vector3::from(a.vel), b[1], epsilon = 1e-15);
            assert_abs_diff_eq!(Vector3::from(a.acc), b[2], epsilon = 1e-14);
        }
    }

    /// `omega` from the attitude's finite differences, `alpha` from `omega`'s, for rotation
    /// vectors in the series' range and beyond it (and past pi).
    #[test]
    fn rotation_rates_are_the_attitudes_derivatives() {
        let k = |t: f64, a: f64, b: f64, c: f64| (t, Vector3::new(a, b, c));
        for scale in [0.01, 0.3, 1.0, 4.0] {
            let turn = Spline::new(&[
                k(0.0, 0.0, 0.0, 0.0),
                k(1.0, 0.4 * scale, -0.2 * scale, 0.5 * scale),
                k(2.0, -0.1 * scale, 0.6 * scale, 0.2 * scale),
            ])
            .unwrap();
            let rot = |t: f64| {
                let [phi, phid, phidd] = turn.eval(t);
                let (w, a) = exp_rates(&phi, &phid, &phidd);
                (UnitQuaternion::from_scaled_axis(phi), w, a)
            };
            let h = 1e-6;
            for t in [0.3, 0.999, 1.4, 1.9] {
                let (qa, wa, _) = rot(t - h);
                let (_, w, a) = rot(t);
                let (qc, wc, _) = rot(t + h);
                let w_fd = (qc * qa.inverse()).scaled_axis() / (2.0 * h);
                assert_abs_diff_eq!(w, w_fd, epsilon = 1e-7 * scale.max(1.0));
                assert_abs_diff_eq!(a, (wc - wa) / (2.0 * h), epsilon = 1e-6 * scale.max(1.0));
            }
        }
    }

    /// The series and the closed forms of `exp_rates`' coefficients agree where they meet
    /// (to the closed forms' cancellation, 1.3e-11 measured), and at a large angle the closed
    /// forms hold the known values.
    #[test]
    fn rotation_series_meets_closed_form() {
        let (s, c) = (exp_series(0.0025), exp_closed(0.0025));
        for (x, y) in [(s.0, c.0), (s.1, c.1), (s.2, c.2), (s.3, c.3)] {
            assert_abs_diff_eq!(x, y, epsilon = 3e-11);
        }
        let pi = std::f64::consts::PI;
        let c = exp_closed(pi * pi);
        assert_abs_diff_eq!(c.0, 2.0 / (pi * pi), epsilon = 1e-15);
        assert_abs_diff_eq!(c.1, 1.0 / (pi * pi), epsilon = 1e-15);
    }

    #[test]
    fn spatial_waypoints_refused_with_their_key() {
        let w = |t: f64| SpatialWaypoint {
            t,
            lift: [0.0, 0.0, 0.1],
            turn: [0.0; 3],
        };
        let mut tr = SpatialTrajectory {
            lift: None,
            turn: None,
            start: 0.5,
            end: None,
            waypoints: Some(vec![w(1.0), w(0.9)]),
        };
        assert_eq!(tr.path().unwrap_err().0, "waypoints[1].t");
        tr.waypoints = Some(vec![w(0.5)]);
        assert_eq!(tr.path().unwrap_err().0, "waypoints[0].t");
        tr.waypoints = Some(vec![w(1.0), w(2.0)]);
        tr.end = Some(2.0);
        assert_eq!(tr.path().unwrap_err().0, "waypoints");
        tr.end = None;
        assert!(matches!(tr.path(), Ok(SpatialPath::Waypoints { .. })));
        tr.waypoints = None;
        assert_eq!(tr.path().unwrap_err().0, "");
    }
}
