//! Closed-chain reference simulator for the **rigid grasp** (the paper's section 2.2, planar
//! rigid body): every arm, the object, and at each hand a compliant 3-DOF coupling.
//!
//! Generalised coordinates `x = (q_1, q_2, ..., phi)` (`n_1 + n_2 + ... + 3`). Hand `i` holds a pad (mass
//! `pad_mass`, inertia `pad_inertia` about its centre at the tip: they ride on the last link)
//! coupled to the object's contact frame by three spring-dampers (eq. 13 extended to three
//! directions). With the contact point `c_i = x_o + R(theta) d_i` (the undeformed surface; `d_i`
//! and the body normal the model's sites, by default `(-a, 0)`, `+x` and `(+a, 0)`, `-x`),
//! inward normal `nu_i`, tangent `t_i = S nu_i` (`S` the 90-degree turn), tip `p_i` and tip
//! angle `theta_t,i`:
//! - penetration `delta_i = nu_i . (p_i - c_i)` (normal, `K_stiff`, `D_stiff`),
//! - shear displacement `s_i = t_i . (p_i - c_i)` (tangential, `K_shear`, `D_shear`),
//! - rotation `rho_i = theta_t,i - theta - rho_0,i` (rotational, `K_rot`, `D_rot`), with
//!   `rho_0,i` the relative angle at [`RigidChain::reset`] (the hands grasp without moment).
//!
//! The potential `V = sum_i (K delta_i^2 + K_shear s_i^2 + K_rot rho_i^2) / 2` and the
//! Rayleigh dissipation `R = sum_i (D delta_dot_i^2 + D_shear s_dot_i^2 + D_rot rho_dot_i^2) / 2`
//! give the force the hand applies on the object at the tip,
//! `f_i = (K delta + D delta_dot) nu_i + (K_shear s + D_shear s_dot) t_i`, and the moment
//! `n_i = K_rot rho + D_rot rho_dot`; the arm
//! feels the opposite (eq. 1: `M q_dd + h = tau - J^T [f; n]`, `J` the 3-row tip Jacobian), the
//! object `I_o phi_dd = [sum f_i; sum (p_i - x_o) x f_i + n_i]`. No constraint is left, so each
//! evaluation is exact (one Cholesky solve per arm); RK4 integrates with the torque held over
//! the period (`substeps` steps of `dt / substeps`). The sensor reading
//! `F = [f1x, f1y, n1, f2x, f2y, n2, ...]` is the wrench the hand applies on the object at its tip (a
//! wrist force/torque sensor at the tip); it is a function of the state alone, so no torque lag
//! arises. Everything is allocation-free after `new`.

use nalgebra::DMatrix;

use crate::arm::{Arm, ArmEval};
use crate::error::{check_finite, check_len, Error, Result};
use crate::geometry::GraspType;
use crate::model::{ContactParams, Model};
use crate::object::Object;
use crate::signals::{Measurement, Plant, Stop};
use crate::sim::{chol_solve, cholesky, measure_state, set_state};
use crate::spatial_object::MAX_HANDS;
use std::sync::Arc;

/// Per-hand quantities of one evaluation (world frame, SI units).
#[derive(Debug, Clone, Copy, Default)]
pub struct RigidContact {
    /// Penetration `delta`, m, and its rate.
    pub delta: [f64; 2],
    /// Shear displacement `s`, m, and its rate.
    pub shear: [f64; 2],
    /// Relative rotation `rho`, rad, and its rate.
    pub rot: [f64; 2],
    /// Force the hand applies on the object at the tip, N.
    pub force: [f64; 2],
    /// Moment the hand applies on the object, N m.
    pub moment: f64,
    /// Tip position, m.
    pub tip: [f64; 2],
}

/// The immutable mechanics of the plant (arms, object, couplings, rest orientations).
#[derive(Debug, Clone)]
struct Body {
    arms: Vec<Arm>,
    obj: Object,
    ns: Vec<usize>,
    /// The contact, shared with the model (no copy of its numbers).
    c: Arc<ContactParams>,
    rho0: Vec<f64>,
}

/// Per-evaluation workspace.
#[derive(Debug, Clone)]
struct Work {
    ev: Vec<ArmEval>,
    chol: Vec<DMatrix<f64>>,
    mass: Vec<DMatrix<f64>>,
}

