//! Spatial serial arms: a chain of hinge and slide joints from a base frame to a hand frame in
//! 3-D, with the rigid bodies it carries (eq. 1 of the paper in its general form,
//! `tau = M(q) q_dd + h(q, q_dot) - tau_passive + J^T F`).
//!
//! The algorithms are Featherstone's (*Rigid Body Dynamics Algorithms*, 2008), written in the
//! **world frame at the world origin**: a spatial motion vector is `[omega; v_O]` (angular
//! velocity, rad/s; velocity of the body point at the world origin, m/s) and a spatial force
//! `[n_O; f]` (moment about the origin, N m; force, N). With every quantity in one frame the
//! transforms between bodies are identities, and each algorithm is a sum over the tree:
//!
//! - forward kinematics, as MuJoCo composes it (`mj_kinematics`): each body's frame is its
//!   parent's times its fixed offset (`pos`, `quat` at the reference configuration), then each
//!   of its joints in order: a hinge rotates the frame by `q - q0` about its axis through its
//!   anchor, a slide translates it by `(q - q0) axis`;
//! - the joint motion subspace `S_j = [a; c x a]` (hinge, axis `a` through the anchor `c`),
//!   `[0; a]` (slide);
//! - the geometric Jacobian of the hand point `p` (6 x n, MuJoCo's `mj_jacSite` rows: 0-2 the
//!   point's linear velocity, 3-5 the angular velocity, world frame): column `j` is
//!   `[a x (p - c); a]` or `[a; 0]`;
//! - the mass matrix by the composite-rigid-body algorithm: `M_jk = S_j^T I^c_b S_k` with
//!   `I^c_b` the spatial inertia of the subtree of the deeper joint's body, plus the joints'
//!   armature on the diagonal;
//! - the bias `h = C(q, q_dot) q_dot + g(q)` by the recursive Newton-Euler algorithm with
//!   `q_dd = 0` and the base accelerating at `-gravity`: `V_b = V_parent + sum S_j q_dot_j`,
//!   `A_b = A_parent + sum (V x S_j) q_dot_j`, `f_b = I_b A_b + V_b x* I_b V_b`, summed from
//!   the leaves, `h_j = S_j^T f_subtree`;
//! - `J_dot q_dot`: the hand point's classical acceleration at `q_dd = 0` without gravity,
//!   `a_p = a_O + alpha x p + omega x v_p`, and the angular acceleration `alpha`;
//! - the passive forces of the joints' springs and dampers, `-k (q - q_spring) - b q_dot`
//!   (MuJoCo's `qfrc_passive`);
//! - manipulability `w = sqrt(det(J_t J_t^T))` of the translational rows (3 x n) or of the
//!   whole Jacobian (6 x n), with its analytic gradient from `dJ/dq_k`: for a joint `k` before
//!   `j` on the chain, rotating about `a_k` through `c_k` moves `a_j`, `c_j` and `p`
//!   (`a_k x (.)`); a joint after `j` moves only `p` (by its Jacobian column).
//!
//! Bodies hanging off the chain (fingers, sensors, a gripper) are carried rigidly; any joint of
//! theirs is held at its reference position `q0` (where its transform is the identity), which
//! is what MuJoCo's arm-joint rows of `M` and `qfrc_bias` give at that configuration with
//! those joints at rest. Every method works in a [`SpatialWork`] allocated once
//! ([`SpatialArm::work`]); kinematics, the Jacobian, `M`, `h`, `J_dot q_dot` and the passive
//! forces allocate nothing, the manipulability's determinant and inverse do (a few small
//! matrices).

use nalgebra::{DMatrix, Matrix3, Matrix6, Quaternion, UnitQuaternion, Vector3, Vector6};

use crate::error::{Error, Result};

/// The kind of an arm joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis through the anchor, rad.
    Hinge,
    /// Translation along the axis, m.
    Slide,
}

