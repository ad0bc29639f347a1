//! The quantities both 3-D controllers share, evaluated once per period at the measured state
//! ([`SpatialKinematics::update`]; conventions of [`crate::spatial_control`]).
//!
//! Shared per period ([`SpatialKinematics::update`]): per arm `J`, `J_dot q_dot`, `J_dot`, `M`,
//! `h`, the passive forces, the decomposition (eqs. 7, 9; [`Decomposition::for_hand`]), the
//! manipulability `w` of the task rows with its gradient and `H_w q_dot` (the gradient's central
//! difference along `q_dot`); for the object `W`, `W^+`, `B`, `(B^T B)^-1` at the measured pose
//! and `J_o = W^T`, `J_o_dot V = [omega x (omega x r_i); 0]`. The torques of both controllers
//! are then ([`SpatialKinematics::assemble`])
//!
//! ```text
//! tau_i = M_i [R(JR)^-1 (p_dd_i - J_dot q_dot_i) + N(ZN)^-1 (n_dd_i - Z_dot q_dot_i)] + h_i
//!         - tau_passive,i + J_i^T F_cmd,i
//! ```

use nalgebra::{DMatrix, Matrix3, Vector3, Vector6};

use crate::decompose::{self, Decomposition};
use crate::error::{check_finite, check_len, Error, Result};
use crate::geometry::{Dim, GraspType};
use crate::model::{SingularOptions, MAX_LINKS};
use crate::signals::SpatialMeasurement;
use crate::spatial::{SpatialArm, SpatialTerms, SpatialWork};
use crate::spatial_object::{orientation_error, Pose, SpatialObject, MAX_HANDS};
use crate::spatial_plant::SpatialScene;
use crate::trajectory::SpatialRef;

/// The most internal components (rigid grasps of [`MAX_HANDS`] hands: `6 MAX_HANDS - 6`).
pub const MAX_INTERNAL: usize = 6 * MAX_HANDS - 6;

/// Shared kinematic and dynamic quantities at the measured state (module doc).
#[derive(Debug, Clone)]
pub struct SpatialKinematics {
    arms: Vec<SpatialArm>,
    /// The object with its pads (the scene's composite body).
    pub body: SpatialObject,
    /// The composite's centre of mass in the object frame, m.
    pub com: Vector3<f64>,
    /// Each pad's orientation in the object frame.
    pub pad_rot: Vec<Matrix3<f64>>,
    /// Each hand's grasp stiffness `(k_lin, k_rot)` (N/m, N m/rad).
    pub stiffness: Vec<(f64, f64)>,
    /// Gravity, m/s^2.
    pub gravity: Vector3<f64>,
    singular: SingularOptions,
    /// Joints per arm.
    pub ns: Vec<usize>,
    /// Task rows per arm (3 point, 6 rigid).
    pub m: usize,
    /// Internal components (two arms: 1 point, 6 rigid; more: the linkage's).
    pub nb: usize,
    ws: Vec<SpatialWork>,
    /// Per arm: hand pose, `J` (6 x n), `J_dot q_dot`, `M`, `h`.
    pub terms: Vec<SpatialTerms>,
    jd6: Vec<DMatrix<f64>>,
    jt: Vec<DMatrix<f64>>,
    jdt: Vec<DMatrix<f64>>,
    /// Per arm passive forces.
    pub passive: Vec<Vec<f64>>,
    /// Per arm decomposition of the task rows.
    pub dec: Vec<Decomposition>,
    /// Per arm manipulability.
    pub w: Vec<f64>,
    grad: Vec<Vec<f64>>,
    hq: Vec<Vec<f64>>,
    /// `B^T B` and its inverse's scratch beyond six components (three or more arms).
    btb_big: DMatrix<f64>,
    gtmp: Vec<f64>,
    qtmp: Vec<f64>,
    /// The composite's pose (centre of mass) at the measurement.
    pub pose: Pose,
    /// Its twist `[v; omega]` (of the centre of mass).
    pub twist: Vector6<f64>,
    /// `W` (`6 x k m`, `k` arms).
    pub wm: DMatrix<f64>,
    /// `W^+` (`k m x 6`).
    pub wpinv: DMatrix<f64>,
    /// `B` (`k m x nb`).
    pub b: DMatrix<f64>,
    /// `(B^T B)^-1`.
    pub btb_inv: DMatrix<f64>,
    /// Stacked hand task velocities `J q_dot` (`k m`).
    pub pdot: Vec<f64>,
    /// Stacked `J_dot q_dot` (`k m`).
    pub jdqd: Vec<f64>,
}

