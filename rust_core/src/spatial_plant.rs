//! The Rust reference plant in 3-D: two or more spatial arms ([`crate::spatial`]), the held object
//! ([`crate::spatial_object`]) and at each hand a 6-D spring-damper, integrated by RK4 with the
//! torques held over the step (zero-order hold).
//!
//! The grasp's compliance is a pad per hand, rigid with the object (its mass and inertia
//! added to the object's), joined to the hand by three slide joints along the hand's axes and
//! a ball joint, all sprung (MuJoCo's joint springs and dampers, so that the MuJoCo reference
//! model of the scene is the same model: the pad a body under the hand with those four joints,
//! welded to the object). With `s` the pad origin in the hand frame and `R_rel` the pad's
//! rotation relative to the hand (rest: the pad frame on the hand frame):
//!
//! - slides: `tau_s = -k s - d s_dot` (N, hand frame), `s_dot = R_h^T (v_p - v_h - omega_h x
//!   (x_p - x_h))`;
//! - ball: `tau_b = -k_r phi - d_r omega_rel` (N m, pad frame), `phi` the rotation vector of
//!   `R_rel` (MuJoCo's ball-joint spring), `omega_rel = R_p^T (omega_p - omega_h)`;
//! - the wrench on the pad (the object), about the pad origin, world: `f_p = R_h tau_s`, `n_p =
//!   R_p tau_b`; on the hand, about the hand point: `-f_p` and `-n_p - (x_p - x_h) x f_p` (the
//!   pair does the virtual work `tau_s . ds + tau_b . dphi`, so the springs are conservative).
//!
//! A point grasp has no rotational spring or damper (`k_r = d_r = 0`: the pad turns freely on
//! the hand, only a force passes). Each arm then obeys eq. 1, `M q_dd + h = tau + tau_passive +
//! J^T [f_h; n_h]`, and the object (with the pads, about their common centre of mass) eq. 2,
//! `m a = sum f_p + m g`, `I_w alpha + omega x I_w omega = sum (n_p + r_i x f_p)`: `W F` with
//! `F = [f_p1; n_p1; f_p2; n_p2]`, the wrench each hand applies on the object (the sensor's
//! reading).
//!
//! RK4 runs in the velocities; positions are advanced from the stages' velocities, the attitude
//! by the exponential map of the stage (and finally the RK4-weighted) angular velocity, as
//! MuJoCo's RK4 advances a free joint's quaternion (`mj_integratePos`). Every step allocates
//! nothing.

use nalgebra::{DMatrix, Matrix3, Rotation3, UnitQuaternion, Vector3, Vector6};

use crate::error::{Error, Result};
use crate::geometry::GraspType;
use crate::spatial::{SpatialArm, SpatialTerms, SpatialWork};
use crate::spatial_object::{integrate_attitude, Pose, SpatialObject};

/// One hand's grasp compliance (module doc): translational stiffness (N/m) and damping (N
/// s/m) of the three slides, rotational stiffness (N m/rad) and damping (N m s/rad) of the
/// ball (zero for a point grasp).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Compliance {
    /// Slide stiffness `k`, N/m.
    pub k_lin: f64,
    /// Slide damping `d`, N s/m.
    pub d_lin: f64,
    /// Ball stiffness `k_r`, N m/rad.
    pub k_rot: f64,
    /// Ball damping `d_r`, N m s/rad.
    pub d_rot: f64,
}

/// One pad: where it sits on the object (origin and orientation in the object frame), its
/// mass (kg) and rotational inertia about its origin (kg m^2, pad frame; its centre of mass at
/// its origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pad {
    /// Origin in the object frame, m.
    pub pos: Vector3<f64>,
    /// Orientation in the object frame.
    pub rot: Matrix3<f64>,
    /// Mass, kg.
    pub mass: f64,
    /// Rotational inertia about its origin, pad frame, kg m^2.
    pub inertia: Matrix3<f64>,
}

/// The scene: two or more arms, the object with its pads as one rigid body, the compliances,
/// gravity.
#[derive(Debug, Clone)]
pub struct SpatialScene {
    /// The arms (their base poses in the world), one per hand.
    pub arms: Vec<SpatialArm>,
    /// The object with its pads, about their common centre of mass; its hands are the pad
    /// origins.
    pub body: SpatialObject,
    /// The common centre of mass in the object frame, m.
    pub com: Vector3<f64>,
    /// Each pad's orientation in the object frame.
    pub pad_rot: Vec<Matrix3<f64>>,
    /// Each hand's compliance.
    pub compliance: Vec<Compliance>,
    /// Gravity, m/s^2, world.
    pub gravity: Vector3<f64>,
}

