//! The paper's two controllers behind one [`Controller`] trait, and what they share.
//!
//! Sign convention (once for all controllers): `F` is the stacked force (and, rigid grasp,
//! moment) the arms apply **on the object**, so eq. (1) reads `tau = M q_dd + h + J^T F`.
//!
//! Each control period the plant gives a [`Measurement`] (`q, q_dot` of both arms stacked,
//! `phi, phi_dot` of the object, the wrist-sensor forces `F`, time) and the controller writes
//! the stacked joint torques and fills [`Diagnostics`]. A step allocates nothing: all storage
//! lives in [`Kinematics`] and the controller structs, sized once from the model.
//!
//! [`Kinematics::update`] evaluates, at the measured state, everything both controllers use:
//! per arm `J, J_dot, M, h` (with the tip point mass `pad_mass`, the pad the arm carries),
//! the decomposition `R (J R)^-1, N (Z N)^-1, Z, Z_dot` (eqs. 7, 9), `w, grad w, H_w`; for the
//! object `W, W^+, B, (B^T B)^-1, B_perp, J_o, J_o_dot` at the measured orientation.
//! [`Kinematics::assemble`] turns a task acceleration `p_dd` (stacked, `2m`), a null
//! acceleration (stacked, `r_1 + r_2`) and a contact force `F_cmd` into
//! `tau_i = M_i [R(JR)^-1 (p_dd_i - J_dot q_dot_i) + N(ZN)^-1 (n_dd_i - Z_dot q_dot_i)] + h_i
//! + J_i^T F_cmd_i`, the common frame of eqs. (11), (12) and (17).

pub mod impedance;
pub mod rac;

use nalgebra::{DMatrix, Matrix3};

use crate::arm::{Arm, ArmEval};
use crate::decompose::{self, Decomposition};
use crate::error::Result;
use crate::geometry::{Dim, GraspType};
use std::sync::Arc;

use crate::model::{ContactParams, ControllerParams, Model, Scenario, SingularOptions, MAX_LINKS};
use crate::object::Object;
/// The controller trait (the loop's, of both dimensions: [`crate::signals::Controller`]).
pub use crate::signals::Controller;
use crate::signals::{Diagnostics, Measurement};
use crate::spatial_object::MAX_HANDS;
use crate::trajectory::{ForceProfile, ObjectPath, ObjectRef};

pub use impedance::Impedance;
pub use rac::Rac;

/// Build the controller a scenario names.
pub fn from_scenario(s: &Scenario) -> Box<dyn Controller + Send + Sync> {
    match &s.controller {
        ControllerParams::Rac(g) => Box::new(Rac::new(s, g.clone())),
        ControllerParams::Impedance(g) => Box::new(Impedance::new(s, g.clone())),
    }
}

/// Shared kinematic and dynamic quantities at the measured state (see the module docs).
#[derive(Debug, Clone)]
pub struct Kinematics {
    /// The arms, in the model's order.
    pub arms: Vec<Arm>,
    /// The object.
    pub obj: Object,
    /// The contact of the controller's model (shared with it: the pad mass the arms carry, kg;
    /// the stiffnesses of [`Kinematics::k_contact`]).
    pub contact: Arc<ContactParams>,
    /// Singularity options.
    pub singular: SingularOptions,
    /// Joints per arm.
    pub ns: Vec<usize>,
    /// The grasp, from which every size below follows.
    pub grasp: GraspType,
    /// Task rows per arm (`grasp.per_hand(Dim::Plane)`: 2 point, 3 rigid).
    pub m: usize,
    /// Internal-force components ([`Object::n_internal`]: two arms 1 point, 3 rigid).
    pub nb: usize,
    /// Per arm `J`, `J_dot`, `M`, `h` (with the pad mass), `w`, `grad w`, `H_w`.
    pub ev: Vec<ArmEval>,
    /// Per arm decomposition.
    pub dec: Vec<Decomposition>,
    /// `W` (`3 x 2m`; `2m` stands for the arms times `m` throughout).
    pub wm: DMatrix<f64>,
    /// `W^+` (`2m x 3`).
    pub wpinv: DMatrix<f64>,
    /// `B` (`2m x nb`).
    pub b: DMatrix<f64>,
    /// `(B^T B)^-1` (`nb x nb`).
    pub btb_inv: DMatrix<f64>,
    /// `B_perp` (`2m x 3`).
    pub bperp: DMatrix<f64>,
    /// `J_o` (`2m x 3`).
    pub jo: DMatrix<f64>,
    /// `J_o_dot` (`2m x 3`).
    pub jod: DMatrix<f64>,
    /// Stacked tip task coordinates `p` (`2m`: x, y (, angle) per arm).
    pub p: Vec<f64>,
    /// Stacked `p_dot = J q_dot`.
    pub pdot: Vec<f64>,
    /// Stacked `J_dot q_dot`.
    pub jdqd: Vec<f64>,
    /// Rigid grasp: `C B` (`2m x nb`), `C` the contacts' compliance in the world frame at the
    /// measured orientation (per hand `nu nu^T / K_stiff + t t^T / K_shear` and `1 / K_rot`;
    /// m/N, rad/(N m)). Zero for the point grasp (not used there).
    pub cb: DMatrix<f64>,
    /// Rigid grasp: `B^T C B` (`nb x nb`).
    pub btcb: DMatrix<f64>,
    /// Rigid grasp: `(B^T C B)^-1` (`nb x nb`).
    pub btcb_inv: DMatrix<f64>,
}