/// One joint of the chain, in the frame of the body it moves.
#[derive(Debug, Clone, PartialEq)]
pub struct JointParams {
    /// The joint's name (its MJCF/URDF name).
    pub name: String,
    /// Hinge or slide.
    pub kind: JointKind,
    /// Index in [`SpatialParams::bodies`] of the body the joint moves.
    pub body: usize,
    /// Axis in the body frame (unit).
    pub axis: [f64; 3],
    /// Anchor (a point of the axis) in the body frame, m.
    pub anchor: [f64; 3],
    /// Reference position `q0` (rad or m): the body frame is its offset from its parent at
    /// `q = q0`.
    pub q0: f64,
    /// Armature (reflected rotor inertia), kg m^2 (hinge) or kg (slide), added to `M_jj`.
    pub armature: f64,
    /// Viscous damping `b`, N m s/rad or N s/m.
    pub damping: f64,
    /// Spring stiffness `k`, N m/rad or N/m.
    pub stiffness: f64,
    /// Spring rest position `q_spring` (rad or m).
    pub springref: f64,
}

/// One rigid body, in its parent's frame at the reference configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyParams {
    /// The body's name.
    pub name: String,
    /// Index of the parent body in [`SpatialParams::bodies`] (smaller than this body's), or
    /// `None` for a body fixed to the base frame.
    pub parent: Option<usize>,
    /// Offset of the body frame from the parent frame, m.
    pub pos: [f64; 3],
    /// Orientation of the body frame in the parent frame, unit quaternion `(w, x, y, z)`.
    pub quat: [f64; 4],
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the body frame, m.
    pub ipos: [f64; 3],
    /// Orientation of the principal axes of inertia in the body frame, `(w, x, y, z)`.
    pub iquat: [f64; 4],
    /// Principal moments of inertia about the centre of mass, kg m^2.
    pub inertia: [f64; 3],
}

/// A spatial arm: bodies (topologically ordered), the chain's joints in order from the base,
/// the hand frame, gravity and the base pose. All vectors are SI, frames as documented per
/// field; the world frame is the base pose's parent.
#[derive(Debug, Clone, PartialEq)]
pub struct SpatialParams {
    /// Where the parameters came from (a file name, for errors).
    pub source: String,
    /// Every body the arm carries, parents before children.
    pub bodies: Vec<BodyParams>,
    /// The chain's joints, from the base to the hand (the order of `q`).
    pub joints: Vec<JointParams>,
    /// The body the hand frame is attached to.
    pub hand_body: usize,
    /// The hand frame's origin in that body's frame, m.
    pub hand_pos: [f64; 3],
    /// The hand frame's orientation in that body's frame, `(w, x, y, z)`.
    pub hand_quat: [f64; 4],
    /// Gravity in the world frame, m/s^2 (MuJoCo's default `(0, 0, -9.81)`).
    pub gravity: [f64; 3],
    /// Position of the base frame in the world, m.
    pub base_pos: [f64; 3],
    /// Orientation of the base frame in the world, `(w, x, y, z)`.
    pub base_quat: [f64; 4],
}

/// A validated spatial arm (module doc). Construct with [`SpatialArm::new`].
#[derive(Debug, Clone)]
pub struct SpatialArm {
    params: SpatialParams,
    body_rot: Vec<Matrix3<f64>>,
    body_pos: Vec<Vector3<f64>>,
    /// Per body, the indices of its chain joints in order.
    body_joints: Vec<Vec<usize>>,
    /// Per body, the spatial inertia's parts in the body frame: mass, centre of mass, the
    /// rotational inertia about the centre of mass.
    inertia_local: Vec<(f64, Vector3<f64>, Matrix3<f64>)>,
    hand_rot: Matrix3<f64>,
    hand_pos: Vector3<f64>,
    base_rot: Matrix3<f64>,
    base_pos: Vector3<f64>,
    gravity: Vector3<f64>,
}

/// The buffers of one evaluation of a [`SpatialArm`] (one per thread), filled by
/// [`SpatialArm::kinematics`]: world frames of the bodies, joint axes and anchors, joint
/// motion subspaces, and the recursion's velocities, accelerations, forces and inertias.
#[derive(Debug, Clone)]
pub struct SpatialWork {
    /// Rotation of each body frame in the world.
    pub rot: Vec<Matrix3<f64>>,
    /// Origin of each body frame in the world, m.
    pub pos: Vec<Vector3<f64>>,
    /// Each joint's axis in the world (unit).
    pub axis: Vec<Vector3<f64>>,
    /// Each joint's anchor in the world, m.
    pub anchor: Vec<Vector3<f64>>,
    s: Vec<Vector6<f64>>,
    vel: Vec<Vector6<f64>>,
    acc: Vec<Vector6<f64>>,
    frc: Vec<Vector6<f64>>,
    ic: Vec<Matrix6<f64>>,
    jac: DMatrix<f64>,
    jjt: DMatrix<f64>,
    djac: DMatrix<f64>,
}

fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

fn rot_of(q: [f64; 4], what: &str, source: &str) -> Result<Matrix3<f64>> {
    let quat = Quaternion::new(q[0], q[1], q[2], q[3]);
    let norm = quat.norm();
    if !(norm.is_finite() && (norm - 1.0).abs() < 1e-6) {
        return Err(Error::Model {
            file: source.into(),
            path: what.into(),
            value: format!("{q:?}"),
            reason: "not a unit quaternion (w, x, y, z)".into(),
        });
    }
    Ok(*UnitQuaternion::from_quaternion(quat)
        .to_rotation_matrix()
        .matrix())
}

/// `[c]x`: the cross-product matrix of `c`.
fn skew(c: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -c[2], c[1], c[2], 0.0, -c[0], -c[1], c[0], 0.0)
}

/// Spatial cross product of motion vectors, `v x m` (`crm(v) m`).
fn crm(v: &Vector6<f64>, m: &Vector6<f64>) -> Vector6<f64> {
    let (w, u) = (v.fixed_rows::<3>(0), v.fixed_rows::<3>(3));
    let (mw, mu) = (m.fixed_rows::<3>(0), m.fixed_rows::<3>(3));
    let a = w.cross(&mw);
    let b = w.cross(&mu) + u.cross(&mw);
    Vector6::new(a[0], a[1], a[2], b[0], b[1], b[2])
}

/// Spatial cross product of a motion and a force vector, `v x* f` (`crf(v) f`).
fn crf(v: &Vector6<f64>, f: &Vector6<f64>) -> Vector6<f64> {
    let (w, u) = (v.fixed_rows::<3>(0), v.fixed_rows::<3>(3));
    let (n, fl) = (f.fixed_rows::<3>(0), f.fixed_rows::<3>(3));
    let a = w.cross(&n) + u.cross(&fl);
    let b = w.cross(&fl);
    Vector6::new(a[0], a[1], a[2], b[0], b[1], b[2])
}

