//! The held object in 3-D and the grasp of two or more hands on it: the paper's general form
//! of eqs. 2-5 (the object's Newton-Euler equation with `omega x I omega`, a grasp matrix of
//! size `6 x 3k` or `6 x 6k` for `k` hands, the internal-wrench basis `B` with `W B = 0`), and
//! the object's pose in SE(3). Two hands use the basis below; three or more the virtual
//! linkage's ([`crate::linkage`]: each member's compression, pair shears and internal
//! moments).
//!
//! Conventions (one for every quantity here, matching the spatial arm's Jacobian rows
//! [`crate::spatial`]: linear over angular):
//!
//! - the object's pose is its centre of mass `p` (m, world) and a unit quaternion `(w, x, y,
//!   z)` rotating object coordinates into world coordinates; its twist is `[v; omega]` (m/s;
//!   rad/s, both in the world frame);
//! - hand `i` holds the object at `d_i` (m, object frame), its offset `r_i = R d_i` in the world;
//! - a **point** grasp gives a 3-D force per hand, `F = [f_1; f_2]` (6); a **rigid** grasp a
//!   6-D wrench per hand, `F = [f_1; n_1; f_2; n_2]` (12), force over moment (N; N m), each
//!   the wrench the hand applies **on the object**, world frame, the moment about the hand point;
//! - the object's wrench about its centre of mass, `L = W F = [sum f_i; sum (n_i + r_i x f_i)]`
//!   (eq. 2: `m a = sum f + m g`, `I_w alpha + omega x I_w omega = sum n`), and the hands'
//!   velocities `W^T [v; omega]` (`v_i = v + omega x r_i`, `omega_i = omega`: eq. 6's `J_o =
//!   W^T`).
//!
//! Internal wrenches (eq. 5) are the `F` with `W F = 0`, written in the grasp's line frame: `e`
//! the unit vector from hand 1 to hand 2 (world), `u`, `v` completing it (fixed in the object,
//! chosen at construction, [`SpatialObject::line_frame`]):
//!
//! - point (1 component): **compression** `f_1 = e`, `f_2 = -e` (each hand pushes toward the
//!   other; N);
//! - rigid (6): compression as above; **shear** along `u` and along `v`, `f_1 = u`, `f_2 = -u`,
//!   `n_1 = n_2 = (r_2 - r_1) x u / 2`; **torsion** about the line, `n_1 = e`, `n_2 = -e`;
//!   **bending** about `u` and about `v`, `n_1 = u`, `n_2 = -u` (N, N, N, N m, N m, N m). In the
//!   plane these are the planar rigid grasp's compression, shear and bending.
//!
//! Two point contacts leave the object's rotation about the line through them uncontrolled:
//! `W` (6 x 6) has rank 5, its left null vector is `y = [r_1 x e; e]` (a moment about the line,
//! which no pair of forces through the hands produces) and [`SpatialObject::grasp_pinv`] is the
//! Moore-Penrose pseudo-inverse `W^T (W W^T + y y^T)^-1` (equal to `W^T (W W^T)^+`, since `W^T y
//! = 0`). A controller of a point grasp takes that axis out of its task, or a model gives the
//! fingers torsional stiffness.
//!
//! The attitude is advanced by the exponential map, `q <- exp(omega dt / 2) q` (exact for a
//! constant `omega` over the step; the product renormalised, so round-off cannot accumulate
//! off the unit sphere: [`integrate_attitude`]); the orientation error of a controller is the rotation vector of
//! `q_d q^-1` on the shortest path ([`orientation_error`]).
//!
//! Every function here works on fixed-size matrices on the stack and writes into the caller's
//! buffers: no allocation.

use nalgebra::{DMatrix, Matrix3, Matrix6, Quaternion, UnitQuaternion, Vector3, Vector6};

use crate::error::{Error, Result};
use crate::geometry::{Dim, GraspType};
use crate::linkage::Linkage;

/// The most hands a grasp may have (the controllers' per-period buffers are sized by it).
pub const MAX_HANDS: usize = 8;

/// A rigid object held by two or more hands (module doc; three or more: [`Linkage`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SpatialObject {
    /// Mass, kg.
    pub mass: f64,
    /// Rotational inertia about the centre of mass, object frame, kg m^2 (symmetric positive
    /// definite).
    pub inertia: Matrix3<f64>,
    /// The grasp.
    pub grasp: GraspType,
    /// Where the hands hold it, object frame, m (`d_1`, `d_2`, ...).
    pub hands: Vec<Vector3<f64>>,
    /// The line frame `(e, u, v)` in the object frame (orthonormal, right-handed; `e` from
    /// hand 1 to hand 2).
    line: Matrix3<f64>,
    /// Three or more hands: the internal-force basis of the virtual linkage.
    linkage: Option<Linkage>,
}