impl Kinematics {
    /// Workspace sized for `model`, with singularity options `singular`.
    pub fn new(model: &Model, singular: SingularOptions) -> Kinematics {
        let arms: Vec<Arm> = model.arms.iter().map(|a| Arm::new(a.clone())).collect();
        let obj = Object::new(model.object.clone());
        let grasp = obj.params.grasp;
        let (m, nb) = (grasp.per_hand(Dim::Plane), obj.n_internal());
        let ns: Vec<usize> = arms.iter().map(|a| a.n()).collect();
        let rows = obj.wrench_len();
        Kinematics {
            contact: model.contact.clone(),
            singular,
            grasp,
            m,
            nb,
            ev: ns.iter().map(|&n| ArmEval::new(n, m, true)).collect(),
            dec: arms
                .iter()
                .map(|a| Decomposition::for_arm(grasp, a))
                .collect(),
            ns,
            wm: DMatrix::zeros(3, rows),
            wpinv: DMatrix::zeros(rows, 3),
            b: DMatrix::zeros(rows, nb),
            btb_inv: DMatrix::zeros(nb, nb),
            bperp: DMatrix::zeros(rows, 3),
            jo: DMatrix::zeros(rows, 3),
            jod: DMatrix::zeros(rows, 3),
            p: vec![0.0; rows],
            pdot: vec![0.0; rows],
            jdqd: vec![0.0; rows],
            cb: DMatrix::zeros(rows, nb),
            btcb: DMatrix::zeros(nb, nb),
            btcb_inv: DMatrix::zeros(nb, nb),
            arms,
            obj,
        }
    }

    /// Total joints `n_1 + n_2 + ...`.
    pub fn n_total(&self) -> usize {
        self.ns.iter().sum()
    }

    /// Number of arms.
    pub fn hands(&self) -> usize {
        self.arms.len()
    }

    /// Rows of the stacked task and contact vectors (`p`, `F`): the arms times `m`.
    pub fn rows(&self) -> usize {
        self.arms.len() * self.m
    }

    /// Each arm's manipulability `w` at the last update (m^2; the first [`Kinematics::hands`]
    /// entries, the rest 0).
    pub fn manipulabilities(&self) -> [f64; MAX_HANDS] {
        let mut w = [0.0; MAX_HANDS];
        for (i, e) in self.ev.iter().enumerate() {
            w[i] = e.w;
        }
        w
    }

    /// Redundancy of arm `i`.
    pub fn r(&self, i: usize) -> usize {
        self.ns[i] - self.m
    }

    /// Offset of arm `i` in stacked joint vectors.
    pub fn off(&self, i: usize) -> usize {
        self.ns[..i].iter().sum()
    }