impl SpatialArm {
    /// Validate `params` (indices, unit axes and quaternions, finite values, non-negative
    /// masses, inertias, armature, damping and stiffness, chain joints on the path from the
    /// base to the hand in order) and build the arm; a named [`Error::Model`] otherwise.
    pub fn new(params: SpatialParams) -> Result<SpatialArm> {
        let src = params.source.clone();
        let err = |path: String, value: String, reason: &str| Error::Model {
            file: src.clone(),
            path,
            value,
            reason: reason.into(),
        };
        let nb = params.bodies.len();
        if nb == 0 || params.joints.is_empty() {
            return Err(err(
                "joints".into(),
                "[]".into(),
                "an arm needs at least one joint",
            ));
        }
        let mut body_rot = Vec::with_capacity(nb);
        let mut body_pos = Vec::with_capacity(nb);
        let mut inertia_local = Vec::with_capacity(nb);
        for (i, b) in params.bodies.iter().enumerate() {
            let at = |f: &str| format!("bodies[{i}] ({}).{f}", b.name);
            if let Some(p) = b.parent {
                if p >= i {
                    return Err(err(
                        at("parent"),
                        p.to_string(),
                        "parents come before children",
                    ));
                }
            }
            let finite = b
                .pos
                .iter()
                .chain(&b.ipos)
                .chain(&b.inertia)
                .all(|x| x.is_finite());
            if !finite || !b.mass.is_finite() {
                return Err(err(
                    at("pos/ipos/inertia/mass"),
                    "non-finite".into(),
                    "not finite",
                ));
            }
            if b.mass < 0.0 || b.inertia.iter().any(|&x| x < 0.0) {
                return Err(err(
                    at("mass/inertia"),
                    format!("{}", b.mass),
                    "must be >= 0",
                ));
            }
            body_rot.push(rot_of(b.quat, &at("quat"), &src)?);
            body_pos.push(v3(b.pos));
            let ri = rot_of(b.iquat, &at("iquat"), &src)?;
            let ic = ri * Matrix3::from_diagonal(&v3(b.inertia)) * ri.transpose();
            inertia_local.push((b.mass, v3(b.ipos), ic));
        }
        if params.hand_body >= nb {
            return Err(err(
                "hand_body".into(),
                params.hand_body.to_string(),
                "no such body",
            ));
        }
        // the path from the base to the hand, and the chain joints along it in order
        let mut path = vec![params.hand_body];
        while let Some(p) = params.bodies[*path.last().unwrap()].parent {
            path.push(p);
        }
        path.reverse();
        let mut body_joints = vec![Vec::new(); nb];
        let mut last = 0usize;
        for (j, jp) in params.joints.iter().enumerate() {
            let at = |f: &str| format!("joints[{j}] ({}).{f}", jp.name);
            if jp.body >= nb {
                return Err(err(at("body"), jp.body.to_string(), "no such body"));
            }
            let depth = path.iter().position(|&b| b == jp.body).ok_or_else(|| {
                err(
                    at("body"),
                    params.bodies[jp.body].name.clone(),
                    "not on the chain from the base to the hand",
                )
            })?;
            if depth < last {
                return Err(err(
                    at("body"),
                    jp.body.to_string(),
                    "joints must be in chain order",
                ));
            }
            last = depth;
            let a = v3(jp.axis);
            if !((a.norm() - 1.0).abs() < 1e-9) || !jp.anchor.iter().all(|x| x.is_finite()) {
                return Err(err(at("axis"), format!("{:?}", jp.axis), "not a unit axis"));
            }
            let vals = [jp.q0, jp.armature, jp.damping, jp.stiffness, jp.springref];
            if !vals.iter().all(|x| x.is_finite()) {
                return Err(err(
                    at("q0/armature/damping/stiffness"),
                    "non-finite".into(),
                    "not finite",
                ));
            }
            if jp.armature < 0.0 || jp.damping < 0.0 || jp.stiffness < 0.0 {
                return Err(err(
                    at("armature/damping/stiffness"),
                    "negative".into(),
                    "must be >= 0",
                ));
            }
            body_joints[jp.body].push(j);
        }
        let hand_rot = rot_of(params.hand_quat, "hand_quat", &src)?;
        let base_rot = rot_of(params.base_quat, "base_quat", &src)?;
        Ok(SpatialArm {
            hand_pos: v3(params.hand_pos),
            base_pos: v3(params.base_pos),
            gravity: v3(params.gravity),
            body_rot,
            body_pos,
            body_joints,
            inertia_local,
            hand_rot,
            base_rot,
            params,
        })
    }

    /// Number of joints `n` (the length of `q`).
    pub fn n(&self) -> usize {
        self.params.joints.len()
    }

    /// The parameters the arm was built from.
    pub fn params(&self) -> &SpatialParams {
        &self.params
    }

    /// Buffers for this arm's evaluations (allocated once; reuse them every call).
    pub fn work(&self) -> SpatialWork {
        let (nb, n) = (self.params.bodies.len(), self.n());
        SpatialWork {
            rot: vec![Matrix3::identity(); nb],
            pos: vec![Vector3::zeros(); nb],
            axis: vec![Vector3::zeros(); n],
            anchor: vec![Vector3::zeros(); n],
            s: vec![Vector6::zeros(); n],
            vel: vec![Vector6::zeros(); nb],
            acc: vec![Vector6::zeros(); nb],
            frc: vec![Vector6::zeros(); nb],
            ic: vec![Matrix6::zeros(); nb],
            jac: DMatrix::zeros(6, n),
            jjt: DMatrix::zeros(6, 6),
            djac: DMatrix::zeros(6, n),
        }
    }

    fn check(&self, what: &str, v: &[f64]) -> Result<()> {
        crate::error::check_len(what, v, self.n())?;
        crate::error::check_finite(what, v)
    }

