//! Impedance control decoupled in three subspaces (eqs. 14-17), in the form docs/equations.md says
//! it must run, with each change behind a switch:
//!
//! ```text
//! tau = M { R(JR)^-1 [ P_B ( B^T pdd_d + M_I^-1 (B_I e_I_dot + K_I e_I + s (f_Id - f_I)) )
//!                     + B_perp ( B_perp^T pdd_d + M_O^-1 (B_O e_O_dot + K_O e_O) ) - J_dot q_dot ]
//!         + N(ZN)^-1 [ ndd_d + M_null^-1 B_null e_null_dot - Z_dot q_dot ] } + h + J^T F_ext
//! e_I = B^T (p_d - p),  e_O = B_perp^T (p_d - p),  e_null_dot = n_dot_d - n_dot
//! ```
//! `s = +1` with `F` the force on the object (change 3; the printed `-1` is positive feedback);
//! `P_B = B (B^T B)^-1` (the projection; the printed `B` with `b_projection = false`);
//! `p_d` are the contact points of the desired pose pushed inward by `delta_d = f_Id / K_stiff`
//! (`push_desired`), so that `V_I` settles at `f_Id` rather than `K / (K + 2 K_I) f_Id`.
//! `F_ext` is the measured `F`: the load is fed forward, so "the object dynamics do not
//! contribute to tracking".

use crate::control::{
    check_measurement, Controller, Diagnostics, Kinematics, Measurement, References,
};
use crate::error::Result;
use crate::model::{ImpedanceGains, Scenario};

/// The impedance controller (eq. 17).
#[derive(Debug, Clone)]
pub struct Impedance {
    /// Gains and switches.
    pub gains: ImpedanceGains,
    /// Shared workspace.
    pub kin: Kinematics,
    refs: References,
    dt: f64,
    k_stiff: f64,
    ep: Vec<f64>,
    epd: Vec<f64>,
    pdd_d: Vec<f64>,
    pdd: Vec<f64>,
    nn: Vec<f64>,
    tau: Vec<f64>,
}

impl Impedance {
    /// Controller for scenario `s` with gains `gains`.
    pub fn new(s: &Scenario, gains: ImpedanceGains) -> Impedance {
        let kin = Kinematics::new(&s.model, s.singular.clone());
        let m2 = 2 * kin.m;
        let r = kin.r(0) + kin.r(1);
        let n = kin.n_total();
        Impedance {
            gains,
            refs: References::new(s),
            dt: s.dt,
            k_stiff: s.model.contact.k_stiff,
            ep: vec![0.0; m2],
            epd: vec![0.0; m2],
            pdd_d: vec![0.0; m2],
            pdd: vec![0.0; m2],
            nn: vec![0.0; r],
            tau: vec![0.0; n],
            kin,
        }
    }

    /// Desired contact points `p_d` (`2m`), their rates and accelerations at time `t`: the
    /// contact points of the desired pose pushed inward by `delta_d(t) = f_Id(t) / K_stiff`.
    fn desired_points(&mut self, t: f64) {
        let rf = self.refs.object(t);
        let (fid, fid_d, fid_dd) = self.refs.force.eval(0, t);
        let (dd, ddd, dddd) = if self.gains.push_desired {
            (
                fid / self.k_stiff,
                fid_d / self.k_stiff,
                fid_dd / self.k_stiff,
            )
        } else {
            (0.0, 0.0, 0.0)
        };
        let m = self.kin.m;
        let a = self.kin.obj.params.half_length;
        let (s, c) = rf.pose[2].sin_cos();
        let (w, wd) = (rf.vel[2], rf.acc[2]);
        for i in 0..2 {
            // body offset d_i + delta_d nu_i = sgn (a - delta_d) x_obj, sgn = -1 (i = 0), +1
            let sgn = if i == 0 { -1.0 } else { 1.0 };
            let ell = sgn * (a - dd);
            let elld = -sgn * ddd;
            let elldd = -sgn * dddd;
            let r = [ell * c, ell * s]; // R (ell, 0)
            let sr = [-r[1], r[0]]; // S r
            let u = [c, s];
            let su = [-s, c];
            let o = i * m;
            self.ep[o] = rf.pose[0] + r[0];
            self.ep[o + 1] = rf.pose[1] + r[1];
            self.epd[o] = rf.vel[0] + w * sr[0] + elld * u[0];
            self.epd[o + 1] = rf.vel[1] + w * sr[1] + elld * u[1];
            self.pdd_d[o] =
                rf.acc[0] + wd * sr[0] - w * w * r[0] + 2.0 * w * elld * su[0] + elldd * u[0];
            self.pdd_d[o + 1] =
                rf.acc[1] + wd * sr[1] - w * w * r[1] + 2.0 * w * elld * su[1] + elldd * u[1];
            if m == 3 {
                self.ep[o + 2] = rf.pose[2];
                self.epd[o + 2] = rf.vel[2];
                self.pdd_d[o + 2] = rf.acc[2];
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
        let m2 = 2 * k.m;
        let nb = k.nb;
        // e_p = p_d - p, e_p_dot = p_d_dot - J q_dot (stored in ep / epd).
        for r in 0..m2 {
            self.ep[r] -= k.p[r];
            self.epd[r] -= k.pdot[r];
        }
        k.internal_force(&meas.f, &mut diag.v_i);
        let sign = if g.corrected_force_sign { 1.0 } else { -1.0 };
        // Internal subspace: coefficient vector c_I = B^T pdd_d + M_I^-1 (...), nb entries.
        let mut ci = [0.0; 3];
        for c in 0..nb {
            let (fid, _, _) = self.refs.force.eval(c, meas.t);
            diag.v_id[c] = fid;
            let (mut ei, mut eid, mut bp) = (0.0, 0.0, 0.0);
            for r in 0..m2 {
                ei += k.b[(r, c)] * self.ep[r];
                eid += k.b[(r, c)] * self.epd[r];
                bp += k.b[(r, c)] * self.pdd_d[r];
            }
            ci[c] = bp + (g.b_i * eid + g.k_i * ei + sign * (fid - diag.v_i[c])) / g.m_i;
        }
        // P_B c_I with P_B = B (B^T B)^-1 (or B).
        let mut pc = [0.0; 3];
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
            diag.pose_error[c] = rf.pose[c] - meas.phi[c];
        }
        diag.pose_error[2] = crate::trajectory::wrap(diag.pose_error[2]);
        // Null subspace.
        let nr = self.nn.len();
        let mut ndd_d = [0.0; 2 * crate::model::MAX_LINKS];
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
        k.finish(
            &meas.qd,
            &self.pdd,
            &self.nn,
            &meas.f,
            &mut self.tau,
            tau,
            diag,
        )
    }
}
