//! Resolved-acceleration control with PI internal-force control (eq. 12), in the form
//! docs/equations.md says it must run, with each change behind a switch:
//!
//! ```text
//! tau = J^T B [V_Id + K_fp (V_Id - V_I,w) + K_fi int(V_Id - V_I)]               [switch 4]
//!     + M { R(JR)^-1 ( J_o (phidd_d + K_d e_dot + K_p e + K_i int e) + J_o_dot phi_dot - J_dot q_dot
//!                      - K_dI B (B^T B)^-1 B^T J q_dot )                            [switch 2]
//!         + N(ZN)^-1 ( ndd_d + K_null e_n_dot + K_null_i int e_n_dot - Z_dot q_dot ) }
//!     + h + J^T W^+ (I_o phidd_d + Q_o)
//! e = phi_d - phi,  e_dot = phi_dot_d - (W W^T)^-1 W J q_dot                         [switch 1]
//!                   (paper-literal: e_dot = phi_dot_d - phi_dot)
//! e_n_dot = n_dot_d - n_dot,  n_dot_d = kappa Z grad w,  ndd_d = kappa (Z_dot grad w + Z H_w q_dot)
//! ```
//! `V_I,w = (B^T C B)^-1 B^T C F`, the compliance-weighted internal force
//! ([`Kinematics::internal_force_weighted`]; paper-literal and point grasp: `V_I`). The integral
//! acts on `V_I` itself, so `V_I` settles at `V_Id` exactly.
//! `Q_o = 0` (horizontal plane). Integrals are rectangle sums over the control period, updated
//! before use, and reset by [`Controller::reset`].

use crate::control::{
    check_measurement, Controller, Diagnostics, Kinematics, Measurement, References, NB_MAX,
};
use crate::error::Result;
use crate::model::{RacGains, Scenario};
use crate::spatial_object::MAX_HANDS;
use crate::trajectory::wrap;

/// The RAC controller (eq. 12).
#[derive(Debug, Clone)]
pub struct Rac {
    /// Gains and switches.
    pub gains: RacGains,
    /// Shared workspace.
    pub kin: Kinematics,
    refs: References,
    dt: f64,
    int_e: [f64; 3],
    int_f: Vec<f64>,
    int_n: Vec<f64>,
    // the integrals before the current step, restored when it is refused
    saved_e: [f64; 3],
    saved_f: Vec<f64>,
    saved_n: Vec<f64>,
    // scratch
    pdd: Vec<f64>,
    nn: Vec<f64>,
    fcmd: Vec<f64>,
    tmp: Vec<f64>,
    tau: Vec<f64>,
}

impl Rac {
    /// Controller for scenario `s` with gains `gains`.
    pub fn new(s: &Scenario, gains: RacGains) -> Rac {
        let kin = Kinematics::new(&s.model, s.singular.clone());
        let m2 = kin.rows();
        let r = (0..kin.hands()).map(|i| kin.r(i)).sum();
        let n = kin.n_total();
        let nb = kin.nb;
        Rac {
            gains,
            refs: References::new(s),
            dt: s.dt,
            int_e: [0.0; 3],
            int_f: vec![0.0; nb],
            int_n: vec![0.0; r],
            saved_e: [0.0; 3],
            saved_f: vec![0.0; nb],
            saved_n: vec![0.0; r],
            pdd: vec![0.0; m2],
            nn: vec![0.0; r],
            fcmd: vec![0.0; m2],
            tmp: vec![0.0; m2],
            tau: vec![0.0; n],
            kin,
        }
    }
}

impl Controller for Rac {
    fn reset(&mut self) {
        self.int_e = [0.0; 3];
        self.int_f.fill(0.0);
        self.int_n.fill(0.0);
    }

    fn dt(&self) -> f64 {
        self.dt
    }

    /// One step; a refused step (an error) leaves the integrals as they were before it.
    fn step(&mut self, meas: &Measurement, tau: &mut [f64], diag: &mut Diagnostics) -> Result<()> {
        self.saved_e = self.int_e;
        self.saved_f.copy_from_slice(&self.int_f);
        self.saved_n.copy_from_slice(&self.int_n);
        let r = self.step_inner(meas, tau, diag);
        if r.is_err() {
            self.int_e = self.saved_e;
            self.int_f.copy_from_slice(&self.saved_f);
            self.int_n.copy_from_slice(&self.saved_n);
        }
        r
    }
}