    /// Forward kinematics at `q` (rad or m, the joints' order): every body frame, joint axis
    /// and anchor, and joint motion subspace, in the world frame, into `ws`.
    pub fn kinematics(&self, q: &[f64], ws: &mut SpatialWork) -> Result<()> {
        self.check("q", q)?;
        for (b, body) in self.params.bodies.iter().enumerate() {
            let (prot, ppos) = match body.parent {
                Some(p) => (ws.rot[p], ws.pos[p]),
                None => (self.base_rot, self.base_pos),
            };
            let mut rot = prot * self.body_rot[b];
            let mut pos = ppos + prot * self.body_pos[b];
            for &j in &self.body_joints[b] {
                let jp = &self.params.joints[j];
                let axis_local = v3(jp.axis);
                let anchor_local = v3(jp.anchor);
                let axis = rot * axis_local;
                let anchor = pos + rot * anchor_local;
                let dq = q[j] - jp.q0;
                match jp.kind {
                    JointKind::Hinge => {
                        let r = UnitQuaternion::from_scaled_axis(axis_local * dq);
                        rot *= r.to_rotation_matrix().matrix();
                        pos = anchor - rot * anchor_local;
                        ws.s[j] = Vector6::new(
                            axis[0],
                            axis[1],
                            axis[2],
                            anchor[1] * axis[2] - anchor[2] * axis[1],
                            anchor[2] * axis[0] - anchor[0] * axis[2],
                            anchor[0] * axis[1] - anchor[1] * axis[0],
                        );
                    }
                    JointKind::Slide => {
                        pos += axis * dq;
                        ws.s[j] = Vector6::new(0.0, 0.0, 0.0, axis[0], axis[1], axis[2]);
                    }
                }
                ws.axis[j] = axis;
                ws.anchor[j] = anchor;
            }
            ws.rot[b] = rot;
            ws.pos[b] = pos;
        }
        Ok(())
    }

    /// The hand frame in the world after [`SpatialArm::kinematics`]: origin (m) and rotation.
    pub fn hand(&self, ws: &SpatialWork) -> (Vector3<f64>, Matrix3<f64>) {
        let b = self.params.hand_body;
        (
            ws.pos[b] + ws.rot[b] * self.hand_pos,
            ws.rot[b] * self.hand_rot,
        )
    }

    /// Whether joint `j` moves body `b` (its body is `b` or an ancestor of `b`).
    fn moves(&self, j: usize, mut b: usize) -> bool {
        let jb = self.params.joints[j].body;
        loop {
            if b == jb {
                return true;
            }
            match self.params.bodies[b].parent {
                Some(p) => b = p,
                None => return false,
            }
        }
    }

    /// The geometric Jacobian of the hand point at `q` into `out` (6 x n; rows 0-2 the hand
    /// origin's linear velocity, m/s per joint rate, rows 3-5 the angular velocity, rad/s;
    /// world frame: MuJoCo's `mj_jacSite` `jacp` over `jacr`).
    pub fn jacobian(&self, q: &[f64], ws: &mut SpatialWork, out: &mut DMatrix<f64>) -> Result<()> {
        self.kinematics(q, ws)?;
        let (p, _) = self.hand(ws);
        self.jacobian_at(&p, ws, out);
        Ok(())
    }

    fn jacobian_at(&self, p: &Vector3<f64>, ws: &SpatialWork, out: &mut DMatrix<f64>) {
        for j in 0..self.n() {
            let (a, c) = (ws.axis[j], ws.anchor[j]);
            let (lin, ang) = match self.params.joints[j].kind {
                JointKind::Hinge => (a.cross(&(p - c)), a),
                JointKind::Slide => (a, Vector3::zeros()),
            };
            for r in 0..3 {
                out[(r, j)] = lin[r];
                out[(r + 3, j)] = ang[r];
            }
        }
    }

