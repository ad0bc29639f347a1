//! Impedance control decoupled in three subspaces (eqs. 14-17), in the form docs/equations.md says
//! it must run, with each change behind a switch:
//!
//! ```text
//! tau = M { R(JR)^-1 [ P_B ( B^T pdd_d + M_I^-1 (B_I e_I_dot + K_I e_I + s G (f_Id - f_I)) )
//!                     + B_perp ( B_perp^T pdd_d + M_O^-1 (B_O e_O_dot + K_O e_O) ) - J_dot q_dot ]
//!         + N(ZN)^-1 [ ndd_d + M_null^-1 B_null e_null_dot - Z_dot q_dot ] } + h + J^T F_ext
//! e_I = B^T (p_d - p),  e_O = B_perp^T (p_d - p),  e_null_dot = n_dot_d - n_dot
//! ```
//! `s = +1` with `F` the force on the object (change 3; the printed `-1` is positive feedback);
//! `P_B = B (B^T B)^-1` (the projection; the printed `B` with `b_projection = false`);
//! `G = K_stiff (B^T B)^-1 B^T C B` with `C` the contact compliance (`weighted_force_error`,
//! [`Kinematics::force_error_weighted`]; `G = 1` for the point grasp and the paper-literal form),
//! so that bending, whose `K_rot` is 100x softer than `K_stiff` in `B`'s units, settles as fast
//! as compression;
//! `p_d` are the contact points of the desired pose pushed inward by `delta_d = f_Id / K_stiff`
//! (`push_desired`), so that `V_I` settles at `f_Id` rather than `K / (K + 2 K_I) f_Id`.
//! `F_ext` is the measured `F`: the load is fed forward, so "the object dynamics do not
//! contribute to tracking".

use crate::control::{
    check_measurement, Controller, Diagnostics, Kinematics, Measurement, References, NB_MAX,
};
use crate::error::Result;
use crate::model::{ImpedanceGains, Scenario};
use crate::spatial_object::MAX_HANDS;

/// Each hand's world angle relative to the object at the model's initial grasp, rad (the last
/// link's world angle of the grasp rule minus the object's angle; 0 for a point grasp).
pub fn hand_angles(s: &Scenario) -> Vec<f64> {
    let g = &s.model.grasp;
    let th = g.object_pose[2];
    g.tail_angles
        .iter()
        .map(|t| t.last().map_or(0.0, |a| a - th))
        .collect()
}

/// The impedance controller (eq. 17).
#[derive(Debug, Clone)]
pub struct Impedance {
    /// Gains and switches.
    pub gains: ImpedanceGains,
    /// Shared workspace.
    pub kin: Kinematics,
    refs: References,
    dt: f64,
    ep: Vec<f64>,
    epd: Vec<f64>,
    pdd_d: Vec<f64>,
    pdd: Vec<f64>,
    nn: Vec<f64>,
    tau: Vec<f64>,
    /// Rigid grasp: each hand's world angle relative to the object at the grasp (`theta_t,i -
    /// theta` of the model's initial grasp), rad; the desired hand angle is `theta_d + rho_0,i`.
    rho0: Vec<f64>,
    /// `B` at `theta = 0`: the internal-force basis in the object's frame.
    b0: nalgebra::DMatrix<f64>,
}

impl Impedance {
    /// Controller for scenario `s` with gains `gains`.
    pub fn new(s: &Scenario, gains: ImpedanceGains) -> Impedance {
        let kin = Kinematics::new(&s.model, s.singular.clone());
        let m2 = kin.rows();
        let r = (0..kin.hands()).map(|i| kin.r(i)).sum();
        let n = kin.n_total();
        Impedance {
            gains,
            refs: References::new(s),
            dt: s.dt,
            ep: vec![0.0; m2],
            epd: vec![0.0; m2],
            pdd_d: vec![0.0; m2],
            pdd: vec![0.0; m2],
            nn: vec![0.0; r],
            tau: vec![0.0; n],
            rho0: hand_angles(s),
            b0: {
                let mut b = nalgebra::DMatrix::zeros(m2, kin.nb);
                kin.obj.internal_basis_into(0.0, &mut b);
                b
            },
            kin,
        }
    }