/// Pose of the object: centre of mass (m, world) and attitude (object to world).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Centre of mass, m, world.
    pub p: Vector3<f64>,
    /// Attitude: rotates object coordinates into world coordinates.
    pub q: UnitQuaternion<f64>,
}

impl Pose {
    /// The world frame itself: at the origin, not turned.
    pub fn identity() -> Pose {
        Pose {
            p: Vector3::zeros(),
            q: UnitQuaternion::identity(),
        }
    }
}

impl SpatialObject {
    /// The object, checked: mass and inertia positive (inertia symmetric positive definite),
    /// two to [`MAX_HANDS`] hands at distinct points (three or more point contacts not on one
    /// line). `source` names the file in errors.
    pub fn new(
        mass: f64,
        inertia: Matrix3<f64>,
        grasp: GraspType,
        hands: &[Vector3<f64>],
        source: &str,
    ) -> Result<SpatialObject> {
        let err = |path: &str, value: String, reason: &str| Error::Model {
            file: source.into(),
            path: path.into(),
            value,
            reason: reason.into(),
        };
        if !(mass > 0.0 && mass.is_finite()) {
            return Err(err("object.mass", mass.to_string(), "must be > 0"));
        }
        let sym = (inertia - inertia.transpose()).abs().max() <= 1e-12 * inertia.abs().max();
        if !(inertia.iter().all(|x| x.is_finite()) && sym && inertia.cholesky().is_some()) {
            return Err(err(
                "object.inertia",
                format!("{inertia:?}"),
                "must be symmetric positive definite",
            ));
        }
        if !(2..=MAX_HANDS).contains(&hands.len()) {
            return Err(err(
                "grasp.hands",
                hands.len().to_string(),
                &format!("2 to {MAX_HANDS} hands"),
            ));
        }
        if !hands.iter().all(|h| h.iter().all(|x| x.is_finite())) {
            return Err(err("grasp.hands", "non-finite".into(), "not finite"));
        }
        let d = hands[1] - hands[0];
        let len = d.norm();
        if !(len > 1e-9) {
            return Err(err(
                "grasp.hands",
                format!("{hands:?}"),
                "the two hands hold the object at one point",
            ));
        }
        let e = d / len;
        // u: the object axis least aligned with e, made orthogonal to it
        let axis = (0..3)
            .min_by(|&a, &b| e[a].abs().total_cmp(&e[b].abs()))
            .unwrap();
        let mut u = Vector3::zeros();
        u[axis] = 1.0;
        u = (u - e * e.dot(&u)).normalize();
        let v = e.cross(&u);
        let linkage = if hands.len() > 2 {
            let l = Linkage::new(Dim::Space, grasp, hands, source)?;
            if grasp == GraspType::Point && l.len() + 6 > l.wrench_len() {
                return Err(err(
                    "grasp.hands",
                    format!("{hands:?}"),
                    "point contacts on one line leave the rotation about it free",
                ));
            }
            Some(l)
        } else {
            None
        };
        Ok(SpatialObject {
            mass,
            inertia,
            grasp,
            hands: hands.to_vec(),
            line: Matrix3::from_columns(&[e, u, v]),
            linkage,
        })
    }

    /// Number of hands.
    pub fn n_hands(&self) -> usize {
        self.hands.len()
    }

    /// Length of `F`: the hands times 3 (point) or 6 (rigid).
    pub fn wrench_len(&self) -> usize {
        self.hands.len() * self.grasp.per_hand(Dim::Space)
    }

    /// Number of internal components (columns of `B`): two hands as
    /// [`GraspType::n_internal`], more as their [`Linkage`].
    pub fn n_internal(&self) -> usize {
        match &self.linkage {
            None => self.grasp.n_internal(Dim::Space),
            Some(l) => l.len(),
        }
    }

    /// The internal components' names, in `B`'s column order (two hands:
    /// [`GraspType::internal_names`]; more: [`Linkage::names`]).
    pub fn internal_names(&self) -> Vec<String> {
        match &self.linkage {
            None => self
                .grasp
                .internal_names(Dim::Space)
                .iter()
                .map(|x| x.to_string())
                .collect(),
            Some(l) => l.names().to_vec(),
        }
    }

    /// The line frame `(e, u, v)` as columns, in the object frame.
    pub fn line_frame(&self) -> Matrix3<f64> {
        self.line
    }

    /// Hand `i`'s world offset from the centre of mass, `r_i = R d_i` (m).
    pub fn offset(&self, pose: &Pose, i: usize) -> Vector3<f64> {
        pose.q * self.hands[i]
    }