/// The composite's centre-of-mass pose and twist from the object frame's, `com` in the object
/// frame: `p_c = p + R c`, `v_c = v + omega x R c`.
fn to_com(pose: &Pose, twist: &Vector6<f64>, com: &Vector3<f64>) -> (Pose, Vector6<f64>) {
    let c = pose.q * com;
    let w = Vector3::new(twist[3], twist[4], twist[5]);
    let v = Vector3::new(twist[0], twist[1], twist[2]) + w.cross(&c);
    (
        Pose {
            p: pose.p + c,
            q: pose.q,
        },
        Vector6::new(v[0], v[1], v[2], w[0], w[1], w[2]),
    )
}

impl SpatialKinematics {
    /// Workspace for `scene` (the controller's model of the plant).
    pub fn new(scene: &SpatialScene, singular: SingularOptions) -> SpatialKinematics {
        let grasp = scene.body.grasp;
        let m = grasp.per_hand(Dim::Space);
        let nb = scene.body.n_internal();
        let arms = scene.arms.clone();
        let ns: Vec<usize> = arms.iter().map(|a| a.n()).collect();
        let z2 = |r: usize| ns.iter().map(|n| DMatrix::zeros(r, *n)).collect();
        let v2 = || ns.iter().map(|n| vec![0.0; *n]).collect();
        let k = scene.body.wrench_len();
        SpatialKinematics {
            ws: arms.iter().map(|a| a.work()).collect(),
            terms: arms.iter().map(|a| a.terms_buffer()).collect(),
            jd6: z2(6),
            jt: z2(m),
            jdt: z2(m),
            passive: v2(),
            dec: (0..ns.len())
                .map(|i| {
                    Decomposition::for_hand(
                        grasp,
                        Dim::Space,
                        ns[i],
                        arms[i].characteristic_length(),
                    )
                })
                .collect(),
            w: vec![0.0; ns.len()],
            grad: v2(),
            hq: v2(),
            btb_big: DMatrix::zeros(if nb > 6 { nb } else { 0 }, if nb > 6 { nb } else { 0 }),
            gtmp: vec![0.0; MAX_LINKS],
            qtmp: vec![0.0; MAX_LINKS],
            pose: Pose::identity(),
            twist: Vector6::zeros(),
            wm: DMatrix::zeros(6, k),
            wpinv: DMatrix::zeros(k, 6),
            b: DMatrix::zeros(k, nb),
            btb_inv: DMatrix::zeros(nb, nb),
            pdot: vec![0.0; k],
            jdqd: vec![0.0; k],
            body: scene.body.clone(),
            com: scene.com,
            pad_rot: scene.pad_rot.clone(),
            stiffness: scene
                .compliance
                .iter()
                .map(|c| (c.k_lin, c.k_rot))
                .collect(),
            gravity: scene.gravity,
            singular,
            ns,
            m,
            nb,
            arms,
        }
    }

    /// Total joints.
    pub fn n_total(&self) -> usize {
        self.ns.iter().sum()
    }

    /// Number of arms.
    pub fn arms(&self) -> usize {
        self.ns.len()
    }

    /// Null-space coordinates of all arms, `r_1 + r_2 + ...`.
    pub fn r_total(&self) -> usize {
        (0..self.ns.len()).map(|i| self.r(i)).sum()
    }

    /// Redundancy `n_i - m` of arm `i` (0 when the arm has fewer joints than task rows).
    pub fn r(&self, i: usize) -> usize {
        self.ns[i].saturating_sub(self.m)
    }

    /// Offset of arm `i` in stacked joint vectors.
    pub fn off(&self, i: usize) -> usize {
        self.ns[..i].iter().sum()
    }