/// The rigid-grasp closed-chain plant.
#[derive(Debug, Clone)]
pub struct RigidChain {
    body: Body,
    ws: Work,
    /// Control period (torque hold), s.
    pub dt: f64,
    /// RK4 steps per control period.
    pub substeps: usize,
    /// Time, s.
    pub t: f64,
    /// Positions `(q_1, q_2, phi)`.
    pub x: Vec<f64>,
    /// Velocities.
    pub v: Vec<f64>,
    /// Torque held over the current period (stacked).
    pub tau: Vec<f64>,
    /// The hands' couplings at the current state (one per arm).
    pub contacts: Vec<RigidContact>,
    ks: [(Vec<f64>, Vec<f64>); 4],
    xs: Vec<f64>,
    vs: Vec<f64>,
    acc: Vec<f64>,
    zero: Vec<f64>,
}

impl Body {
    /// Accelerations at `(x, v)` under `tau` into `acc`; the hands' couplings into `out` (one
    /// per arm).
    fn eval(
        &self,
        ws: &mut Work,
        x: &[f64],
        v: &[f64],
        tau: &[f64],
        acc: &mut [f64],
        out: &mut [RigidContact],
    ) {
        let nq = tau.len();
        let phi = &x[nq..nq + 3];
        let phid = &v[nq..nq + 3];
        let (s, c) = phi[2].sin_cos();
        let mut wrench = [0.0; 3];
        let mut o = 0;
        for i in 0..self.arms.len() {
            let site = self.obj.sites()[i];
            let (nub, db) = (site.normal, site.at);
            let n = self.ns[i];
            let (q, qd) = (&x[o..o + n], &v[o..o + n]);
            self.arms[i].evaluate(q, qd, self.c.pad_mass, &mut ws.ev[i]);
            let ev = &ws.ev[i];
            // contact frame on the object
            let nu = [c * nub[0] - s * nub[1], s * nub[0] + c * nub[1]];
            let tg = [-nu[1], nu[0]];
            let r = [c * db[0] - s * db[1], s * db[0] + c * db[1]];
            let cp = [phi[0] + r[0], phi[1] + r[1]];
            let cv = [phid[0] - phid[2] * r[1], phid[1] + phid[2] * r[0]];
            // tip velocity and rate
            let (mut pv, mut wt) = ([0.0; 2], 0.0);
            for k in 0..n {
                pv[0] += ev.j[(0, k)] * qd[k];
                pv[1] += ev.j[(1, k)] * qd[k];
                wt += ev.j[(2, k)] * qd[k];
            }
            let e = [ev.tip[0] - cp[0], ev.tip[1] - cp[1]];
            let ed = [pv[0] - cv[0], pv[1] - cv[1]];
            let delta = nu[0] * e[0] + nu[1] * e[1];
            let shear = tg[0] * e[0] + tg[1] * e[1];
            // d(nu)/dt = theta_dot t, d(t)/dt = -theta_dot nu
            let delta_d = phid[2] * shear + nu[0] * ed[0] + nu[1] * ed[1];
            let shear_d = -phid[2] * delta + tg[0] * ed[0] + tg[1] * ed[1];
            let rho = ev.tip[2] - phi[2] - self.rho0[i];
            let rho_d = wt - phid[2];
            let fnorm = self.c.k_stiff * delta + self.c.d_stiff * delta_d;
            let ftan = self.c.k_shear * shear + self.c.d_shear * shear_d;
            let f = [fnorm * nu[0] + ftan * tg[0], fnorm * nu[1] + ftan * tg[1]];
            let mom = self.c.k_rot * rho + self.c.d_rot * rho_d;
            out[i] = RigidContact {
                delta: [delta, delta_d],
                shear: [shear, shear_d],
                rot: [rho, rho_d],
                force: f,
                moment: mom,
                tip: [ev.tip[0], ev.tip[1]],
            };
            let lever = [ev.tip[0] - phi[0], ev.tip[1] - phi[1]];
            wrench[0] += f[0];
            wrench[1] += f[1];
            wrench[2] += lever[0] * f[1] - lever[1] * f[0] + mom;
            // arm: (M + pad inertia on the last link) q_dd = tau - h - J^T [f; n]
            let m = &mut ws.mass[i];
            m.copy_from(&ev.mass);
            m.add_scalar_mut(self.c.pad_inertia);
            let rhs = &mut acc[o..o + n];
            for k in 0..n {
                rhs[k] = tau[o + k]
                    - ev.h[k]
                    - (ev.j[(0, k)] * f[0] + ev.j[(1, k)] * f[1] + ev.j[(2, k)] * mom);
            }
            if cholesky(m, &mut ws.chol[i]).is_ok() {
                chol_solve(&ws.chol[i], rhs);
            } else {
                rhs.fill(f64::NAN);
            }
            o += n;
        }
        for k in 0..3 {
            acc[nq + k] = wrench[k] / self.obj.inertia_diag()[k];
        }
    }
}