impl SpatialScene {
    /// The scene of `arms` holding an object of `mass` (kg) and rotational inertia about its
    /// centre of mass `inertia` (kg m^2, object frame) by `pads` with `compliance`; a point
    /// grasp must have no rotational compliance, and each arm the scene's `gravity`; one pad
    /// and one compliance per arm, two to [`crate::spatial_object::MAX_HANDS`] arms. Errors
    /// name the offending value.
    pub fn new(
        arms: Vec<SpatialArm>,
        mass: f64,
        inertia: Matrix3<f64>,
        grasp: GraspType,
        pads: &[Pad],
        compliance: Vec<Compliance>,
        gravity: Vector3<f64>,
    ) -> Result<SpatialScene> {
        let err = |path: String, value: String, reason: &str| Error::Model {
            file: "scene".into(),
            path,
            value,
            reason: reason.into(),
        };
        if pads.len() != arms.len() || compliance.len() != arms.len() {
            return Err(err(
                "grasp".into(),
                format!(
                    "{} arms, {} pads, {} compliances",
                    arms.len(),
                    pads.len(),
                    compliance.len()
                ),
                "one pad and one compliance per arm",
            ));
        }
        for (i, c) in compliance.iter().enumerate() {
            let v = [c.k_lin, c.d_lin, c.k_rot, c.d_rot];
            if !v.iter().all(|x| x.is_finite() && *x >= 0.0) || c.k_lin <= 0.0 {
                return Err(err(
                    format!("grasp.compliance[{i}]"),
                    format!("{v:?}"),
                    "finite, >= 0, k_lin > 0",
                ));
            }
            if grasp == GraspType::Point && (c.k_rot != 0.0 || c.d_rot != 0.0) {
                return Err(err(
                    format!("grasp.compliance[{i}]"),
                    format!("{v:?}"),
                    "a point grasp passes no moment: k_rot = d_rot = 0",
                ));
            }
        }
        for (i, a) in arms.iter().enumerate() {
            if Vector3::from(a.params().gravity) != gravity {
                return Err(err(
                    format!("arms[{i}].gravity"),
                    format!("{:?}", a.params().gravity),
                    "differs from the scene's gravity",
                ));
            }
        }
        for (i, p) in pads.iter().enumerate() {
            if !(p.mass >= 0.0 && p.mass.is_finite()) {
                return Err(err(format!("pads[{i}].mass"), p.mass.to_string(), ">= 0"));
            }
        }
        // the composite: mass, centre of mass, inertia about it (parallel axes)
        let total = pads.iter().fold(mass, |s, p| s + p.mass);
        let com = pads[1..]
            .iter()
            .fold(pads[0].pos * pads[0].mass, |s, p| s + p.pos * p.mass)
            / total;
        let shift = |m: f64, r: Vector3<f64>| {
            (Matrix3::identity() * r.norm_squared() - r * r.transpose()) * m
        };
        let mut i_c = inertia + shift(mass, -com);
        for p in pads {
            i_c += p.rot * p.inertia * p.rot.transpose() + shift(p.mass, p.pos - com);
        }
        let hands: Vec<Vector3<f64>> = pads.iter().map(|p| p.pos - com).collect();
        let body = SpatialObject::new(total, i_c, grasp, &hands, "scene")?;
        Ok(SpatialScene {
            arms,
            body,
            com,
            pad_rot: pads.iter().map(|p| p.rot).collect(),
            compliance,
            gravity,
        })
    }
}

/// The plant's state: every arm's joints, and the object's frame (origin at the object's own
/// centre of mass; attitude) with its twist `[v; omega]` (the origin's velocity, m/s; rad/s;
/// world).
#[derive(Debug, Clone, PartialEq)]
pub struct SpatialState {
    /// Joint positions per arm.
    pub q: Vec<Vec<f64>>,
    /// Joint rates per arm.
    pub qd: Vec<Vec<f64>>,
    /// The object frame.
    pub pose: Pose,
    /// The object frame's twist.
    pub twist: Vector6<f64>,
}

impl SpatialState {
    /// A state for arms of `n[0]`, `n[1]`, ... joints, every entry zero and the object at the
    /// world frame (the buffer [`SpatialPlant::state_into`] fills).
    pub fn zeros(n: &[usize]) -> SpatialState {
        SpatialState {
            q: zeros_n(n),
            qd: zeros_n(n),
            pose: Pose::identity(),
            twist: Vector6::zeros(),
        }
    }
}

