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
//! those joints at rest. At construction every body is lumped into its *link* (the nearest
//! body at or above it that carries a chain joint: mass, centre of mass and rotational inertia
//! about it by the parallel-axis theorem), so the recursions run over the chain's links only;
//! bodies no chain joint moves do not enter `M` or `h`. [`SpatialArm::terms`] gives the hand
//! pose, `J`, `J_dot q_dot`, `M` and `h` from one pass (the base's acceleration `-gravity`
//! passes through the recursion unchanged, so the hand's acceleration without it is `J_dot
//! q_dot`); [`SpatialArm::jacobian_dot`] the whole `J_dot`; [`SpatialArm::kinematics`] the
//! frame of every body. Every method works in a [`SpatialWork`] allocated once
//! ([`SpatialArm::work`]); kinematics, the Jacobian, `M`, `h`, `J_dot q_dot` and the passive
//! forces and the manipulability with its gradient allocate nothing. The decomposition of eqs. 6-9 for the hand Jacobian is
//! [`crate::decompose::Decomposition::for_hand`].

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

impl SpatialParams {
    /// The paper's planar arm (`arm`) as a spatial chain in the plane `z = 0` without
    /// gravity: link `k` a body at the previous link's end (the first at the base, turned by
    /// the base angle), a hinge about `z` at its origin, its centre of mass at `l_k / 2` on
    /// its `x` axis, the principal moments `I_zz` about all three axes (the out-of-plane ones
    /// do not act in the plane), and a pad of `pad_mass` (kg) as a point mass at the tip, which
    /// is the hand. FK, `J`, `J_dot q_dot`, `M` and `h` are the planar arm's (tested).
    pub fn planar(arm: &crate::model::ArmParams, pad_mass: f64) -> SpatialParams {
        let n = arm.n();
        let (c, s) = ((arm.base_angle / 2.0).cos(), (arm.base_angle / 2.0).sin());
        let unit = [1.0, 0.0, 0.0, 0.0];
        let mut bodies: Vec<BodyParams> = (0..n)
            .map(|k| BodyParams {
                name: format!("link{k}"),
                parent: k.checked_sub(1),
                pos: if k == 0 {
                    [arm.base[0], arm.base[1], 0.0]
                } else {
                    [arm.lengths[k - 1], 0.0, 0.0]
                },
                quat: if k == 0 { [c, 0.0, 0.0, s] } else { unit },
                mass: arm.masses[k],
                ipos: [arm.lengths[k] / 2.0, 0.0, 0.0],
                iquat: unit,
                inertia: [arm.inertias[k]; 3],
            })
            .collect();
        bodies.push(BodyParams {
            name: "pad".into(),
            parent: Some(n - 1),
            pos: [arm.lengths[n - 1], 0.0, 0.0],
            quat: unit,
            mass: pad_mass,
            ipos: [0.0; 3],
            iquat: unit,
            inertia: [0.0; 3],
        });
        let joints = (0..n)
            .map(|k| JointParams {
                name: format!("q{k}"),
                kind: JointKind::Hinge,
                body: k,
                axis: [0.0, 0.0, 1.0],
                anchor: [0.0; 3],
                q0: 0.0,
                armature: 0.0,
                damping: 0.0,
                stiffness: 0.0,
                springref: 0.0,
            })
            .collect();
        SpatialParams {
            source: "planar arm".into(),
            bodies,
            joints,
            hand_body: n,
            hand_pos: [0.0; 3],
            hand_quat: unit,
            gravity: [0.0; 3],
            base_pos: [0.0; 3],
            base_quat: unit,
        }
    }
}

/// A validated spatial arm (module doc). Construct with [`SpatialArm::new`].
#[derive(Debug, Clone)]
pub struct SpatialArm {
    params: SpatialParams,
    body_rot: Vec<Matrix3<f64>>,
    body_pos: Vec<Vector3<f64>>,
    /// Per body, the indices of its chain joints in order.
    body_joints: Vec<Vec<usize>>,
    /// The chain's links, base to hand (bodies that carry chain joints, with every body
    /// rigidly attached to them lumped in).
    links: Vec<Link>,
    /// Per joint, the index of its link.
    joint_link: Vec<usize>,
    /// Per joint, its axis and anchor in its body's frame.
    joint_axis: Vec<Vector3<f64>>,
    joint_anchor: Vec<Vector3<f64>>,
    /// The hand frame in the last link's frame.
    hand_rot: Matrix3<f64>,
    hand_pos: Vector3<f64>,
    base_rot: Matrix3<f64>,
    base_pos: Vector3<f64>,
    gravity: Vector3<f64>,
    length: f64,
}