    /// Evaluate every shared quantity at `meas` (sizes already validated).
    pub fn update(&mut self, meas: &Measurement) {
        let m = self.m;
        for i in 0..self.hands() {
            let o = self.off(i);
            let n = self.ns[i];
            let q = &meas.q[o..o + n];
            let qd = &meas.qd[o..o + n];
            let ev = &mut self.ev[i];
            self.arms[i].evaluate(q, qd, self.contact.pad_mass, ev);
            self.dec[i].compute(&ev.j, &ev.jd, &self.singular);
            for r in 0..m {
                self.p[i * m + r] = ev.tip[r];
                let mut s = 0.0;
                for k in 0..n {
                    s += ev.j[(r, k)] * qd[k];
                }
                self.pdot[i * m + r] = s;
                self.jdqd[i * m + r] = if r < 2 { ev.jdqd[r] } else { 0.0 };
            }
        }
        let th = meas.pose[2];
        self.obj.grasp_matrix_into(th, &mut self.wm);
        self.obj.grasp_pinv_into(&self.wm, &mut self.wpinv);
        self.obj.internal_basis_into(th, &mut self.b);
        self.obj.complement_basis_into(&self.wm, &mut self.bperp);
        self.obj.contact_jacobian_into(th, &mut self.jo);
        self.obj
            .contact_jacobian_dot_into(th, meas.twist[2], &mut self.jod);
        match (self.grasp, self.hands()) {
            (GraspType::Point, 2) => {
                let mut s = 0.0;
                for k in 0..2 * m {
                    s += self.b[(k, 0)] * self.b[(k, 0)];
                }
                self.btb_inv[(0, 0)] = 1.0 / s;
            }
            (GraspType::Rigid, 2) => {
                let g = gram3(&self.b, &self.b);
                copy3(&inverse3(&g), &mut self.btb_inv);
                self.compliance_terms(th);
            }
            (grasp, _) => {
                // three or more arms: the linkage's columns are not orthogonal
                inverse_gram(&self.b, &self.b, &mut self.btb_inv);
                if grasp == GraspType::Rigid {
                    self.compliance_terms(th);
                }
            }
        }
    }

    /// Contact stiffnesses of the controller's model `[K_stiff, K_shear, K_rot]` (normal and
    /// tangent N/m, rotation N m/rad).
    pub fn k_contact(&self) -> [f64; 3] {
        let c = &self.contact;
        [c.k_stiff, c.k_shear, c.k_rot]
    }

    /// Rigid grasp: `C B`, `B^T C B` and its inverse at orientation `theta` (rad).
    fn compliance_terms(&mut self, theta: f64) {
        let [kn, kt, kr] = self.k_contact();
        for i in 0..self.hands() {
            let nu = self.obj.contact_normal(i, theta);
            let tg = [-nu[1], nu[0]];
            let cxy = |a: usize, b: usize| nu[a] * nu[b] / kn + tg[a] * tg[b] / kt;
            for c in 0..self.nb {
                let (bx, by) = (self.b[(3 * i, c)], self.b[(3 * i + 1, c)]);
                self.cb[(3 * i, c)] = cxy(0, 0) * bx + cxy(0, 1) * by;
                self.cb[(3 * i + 1, c)] = cxy(1, 0) * bx + cxy(1, 1) * by;
                self.cb[(3 * i + 2, c)] = self.b[(3 * i + 2, c)] / kr;
            }
        }
        if self.hands() == 2 {
            let g = gram3(&self.b, &self.cb);
            copy3(&g, &mut self.btcb);
            copy3(&inverse3(&g), &mut self.btcb_inv);
        } else {
            gram_into(&self.b, &self.cb, &mut self.btcb);
            inverse_gram(&self.b, &self.cb, &mut self.btcb_inv);
        }
    }

    /// Compliance-weighted internal force `(B^T C B)^-1 B^T C F` into `out` (`nb`, N and N m):
    /// the internal force the contacts' deflection along `B` says, `(B^T C B)^-1 B^T x` for
    /// `x = C F`. Equals `V_I` for a purely internal `F = B V_I`; a load on the object
    /// (`F` with a part in `range(W^T)`) shifts it, since `B^T C W^T != 0`. Fed back, its
    /// closed-loop contact stiffness `K_c + K_fp B (B^T C B)^-1 B^T` is symmetric, where that of
    /// `V_I` (`(I + K_fp B (B^T B)^-1 B^T) K_c`) is not when `K_c` mixes N/m and N m/rad
    /// (docs/equations.md, change 4). Point grasp: `V_I` itself (the two coincide there).
    pub fn internal_force_weighted(&self, f: &[f64], out: &mut [f64]) {
        if !self.grasp.has_moment() {
            self.internal_force(f, out);
            return;
        }
        self.coefficients(&self.cb, &self.btcb_inv, f, out);
    }

    /// A force error `df` (`nb`, N and N m) as the impedance's internal subspace should see it:
    /// `K_stiff (B^T B)^-1 (B^T C B) df`, the deflection along `B` that `df` makes, in the
    /// normal contact's force units. Each component then meets the stiffness of the normal
    /// contact (bending's `K_rot` is `K_stiff a^2` by default: seen raw it is 100x softer and
    /// settles 100x slower; docs/equations.md, change 5). Point grasp: `df` itself.
    pub fn force_error_weighted(&self, df: &[f64], out: &mut [f64]) {
        if !self.grasp.has_moment() {
            out[..self.nb].copy_from_slice(&df[..self.nb]);
            return;
        }
        let nb = self.nb;
        let mut t = [0.0; NB_MAX];
        for (r, v) in t[..nb].iter_mut().enumerate() {
            *v = (0..nb).map(|c| self.btcb[(r, c)] * df[c]).sum();
        }
        for r in 0..nb {
            out[r] =
                self.contact.k_stiff * (0..nb).map(|c| self.btb_inv[(r, c)] * t[c]).sum::<f64>();
        }
    }