    /// The axis of object motion a two-hand point grasp leaves uncontrolled (unit, world: the
    /// line through the hands) at the measured pose; `None` for a rigid grasp or three or more
    /// hands.
    pub fn uncontrolled(&self) -> Option<Vector3<f64>> {
        match self.body.grasp {
            GraspType::Rigid => None,
            GraspType::Point if self.body.n_hands() > 2 => None,
            GraspType::Point => {
                let e = self.pose.q * self.body.line_frame().column(0).into_owned();
                Some(e)
            }
        }
    }

    fn check(&self, meas: &SpatialMeasurement) -> Result<()> {
        let n = self.n_total();
        check_len("q", &meas.q, n)?;
        check_len("qd", &meas.qd, n)?;
        check_len("wrench", &meas.f, self.body.wrench_len())?;
        check_finite("q", &meas.q)?;
        check_finite("qd", &meas.qd)?;
        check_finite("wrench", &meas.f)?;
        let pose = [
            meas.pose.p[0],
            meas.pose.p[1],
            meas.pose.p[2],
            meas.pose.q.w,
            meas.pose.q.i,
            meas.pose.q.j,
            meas.pose.q.k,
        ];
        check_finite("object pose", &pose)?;
        check_finite("object twist", meas.twist.as_slice())?;
        if !meas.t.is_finite() {
            return Err(Error::NonFinite {
                what: "t".into(),
                index: 0,
            });
        }
        Ok(())
    }

    /// Evaluate every shared quantity at `meas` (module doc), after checking its sizes and
    /// values.
    pub fn update(&mut self, meas: &SpatialMeasurement, kappa: f64) -> Result<()> {
        self.check(meas)?;
        let m = self.m;
        for i in 0..self.ns.len() {
            let (o, n) = (self.off(i), self.ns[i]);
            let (q, qd) = (&meas.q[o..o + n], &meas.qd[o..o + n]);
            let arm = &self.arms[i];
            arm.terms(q, qd, &mut self.ws[i], &mut self.terms[i])?;
            arm.jacobian_dot(q, qd, &mut self.ws[i], &mut self.jd6[i])?;
            arm.passive(q, qd, &mut self.passive[i])?;
            let t = &self.terms[i];
            for r in 0..m {
                for c in 0..n {
                    self.jt[i][(r, c)] = t.jac[(r, c)];
                    self.jdt[i][(r, c)] = self.jd6[i][(r, c)];
                }
                self.pdot[i * m + r] = (0..n).map(|c| t.jac[(r, c)] * qd[c]).sum();
                self.jdqd[i * m + r] = t.jdot_qdot[r];
            }
            if n >= m {
                self.dec[i].compute(&self.jt[i], &self.jdt[i], &self.singular);
            }
            self.w[i] = arm.manipulability(q, m, &mut self.ws[i], Some(&mut self.grad[i]))?;
            // H_w q_dot: the gradient's central difference along q_dot (only needed when the
            // null motion is on and the arm is redundant)
            self.hq[i].fill(0.0);
            let speed = qd.iter().map(|x| x * x).sum::<f64>().sqrt();
            if kappa != 0.0 && self.r(i) > 0 && speed > 0.0 {
                let h = 1e-6 / speed.max(1.0);
                for sign in [1.0, -1.0] {
                    for c in 0..n {
                        self.qtmp[c] = q[c] + sign * h * qd[c];
                    }
                    arm.manipulability(
                        &self.qtmp[..n],
                        m,
                        &mut self.ws[i],
                        Some(&mut self.gtmp[..n]),
                    )?;
                    for c in 0..n {
                        self.hq[i][c] += sign * self.gtmp[c] / (2.0 * h);
                    }
                }
            }
        }
        (self.pose, self.twist) = to_com(&meas.pose, &meas.twist, &self.com);
        self.body.grasp_matrix(&self.pose, &mut self.wm)?;
        self.body
            .grasp_pinv(&self.pose, &self.wm, &mut self.wpinv)?;
        self.body.internal_basis(&self.pose, &mut self.b)?;
        let nb = self.nb;
        let rows = self.b.nrows();
        if nb > 6 {
            // three or more arms: B^T B in full (the linkage's columns are not orthogonal)
            for r in 0..nb {
                for c in 0..nb {
                    self.btb_big[(r, c)] = (0..rows).map(|k| self.b[(k, r)] * self.b[(k, c)]).sum();
                }
            }
            let lu = self.btb_big.clone_owned().lu();
            let ok = lu.try_inverse_to(&mut self.btb_inv);
            if !ok {
                return Err(Error::Dimension {
                    what: "B^T B (singular)".into(),
                    expected: nb,
                    got: 0,
                });
            }
            return Ok(());
        }
        // B^T B (its columns are mutually orthogonal, so it is diagonal; inverted in full all
        // the same)
        let mut btb = [[0.0; 6]; 6];
        for (r, row) in btb.iter_mut().enumerate().take(nb) {
            for (c, x) in row.iter_mut().enumerate().take(nb) {
                *x = (0..rows).map(|k| self.b[(k, r)] * self.b[(k, c)]).sum();
            }
        }
        let full = nalgebra::Matrix6::from_fn(|r, c| {
            if r < nb && c < nb {
                btb[r][c]
            } else if r == c {
                1.0
            } else {
                0.0
            }
        });
        let inv = full.try_inverse().ok_or_else(|| Error::Dimension {
            what: "B^T B (singular: the hands coincide)".into(),
            expected: nb,
            got: 0,
        })?;
        for r in 0..nb {
            for c in 0..nb {
                self.btb_inv[(r, c)] = inv[(r, c)];
            }
        }
        Ok(())
    }