/// One link of the chain: a body carrying chain joints and the bodies rigidly attached to it
/// (fixed links after it, fingers, sensors: every body whose nearest ancestor-or-self with a
/// chain joint is this one), lumped into one rigid body in the link's frame.
#[derive(Debug, Clone)]
struct Link {
    /// Its joints (a contiguous range of the chain's).
    joints: std::ops::Range<usize>,
    /// The link's body frame in the previous link's frame (the base frame for the first link)
    /// at the reference configuration.
    off_rot: Matrix3<f64>,
    off_pos: Vector3<f64>,
    /// Lumped mass (kg), centre of mass (m, link frame), rotational inertia about it (kg m^2,
    /// link frame).
    mass: f64,
    com: Vector3<f64>,
    inertia: Matrix3<f64>,
}

/// The buffers of one evaluation of a [`SpatialArm`] (one per thread): world frames of the
/// bodies ([`SpatialArm::kinematics`]) and of the chain's links, joint axes and anchors, joint
/// motion subspaces, and the recursion's velocities, accelerations, forces and inertias.
#[derive(Debug, Clone)]
pub struct SpatialWork {
    /// Rotation of each body frame in the world (after [`SpatialArm::kinematics`]).
    pub rot: Vec<Matrix3<f64>>,
    /// Origin of each body frame in the world, m (after [`SpatialArm::kinematics`]).
    pub pos: Vec<Vector3<f64>>,
    /// Each joint's axis in the world (unit).
    pub axis: Vec<Vector3<f64>>,
    /// Each joint's anchor in the world, m.
    pub anchor: Vec<Vector3<f64>>,
    link_rot: Vec<Matrix3<f64>>,
    link_pos: Vec<Vector3<f64>>,
    s: Vec<Vector6<f64>>,
    /// Per joint, the spatial velocity of its body just before the joint's own motion.
    vel_before: Vec<Vector6<f64>>,
    vel: Vec<Vector6<f64>>,
    acc: Vec<Vector6<f64>>,
    frc: Vec<Vector6<f64>>,
    ic: Vec<Matrix6<f64>>,
    jac: DMatrix<f64>,
    djac: DMatrix<f64>,
}