    /// Desired contact points `p_d` (`2m`), their rates and accelerations at time `t`: the
    /// contact points of the desired pose displaced by the contact's deflection under the
    /// desired internal force (`push_desired`; without it `V_I` settles at `K / (K + 2 K_I)
    /// f_Id`). Per hand, in the object's frame, the desired force `B_i(0) V_Id` (`B` at
    /// `theta = 0` gives body-frame components) moves the tip by `f_n / K_stiff` along the inward
    /// normal and, rigid grasp, by `f_t / K_shear` along the tangent, and turns the hand by
    /// `n / K_rot` from its grasp angle. Point grasp: the compression pushes the point in by
    /// `delta_d = f_Id / K_stiff`.
    fn desired_points(&mut self, t: f64) {
        let rf = self.refs.object(t);
        let m = self.kin.m;
        let nb = self.kin.nb;
        let moment = self.kin.grasp.has_moment();
        // the desired internal force and its rates
        let mut v = [[0.0; NB_MAX]; 3];
        if self.gains.push_desired {
            for c in 0..nb {
                let (f, fd, fdd) = self.refs.force.eval(c, t);
                v[0][c] = f;
                v[1][c] = fd;
                v[2][c] = fdd;
            }
        }
        let (s, c) = rf.pose[2].sin_cos();
        let (w, wd) = (rf.vel[2], rf.acc[2]);
        let [k_n, k_t, k_r] = self.kin.k_contact();
        for i in 0..self.kin.hands() {
            let o = i * m;
            let site = self.kin.obj.sites()[i];
            let nu = site.normal;
            let tg = [-nu[1], nu[0]];
            // body-frame offset of the desired tip, its rate and acceleration; hand angle offset
            let mut ob = [site.at, [0.0; 2], [0.0; 2]];
            let mut rot = [0.0; 3];
            for (d, vd) in v.iter().enumerate() {
                let (mut fb, mut n) = ([0.0; 2], 0.0);
                for cc in 0..nb {
                    fb[0] += self.b0[(o, cc)] * vd[cc];
                    fb[1] += self.b0[(o + 1, cc)] * vd[cc];
                    if moment {
                        n += self.b0[(o + 2, cc)] * vd[cc];
                    }
                }
                let fnorm = fb[0] * nu[0] + fb[1] * nu[1];
                let ftan = fb[0] * tg[0] + fb[1] * tg[1];
                let dn = fnorm / k_n;
                ob[d][0] += dn * nu[0];
                ob[d][1] += dn * nu[1];
                if moment {
                    let dt = ftan / k_t;
                    ob[d][0] += dt * tg[0];
                    ob[d][1] += dt * tg[1];
                    rot[d] = n / k_r;
                }
            }
            let rot_b = |x: [f64; 2]| [c * x[0] - s * x[1], s * x[0] + c * x[1]];
            let r = rot_b(ob[0]); // R o_b
            let rd = rot_b(ob[1]); // R o_b_dot
            let rdd = rot_b(ob[2]);
            let sr = [-r[1], r[0]]; // S R o_b
            let srd = [-rd[1], rd[0]];
            self.ep[o] = rf.pose[0] + r[0];
            self.ep[o + 1] = rf.pose[1] + r[1];
            self.epd[o] = rf.vel[0] + w * sr[0] + rd[0];
            self.epd[o + 1] = rf.vel[1] + w * sr[1] + rd[1];
            self.pdd_d[o] = rf.acc[0] + wd * sr[0] - w * w * r[0] + 2.0 * w * srd[0] + rdd[0];
            self.pdd_d[o + 1] = rf.acc[1] + wd * sr[1] - w * w * r[1] + 2.0 * w * srd[1] + rdd[1];
            if moment {
                self.ep[o + 2] = rf.pose[2] + self.rho0[i] + rot[0];
                self.epd[o + 2] = rf.vel[2] + rot[1];
                self.pdd_d[o + 2] = rf.acc[2] + rot[2];
            }
        }
    }
}

impl Controller for Impedance {
    fn reset(&mut self) {}

    fn dt(&self) -> f64 {
        self.dt
    }