    /// `out = (B^T B)^-1 B^T x` (`nb`) for `x` (`k m`): the internal coordinates of `x`
    /// (`V_I` for `x = F`).
    pub fn internal_coords(&self, x: &[f64], out: &mut [f64]) {
        let nb = self.nb;
        let mut btx = [0.0; MAX_INTERNAL];
        for (c, v) in btx.iter_mut().enumerate().take(nb) {
            *v = (0..x.len()).map(|k| self.b[(k, c)] * x[k]).sum();
        }
        for (r, o) in out.iter_mut().enumerate().take(nb) {
            *o = (0..nb).map(|c| self.btb_inv[(r, c)] * btx[c]).sum();
        }
    }

    /// `out = B^T x` (`nb`).
    pub fn b_transpose(&self, x: &[f64], out: &mut [f64]) {
        for (c, o) in out.iter_mut().enumerate().take(self.nb) {
            *o = (0..x.len()).map(|k| self.b[(k, c)] * x[k]).sum();
        }
    }

    /// `out = B y` (`2m`) for `y` (`nb`).
    pub fn b_times(&self, y: &[f64], out: &mut [f64]) {
        for (k, o) in out.iter_mut().enumerate() {
            *o = (0..self.nb).map(|c| self.b[(k, c)] * y[c]).sum();
        }
    }

    /// The hands' task acceleration of an object acceleration `acc` (`[a; alpha]` of the
    /// centre of mass): `J_o acc + J_o_dot V` (`2m`) at the measured twist `V`, into `out`.
    /// `J_o = W^T`: `v_i = v + omega x r_i` (and `omega_i = omega`), so `J_o_dot V = [omega x
    /// (omega x r_i); 0]`.
    pub fn hand_acc(&self, acc: &Vector6<f64>, out: &mut [f64]) {
        let w = Vector3::new(self.twist[3], self.twist[4], self.twist[5]);
        let a = Vector3::new(acc[0], acc[1], acc[2]);
        let al = Vector3::new(acc[3], acc[4], acc[5]);
        let m = self.m;
        for i in 0..self.ns.len() {
            let r = &self.body.offset(&self.pose, i);
            let lin = a + al.cross(r) + w.cross(&w.cross(r));
            for c in 0..3 {
                out[i * m + c] = lin[c];
                if self.body.grasp.has_moment() {
                    out[i * m + 3 + c] = al[c];
                }
            }
        }
    }