    /// Hand `i`'s point in the world, `p + r_i` (m).
    pub fn hand_point(&self, pose: &Pose, i: usize) -> Vector3<f64> {
        pose.p + self.offset(pose, i)
    }

    fn check_out(&self, what: &str, out: &DMatrix<f64>, rows: usize, cols: usize) -> Result<()> {
        if out.nrows() != rows || out.ncols() != cols {
            return Err(Error::Dimension {
                what: format!("{what} ({rows} x {cols})"),
                expected: rows * cols,
                got: out.nrows() * out.ncols(),
            });
        }
        Ok(())
    }

    /// Grasp matrix `W` (eqs. 2, 4) at `pose` into `out` (`6 x 6` point, `6 x 12` rigid): the
    /// object's wrench about its centre of mass `[f; n]` from `F` (module doc).
    pub fn grasp_matrix(&self, pose: &Pose, out: &mut DMatrix<f64>) -> Result<()> {
        let k = self.grasp.per_hand(Dim::Space);
        self.check_out("W", out, 6, self.wrench_len())?;
        out.fill(0.0);
        for i in 0..self.hands.len() {
            let r = self.offset(pose, i);
            let c = i * k;
            let rx = skew(&r);
            for a in 0..3 {
                out[(a, c + a)] = 1.0;
                for b in 0..3 {
                    out[(3 + a, c + b)] = rx[(a, b)];
                }
                if self.grasp.has_moment() {
                    out[(3 + a, c + 3 + a)] = 1.0;
                }
            }
        }
        Ok(())
    }

    /// The left null vector of a two-hand point grasp's `W` (unit, `[r_1 x e; e]`
    /// normalised): the moment about the line through the hands that the grasp cannot apply;
    /// `None` for a rigid grasp or three or more hands (rank 6).
    pub fn uncontrolled(&self, pose: &Pose) -> Option<Vector6<f64>> {
        match self.grasp {
            GraspType::Rigid => None,
            GraspType::Point if self.hands.len() > 2 => None,
            GraspType::Point => {
                let e = pose.q * self.line.column(0).into_owned();
                let f = self.offset(pose, 0).cross(&e);
                let y = Vector6::new(f[0], f[1], f[2], e[0], e[1], e[2]);
                Some(y / y.norm())
            }
        }
    }

    /// The Moore-Penrose pseudo-inverse `W^+` (eq. 3; `2k x 6`) of `w` (which holds `W` at
    /// `pose`) into `out`: `W^T (W W^T)^-1` for a rigid grasp, `W^T (W W^T + y y^T)^-1` for a
    /// point grasp ([`SpatialObject::uncontrolled`]). `W W^+ = I` (rigid), `W W^+ W = W`.
    pub fn grasp_pinv(&self, pose: &Pose, w: &DMatrix<f64>, out: &mut DMatrix<f64>) -> Result<()> {
        let cols = self.wrench_len();
        self.check_out("W", w, 6, cols)?;
        self.check_out("W^+", out, cols, 6)?;
        let mut g = Matrix6::zeros();
        for a in 0..6 {
            for b in 0..6 {
                g[(a, b)] = (0..cols).map(|k| w[(a, k)] * w[(b, k)]).sum();
            }
        }
        if let Some(y) = self.uncontrolled(pose) {
            g += y * y.transpose();
        }
        let gi = g.try_inverse().ok_or_else(|| Error::Dimension {
            what: "W W^T (singular: the hands coincide)".into(),
            expected: 6,
            got: 5,
        })?;
        for k in 0..cols {
            for c in 0..6 {
                out[(k, c)] = (0..6).map(|a| w[(a, k)] * gi[(a, c)]).sum();
            }
        }
        Ok(())
    }

    /// Internal-wrench basis `B` (eq. 5; `2k x n_internal`, `W B = 0`) at `pose` into `out`,
    /// columns as [`GraspType::internal_names`] (module doc). `V_I = (B^T B)^-1 B^T F` is then
    /// in N and N m.
    pub fn internal_basis(&self, pose: &Pose, out: &mut DMatrix<f64>) -> Result<()> {
        let k = self.grasp.per_hand(Dim::Space);
        self.check_out("B", out, self.wrench_len(), self.n_internal())?;
        if let Some(l) = &self.linkage {
            l.basis(pose.q.to_rotation_matrix().matrix(), out);
            return Ok(());
        }
        out.fill(0.0);
        let frame = pose.q.to_rotation_matrix() * self.line;
        let (e, u, v) = (
            frame.column(0).into_owned(),
            frame.column(1).into_owned(),
            frame.column(2).into_owned(),
        );
        let mut put = |col: usize, hand: usize, off: usize, x: &Vector3<f64>| {
            for a in 0..3 {
                out[(hand * k + off + a, col)] = x[a];
            }
        };
        put(0, 0, 0, &e);
        put(0, 1, 0, &-e);
        if self.grasp == GraspType::Rigid {
            let d = self.offset(pose, 1) - self.offset(pose, 0);
            for (col, s) in [(1, u), (2, v)] {
                let n = d.cross(&s) * 0.5;
                put(col, 0, 0, &s);
                put(col, 1, 0, &-s);
                put(col, 0, 3, &n);
                put(col, 1, 3, &n);
            }
            for (col, s) in [(3, e), (4, u), (5, v)] {
                put(col, 0, 3, &s);
                put(col, 1, 3, &-s);
            }
        }
        Ok(())
    }