/// One evaluation's rates: joint accelerations per arm and the composite's acceleration `[a;
/// alpha]` (its centre of mass).
#[derive(Debug, Clone)]
struct Rates {
    qd: Vec<Vec<f64>>,
    qdd: Vec<Vec<f64>>,
    v: Vector3<f64>,
    w: Vector3<f64>,
    acc: Vector6<f64>,
}

/// The plant (module doc). Construct with [`SpatialPlant::new`]; advance with
/// [`SpatialPlant::step`].
#[derive(Debug, Clone)]
pub struct SpatialPlant {
    scene: SpatialScene,
    /// Composite state: joints, the composite's centre-of-mass pose and twist.
    q: Vec<Vec<f64>>,
    qd: Vec<Vec<f64>>,
    pose: Pose,
    twist: Vector6<f64>,
    ws: Vec<SpatialWork>,
    terms: Vec<SpatialTerms>,
    mass: Vec<DMatrix<f64>>,
    rhs: Vec<Vec<f64>>,
    passive: Vec<Vec<f64>>,
    stages: [Rates; 4],
    sq: Vec<Vec<f64>>,
    sqd: Vec<Vec<f64>>,
    /// The wrench each hand applies on the object at the last evaluation `[f; n]` (N, N m,
    /// world, about the pad origin).
    wrench: Vec<Vector6<f64>>,
    time: f64,
}

/// A zero vector per arm of `n[i]` entries.
fn zeros_n(n: &[usize]) -> Vec<Vec<f64>> {
    n.iter().map(|k| vec![0.0; *k]).collect()
}

/// Solve `a x = b` for symmetric positive definite `a` in place (Cholesky; `a` destroyed,
/// `b` becomes `x`); false when `a` is not positive definite.
fn solve_spd(a: &mut DMatrix<f64>, b: &mut [f64]) -> bool {
    let n = b.len();
    for j in 0..n {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        if !(d > 0.0) {
            return false;
        }
        let d = d.sqrt();
        a[(j, j)] = d;
        for i in (j + 1)..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[(i, k)] * b[k];
        }
        b[i] = s / a[(i, i)];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in (i + 1)..n {
            s -= a[(k, i)] * b[k];
        }
        b[i] = s / a[(i, i)];
    }
    true
}

impl SpatialPlant {
    /// The plant of `scene` at `state`.
    pub fn new(scene: SpatialScene, state: &SpatialState) -> Result<SpatialPlant> {
        let n: Vec<usize> = scene.arms.iter().map(|a| a.n()).collect();
        let n = &n[..];
        let rates = || Rates {
            qd: zeros_n(n),
            qdd: zeros_n(n),
            v: Vector3::zeros(),
            w: Vector3::zeros(),
            acc: Vector6::zeros(),
        };
        let mut p = SpatialPlant {
            ws: scene.arms.iter().map(|a| a.work()).collect(),
            terms: scene.arms.iter().map(|a| a.terms_buffer()).collect(),
            mass: n.iter().map(|k| DMatrix::zeros(*k, *k)).collect(),
            rhs: zeros_n(n),
            passive: zeros_n(n),
            stages: [rates(), rates(), rates(), rates()],
            sq: zeros_n(n),
            sqd: zeros_n(n),
            q: zeros_n(n),
            qd: zeros_n(n),
            pose: state.pose,
            twist: state.twist,
            wrench: vec![Vector6::zeros(); n.len()],
            time: 0.0,
            scene,
        };
        p.set_state(state)?;
        Ok(p)
    }

    /// The scene.
    pub fn scene(&self) -> &SpatialScene {
        &self.scene
    }

    /// Time since the start, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Set the state (the object frame's pose and twist converted to the composite's).
    pub fn set_state(&mut self, s: &SpatialState) -> Result<()> {
        if s.q.len() != self.q.len() || s.qd.len() != self.q.len() {
            return Err(Error::Dimension {
                what: "state: arms".into(),
                expected: self.q.len(),
                got: s.q.len().min(s.qd.len()),
            });
        }
        for i in 0..self.q.len() {
            crate::error::check_len("q", &s.q[i], self.q[i].len())?;
            crate::error::check_len("qd", &s.qd[i], self.qd[i].len())?;
            self.q[i].copy_from_slice(&s.q[i]);
            self.qd[i].copy_from_slice(&s.qd[i]);
        }
        let c = s.pose.q * self.scene.com;
        let w = Vector3::new(s.twist[3], s.twist[4], s.twist[5]);
        let v = Vector3::new(s.twist[0], s.twist[1], s.twist[2]) + w.cross(&c);
        self.pose = Pose {
            p: s.pose.p + c,
            q: s.pose.q,
        };
        self.twist = Vector6::new(v[0], v[1], v[2], w[0], w[1], w[2]);
        Ok(())
    }