impl RigidChain {
    /// A plant for `model` (its grasp must be `rigid`) with control period `dt` and `substeps`
    /// RK4 steps per period. Call [`RigidChain::reset`] before stepping.
    pub fn new(model: &Model, dt: f64, substeps: usize) -> Result<RigidChain> {
        if model.object.grasp != GraspType::Rigid {
            return Err(Error::Model {
                file: model.file.clone(),
                path: "object.grasp".into(),
                value: "\"point\"".into(),
                reason: "the rigid-grasp plant needs \"grasp\": \"rigid\" (the point grasp runs on sim::ClosedChain)".into(),
            });
        }
        crate::sim::check_period(model, dt, substeps)?;
        let arms: Vec<Arm> = model.arms.iter().map(|a| Arm::new(a.clone())).collect();
        let ns: Vec<usize> = arms.iter().map(|a| a.n()).collect();
        let nq: usize = ns.iter().sum();
        let nx = nq + 3;
        let z = || (vec![0.0; nx], vec![0.0; nx]);
        let obj = Object::new(model.object.clone());
        let square = || ns.iter().map(|&n| DMatrix::zeros(n, n)).collect();
        Ok(RigidChain {
            ws: Work {
                ev: ns.iter().map(|&n| ArmEval::new(n, 3, false)).collect(),
                chol: square(),
                mass: square(),
            },
            contacts: vec![RigidContact::default(); arms.len()],
            body: Body {
                obj,
                c: model.contact.clone(),
                rho0: vec![0.0; arms.len()],
                ns,
                arms,
            },
            dt,
            substeps,
            t: 0.0,
            x: vec![0.0; nx],
            v: vec![0.0; nx],
            tau: vec![0.0; nq],
            ks: [z(), z(), z(), z()],
            xs: vec![0.0; nx],
            vs: vec![0.0; nx],
            acc: vec![0.0; nx],
            zero: vec![0.0; nq],
        })
    }

    fn nq(&self) -> usize {
        self.tau.len()
    }

    /// Set the state; the hands' rest orientations `rho_0,i` are taken from it (no moment at
    /// this state). Time and the held torque reset to 0.
    pub fn reset(&mut self, q: &[f64], qd: &[f64], phi: [f64; 3], phi_dot: [f64; 3]) -> Result<()> {
        set_state(&mut self.x, &mut self.v, q, qd, phi, phi_dot)?;
        let mut o = 0;
        for i in 0..self.body.arms.len() {
            let tip = self.body.arms[i].tip(&q[o..o + self.body.ns[i]]);
            self.body.rho0[i] = tip[2] - phi[2];
            o += self.body.ns[i];
        }
        self.t = 0.0;
        self.tau.fill(0.0);
        self.body.eval(
            &mut self.ws,
            &self.x,
            &self.v,
            &self.zero,
            &mut self.acc,
            &mut self.contacts,
        );
        Ok(())
    }