    /// The object's rotational inertia in the world at `pose`, `R I R^T` (kg m^2).
    pub fn world_inertia(&self, pose: &Pose) -> Matrix3<f64> {
        let r = pose.q.to_rotation_matrix();
        r * self.inertia * r.transpose()
    }

    /// The object's acceleration `[a; alpha]` (m/s^2, rad/s^2, world) under the hands' wrench
    /// about its centre of mass `l = W F` (`[f; n]`, N, N m) and gravity `g` (m/s^2), from its
    /// twist `[v; omega]`: Newton-Euler, `m a = f + m g`, `I_w alpha = n - omega x I_w omega`
    /// (eq. 2 in 3-D).
    pub fn acceleration(
        &self,
        pose: &Pose,
        twist: &Vector6<f64>,
        l: &Vector6<f64>,
        g: &Vector3<f64>,
    ) -> Vector6<f64> {
        let iw = self.world_inertia(pose);
        let w = Vector3::new(twist[3], twist[4], twist[5]);
        let f = Vector3::new(l[0], l[1], l[2]);
        let n = Vector3::new(l[3], l[4], l[5]);
        let a = f / self.mass + g;
        let rhs = n - w.cross(&(iw * w));
        let alpha = iw
            .cholesky()
            .map(|c| c.solve(&rhs))
            .unwrap_or_else(Vector3::zeros);
        Vector6::new(a[0], a[1], a[2], alpha[0], alpha[1], alpha[2])
    }

    /// Kinetic energy `m |v|^2 / 2 + omega^T I_w omega / 2` (J) at `pose` with twist `[v;
    /// omega]`.
    pub fn kinetic_energy(&self, pose: &Pose, twist: &Vector6<f64>) -> f64 {
        let v = Vector3::new(twist[0], twist[1], twist[2]);
        let w = Vector3::new(twist[3], twist[4], twist[5]);
        0.5 * self.mass * v.norm_squared() + 0.5 * w.dot(&(self.world_inertia(pose) * w))
    }
}

/// `[c]x`: the cross-product matrix of `c` (`[c]x b = c x b`).
fn skew(c: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -c[2], c[1], c[2], 0.0, -c[0], -c[1], c[0], 0.0)
}

/// The attitude after `dt` (s) at the constant world angular velocity `omega` (rad/s): `q <-
/// exp(omega dt / 2) q`, renormalised (module doc).
pub fn integrate_attitude(
    q: &UnitQuaternion<f64>,
    omega: &Vector3<f64>,
    dt: f64,
) -> UnitQuaternion<f64> {
    // the product of unit quaternions drifts off the unit sphere by round-off (2.5e-12 after
    // 1e5 steps, measured); one renormalisation per step keeps it at 1e-16
    UnitQuaternion::new_normalize((UnitQuaternion::from_scaled_axis(omega * dt) * q).into_inner())
}

/// The time derivative of the attitude quaternion at world angular velocity `omega`, `q_dot =
/// [0; omega] q / 2` (per second, as a plain quaternion).
pub fn attitude_rate(q: &UnitQuaternion<f64>, omega: &Vector3<f64>) -> Quaternion<f64> {
    Quaternion::from_imag(*omega) * q.into_inner() * 0.5
}

/// The orientation error of `q` against the desired `q_d`: the rotation vector (rad, world)
/// of `q_d q^-1` on the shortest path (angle in `[0, pi]`), so that a rotation by it about the
/// world axes takes `q` to `q_d`. For small errors it is `2 vec(q_d q^-1)` to first order.
pub fn orientation_error(q_d: &UnitQuaternion<f64>, q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let mut e = (q_d * q.inverse()).into_inner();
    if e.w < 0.0 {
        e = -e; // the same rotation, the short way
    }
    UnitQuaternion::from_quaternion(e).scaled_axis()
}