    /// The state (the object frame, module doc) into `out`.
    pub fn state_into(&self, out: &mut SpatialState) {
        for i in 0..self.q.len() {
            out.q[i].copy_from_slice(&self.q[i]);
            out.qd[i].copy_from_slice(&self.qd[i]);
        }
        let c = self.pose.q * self.scene.com;
        let w = Vector3::new(self.twist[3], self.twist[4], self.twist[5]);
        let v = Vector3::new(self.twist[0], self.twist[1], self.twist[2]) - w.cross(&c);
        out.pose = Pose {
            p: self.pose.p - c,
            q: self.pose.q,
        };
        out.twist = Vector6::new(v[0], v[1], v[2], w[0], w[1], w[2]);
    }

    /// Joint rates per arm that carry each hand with the object at the object frame's twist
    /// `twist` (`[v; omega]`, world, `v` of the frame's origin) from the current joint
    /// positions: the least-norm `q_dot_i` with `J_i q_dot_i = [v + omega x (x_h,i - p);
    /// omega]` (the hand's whole twist, so the pads' joints stay at rest). An arm whose `J J^T`
    /// is singular (fewer than six joints, or a singular pose) is an error.
    pub fn rates_with_object(&mut self, twist: &Vector6<f64>) -> Result<Vec<Vec<f64>>> {
        let mut st = SpatialState {
            q: self.q.clone(),
            qd: self.qd.clone(),
            pose: self.pose,
            twist: self.twist,
        };
        self.state_into(&mut st);
        let v = Vector3::new(twist[0], twist[1], twist[2]);
        let w = Vector3::new(twist[3], twist[4], twist[5]);
        let mut out = vec![Vec::new(); self.q.len()];
        for i in 0..self.q.len() {
            let arm = &self.scene.arms[i];
            let n = arm.n();
            arm.terms(&st.q[i], &vec![0.0; n], &mut self.ws[i], &mut self.terms[i])?;
            let t = &self.terms[i];
            let lin = v + w.cross(&(t.hand_pos - st.pose.p));
            let target = Vector6::new(lin[0], lin[1], lin[2], w[0], w[1], w[2]);
            let jjt = &t.jac * t.jac.transpose();
            let y = jjt
                .lu()
                .solve(&DMatrix::from_column_slice(6, 1, target.as_slice()));
            let y = y.ok_or_else(|| Error::Dimension {
                what: format!("arm {i}: J J^T singular (the hand cannot follow the object)"),
                expected: 6,
                got: n.min(6),
            })?;
            out[i] = (t.jac.transpose() * y).column(0).iter().copied().collect();
        }
        Ok(out)
    }

    /// The wrench each hand applies on the object at the current state (`[f; n]`, N, N m,
    /// world, about the pad origin), the force sensor's reading (also kept:
    /// [`SpatialPlant::last_wrenches`]).
    pub fn wrenches(&mut self) -> Result<&[Vector6<f64>]> {
        let (q, qd, pose, twist) = (
            std::mem::take(&mut self.q),
            std::mem::take(&mut self.qd),
            self.pose,
            self.twist,
        );
        let r = self.evaluate_forces(&q, &qd, &pose, &twist);
        (self.q, self.qd) = (q, qd);
        r.map(|_| &self.wrench[..])
    }

    /// The wrenches of the last evaluation ([`SpatialPlant::wrenches`], or a step's last
    /// stage).
    pub fn last_wrenches(&self) -> &[Vector6<f64>] {
        &self.wrench
    }