/// What a controller of a real arm needs each period, from one pass over the chain
/// ([`SpatialArm::terms`]): the hand Jacobian, `J_dot q_dot`, `M` and `h` (with gravity).
#[derive(Debug, Clone)]
pub struct SpatialTerms {
    /// Hand origin in the world, m.
    pub hand_pos: Vector3<f64>,
    /// Hand orientation in the world.
    pub hand_rot: Matrix3<f64>,
    /// The hand Jacobian (6 x n, rows as [`SpatialArm::jacobian`]).
    pub jac: DMatrix<f64>,
    /// `J_dot q_dot` (rows as [`SpatialArm::jdot_qdot`]).
    pub jdot_qdot: [f64; 6],
    /// The mass matrix with armature (n x n, [`SpatialArm::mass_matrix`]).
    pub mass: DMatrix<f64>,
    /// The bias forces with gravity (n, [`SpatialArm::bias`]).
    pub bias: Vec<f64>,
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

/// The rotation by `angle` (rad) about the unit axis `a` (Rodrigues).
fn axis_angle(a: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    let (s, c) = angle.sin_cos();
    let k = skew(a);
    Matrix3::identity() + k * s + k * k * (1.0 - c)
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

/// The angular and linear parts of a spatial vector.
fn parts(v: &Vector6<f64>) -> (Vector3<f64>, Vector3<f64>) {
    (
        Vector3::new(v[0], v[1], v[2]),
        Vector3::new(v[3], v[4], v[5]),
    )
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

        // Every body's frame at the reference configuration (base at the identity): the
        // joints' transforms are identities there, so frames of rigidly attached bodies
        // relative to each other are these.
        let mut ref_rot = Vec::with_capacity(nb);
        let mut ref_pos = Vec::with_capacity(nb);
        for (b, body) in params.bodies.iter().enumerate() {
            let (prot, ppos) = match body.parent {
                Some(p) => (ref_rot[p], ref_pos[p]),
                None => (Matrix3::identity(), Vector3::zeros()),
            };
            ref_rot.push(prot * body_rot[b]);
            ref_pos.push(ppos + prot * body_pos[b]);
        }
        let rel = |a: Option<usize>, b: usize| -> (Matrix3<f64>, Vector3<f64>) {
            match a {
                Some(a) => (
                    ref_rot[a].transpose() * ref_rot[b],
                    ref_rot[a].transpose() * (ref_pos[b] - ref_pos[a]),
                ),
                None => (ref_rot[b], ref_pos[b]),
            }
        };
        // the links, base to hand, and each body's link (nearest ancestor-or-self carrying a
        // chain joint; none for the bodies the chain does not move)
        let link_bodies: Vec<usize> = path
            .iter()
            .copied()
            .filter(|&b| !body_joints[b].is_empty())
            .collect();
        let mut links = Vec::with_capacity(link_bodies.len());
        let mut joint_link = vec![0; params.joints.len()];
        for (k, &b) in link_bodies.iter().enumerate() {
            let prev = k.checked_sub(1).map(|i| link_bodies[i]);
            let (off_rot, off_pos) = rel(prev, b);
            let js = &body_joints[b];
            for &j in js {
                joint_link[j] = k;
            }
            links.push(Link {
                joints: js[0]..js[js.len() - 1] + 1,
                off_rot,
                off_pos,
                mass: 0.0,
                com: Vector3::zeros(),
                inertia: Matrix3::zeros(),
            });
        }
        let link_of = |mut b: usize| -> Option<usize> {
            loop {
                if let Some(k) = link_bodies.iter().position(|&l| l == b) {
                    return Some(k);
                }
                b = params.bodies[b].parent?;
            }
        };
        // lumped inertias: mass and first moment, then the rotational inertia about the COM
        let owner: Vec<Option<usize>> = (0..nb).map(link_of).collect();
        let placed = |d: usize, k: usize| {
            let (r, p) = rel(Some(link_bodies[k]), d);
            let (m, ipos, ic) = &inertia_local[d];
            (*m, p + r * ipos, r * ic * r.transpose())
        };
        for d in 0..nb {
            if let Some(k) = owner[d] {
                let (m, c, _) = placed(d, k);
                links[k].mass += m;
                links[k].com += c * m;
            }
        }
        for link in &mut links {
            if link.mass > 0.0 {
                link.com /= link.mass;
            }
        }
        for d in 0..nb {
            if let Some(k) = owner[d] {
                let (m, c, ic) = placed(d, k);
                let r = c - links[k].com;
                links[k].inertia +=
                    ic + (Matrix3::identity() * r.norm_squared() - r * r.transpose()) * m;
            }
        }
        let last_link = *link_bodies.last().unwrap();
        let (hr, hp) = rel(Some(last_link), params.hand_body);
        // the chain's length at the reference configuration: from anchor to anchor, then to
        // the hand
        let mut points: Vec<Vector3<f64>> = params
            .joints
            .iter()
            .map(|j| ref_pos[j.body] + ref_rot[j.body] * v3(j.anchor))
            .collect();
        let hb = params.hand_body;
        points.push(ref_pos[hb] + ref_rot[hb] * v3(params.hand_pos));
        let total: f64 = points.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        let length = if total > 0.0 {
            total / params.joints.len() as f64
        } else {
            1.0
        };
        Ok(SpatialArm {
            hand_pos: hp + hr * v3(params.hand_pos),
            hand_rot: hr * hand_rot,
            base_pos: v3(params.base_pos),
            gravity: v3(params.gravity),
            joint_axis: params.joints.iter().map(|j| v3(j.axis)).collect(),
            joint_anchor: params.joints.iter().map(|j| v3(j.anchor)).collect(),
            body_rot,
            body_pos,
            body_joints,
            links,
            joint_link,
            base_rot,
            length,
            params,
        })
    }

    /// Number of joints `n` (the length of `q`).
    pub fn n(&self) -> usize {
        self.params.joints.len()
    }

    /// Number of links: bodies carrying chain joints, each with the bodies rigidly attached to
    /// it lumped in (the chain the dynamics recurse over).
    pub fn links(&self) -> usize {
        self.links.len()
    }

    /// The arm's characteristic length, m: the chain's length at the reference configuration
    /// (anchor to anchor, then to the hand) over `n` (1 m for a chain of coincident points).
    /// It turns the Jacobian's angular rows (rad) into metres for the conditioning of the
    /// decomposition ([`crate::decompose::Decomposition::for_hand`]), as the planar arm's mean
    /// link length does.
    pub fn characteristic_length(&self) -> f64 {
        self.length
    }

    /// The parameters the arm was built from.
    pub fn params(&self) -> &SpatialParams {
        &self.params
    }

    /// Buffers for this arm's evaluations (allocated once; reuse them every call).
    pub fn work(&self) -> SpatialWork {
        let (nb, n, nl) = (self.params.bodies.len(), self.n(), self.links.len());
        SpatialWork {
            rot: vec![Matrix3::identity(); nb],
            pos: vec![Vector3::zeros(); nb],
            axis: vec![Vector3::zeros(); n],
            anchor: vec![Vector3::zeros(); n],
            link_rot: vec![Matrix3::identity(); nl],
            link_pos: vec![Vector3::zeros(); nl],
            s: vec![Vector6::zeros(); n],
            vel_before: vec![Vector6::zeros(); n],
            vel: vec![Vector6::zeros(); nl],
            acc: vec![Vector6::zeros(); nl],
            frc: vec![Vector6::zeros(); nl],
            ic: vec![Matrix6::zeros(); nl],
            jac: DMatrix::zeros(6, n),
            djac: DMatrix::zeros(6, n),
        }
    }

    /// Output buffers for [`SpatialArm::terms`] (allocated once).
    pub fn terms_buffer(&self) -> SpatialTerms {
        let n = self.n();
        SpatialTerms {
            hand_pos: Vector3::zeros(),
            hand_rot: Matrix3::identity(),
            jac: DMatrix::zeros(6, n),
            jdot_qdot: [0.0; 6],
            mass: DMatrix::zeros(n, n),
            bias: vec![0.0; n],
        }
    }

    fn check(&self, what: &str, v: &[f64]) -> Result<()> {
        crate::error::check_len(what, v, self.n())?;
        crate::error::check_finite(what, v)
    }

    /// Move the frame `(rot, pos)` of joint `j`'s body by the joint at position `qj` (module
    /// doc: a hinge turns it by `qj - q0` about the axis through the anchor, a slide
    /// translates it along the axis); the joint's world axis and anchor before its motion.
    fn apply_joint(
        &self,
        j: usize,
        qj: f64,
        rot: &mut Matrix3<f64>,
        pos: &mut Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let (axis_local, anchor_local) = (&self.joint_axis[j], &self.joint_anchor[j]);
        let axis = *rot * axis_local;
        let anchor = *pos + *rot * anchor_local;
        let dq = qj - self.params.joints[j].q0;
        match self.params.joints[j].kind {
            JointKind::Hinge => {
                *rot *= axis_angle(axis_local, dq);
                *pos = anchor - *rot * anchor_local;
            }
            JointKind::Slide => *pos += axis * dq,
        }
        (axis, anchor)
    }

    /// Forward kinematics of the chain at `q`: each link's frame, joint axis, anchor and motion
    /// subspace in the world frame, into `ws`.
    fn chain(&self, q: &[f64], ws: &mut SpatialWork) -> Result<()> {
        self.check("q", q)?;
        for (k, link) in self.links.iter().enumerate() {
            let (prot, ppos) = match k.checked_sub(1) {
                Some(p) => (ws.link_rot[p], ws.link_pos[p]),
                None => (self.base_rot, self.base_pos),
            };
            let mut rot = prot * link.off_rot;
            let mut pos = ppos + prot * link.off_pos;
            for j in link.joints.clone() {
                let (axis, anchor) = self.apply_joint(j, q[j], &mut rot, &mut pos);
                ws.s[j] = match self.params.joints[j].kind {
                    JointKind::Hinge => {
                        let m = anchor.cross(&axis);
                        Vector6::new(axis[0], axis[1], axis[2], m[0], m[1], m[2])
                    }
                    JointKind::Slide => Vector6::new(0.0, 0.0, 0.0, axis[0], axis[1], axis[2]),
                };
                ws.axis[j] = axis;
                ws.anchor[j] = anchor;
            }
            ws.link_rot[k] = rot;
            ws.link_pos[k] = pos;
        }
        Ok(())
    }

    /// Forward kinematics at `q` (rad or m, the joints' order): every body frame (`ws.rot`,
    /// `ws.pos`), joint axis and anchor, and joint motion subspace, in the world frame, into
    /// `ws`. Bodies off the chain are placed with their own joints at `q0`.
    pub fn kinematics(&self, q: &[f64], ws: &mut SpatialWork) -> Result<()> {
        self.chain(q, ws)?;
        for (b, body) in self.params.bodies.iter().enumerate() {
            let (prot, ppos) = match body.parent {
                Some(p) => (ws.rot[p], ws.pos[p]),
                None => (self.base_rot, self.base_pos),
            };
            let mut rot = prot * self.body_rot[b];
            let mut pos = ppos + prot * self.body_pos[b];
            for &j in &self.body_joints[b] {
                self.apply_joint(j, q[j], &mut rot, &mut pos);
            }
            ws.rot[b] = rot;
            ws.pos[b] = pos;
        }
        Ok(())
    }

    /// The hand frame in the world after any evaluation at `q` (the chain's kinematics, which
    /// every method runs): origin (m) and rotation.
    pub fn hand(&self, ws: &SpatialWork) -> (Vector3<f64>, Matrix3<f64>) {
        let k = self.links.len() - 1;
        let (r, p) = (ws.link_rot[k], ws.link_pos[k]);
        (p + r * self.hand_pos, r * self.hand_rot)
    }

    /// The geometric Jacobian of the hand point at `q` into `out` (6 x n; rows 0-2 the hand
    /// origin's linear velocity, m/s per joint rate, rows 3-5 the angular velocity, rad/s;
    /// world frame: MuJoCo's `mj_jacSite` `jacp` over `jacr`).
    pub fn jacobian(&self, q: &[f64], ws: &mut SpatialWork, out: &mut DMatrix<f64>) -> Result<()> {
        self.chain(q, ws)?;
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

    /// Spatial inertia of link `k` in the world frame at the origin, `[[I_c - m [c][c], m [c]],
    /// [-m [c], m 1]]` (`c` the world centre of mass, `I_c` the rotational inertia about it).
    fn spatial_inertia(&self, k: usize, ws: &SpatialWork) -> Matrix6<f64> {
        let link = &self.links[k];
        let m = link.mass;
        let r = ws.link_rot[k];
        let c = ws.link_pos[k] + r * link.com;
        let ic = r * link.inertia * r.transpose();
        let cx = skew(&c);
        let mut out = Matrix6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(ic - cx * cx * m));
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(cx * m));
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-cx * m));
        out.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * m));
        out
    }

    /// Each link's spatial inertia in the world (`ws.ic`, before the subtree sums).
    fn inertias(&self, ws: &mut SpatialWork) {
        for k in 0..self.links.len() {
            ws.ic[k] = self.spatial_inertia(k, ws);
        }
    }

    /// CRBA after [`SpatialArm::inertias`]: the subtree sums in `ws.ic` and `M` into `out`.
    fn crba(&self, ws: &mut SpatialWork, out: &mut DMatrix<f64>) {
        for k in (1..self.links.len()).rev() {
            let child = ws.ic[k];
            ws.ic[k - 1] += child;
        }
        for j in 0..self.n() {
            // joint j's link is at or below joint k's for k <= j (chain order)
            let f = ws.ic[self.joint_link[j]] * ws.s[j];
            for k in 0..=j {
                let v = ws.s[k].dot(&f);
                out[(j, k)] = v;
                out[(k, j)] = v;
            }
            out[(j, j)] += self.params.joints[j].armature;
        }
    }

    /// The joint-space mass matrix at `q` into `out` (n x n, kg m^2 / kg; symmetric positive
    /// definite), with each joint's armature on the diagonal (CRBA, module doc).
    pub fn mass_matrix(
        &self,
        q: &[f64],
        ws: &mut SpatialWork,
        out: &mut DMatrix<f64>,
    ) -> Result<()> {
        self.chain(q, ws)?;
        self.inertias(ws);
        self.crba(ws, out);
        Ok(())
    }

    /// Velocities and accelerations of every link at `q_dd = 0` (`ws.vel`, `ws.acc`, and each
    /// joint's `ws.vel_before`), the base accelerating at `a0` (`-gravity` for the bias, 0 for
    /// `J_dot q_dot`).
    fn velocities(&self, qd: &[f64], a0: Vector6<f64>, ws: &mut SpatialWork) {
        for (k, link) in self.links.iter().enumerate() {
            let (mut v, mut a) = match k.checked_sub(1) {
                Some(p) => (ws.vel[p], ws.acc[p]),
                None => (Vector6::zeros(), a0),
            };
            for j in link.joints.clone() {
                ws.vel_before[j] = v;
                let sq = ws.s[j] * qd[j];
                v += sq;
                a += crm(&v, &sq);
            }
            ws.vel[k] = v;
            ws.acc[k] = a;
        }
    }

    /// RNEA's force pass after [`SpatialArm::inertias`] and [`SpatialArm::velocities`] (the
    /// inertias before the CRBA's subtree sums): `h` into `out`.
    fn forces(&self, ws: &mut SpatialWork, out: &mut [f64]) {
        let nl = self.links.len();
        for k in 0..nl {
            let i = &ws.ic[k];
            ws.frc[k] = i * ws.acc[k] + crf(&ws.vel[k], &(i * ws.vel[k]));
        }
        for k in (1..nl).rev() {
            let f = ws.frc[k];
            ws.frc[k - 1] += f;
        }
        for (j, o) in out.iter_mut().enumerate() {
            *o = ws.s[j].dot(&ws.frc[self.joint_link[j]]);
        }
    }

    /// The base's spatial acceleration that puts gravity into the recursion.
    fn gravity_acc(&self) -> Vector6<f64> {
        let g = self.gravity;
        Vector6::new(0.0, 0.0, 0.0, -g[0], -g[1], -g[2])
    }

    /// The bias forces at `(q, q_dot)` into `out` (n; N m or N): Coriolis, centrifugal and
    /// gravity, `h` of eq. 1 (MuJoCo's `qfrc_bias`), by RNEA (module doc).
    pub fn bias(&self, q: &[f64], qd: &[f64], ws: &mut SpatialWork, out: &mut [f64]) -> Result<()> {
        self.check("qd", qd)?;
        crate::error::check_len("h", out, self.n())?;
        self.chain(q, ws)?;
        self.velocities(qd, self.gravity_acc(), ws);
        self.inertias(ws);
        self.forces(ws, out);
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

    /// The hand's `J_dot q_dot` from the last link's velocity and its acceleration without
    /// gravity (`acc`): `[a_p; alpha]`.
    fn hand_acc(&self, p: &Vector3<f64>, v: &Vector6<f64>, acc: &Vector6<f64>) -> [f64; 6] {
        let (w, vo) = parts(v);
        let (alpha, ao) = parts(acc);
        let vp = vo + w.cross(p);
        let ap = ao + alpha.cross(p) + w.cross(&vp);
        [ap[0], ap[1], ap[2], alpha[0], alpha[1], alpha[2]]
    }

    /// `J_dot q_dot` of the hand at `(q, q_dot)` (6; rows as [`SpatialArm::jacobian`]: the
    /// hand origin's acceleration at `q_dd = 0`, m/s^2, and the angular acceleration, rad/s^2).
    pub fn jdot_qdot(&self, q: &[f64], qd: &[f64], ws: &mut SpatialWork) -> Result<[f64; 6]> {
        self.check("qd", qd)?;
        self.chain(q, ws)?;
        self.velocities(qd, Vector6::zeros(), ws);
        let k = self.links.len() - 1;
        let (p, _) = self.hand(ws);
        Ok(self.hand_acc(&p, &ws.vel[k], &ws.acc[k]))
    }

    /// The time derivative of the hand Jacobian at `(q, q_dot)` into `out` (6 x n, rows as
    /// [`SpatialArm::jacobian`], per second): column `j` of a hinge is `[a_dot x (p - c) + a x
    /// (p_dot - c_dot); a_dot]`, of a slide `[a_dot; 0]`, with `a_dot = omega x a` and `c_dot`
    /// the anchor's velocity before the joint's own motion, `p_dot` the hand's. `J_dot q_dot`
    /// is [`SpatialArm::jdot_qdot`] (tested).
    pub fn jacobian_dot(
        &self,
        q: &[f64],
        qd: &[f64],
        ws: &mut SpatialWork,
        out: &mut DMatrix<f64>,
    ) -> Result<()> {
        self.check("qd", qd)?;
        self.chain(q, ws)?;
        self.velocities(qd, Vector6::zeros(), ws);
        let (p, _) = self.hand(ws);
        let (wh, voh) = parts(&ws.vel[self.links.len() - 1]);
        let pdot = voh + wh.cross(&p);
        for j in 0..self.n() {
            let (w, vo) = parts(&ws.vel_before[j]);
            let (a, c) = (ws.axis[j], ws.anchor[j]);
            let adot = w.cross(&a);
            let (lin, ang) = match self.params.joints[j].kind {
                JointKind::Hinge => {
                    let cdot = vo + w.cross(&c);
                    (adot.cross(&(p - c)) + a.cross(&(pdot - cdot)), adot)
                }
                JointKind::Slide => (adot, Vector3::zeros()),
            };
            for r in 0..3 {
                out[(r, j)] = lin[r];
                out[(r + 3, j)] = ang[r];
            }
        }
        Ok(())
    }

    /// Everything a controller needs each period, in one pass over the chain: the hand pose,
    /// `J`, `J_dot q_dot`, `M` (with armature) and `h` (with gravity) at `(q, q_dot)` into
    /// `out` ([`SpatialArm::terms_buffer`]); each equals its own method's result.
    pub fn terms(
        &self,
        q: &[f64],
        qd: &[f64],
        ws: &mut SpatialWork,
        out: &mut SpatialTerms,
    ) -> Result<()> {
        self.check("qd", qd)?;
        self.chain(q, ws)?;
        let (p, r) = self.hand(ws);
        (out.hand_pos, out.hand_rot) = (p, r);
        self.jacobian_at(&p, ws, &mut out.jac);
        let a0 = self.gravity_acc();
        self.velocities(qd, a0, ws);
        self.inertias(ws);
        self.forces(ws, &mut out.bias);
        let k = self.links.len() - 1;
        // the base's acceleration propagates unchanged: without it, the acceleration at q_dd = 0
        out.jdot_qdot = self.hand_acc(&p, &ws.vel[k], &(ws.acc[k] - a0));
        self.crba(ws, &mut out.mass);
        Ok(())
    }

    /// Inverse kinematics: joint positions (into `q`, which holds the seed on entry) that put
    /// the hand at `pos` (m, world) and, when given, orientation `rot`, by damped least
    /// squares on the hand's pose error (position; rotation vector of `rot R^T`): `dq = J^T (J
    /// J^T + lambda^2 I)^-1 e`, the damping `lambda = 1e-3` m, each step at most 0.2 rad.
    /// Converged when the hand is within `1e-10` m and `1e-10` rad; otherwise
    /// [`Error::PoseUnreachable`] naming `what` (a target out of reach, or a seed in the
    /// wrong basin), `q` then at the last iterate. Returns the iterations used.
    pub fn inverse_kinematics(
        &self,
        pos: &Vector3<f64>,
        rot: Option<&Matrix3<f64>>,
        q: &mut [f64],
        ws: &mut SpatialWork,
        what: &str,
    ) -> Result<usize> {
        const ITER: usize = 500;
        let n = self.n();
        let rows = if rot.is_some() { 6 } else { 3 };
        let mut jac = std::mem::replace(&mut ws.jac, DMatrix::zeros(0, 0));
        let mut out = Err(Error::PoseUnreachable {
            what: what.into(),
            position_error: f64::NAN,
            angle_error: f64::NAN,
            iterations: ITER,
        });
        for it in 0..=ITER {
            if let Err(e) = self.chain(q, ws) {
                out = Err(e);
                break;
            }
            let (p, r) = self.hand(ws);
            let ep = pos - p;
            let er = match rot {
                Some(target) => UnitQuaternion::from_rotation_matrix(
                    &nalgebra::Rotation3::from_matrix_unchecked(target * r.transpose()),
                )
                .scaled_axis(),
                None => Vector3::zeros(),
            };
            if ep.norm() < 1e-10 && er.norm() < 1e-10 {
                out = Ok(it);
                break;
            }
            if it == ITER {
                out = Err(Error::PoseUnreachable {
                    what: what.into(),
                    position_error: ep.norm(),
                    angle_error: er.norm(),
                    iterations: ITER,
                });
                break;
            }
            self.jacobian_at(&p, ws, &mut jac);
            let e = Vector6::new(ep[0], ep[1], ep[2], er[0], er[1], er[2]);
            let mut a = Matrix6::identity();
            for i in 0..rows {
                for k in 0..rows {
                    a[(i, k)] = (0..n).map(|c| jac[(i, c)] * jac[(k, c)]).sum::<f64>()
                        + if i == k { 1e-6 } else { 0.0 };
                }
            }
            let y = a
                .try_inverse()
                .map(|ai| ai * e)
                .unwrap_or_else(Vector6::zeros);
            let mut step: f64 = 0.0;
            for (c, _) in q.iter().enumerate() {
                let d: f64 = (0..rows).map(|i| jac[(i, c)] * y[i]).sum();
                step = step.max(d.abs());
            }
            let scale = if step > 0.2 { 0.2 / step } else { 1.0 };
            for (c, qc) in q.iter_mut().enumerate() {
                let d: f64 = (0..rows).map(|i| jac[(i, c)] * y[i]).sum();
                *qc += scale * d;
            }
        }
        ws.jac = jac;
        out
    }

    /// The potential energy of gravity at `q`, `-sum m_k gravity . c_k` over the links (J; the
    /// bodies the chain does not move are left out: a constant). `h(q, 0)` is its gradient.
    pub fn potential(&self, q: &[f64], ws: &mut SpatialWork) -> Result<f64> {
        self.chain(q, ws)?;
        Ok(self
            .links
            .iter()
            .enumerate()
            .map(|(k, l)| -l.mass * self.gravity.dot(&(ws.link_pos[k] + ws.link_rot[k] * l.com)))
            .sum())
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
        self.chain(q, ws)?;
        if let Some(g) = &grad {
            crate::error::check_len("grad", g, self.n())?;
        }
        let (p, _) = self.hand(ws);
        let mut jac = std::mem::replace(&mut ws.jac, DMatrix::zeros(0, 0));
        self.jacobian_at(&p, ws, &mut jac);
        let n = self.n();
        // J_t J_t^T in the leading rows x rows block of a stack matrix, the identity below it:
        // the same determinant and, in that block, the same inverse
        let mut jjt = Matrix6::identity();
        for r in 0..rows {
            for c in 0..rows {
                jjt[(r, c)] = (0..n).map(|k| jac[(r, k)] * jac[(c, k)]).sum::<f64>();
            }
        }
        let w = jjt.determinant().max(0.0).sqrt();
        if let Some(grad) = grad {
            // dw/dq_k = w tr((J J^T)^-1 J dJ^T/dq_k) = w sum_ij [(J J^T)^-1 J]_ij dJ_ij/dq_k
            let inv = jjt.try_inverse();
            let mut djac = std::mem::replace(&mut ws.djac, DMatrix::zeros(0, 0));
            for (k, g) in grad.iter_mut().enumerate() {
                *g = match &inv {
                    Some(inv) if w > 0.0 => {
                        self.djacobian_dq(k, &p, ws, &mut djac);
                        let mut s = 0.0;
                        for r in 0..rows {
                            for c in 0..n {
                                let a: f64 = (0..rows).map(|m| inv[(r, m)] * jac[(m, c)]).sum();
                                s += a * djac[(r, c)];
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
        Ok(w)
    }

    /// `dJ/dq_k` of the hand point's Jacobian (6 x n) after the chain's kinematics.
    fn djacobian_dq(&self, k: usize, p: &Vector3<f64>, ws: &SpatialWork, out: &mut DMatrix<f64>) {
        let (ak, ck) = (ws.axis[k], ws.anchor[k]);
        let hinge_k = self.params.joints[k].kind == JointKind::Hinge;
        // how joint k moves a point x downstream of it
        let moved = |x: &Vector3<f64>| if hinge_k { ak.cross(&(x - ck)) } else { ak };
        let dp = moved(p);
        for j in 0..self.n() {
            let (a, c) = (ws.axis[j], ws.anchor[j]);
            // every chain joint before j moves joint j's axis and anchor (joint j itself
            // leaves its own in place)
            let (da, dc) = if k < j {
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