    fn step(&mut self, meas: &Measurement, tau: &mut [f64], diag: &mut Diagnostics) -> Result<()> {
        check_measurement(&self.kin, meas)?;
        crate::error::check_len("tau", tau, self.kin.n_total())?;
        self.kin.update(meas);
        self.desired_points(meas.t);
        let g = &self.gains;
        let k = &self.kin;
        let m2 = k.rows();
        let nb = k.nb;
        // e_p = p_d - p, e_p_dot = p_d_dot - J q_dot (stored in ep / epd).
        for r in 0..m2 {
            self.ep[r] -= k.p[r];
            self.epd[r] -= k.pdot[r];
        }
        if k.grasp.has_moment() {
            // hand angles: the error on the circle
            for i in 0..k.hands() {
                self.ep[3 * i + 2] = crate::trajectory::wrap(self.ep[3 * i + 2]);
            }
        }
        k.internal_force(&meas.f, &mut diag.v_i);
        let sign = if g.corrected_force_sign { 1.0 } else { -1.0 };
        // Internal subspace: coefficient vector c_I = B^T pdd_d + M_I^-1 (...), nb entries.
        let mut ci = [0.0; NB_MAX];
        // The force error f_Id - f_I, weighted by the compliance (switch weighted_force_error).
        let mut dfw = [0.0; NB_MAX];
        for c in 0..nb {
            let (fid, _, _) = self.refs.force.eval(c, meas.t);
            diag.v_id[c] = fid;
            dfw[c] = fid - diag.v_i[c];
        }
        if g.weighted_force_error {
            let df = dfw;
            k.force_error_weighted(&df[..nb], &mut dfw[..nb]);
        }
        for c in 0..nb {
            let (mut ei, mut eid, mut bp) = (0.0, 0.0, 0.0);
            for r in 0..m2 {
                ei += k.b[(r, c)] * self.ep[r];
                eid += k.b[(r, c)] * self.epd[r];
                bp += k.b[(r, c)] * self.pdd_d[r];
            }
            ci[c] = bp + (g.b_i * eid + g.k_i * ei + sign * dfw[c]) / g.m_i;
        }
        // P_B c_I with P_B = B (B^T B)^-1 (or B).
        let mut pc = [0.0; NB_MAX];
        for r in 0..nb {
            if g.b_projection {
                for c in 0..nb {
                    pc[r] += k.btb_inv[(r, c)] * ci[c];
                }
            } else {
                pc[r] = ci[r];
            }
        }
        // Orthogonal subspace.
        let mut co = [0.0; 3];
        for c in 0..3 {
            let (mut eo, mut eod, mut bp) = (0.0, 0.0, 0.0);
            for r in 0..m2 {
                eo += k.bperp[(r, c)] * self.ep[r];
                eod += k.bperp[(r, c)] * self.epd[r];
                bp += k.bperp[(r, c)] * self.pdd_d[r];
            }
            co[c] = bp + (g.b_o * eod + g.k_o * eo) / g.m_o;
        }
        for r in 0..m2 {
            let mut s = 0.0;
            for c in 0..nb {
                s += k.b[(r, c)] * pc[c];
            }
            for c in 0..3 {
                s += k.bperp[(r, c)] * co[c];
            }
            self.pdd[r] = s;
        }
        let rf = self.refs.object(meas.t);
        for c in 0..3 {
            diag.pose_error[c] = rf.pose[c] - meas.pose[c];
        }
        diag.pose_error[2] = crate::trajectory::wrap(diag.pose_error[2]);
        // Null subspace.
        let nr = self.nn.len();
        let mut ndd_d = [0.0; MAX_HANDS * crate::model::MAX_LINKS];
        k.null_terms(
            &meas.qd,
            g.kappa,
            &mut diag.n_dot,
            &mut diag.n_dot_d,
            &mut ndd_d[..nr],
        );
        for j in 0..nr {
            let en = diag.n_dot_d[j] - diag.n_dot[j];
            self.nn[j] = ndd_d[j] + g.b_null * en / g.m_null;
        }
        k.assemble(&meas.qd, &self.pdd, &self.nn, &meas.f, &mut self.tau);
        diag.finish_step(&k.manipulabilities()[..k.hands()], &k.dec, &self.tau, tau)
    }
}