impl Rac {
    fn step_inner(
        &mut self,
        meas: &Measurement,
        tau: &mut [f64],
        diag: &mut Diagnostics,
    ) -> Result<()> {
        check_measurement(&self.kin, meas)?;
        crate::error::check_len("tau", tau, self.kin.n_total())?;
        let g = &self.gains;
        let k = &mut self.kin;
        k.update(meas);
        let k = &self.kin;
        let m2 = k.rows();
        let nb = k.nb;
        let dt = self.dt;
        let rf = self.refs.object(meas.t);

        // Internal force: V_I from the sensor, PI on V_Id - V_I.
        k.internal_force(&meas.f, &mut diag.v_i);
        // The proportional term's V_I: compliance-weighted (switch 4) or V_I itself.
        let mut v_p = [0.0; NB_MAX];
        if g.weighted_force_feedback {
            k.internal_force_weighted(&meas.f, &mut v_p);
        } else {
            v_p[..nb].copy_from_slice(&diag.v_i[..nb]);
        }
        let mut vcmd = [0.0; NB_MAX];
        for c in 0..nb {
            let (vid, _, _) = self.refs.force.eval(c, meas.t);
            diag.v_id[c] = vid;
            self.int_f[c] += (vid - diag.v_i[c]) * dt;
            vcmd[c] = vid + g.kfp * (vid - v_p[c]) + g.kfi * self.int_f[c];
        }
        // F_cmd = B vcmd + W^+ (I_o phidd_d)
        let io = k.obj.inertia_diag();
        let load = [io[0] * rf.acc[0], io[1] * rf.acc[1], io[2] * rf.acc[2]];
        for r in 0..m2 {
            let mut s = 0.0;
            for c in 0..nb {
                s += k.b[(r, c)] * vcmd[c];
            }
            for c in 0..3 {
                s += k.wpinv[(r, c)] * load[c];
            }
            self.fcmd[r] = s;
        }

        // Object pose error and its rate.
        let mut e = [0.0; 3];
        for c in 0..3 {
            e[c] = rf.pose[c] - meas.pose[c];
        }
        e[2] = wrap(e[2]);
        let phi_dot_fb = if g.tip_velocity_feedback {
            // (W W^T)^-1 W J q_dot = (W^+)^T p_dot, since W^+ = W^T (W W^T)^-1.
            let mut v = [0.0; 3];
            for r in 0..3 {
                for c in 0..m2 {
                    v[r] += k.wpinv[(c, r)] * k.pdot[c];
                }
            }
            v
        } else {
            meas.twist
        };
        let mut acc = [0.0; 3];
        for c in 0..3 {
            let edot = rf.vel[c] - phi_dot_fb[c];
            self.int_e[c] += e[c] * dt;
            acc[c] = rf.acc[c] + g.kd * edot + g.kp * e[c] + g.ki * self.int_e[c];
        }
        diag.pose_error = e;
        // p_dd = J_o acc + J_o_dot phi_dot (- K_dI B (B^T B)^-1 B^T J q_dot)
        for r in 0..m2 {
            let mut s = 0.0;
            for c in 0..3 {
                s += k.jo[(r, c)] * acc[c] + k.jod[(r, c)] * meas.twist[c];
            }
            self.pdd[r] = s;
        }
        if g.squeeze_damping {
            k.project_internal(&k.pdot, &mut self.tmp);
            for r in 0..m2 {
                self.pdd[r] -= g.kdi * self.tmp[r];
            }
        }

        // Null motion toward kappa Z grad w.
        let mut ndd_d = [0.0; MAX_HANDS * crate::model::MAX_LINKS];
        let nr = self.nn.len();
        k.null_terms(
            &meas.qd,
            g.kappa,
            &mut diag.n_dot,
            &mut diag.n_dot_d,
            &mut ndd_d[..nr],
        );
        for j in 0..nr {
            let en = diag.n_dot_d[j] - diag.n_dot[j];
            self.int_n[j] += en * dt;
            self.nn[j] = ndd_d[j] + g.knull * en + g.knull_i * self.int_n[j];
        }

        k.assemble(&meas.qd, &self.pdd, &self.nn, &self.fcmd, &mut self.tau);
        diag.finish_step(&k.manipulabilities()[..k.hands()], &k.dec, &self.tau, tau)
    }
}