    /// The hands' task velocities of an object twist `v` (of the centre of mass): `J_o v`.
    pub fn hand_vel(&self, v: &Vector6<f64>, out: &mut [f64]) {
        let lin = Vector3::new(v[0], v[1], v[2]);
        let w = Vector3::new(v[3], v[4], v[5]);
        let m = self.m;
        for i in 0..self.ns.len() {
            let r = &self.body.offset(&self.pose, i);
            let l = lin + w.cross(r);
            for c in 0..3 {
                out[i * m + c] = l[c];
                if self.body.grasp.has_moment() {
                    out[i * m + 3 + c] = w[c];
                }
            }
        }
    }

    /// Null terms (module doc) stacked over the arms: `n_dot`, `n_dot_d`, `n_dd_d`.
    pub fn null_terms(
        &self,
        qd: &[f64],
        kappa: f64,
        n_dot: &mut [f64],
        n_dot_d: &mut [f64],
        ndd_d: &mut [f64],
    ) {
        decompose::null_terms(
            &self.dec,
            qd,
            |i| &self.grad[i][..],
            |i| &self.hq[i][..],
            kappa,
            n_dot,
            n_dot_d,
            ndd_d,
        );
    }

    /// The torques of the common frame (module doc) from the task accelerations `pdd` (`2m`),
    /// null accelerations `nn` and the wrench `f_cmd` (`2m`, on the object) into `tau`.
    pub fn assemble(&self, qd: &[f64], pdd: &[f64], nn: &[f64], f_cmd: &[f64], tau: &mut [f64]) {
        let k = self.ns.len();
        let mut base = [[0.0; MAX_LINKS]; MAX_HANDS];
        for (i, b) in base.iter_mut().enumerate().take(k) {
            for (a, x) in b.iter_mut().enumerate().take(self.ns[i]) {
                *x = self.terms[i].bias[a] - self.passive[i][a];
            }
        }
        let arm = |i: usize| {
            (
                &base[i][..self.ns[i]],
                &self.terms[i].mass,
                &self.terms[i].jac,
            )
        };
        let arms: [_; MAX_HANDS] = std::array::from_fn(|i| arm(i.min(k - 1)));
        decompose::torques(&self.dec, qd, pdd, &self.jdqd, nn, f_cmd, &arms[..k], tau);
    }

    /// The wrench on the object (about its centre of mass, world) that gives it the
    /// acceleration `acc` at twist `twist` against gravity (eq. 2): `[m (a - g); I_w alpha +
    /// omega x I_w omega]`, `I_w` at the measured pose.
    pub fn load(&self, acc: &Vector6<f64>, twist: &Vector6<f64>) -> [f64; 6] {
        let iw = self.body.world_inertia(&self.pose);
        let w = Vector3::new(twist[3], twist[4], twist[5]);
        let al = Vector3::new(acc[3], acc[4], acc[5]);
        let f = (Vector3::new(acc[0], acc[1], acc[2]) - self.gravity) * self.body.mass;
        let n = iw * al + w.cross(&(iw * w));
        [f[0], f[1], f[2], n[0], n[1], n[2]]
    }

    /// The object frame's pose error `[p_d - p; log(q_d q^-1)]` (m; rad, world) of `meas`
    /// against `rf`.
    pub fn pose_error(meas: &SpatialMeasurement, rf: &SpatialRef) -> [f64; 6] {
        let ep = rf.pose.p - meas.pose.p;
        let eo = orientation_error(&rf.pose.q, &meas.pose.q);
        [ep[0], ep[1], ep[2], eo[0], eo[1], eo[2]]
    }

    /// The desired pose, twist and twist rate of the centre of mass from the object frame's
    /// reference (`a_c = a + alpha x c + omega x (omega x c)`).
    pub fn reference_at_com(&self, rf: &SpatialRef) -> (Pose, Vector6<f64>, Vector6<f64>) {
        let (pose, tw) = to_com(&rf.pose, &rf.twist, &self.com);
        let c = rf.pose.q * self.com;
        let w = Vector3::new(rf.twist[3], rf.twist[4], rf.twist[5]);
        let al = Vector3::new(rf.acc[3], rf.acc[4], rf.acc[5]);
        let a =
            Vector3::new(rf.acc[0], rf.acc[1], rf.acc[2]) + al.cross(&c) + w.cross(&w.cross(&c));
        (
            pose,
            tw,
            Vector6::new(a[0], a[1], a[2], al[0], al[1], al[2]),
        )
    }
}