    /// Measured internal force `V_I = (B^T B)^-1 B^T F` into `out` (`nb`).
    pub fn internal_force(&self, f: &[f64], out: &mut [f64]) {
        self.coefficients(&self.b, &self.btb_inv, f, out);
    }

    /// `out = G X^T f` (`nb`) for `X` (`2m x nb`) and `G` (`nb x nb`): `V_I` with `(B, (B^T
    /// B)^-1)`, its compliance-weighted form with `(C B, (B^T C B)^-1)`.
    fn coefficients(&self, x: &DMatrix<f64>, g: &DMatrix<f64>, f: &[f64], out: &mut [f64]) {
        let mut xtf = [0.0; NB_MAX];
        for c in 0..self.nb {
            for k in 0..self.rows() {
                xtf[c] += x[(k, c)] * f[k];
            }
        }
        for r in 0..self.nb {
            let mut s = 0.0;
            for c in 0..self.nb {
                s += g[(r, c)] * xtf[c];
            }
            out[r] = s;
        }
    }

    /// `out = B (B^T B)^-1 B^T v` (`2m`), the projection onto the internal-force directions.
    pub fn project_internal(&self, v: &[f64], out: &mut [f64]) {
        let mut coef = [0.0; NB_MAX];
        self.internal_force(v, &mut coef);
        for k in 0..self.rows() {
            let mut s = 0.0;
            for c in 0..self.nb {
                s += self.b[(k, c)] * coef[c];
            }
            out[k] = s;
        }
    }

    /// Null velocities `n_dot = Z q_dot`, desired `kappa Z grad w` and the feedforward
    /// `n_dd_d = kappa (Z_dot grad w + Z H_w q_dot)` (stacked, `r_1 + r_2`).
    pub fn null_terms(
        &self,
        qd: &[f64],
        kappa: f64,
        n_dot: &mut [f64],
        n_dot_d: &mut [f64],
        ndd_d: &mut [f64],
    ) {
        let nh = self.hands();
        let mut hq = [[0.0; MAX_LINKS]; MAX_HANDS];
        for (i, hq) in hq[..nh].iter_mut().enumerate() {
            let (o, n) = (self.off(i), self.ns[i]);
            for a in 0..n {
                for b in 0..n {
                    hq[a] += self.ev[i].hess[(a, b)] * qd[o + b];
                }
            }
        }
        decompose::null_terms(
            &self.dec,
            qd,
            |i| &self.ev[i].grad[..],
            |i| &hq[i][..self.ns[i]],
            kappa,
            n_dot,
            n_dot_d,
            ndd_d,
        );
    }

    /// Torques of eq. (11)'s frame from task acceleration `pdd` (`2m`), null acceleration `nn`
    /// (`r_1 + r_2`) and contact force `f_cmd` (`2m`, on the object), into `tau` (stacked).
    pub fn assemble(&self, qd: &[f64], pdd: &[f64], nn: &[f64], f_cmd: &[f64], tau: &mut [f64]) {
        let ev = |i: usize| (&self.ev[i].h[..], &self.ev[i].mass, &self.ev[i].j);
        let mut arms = [ev(0); MAX_HANDS];
        for (i, a) in arms.iter_mut().enumerate().take(self.hands()) {
            *a = ev(i);
        }
        decompose::torques(
            &self.dec,
            qd,
            pdd,
            &self.jdqd,
            nn,
            f_cmd,
            &arms[..self.hands()],
            tau,
        );
    }
}

/// The most internal components of a planar grasp: rigid, [`MAX_HANDS`] arms (`3 n - 3`).
pub const NB_MAX: usize = 3 * MAX_HANDS - 3;

/// `A^T B` into `out` (`nb x nb`) for `A`, `B` (`rows x nb`).
fn gram_into(a: &DMatrix<f64>, b: &DMatrix<f64>, out: &mut DMatrix<f64>) {
    for r in 0..a.ncols() {
        for c in 0..b.ncols() {
            let mut s = 0.0;
            for k in 0..a.nrows() {
                s += a[(k, r)] * b[(k, c)];
            }
            out[(r, c)] = s;
        }
    }
}