    /// Spatial inertia of body `b` in the world frame at the origin, `[[I_c - m [c][c], m [c]],
    /// [-m [c], m 1]]` (`c` the world centre of mass, `I_c` the rotational inertia about it).
    fn spatial_inertia(&self, b: usize, ws: &SpatialWork) -> Matrix6<f64> {
        let (m, ipos, ic_local) = &self.inertia_local[b];
        let r = ws.rot[b];
        let c = ws.pos[b] + r * ipos;
        let ic = r * ic_local * r.transpose();
        let cx = skew(&c);
        let mut out = Matrix6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(ic - cx * cx * *m));
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(cx * *m));
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-cx * *m));
        out.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * *m));
        out
    }

    /// The joint-space mass matrix at `q` into `out` (n x n, kg m^2 / kg; symmetric positive
    /// definite), with each joint's armature on the diagonal (CRBA, module doc).
    pub fn mass_matrix(
        &self,
        q: &[f64],
        ws: &mut SpatialWork,
        out: &mut DMatrix<f64>,
    ) -> Result<()> {
        self.kinematics(q, ws)?;
        let nb = self.params.bodies.len();
        for b in 0..nb {
            ws.ic[b] = self.spatial_inertia(b, ws);
        }
        for b in (0..nb).rev() {
            if let Some(p) = self.params.bodies[b].parent {
                let child = ws.ic[b];
                ws.ic[p] += child;
            }
        }
        let n = self.n();
        for j in 0..n {
            // joint j's body is at or below joint k's for k <= j (chain order)
            let f = ws.ic[self.params.joints[j].body] * ws.s[j];
            for k in 0..=j {
                let v = ws.s[k].dot(&f);
                out[(j, k)] = v;
                out[(k, j)] = v;
            }
            out[(j, j)] += self.params.joints[j].armature;
        }
        Ok(())
    }

    /// Velocities and accelerations of every body at `q_dd = 0` (`ws.vel`, `ws.acc`), the
    /// base accelerating at `a0` (`-gravity` for the bias, 0 for `J_dot q_dot`).
    fn velocities(&self, qd: &[f64], a0: Vector6<f64>, ws: &mut SpatialWork) {
        for b in 0..self.params.bodies.len() {
            let (mut v, mut a) = match self.params.bodies[b].parent {
                Some(p) => (ws.vel[p], ws.acc[p]),
                None => (Vector6::zeros(), a0),
            };
            for &j in &self.body_joints[b] {
                let sq = ws.s[j] * qd[j];
                v += sq;
                a += crm(&v, &sq);
            }
            ws.vel[b] = v;
            ws.acc[b] = a;
        }
    }

    /// The bias forces at `(q, q_dot)` into `out` (n; N m or N): Coriolis, centrifugal and
    /// gravity, `h` of eq. 1 (MuJoCo's `qfrc_bias`), by RNEA (module doc).
    pub fn bias(&self, q: &[f64], qd: &[f64], ws: &mut SpatialWork, out: &mut [f64]) -> Result<()> {
        self.check("qd", qd)?;
        crate::error::check_len("h", out, self.n())?;
        self.kinematics(q, ws)?;
        let g = self.gravity;
        self.velocities(qd, Vector6::new(0.0, 0.0, 0.0, -g[0], -g[1], -g[2]), ws);
        let nb = self.params.bodies.len();
        for b in 0..nb {
            let i = self.spatial_inertia(b, ws);
            ws.frc[b] = i * ws.acc[b] + crf(&ws.vel[b], &(i * ws.vel[b]));
        }
        for b in (0..nb).rev() {
            if let Some(p) = self.params.bodies[b].parent {
                let f = ws.frc[b];
                ws.frc[p] += f;
            }
        }
        for (j, o) in out.iter_mut().enumerate() {
            *o = ws.s[j].dot(&ws.frc[self.params.joints[j].body]);
        }
        Ok(())
    }

    /// The joints' passive forces at `(q, q_dot)` into `out` (n; N m or N): `-k (q -
    /// q_spring) - b q_dot` (MuJoCo's `qfrc_passive` of joint springs and dampers).
    pub fn passive(&self, q: &[f64], qd: &[f64], out: &mut [f64]) -> Result<()> {
        self.check("q", q)?;
        self.check("qd", qd)?;
        crate::error::check_len("passive", out, self.n())?;
        for (j, jp) in self.params.joints.iter().enumerate() {
            out[j] = -jp.stiffness * (q[j] - jp.springref) - jp.damping * qd[j];
        }
        Ok(())
    }

    /// `J_dot q_dot` of the hand at `(q, q_dot)` (6; rows as [`SpatialArm::jacobian`]: the
    /// hand origin's acceleration at `q_dd = 0`, m/s^2, and the angular acceleration, rad/s^2).
    pub fn jdot_qdot(&self, q: &[f64], qd: &[f64], ws: &mut SpatialWork) -> Result<[f64; 6]> {
        self.check("qd", qd)?;
        self.kinematics(q, ws)?;
        self.velocities(qd, Vector6::zeros(), ws);
        let b = self.params.hand_body;
        let (p, _) = self.hand(ws);
        let (v, a) = (ws.vel[b], ws.acc[b]);
        let w = Vector3::new(v[0], v[1], v[2]);
        let vo = Vector3::new(v[3], v[4], v[5]);
        let alpha = Vector3::new(a[0], a[1], a[2]);
        let ao = Vector3::new(a[3], a[4], a[5]);
        let vp = vo + w.cross(&p);
        let ap = ao + alpha.cross(&p) + w.cross(&vp);
        Ok([ap[0], ap[1], ap[2], alpha[0], alpha[1], alpha[2]])
    }

    /// Manipulability `w = sqrt(det(J_t J_t^T))` at `q` of the first `rows` rows of the
    /// Jacobian (3: translational, m^3 for three independent directions; 6: the whole
    /// Jacobian), with its gradient `dw/dq` (n) into `grad` when given (analytic, module doc).
    pub fn manipulability(
        &self,
        q: &[f64],
        rows: usize,
        ws: &mut SpatialWork,
        grad: Option<&mut [f64]>,
    ) -> Result<f64> {
        if rows != 3 && rows != 6 {
            return Err(Error::Dimension {
                what: "manipulability rows (3 or 6)".into(),
                expected: 6,
                got: rows,
            });
        }
        self.kinematics(q, ws)?;
        let (p, _) = self.hand(ws);
        let mut jac = std::mem::replace(&mut ws.jac, DMatrix::zeros(0, 0));
        self.jacobian_at(&p, ws, &mut jac);
        let n = self.n();
        let jt = jac.rows(0, rows);
        let mut jjt = std::mem::replace(&mut ws.jjt, DMatrix::zeros(0, 0));
        for r in 0..rows {
            for c in 0..rows {
                jjt[(r, c)] = jt.row(r).dot(&jt.row(c));
            }
        }
        let view = jjt.view((0, 0), (rows, rows)).clone_owned();
        let det = view.determinant();
        let w = det.max(0.0).sqrt();
        if let Some(grad) = grad {
            crate::error::check_len("grad", grad, n)?;
            // dw/dq_k = w tr((J J^T)^-1 J dJ^T/dq_k) = w sum_ij [(J J^T)^-1 J]_ij dJ_ij/dq_k
            let inv = view.clone().try_inverse();
            let mut djac = std::mem::replace(&mut ws.djac, DMatrix::zeros(0, 0));
            for (k, g) in grad.iter_mut().enumerate() {
                *g = match &inv {
                    Some(inv) if w > 0.0 => {
                        self.djacobian_dq(k, &p, ws, &mut djac);
                        let a = inv * jt;
                        let mut s = 0.0;
                        for r in 0..rows {
                            for c in 0..n {
                                s += a[(r, c)] * djac[(r, c)];
                            }
                        }
                        w * s
                    }
                    _ => 0.0,
                };
            }
            ws.djac = djac;
        }
        ws.jac = jac;
        ws.jjt = jjt;
        Ok(w)
    }

    /// `dJ/dq_k` of the hand point's Jacobian (6 x n) after [`SpatialArm::kinematics`].
    fn djacobian_dq(&self, k: usize, p: &Vector3<f64>, ws: &SpatialWork, out: &mut DMatrix<f64>) {
        let (ak, ck) = (ws.axis[k], ws.anchor[k]);
        let hinge_k = self.params.joints[k].kind == JointKind::Hinge;
        // how joint k moves a point x downstream of it
        let moved = |x: &Vector3<f64>| if hinge_k { ak.cross(&(x - ck)) } else { ak };
        let dp = moved(p);
        for j in 0..self.n() {
            let (a, c) = (ws.axis[j], ws.anchor[j]);
            // joint k moves joint j's axis and anchor when k comes first on the chain (or k is
            // j itself, which leaves its own axis and anchor in place)
            let upstream = k < j && self.moves(k, self.params.joints[j].body);
            let (da, dc) = if upstream {
                (
                    if hinge_k {
                        ak.cross(&a)
                    } else {
                        Vector3::zeros()
                    },
                    moved(&c),
                )
            } else {
                (Vector3::zeros(), Vector3::zeros())
            };
            let (lin, ang) = match self.params.joints[j].kind {
                JointKind::Hinge => (da.cross(&(p - c)) + a.cross(&(dp - dc)), da),
                JointKind::Slide => (da, Vector3::zeros()),
            };
            for r in 0..3 {
                out[(r, j)] = lin[r];
                out[(r + 3, j)] = ang[r];
            }
        }
    }
}