    /// The grasp springs' wrenches at a state, into `self.wrench` and the arms' generalized
    /// forces `J^T [f_h; n_h]` into `self.rhs` (after `terms` of every arm).
    fn evaluate_forces(
        &mut self,
        q: &[Vec<f64>],
        qd: &[Vec<f64>],
        pose: &Pose,
        twist: &Vector6<f64>,
    ) -> Result<()> {
        let r_o = pose.q.to_rotation_matrix();
        let w = Vector3::new(twist[3], twist[4], twist[5]);
        let v = Vector3::new(twist[0], twist[1], twist[2]);
        for i in 0..self.scene.arms.len() {
            let arm = &self.scene.arms[i];
            arm.terms(&q[i], &qd[i], &mut self.ws[i], &mut self.terms[i])?;
            let t = &self.terms[i];
            let n = arm.n();
            let (mut vh, mut wh) = (Vector3::zeros(), Vector3::zeros());
            for k in 0..n {
                for a in 0..3 {
                    vh[a] += t.jac[(a, k)] * qd[i][k];
                    wh[a] += t.jac[(a + 3, k)] * qd[i][k];
                }
            }
            let (xh, rh) = (t.hand_pos, t.hand_rot);
            let r = self.scene.body.offset(pose, i);
            let (xp, rp) = (pose.p + r, r_o * self.scene.pad_rot[i]);
            let (vp, wp) = (v + w.cross(&r), w);
            let c = &self.scene.compliance[i];
            let delta = xp - xh;
            let s = rh.transpose() * delta;
            let sd = rh.transpose() * (vp - vh - wh.cross(&delta));
            let fp = rh * (-s * c.k_lin - sd * c.d_lin);
            let np = if c.k_rot == 0.0 && c.d_rot == 0.0 {
                Vector3::zeros()
            } else {
                let rel = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                    rh.transpose() * rp,
                ));
                let phi = rel.scaled_axis();
                let wrel = rp.transpose() * (wp - wh);
                rp * (-phi * c.k_rot - wrel * c.d_rot)
            };
            self.wrench[i] = Vector6::new(fp[0], fp[1], fp[2], np[0], np[1], np[2]);
            let fh = -fp;
            let nh = -np - delta.cross(&fp);
            for k in 0..n {
                let mut g = 0.0;
                for a in 0..3 {
                    g += t.jac[(a, k)] * fh[a] + t.jac[(a + 3, k)] * nh[a];
                }
                self.rhs[i][k] = g;
            }
        }
        Ok(())
    }

    /// The rates at a state under `tau` into stage `k`.
    #[allow(clippy::too_many_arguments)]
    fn rates(
        &mut self,
        k: usize,
        q: &[Vec<f64>],
        qd: &[Vec<f64>],
        pose: &Pose,
        twist: &Vector6<f64>,
        tau: &[&[f64]],
    ) -> Result<()> {
        self.evaluate_forces(q, qd, pose, twist)?;
        for i in 0..self.scene.arms.len() {
            let arm = &self.scene.arms[i];
            arm.passive(&q[i], &qd[i], &mut self.passive[i])?;
            let t = &self.terms[i];
            for j in 0..arm.n() {
                self.rhs[i][j] += tau[i][j] - t.bias[j] + self.passive[i][j];
            }
            self.mass[i].copy_from(&t.mass);
            if !solve_spd(&mut self.mass[i], &mut self.rhs[i]) {
                return Err(Error::NonFinite {
                    what: format!("arm {i} mass matrix (not positive definite)"),
                    index: i,
                });
            }
            let st = &mut self.stages[k];
            st.qd[i].copy_from_slice(&qd[i]);
            st.qdd[i].copy_from_slice(&self.rhs[i]);
        }
        let mut l = Vector6::zeros();
        for i in 0..self.scene.arms.len() {
            let r = self.scene.body.offset(pose, i);
            let f = self.wrench[i].fixed_rows::<3>(0).into_owned();
            let n = self.wrench[i].fixed_rows::<3>(3).into_owned() + r.cross(&f);
            for a in 0..3 {
                l[a] += f[a];
                l[a + 3] += n[a];
            }
        }
        let acc = self
            .scene
            .body
            .acceleration(pose, twist, &l, &self.scene.gravity);
        let st = &mut self.stages[k];
        st.v = twist.fixed_rows::<3>(0).into_owned();
        st.w = twist.fixed_rows::<3>(3).into_owned();
        st.acc = acc;
        Ok(())
    }

    /// The stage state `y0 + c dt k_prev` into `self.sq`, `self.sqd` and the returned pose and
    /// twist.
    fn stage_state(&mut self, prev: usize, c: f64) -> (Pose, Vector6<f64>) {
        let st = &self.stages[prev];
        for i in 0..self.q.len() {
            for j in 0..self.q[i].len() {
                self.sq[i][j] = self.q[i][j] + c * st.qd[i][j];
                self.sqd[i][j] = self.qd[i][j] + c * st.qdd[i][j];
            }
        }
        let pose = Pose {
            p: self.pose.p + st.v * c,
            q: integrate_attitude(&self.pose.q, &st.w, c),
        };
        (pose, self.twist + st.acc * c)
    }

    /// One RK4 step of `dt` (s) with the arms' torques `tau` (N m or N per joint, one slice
    /// per arm) held.
    pub fn step(&mut self, tau: &[&[f64]], dt: f64) -> Result<()> {
        if tau.len() != self.q.len() {
            return Err(Error::Dimension {
                what: "tau: arms".into(),
                expected: self.q.len(),
                got: tau.len(),
            });
        }
        for i in 0..self.q.len() {
            crate::error::check_len("tau", tau[i], self.q[i].len())?;
            crate::error::check_finite("tau", tau[i])?;
        }
        let (q, qd, pose, twist) = (
            std::mem::take(&mut self.q),
            std::mem::take(&mut self.qd),
            self.pose,
            self.twist,
        );
        let r = self.rates(0, &q, &qd, &pose, &twist, tau);
        (self.q, self.qd) = (q, qd);
        r?;
        for (k, c) in [(1, 0.5 * dt), (2, 0.5 * dt), (3, dt)] {
            let (p, t) = self.stage_state(k - 1, c);
            let (sq, sqd) = (std::mem::take(&mut self.sq), std::mem::take(&mut self.sqd));
            let r = self.rates(k, &sq, &sqd, &p, &t, tau);
            (self.sq, self.sqd) = (sq, sqd);
            r?;
        }
        let b = [dt / 6.0, dt / 3.0, dt / 3.0, dt / 6.0];
        let mut w = Vector3::zeros();
        let mut v = Vector3::zeros();
        let mut acc = Vector6::zeros();
        for (k, st) in self.stages.iter().enumerate() {
            for i in 0..self.q.len() {
                for j in 0..self.q[i].len() {
                    self.q[i][j] += b[k] * st.qd[i][j];
                    self.qd[i][j] += b[k] * st.qdd[i][j];
                }
            }
            v += st.v * b[k];
            w += st.w * b[k];
            acc += st.acc * b[k];
        }
        self.pose = Pose {
            p: self.pose.p + v,
            q: integrate_attitude(&self.pose.q, &w, 1.0),
        };
        self.twist += acc;
        self.time += dt;
        if !(self
            .q
            .iter()
            .chain(&self.qd)
            .flatten()
            .all(|x| x.is_finite())
            && self.twist.iter().all(|x| x.is_finite()))
        {
            return Err(Error::NonFinite {
                what: "spatial plant state".into(),
                index: 0,
            });
        }
        Ok(())
    }

    /// Total mechanical energy (J): every arm's kinetic and gravity potential energy, the
    /// object's (with the pads), and the grasp springs'. Without damping or input it is
    /// conserved (tested).
    pub fn energy(&mut self) -> Result<f64> {
        let (q, qd, pose, twist) = (self.q.clone(), self.qd.clone(), self.pose, self.twist);
        self.evaluate_forces(&q, &qd, &pose, &twist)?;
        let mut e = 0.0;
        for i in 0..self.scene.arms.len() {
            let arm = &self.scene.arms[i];
            let t = &self.terms[i];
            let n = arm.n();
            for a in 0..n {
                for b in 0..n {
                    e += 0.5 * qd[i][a] * t.mass[(a, b)] * qd[i][b];
                }
            }
            e += arm.potential(&q[i], &mut self.ws[i])?;
            for (j, jp) in arm.params().joints.iter().enumerate() {
                e += 0.5 * jp.stiffness * (q[i][j] - jp.springref).powi(2);
            }
        }
        let body = &self.scene.body;
        e += body.kinetic_energy(&pose, &twist) - body.mass * self.scene.gravity.dot(&pose.p);
        let r_o = pose.q.to_rotation_matrix();
        for i in 0..self.scene.arms.len() {
            let r = body.offset(&pose, i);
            let t = &self.terms[i]; // the hand pose at this state (evaluate_forces above)
            let c = &self.scene.compliance[i];
            let s = t.hand_rot.transpose() * (pose.p + r - t.hand_pos);
            e += 0.5 * c.k_lin * s.norm_squared();
            if c.k_rot > 0.0 {
                let rel = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                    t.hand_rot.transpose() * r_o * self.scene.pad_rot[i],
                ));
                e += 0.5 * c.k_rot * rel.scaled_axis().norm_squared();
            }
        }
        Ok(e)
    }
}