/// `(A^T B)^-1` into `out` (three or more arms; zero if singular, as [`inverse3`]): an LU of
/// a copy (this step allocates, as the 3-D core's beyond two arms).
fn inverse_gram(a: &DMatrix<f64>, b: &DMatrix<f64>, out: &mut DMatrix<f64>) {
    gram_into(a, b, out);
    let lu = out.clone_owned().lu();
    if !lu.try_inverse_to(out) {
        out.fill(0.0);
    }
}

/// `A^T B` (3 x 3) for two `6 x 3` matrices (the rigid grasp's `B`, `C B`).
fn gram3(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Matrix3<f64> {
    let mut g = Matrix3::zeros();
    for r in 0..3 {
        for c in 0..3 {
            let mut s = 0.0;
            for k in 0..a.nrows() {
                s += a[(k, r)] * b[(k, c)];
            }
            g[(r, c)] = s;
        }
    }
    g
}

/// The inverse of `g`, zero if it is singular.
fn inverse3(g: &Matrix3<f64>) -> Matrix3<f64> {
    g.try_inverse().unwrap_or_else(Matrix3::zeros)
}

/// `g` into the `3 x 3` workspace `out`.
fn copy3(g: &Matrix3<f64>, out: &mut DMatrix<f64>) {
    for r in 0..3 {
        for c in 0..3 {
            out[(r, c)] = g[(r, c)];
        }
    }
}

/// Reference signals both controllers use: object trajectory and internal-force profile.
#[derive(Debug, Clone)]
pub struct References {
    /// Object trajectory.
    pub traj: ObjectPath,
    /// Desired internal force.
    pub force: ForceProfile,
}

impl References {
    /// From a scenario.
    pub fn new(s: &Scenario) -> References {
        References {
            traj: s.object_trajectory(),
            force: s.force_profile(),
        }
    }

    /// Object reference at `t`.
    pub fn object(&self, t: f64) -> ObjectRef {
        self.traj.eval(t)
    }
}

/// Validate a measurement against the workspace sizes; a size error names the vector.
pub(crate) fn check_measurement(k: &Kinematics, meas: &Measurement) -> Result<()> {
    meas.validate(k.n_total(), k.rows())
}

/// The diagnostics both controllers record, computed from a measurement alone (no controller
/// state): what the harness records for a controller it does not own (a user's Python
/// controller), so that its traces carry the same fields and the same checks apply.
///
/// `V_I = (B^T B)^-1 B^T F` (eq. 5), `V_Id` of the scenario's force profile at `t`, the pose
/// error `phi_d(t) - phi` (angle wrapped), `n_dot = Z q_dot` and `n_dot_d = kappa Z grad w`
/// (eqs. 9-10, `kappa` of the scenario's gains), `w` and the singular fallback per arm:
/// the same expressions, in the same order, as [`Rac`] and [`Impedance`] record them.
#[derive(Debug, Clone)]
pub struct Observer {
    kin: Kinematics,
    refs: References,
    kappa: f64,
}

impl Observer {
    /// The observer of scenario `s` (its model, references and `kappa`).
    pub fn new(s: &Scenario) -> Observer {
        let kappa = match &s.controller {
            ControllerParams::Rac(g) => g.kappa,
            ControllerParams::Impedance(g) => g.kappa,
        };
        Observer {
            kin: Kinematics::new(&s.model, s.singular.clone()),
            refs: References::new(s),
            kappa,
        }
    }

    /// Diagnostics at `meas` into `diag`; a wrongly sized or non-finite measurement is an
    /// error and leaves `diag` unchanged.
    pub fn observe(&mut self, meas: &Measurement, diag: &mut Diagnostics) -> Result<()> {
        check_measurement(&self.kin, meas)?;
        self.kin.update(meas);
        let k = &self.kin;
        k.internal_force(&meas.f, &mut diag.v_i);
        for c in 0..k.nb {
            diag.v_id[c] = self.refs.force.eval(c, meas.t).0;
        }
        let rf = self.refs.object(meas.t);
        for c in 0..3 {
            diag.pose_error[c] = rf.pose[c] - meas.pose[c];
        }
        diag.pose_error[2] = crate::trajectory::wrap(diag.pose_error[2]);
        let mut ndd_d = [0.0; MAX_HANDS * MAX_LINKS];
        let nr = diag.n_dot.len();
        k.null_terms(
            &meas.qd,
            self.kappa,
            &mut diag.n_dot,
            &mut diag.n_dot_d,
            &mut ndd_d[..nr],
        );
        diag.record_arms(&k.manipulabilities()[..k.hands()], &k.dec);
        Ok(())
    }
}