    /// Advance one control period under `tau` (stacked, N m, held): `substeps` RK4 steps.
    pub fn step(&mut self, tau: &[f64]) -> Result<()> {
        let nq = self.nq();
        check_len("tau", tau, nq)?;
        check_finite("tau", tau)?;
        self.tau.copy_from_slice(tau);
        let h = self.dt / self.substeps as f64;
        let nx = self.x.len();
        let mut scratch = [RigidContact::default(); MAX_HANDS];
        let nh = self.contacts.len();
        for _ in 0..self.substeps {
            for stage in 0..4 {
                let w = [0.0, 0.5, 0.5, 1.0][stage];
                for k in 0..nx {
                    let (dx, dv) = if stage == 0 {
                        (0.0, 0.0)
                    } else {
                        (self.ks[stage - 1].0[k], self.ks[stage - 1].1[k])
                    };
                    self.xs[k] = self.x[k] + w * h * dx;
                    self.vs[k] = self.v[k] + w * h * dv;
                }
                let (kx, kv) = &mut self.ks[stage];
                kx.copy_from_slice(&self.vs);
                self.body.eval(
                    &mut self.ws,
                    &self.xs,
                    &self.vs,
                    &self.tau,
                    kv,
                    &mut scratch[..nh],
                );
            }
            let k = &self.ks;
            for i in 0..nx {
                self.x[i] += h / 6.0 * (k[0].0[i] + 2.0 * k[1].0[i] + 2.0 * k[2].0[i] + k[3].0[i]);
                self.v[i] += h / 6.0 * (k[0].1[i] + 2.0 * k[1].1[i] + 2.0 * k[2].1[i] + k[3].1[i]);
            }
        }
        self.t += self.dt;
        if let Some(index) = self
            .x
            .iter()
            .chain(self.v.iter())
            .position(|z| !z.is_finite())
        {
            return Err(Error::NonFinite {
                what: "rigid-grasp plant state (x, v)".into(),
                index,
            });
        }
        self.body.eval(
            &mut self.ws,
            &self.x,
            &self.v,
            &self.tau,
            &mut self.acc,
            &mut self.contacts,
        );
        Ok(())
    }

    /// Fill `meas` with the current state and the sensor wrenches `F = [f1x, f1y, n1, f2x,
    /// f2y, n2]` (world, on the object, at the tips; N and N m).
    pub fn measure(&self, meas: &mut Measurement) {
        measure_state(self.t, &self.x, &self.v, meas);
        for i in 0..self.contacts.len() {
            meas.f[3 * i] = self.contacts[i].force[0];
            meas.f[3 * i + 1] = self.contacts[i].force[1];
            meas.f[3 * i + 2] = self.contacts[i].moment;
        }
    }

    /// Total mechanical energy, J: kinetic (arms with the pads' mass and inertia, object) and
    /// the three springs of each hand.
    pub fn energy(&self) -> f64 {
        let nq = self.nq();
        let mut e = 0.0;
        let b = &self.body;
        let mut o = 0;
        for i in 0..b.arms.len() {
            let n = b.ns[i];
            let (q, qd) = (&self.x[o..o + n], &self.v[o..o + n]);
            e += b.arms[i].kinetic_energy(q, qd, b.c.pad_mass);
            let w: f64 = qd.iter().sum();
            e += 0.5 * b.c.pad_inertia * w * w;
            o += n;
        }
        for k in 0..3 {
            e += 0.5 * b.obj.inertia_diag()[k] * self.v[nq + k] * self.v[nq + k];
        }
        for cs in &self.contacts {
            e += 0.5 * b.c.k_stiff * cs.delta[0] * cs.delta[0]
                + 0.5 * b.c.k_shear * cs.shear[0] * cs.shear[0]
                + 0.5 * b.c.k_rot * cs.rot[0] * cs.rot[0];
        }
        e
    }

    /// Accelerations `(q_dd_1, q_dd_2, phi_dd)` at the current state under `tau` (for the
    /// equation-of-motion tests).
    pub fn acceleration(&mut self, tau: &[f64]) -> Result<Vec<f64>> {
        check_len("tau", tau, self.nq())?;
        let mut acc = vec![0.0; self.x.len()];
        let mut out = self.contacts.clone();
        self.body
            .eval(&mut self.ws, &self.x, &self.v, tau, &mut acc, &mut out);
        Ok(acc)
    }

    /// Penetration of each hand, m.
    pub fn delta(&self) -> Vec<f64> {
        self.contacts.iter().map(|c| c.delta[0]).collect()
    }
}

/// The closed loop's view of the plant ([`crate::run::run`]).
impl Plant for RigidChain {
    fn measure(&mut self, meas: &mut Measurement) -> std::result::Result<(), Stop> {
        RigidChain::measure(self, meas);
        Ok(())
    }
    fn step(&mut self, tau: &[f64]) -> std::result::Result<(), Stop> {
        RigidChain::step(self, tau).map_err(Stop::plant)
    }
    fn delta(&self) -> Vec<f64> {
        RigidChain::delta(self)
    }
    fn residual(&self) -> f64 {
        0.0
    }
}
