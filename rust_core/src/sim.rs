//! Closed-chain reference simulator: every arm + the object + compliant contact as one system.
//!
//! Generalised coordinates `x = (q_1, q_2, ..., phi)` (`n_1 + n_2 + ... + 3`). Contact `i`
//! (point grasp) at body point `d_i` with inward body normal `nu_b,i` (the model's sites; by
//! default `(-a, 0)`, `+x` and `(+a, 0)`, `-x`): with `rel_i = p_i(q_i) - x_o`, inward world
//! normal `nu_i = R(theta) nu_b,i` and tangent `t_i = R(theta) S nu_b,i`,
//! - the penetration `delta_i = nu_i . rel_i - nu_b,i . d_i` (`nu_i . rel_i + a` for the default
//!   sites) carries the normal force
//!   `f_n,i = K_stiff delta_i + D_stiff delta_dot_i` on the object along `nu_i` (eq. 13; a
//!   potential `K delta^2 / 2` and a Rayleigh dissipation `D delta_dot^2 / 2`);
//! - the tip is pinned tangentially to its material point, `g_i = t_i . rel_i - t_b,i . d_i = 0`
//!   (one
//!   holonomic constraint per contact, assumption (i)); its multiplier `lambda_i` is the
//!   tangential force, `f_i = f_n,i nu_i - lambda_i t_i` on the object.
//!
//! `pad_mass` rides at each tip as a point mass (the MuJoCo pad). Each evaluation solves the
//! constrained dynamics exactly (`M a = Q + G^T lambda`, `G a = -gamma`, by the Schur
//! complement on the `n x n` `G M^-1 G^T`: closed form for two arms, elimination with partial
//! pivoting for more), RK4 integrates with the torque held over the period,
//! and a step whose residual exceeds [`PROJECT_POSITION`] or [`PROJECT_VELOCITY`] ends with a
//! projection back onto `g = 0`, `G v = 0` (mass-weighted Newton), so the residual stays near
//! round-off. Everything is allocation-free after `new`.
//!
//! A rigid grasp (a moment at each contact, three constraints per contact) is the plant of
//! [`crate::sim_rigid`]; this constructor refuses one with a named error.

use nalgebra::DMatrix;

use crate::arm::{Arm, ArmEval};
use crate::error::{check_finite, check_len, Error, Result};
use crate::geometry::GraspType;
use crate::model::MAX_LINKS;
use crate::model::{ContactParams, Model};
use crate::object::Object;
use crate::signals::{Measurement, Plant, Stop};
use crate::spatial_object::MAX_HANDS;
use std::sync::Arc;

const NMAX: usize = MAX_HANDS * MAX_LINKS + 3;
/// Entries of one contact's row: its arm's joints (at most `MAX_LINKS`), then the object's
/// three. Row i of `G` (and of `grad delta`, `Y = M^-1 G^T`) is zero outside arm i and the
/// object, so it is stored compactly: entry `k < n_i` is coordinate `offs[i] + k`, entry
/// `n_i + c` the object's coordinate `c`.
const R: usize = MAX_LINKS + 3;
/// Contacts at most (one per arm).
const H: usize = MAX_HANDS;
/// Constraint residual (m) above which a step ends with a projection onto `g = 0`.
pub const PROJECT_POSITION: f64 = 1e-12;
/// Constraint-rate residual (m/s) above which a step ends with a projection onto `G v = 0`.
pub const PROJECT_VELOCITY: f64 = 1e-12;

/// Per-contact quantities of one evaluation.
#[derive(Debug, Clone, Copy, Default)]
pub struct ContactState {
    /// Penetration `delta`, m (> 0 while in contact).
    pub delta: f64,
    /// `delta_dot`, m/s.
    pub delta_dot: f64,
    /// Tangential constraint residual `g`, m.
    pub residual: f64,
    /// Its rate `g_dot = G v`, m/s.
    pub residual_rate: f64,
    /// Force on the object, world frame, N.
    pub force: [f64; 2],
}

/// The closed-chain plant.
#[derive(Debug, Clone)]
pub struct ClosedChain {
    arms: Vec<Arm>,
    ns: Vec<usize>,
    /// Offset of each arm in the stacked joints.
    offs: Vec<usize>,
    /// Per contact `(nu_b . d, t_b . d)`, m: the site's depth along its normal and tangent.
    site_depth: Vec<[f64; 2]>,
    /// The object and the contact, shared with the model (no copies of their numbers).
    obj: Object,
    contact: Arc<ContactParams>,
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
    /// Contacts at the current state with the held torque (one per arm).
    pub contacts: Vec<ContactState>,
    /// Number of periods that ended with a projection (diagnostic).
    pub projections: usize,
    /// The evaluation `refresh_contacts` made at the current state (its Cholesky factors are
    /// the ones in `chol`); the next RK4 stage 0 reuses it with the new torque.
    prepared: Option<Prepared>,
    // workspace
    ev: Vec<ArmEval>,
    chol: Vec<DMatrix<f64>>,
    k1: (Vec<f64>, Vec<f64>),
    k2: (Vec<f64>, Vec<f64>),
    k3: (Vec<f64>, Vec<f64>),
    k4: (Vec<f64>, Vec<f64>),
    xs: Vec<f64>,
    vs: Vec<f64>,
    acc: Vec<f64>,
    saved_x: Vec<f64>,
    saved_v: Vec<f64>,
    saved_tau: Vec<f64>,
}

/// The torque-independent part of one evaluation (see `ClosedChain::prepare`).
#[derive(Debug, Clone, Copy)]
struct Prepared {
    g: [[f64; R]; H],
    gamma: [f64; H],
    y: [[f64; R]; H],
    schur: Schur,
    q_rest: [f64; NMAX],
    fnorm: [f64; H],
    frames: [[[f64; 2]; 2]; H],
}

/// Rows of the constraint Jacobian and the bias of one evaluation.
struct Constraint {
    g: [[f64; R]; H],
    gamma: [f64; H],
    resid: [f64; H],
    /// Whether both arm inertia matrices factored (SPD).
    spd: bool,
}

/// A plant's control period `dt` (s) and its RK4 `substeps`, as both plants require them:
/// `dt > 0` and at least one substep, else an error naming them.
pub(crate) fn check_period(model: &Model, dt: f64, substeps: usize) -> Result<()> {
    if !(dt > 0.0) || substeps == 0 {
        return Err(Error::Model {
            file: model.file.clone(),
            path: "dt".into(),
            value: format!("{dt} s, {substeps} substeps"),
            reason: "need dt > 0 and substeps >= 1".into(),
        });
    }
    Ok(())
}

impl ClosedChain {
    /// A plant for `model` with control period `dt` and `substeps` RK4 steps per period.
    pub fn new(model: &Model, dt: f64, substeps: usize) -> Result<ClosedChain> {
        if model.object.grasp != GraspType::Point {
            return Err(Error::Model {
                file: model.file.clone(),
                path: "object.grasp".into(),
                value: "\"rigid\"".into(),
                reason: "the closed-chain simulator builds point contacts only".into(),
            });
        }
        check_period(model, dt, substeps)?;
        let arms: Vec<Arm> = model.arms.iter().map(|a| Arm::new(a.clone())).collect();
        let ns: Vec<usize> = arms.iter().map(|a| a.n()).collect();
        let nq: usize = ns.iter().sum();
        let nt = nq + 3;
        let z = || (vec![0.0; nt], vec![0.0; nt]);
        let obj = Object::new(model.object.clone());
        Ok(ClosedChain {
            ev: ns.iter().map(|&n| ArmEval::new(n, 2, false)).collect(),
            chol: ns.iter().map(|&n| DMatrix::zeros(n, n)).collect(),
            offs: (0..ns.len()).map(|i| ns[..i].iter().sum()).collect(),
            site_depth: obj.sites().iter().map(site_depth).collect(),
            contacts: vec![ContactState::default(); arms.len()],
            arms,
            ns,
            obj,
            contact: model.contact.clone(),
            dt,
            substeps,
            t: 0.0,
            x: vec![0.0; nt],
            v: vec![0.0; nt],
            tau: vec![0.0; nq],
            projections: 0,
            prepared: None,
            k1: z(),
            k2: z(),
            k3: z(),
            k4: z(),
            xs: vec![0.0; nt],
            vs: vec![0.0; nt],
            acc: vec![0.0; nt],
            saved_x: vec![0.0; nt],
            saved_v: vec![0.0; nt],
            saved_tau: vec![0.0; nq],
        })
    }

    /// Set the state: stacked `q`, `q_dot`, object `phi`, `phi_dot`; time and torque to 0.
    /// Velocities are projected onto the constraint (`G v = 0`).
    pub fn reset(&mut self, q: &[f64], qd: &[f64], phi: [f64; 3], phi_dot: [f64; 3]) -> Result<()> {
        set_state(&mut self.x, &mut self.v, q, qd, phi, phi_dot)?;
        self.t = 0.0;
        self.tau.fill(0.0);
        self.project();
        self.refresh_contacts();
        Ok(())
    }

    /// Number of generalised coordinates.
    pub fn nx(&self) -> usize {
        self.x.len()
    }

    fn nq(&self) -> usize {
        self.tau.len()
    }

    /// Number of arms (contacts).
    pub fn hands(&self) -> usize {
        self.arms.len()
    }

    /// Contact geometry at positions `x` and velocities `v`: constraint rows, bias, residuals,
    /// and per contact `(delta, delta_dot, grad delta row, nu, t)`.
    fn geometry(
        &mut self,
        x: &[f64],
        v: &[f64],
        grad_delta: &mut [[f64; R]; H],
        cs: &mut [ContactState],
        frames: &mut [[[f64; 2]; 2]; H],
    ) -> Constraint {
        let nq = self.nq();
        let th = x[nq + 2];
        let xo = [x[nq], x[nq + 1]];
        let vo = [v[nq], v[nq + 1]];
        let w = v[nq + 2];
        let mut con = Constraint {
            g: [[0.0; R]; H],
            gamma: [0.0; H],
            resid: [0.0; H],
            spd: true,
        };
        for i in 0..self.hands() {
            let o = self.offs[i];
            let n = self.ns[i];
            let q = &x[o..o + n];
            let qd = &v[o..o + n];
            self.arms[i].evaluate(q, qd, self.contact.pad_mass, &mut self.ev[i]);
            if cholesky(&self.ev[i].mass, &mut self.chol[i]).is_err() {
                con.spd = false;
            }
            let ev = &self.ev[i];
            let tip = ev.tip;
            let jdqd = ev.jdqd;
            let mut pd = [0.0; 2];
            for r in 0..2 {
                for k in 0..n {
                    pd[r] += ev.j[(r, k)] * qd[k];
                }
            }
            let nu = self.obj.contact_normal(i, th);
            let tt = [-nu[1], nu[0]];
            let [depth_n, depth_t] = self.site_depth[i];
            frames[i] = [nu, tt];
            let rel = [tip[0] - xo[0], tip[1] - xo[1]];
            let reld = [pd[0] - vo[0], pd[1] - vo[1]];
            let nu_rel = nu[0] * rel[0] + nu[1] * rel[1];
            let t_rel = tt[0] * rel[0] + tt[1] * rel[1];
            let delta = nu_rel - depth_n;
            let delta_dot = nu[0] * reld[0] + nu[1] * reld[1] + w * t_rel;
            cs[i].delta = delta;
            cs[i].delta_dot = delta_dot;
            cs[i].residual = t_rel - depth_t;
            con.resid[i] = t_rel - depth_t;
            let gd = &mut grad_delta[i];
            gd.fill(0.0);
            let gr = &mut con.g[i];
            for k in 0..n {
                gd[k] = nu[0] * ev.j[(0, k)] + nu[1] * ev.j[(1, k)];
                gr[k] = tt[0] * ev.j[(0, k)] + tt[1] * ev.j[(1, k)];
            }
            gd[n] = -nu[0];
            gd[n + 1] = -nu[1];
            gd[n + 2] = t_rel;
            gr[n] = -tt[0];
            gr[n + 1] = -tt[1];
            gr[n + 2] = -nu_rel;
            cs[i].residual_rate = self.row_dot(gr, i, v);
            con.gamma[i] = -w * w * t_rel - 2.0 * w * (nu[0] * reld[0] + nu[1] * reld[1])
                + tt[0] * jdqd[0]
                + tt[1] * jdqd[1];
        }
        con
    }

    /// Accelerations at `(x, v)` under the held torque into `acc`; contact forces into `cs`.
    fn dynamics(
        &mut self,
        x: &[f64],
        v: &[f64],
        acc_out: Option<&mut [f64]>,
        cs: &mut [ContactState],
    ) -> Result<()> {
        let p = self.prepare(x, v, cs)?;
        self.accelerate(&p, acc_out, cs);
        Ok(())
    }

    /// The torque-independent part of an evaluation at `(x, v)`: contact geometry, the
    /// Cholesky factors of `M` (left in `self.chol`), `Y = M^-1 G^T`, `S = G Y` and the
    /// generalised forces without the torque.
    fn prepare(&mut self, x: &[f64], v: &[f64], cs: &mut [ContactState]) -> Result<Prepared> {
        let nq = self.nq();
        let mut gdel = [[0.0; R]; H];
        let mut frames = [[[0.0; 2]; 2]; H];
        let con = self.geometry(x, v, &mut gdel, cs, &mut frames);
        if !con.spd {
            return Err(Error::Simulation {
                t: self.t,
                reason: "arm inertia matrix not positive definite".into(),
            });
        }
        // Q without the torque: -h - sum_i f_n,i grad delta_i.
        let mut q_rest = [0.0; NMAX];
        for i in 0..self.hands() {
            let o = self.offs[i];
            for k in 0..self.ns[i] {
                q_rest[o + k] = -self.ev[i].h[k];
            }
        }
        let mut fnorm = [0.0; H];
        for i in 0..self.hands() {
            fnorm[i] = self.contact.k_stiff * cs[i].delta + self.contact.d_stiff * cs[i].delta_dot;
            let (o, n) = (self.offs[i], self.ns[i]);
            for k in 0..n {
                q_rest[o + k] -= fnorm[i] * gdel[i][k];
            }
            for c in 0..3 {
                q_rest[nq + c] -= fnorm[i] * gdel[i][n + c];
            }
        }
        let (y, schur) = self.schur(&con.g);
        if !(schur.det.abs() > 0.0) {
            return Err(Error::Simulation {
                t: self.t,
                reason: "constraint matrix G M^-1 G^T singular".into(),
            });
        }
        Ok(Prepared {
            g: con.g,
            gamma: con.gamma,
            y,
            schur,
            q_rest,
            fnorm,
            frames,
        })
    }

    /// Finish an evaluation for the held torque: `u = M^-1 Q`, `S lambda = -gamma - G u`,
    /// `a = u + Y lambda`, the contact forces on the object. Uses the factors of `prepare`.
    fn accelerate(&self, p: &Prepared, acc_out: Option<&mut [f64]>, cs: &mut [ContactState]) {
        let nq = self.nq();
        let mut u = p.q_rest;
        for k in 0..nq {
            u[k] += self.tau[k];
        }
        self.solve_m(&mut u);
        let nh = self.hands();
        let mut rhs = [0.0; H];
        for a in 0..nh {
            rhs[a] = -p.gamma[a];
            let (o, n) = (self.offs[a], self.ns[a]);
            for k in 0..n {
                rhs[a] -= p.g[a][k] * u[o + k];
            }
            for c in 0..3 {
                rhs[a] -= p.g[a][n + c] * u[nq + c];
            }
        }
        let lam = p.schur.solve(&rhs);
        for i in 0..nh {
            let [nu, tt] = p.frames[i];
            cs[i].force = [
                p.fnorm[i] * nu[0] - lam[i] * tt[0],
                p.fnorm[i] * nu[1] - lam[i] * tt[1],
            ];
        }
        if let Some(acc) = acc_out {
            // arm i's joints see only row i; the object every row, summed in row order
            for i in 0..nh {
                let (o, n) = (self.offs[i], self.ns[i]);
                for k in 0..n {
                    acc[o + k] = u[o + k] + p.y[i][k] * lam[i];
                }
            }
            for c in 0..3 {
                let mut s = u[nq + c];
                for a in 0..nh {
                    s += p.y[a][self.ns[a] + c] * lam[a];
                }
                acc[nq + c] = s;
            }
        }
    }

    /// `Y = M^-1 G^T` (one row per contact) and the Schur complement `S = G Y` (`n x n`),
    /// factored ([`Schur`]), with the current Cholesky factors. Row i of `G` touches only arm i and the object, so only those
    /// blocks are solved.
    fn schur(&self, g: &[[f64; R]; H]) -> ([[f64; R]; H], Schur) {
        let nh = self.hands();
        let mut y = *g;
        for (i, yi) in y.iter_mut().enumerate().take(nh) {
            self.solve_m_arm(yi, i);
        }
        // S_ab = G_a . Y_b: arm a's block where a = b, the object's entries always.
        let mut sm = [[0.0; H]; H];
        for a in 0..nh {
            let na = self.ns[a];
            for b in 0..nh {
                let nb = self.ns[b];
                if a == b {
                    for k in 0..na {
                        sm[a][b] += g[a][k] * y[b][k];
                    }
                }
                for c in 0..3 {
                    sm[a][b] += g[a][na + c] * y[b][nb + c];
                }
            }
        }
        (y, Schur::factor(sm, nh))
    }

    /// `row . v` for contact `arm`'s compact row and a full coordinate vector `v`: its arm's
    /// joints, then the object's three.
    fn row_dot(&self, row: &[f64; R], arm: usize, v: &[f64]) -> f64 {
        let (o, n, nq) = (self.offs[arm], self.ns[arm], self.nq());
        (0..n)
            .map(|k| row[k] * v[o + k])
            .chain((0..3).map(|c| row[n + c] * v[nq + c]))
            .sum()
    }

    /// `v <- M^-1 v` for contact `arm`'s compact row (zero outside its arm and the object).
    fn solve_m_arm(&self, v: &mut [f64; R], arm: usize) {
        let n = self.ns[arm];
        chol_solve(&self.chol[arm], &mut v[..n]);
        for c in 0..3 {
            v[n + c] /= self.obj.inertia_diag()[c];
        }
    }

    /// `v <- M^-1 v` in place (first `nt` entries), using the current Cholesky factors.
    fn solve_m(&self, v: &mut [f64; NMAX]) {
        for i in 0..self.hands() {
            let o = self.offs[i];
            chol_solve(&self.chol[i], &mut v[o..o + self.ns[i]]);
        }
        let nq = self.nq();
        for c in 0..3 {
            v[nq + c] /= self.obj.inertia_diag()[c];
        }
    }

    /// Recompute `contacts` (forces at the current state with the held torque).
    fn refresh_contacts(&mut self) {
        let (x, v) = (std::mem::take(&mut self.x), std::mem::take(&mut self.v));
        let mut cs = [ContactState::default(); H];
        self.prepared = match self.prepare(&x, &v, &mut cs) {
            Ok(p) => {
                self.accelerate(&p, None, &mut cs);
                Some(p)
            }
            Err(_) => None,
        };
        self.x = x;
        self.v = v;
        let nh = self.hands();
        self.contacts.copy_from_slice(&cs[..nh]);
    }

    /// Project `(x, v)` onto `g = 0` (three Newton iterations, mass-weighted) and `G v = 0`.
    fn project(&mut self) {
        self.prepared = None; // the factors in `chol` are about to change
        let nq = self.nq();
        let mut x = std::mem::take(&mut self.x);
        let mut v = std::mem::take(&mut self.v);
        let nh = self.hands();
        let mut gdel = [[0.0; R]; H];
        let mut frames = [[[0.0; 2]; 2]; H];
        let mut cs = [ContactState::default(); H];
        // One Newton pass on g = 0 (the RK4 drift is ~1e-12 m, so one pass reaches round-off),
        // then the velocity projection at the corrected positions.
        for pass in 0..2 {
            let con = self.geometry(&x, &v, &mut gdel, &mut cs, &mut frames);
            if !con.spd {
                break;
            }
            let (y, schur) = self.schur(&con.g);
            if schur.det.abs() == 0.0 {
                break;
            }
            // rhs: position residual for the first passes, velocity residual for the last.
            let rhs = if pass == 0 {
                con.resid
            } else {
                let mut r = [0.0; H];
                for (a, ra) in r.iter_mut().enumerate().take(nh) {
                    *ra = self.row_dot(&con.g[a], a, &v);
                }
                r
            };
            let mu = schur.solve(&rhs);
            let target = if pass == 0 { &mut x } else { &mut v };
            for i in 0..nh {
                let (o, n) = (self.offs[i], self.ns[i]);
                for k in 0..n {
                    let mut s = 0.0;
                    s += y[i][k] * mu[i];
                    target[o + k] -= s;
                }
            }
            for c in 0..3 {
                let mut s = 0.0;
                for a in 0..nh {
                    s += y[a][self.ns[a] + c] * mu[a];
                }
                target[nq + c] -= s;
            }
        }
        self.x = x;
        self.v = v;
    }

    /// One control period under torque `tau` (held): `substeps` RK4 steps, projection, and
    /// the contact forces at the new state with this torque (what the sensor reads next). A
    /// refused torque or a failed period (an error) leaves the plant as it was before the call.
    pub fn step(&mut self, tau: &[f64]) -> Result<()> {
        check_len("tau", tau, self.nq())?;
        check_finite("tau", tau)?;
        self.saved_x.copy_from_slice(&self.x);
        self.saved_v.copy_from_slice(&self.v);
        self.saved_tau.copy_from_slice(&self.tau);
        let (t0, projections) = (self.t, self.projections);
        let r = self.advance(tau);
        if r.is_err() {
            // a failed period leaves the plant at the state it started from; the evaluation
            // there (and the factors stage 0 reuses) is redone from that state
            self.x.copy_from_slice(&self.saved_x);
            self.v.copy_from_slice(&self.saved_v);
            self.tau.copy_from_slice(&self.saved_tau);
            (self.t, self.projections) = (t0, projections);
            self.refresh_contacts();
        }
        r
    }

    fn advance(&mut self, tau: &[f64]) -> Result<()> {
        self.tau.copy_from_slice(tau);
        let h = self.dt / self.substeps as f64;
        for _ in 0..self.substeps {
            self.rk4(h)?;
            self.t += h;
        }
        self.project();
        if let Some(i) = self
            .x
            .iter()
            .chain(self.v.iter())
            .position(|z| !z.is_finite())
        {
            return Err(Error::Simulation {
                t: self.t,
                reason: format!("non-finite state entry {i}"),
            });
        }
        self.refresh_contacts();
        Ok(())
    }

    fn rk4(&mut self, h: f64) -> Result<()> {
        let nt = self.nx();
        let mut cs = [ContactState::default(); H];
        let x0 = std::mem::take(&mut self.x);
        let v0 = std::mem::take(&mut self.v);
        let mut xs = std::mem::take(&mut self.xs);
        let mut vs = std::mem::take(&mut self.vs);
        let mut acc = std::mem::take(&mut self.acc);
        let mut ks = [
            std::mem::take(&mut self.k1),
            std::mem::take(&mut self.k2),
            std::mem::take(&mut self.k3),
            std::mem::take(&mut self.k4),
        ];
        let mut result = Ok(());
        for stage in 0..4 {
            let c = match stage {
                0 => 0.0,
                3 => h,
                _ => 0.5 * h,
            };
            if stage == 0 {
                xs.copy_from_slice(&x0);
                vs.copy_from_slice(&v0);
            } else {
                let (dx, dv) = &ks[stage - 1];
                for k in 0..nt {
                    xs[k] = x0[k] + c * dx[k];
                    vs[k] = v0[k] + c * dv[k];
                }
            }
            // Stage 0 is at the state `refresh_contacts` just prepared: only the torque changed.
            let step = match (stage, self.prepared.take()) {
                (0, Some(p)) => {
                    self.accelerate(&p, Some(&mut acc), &mut cs);
                    Ok(())
                }
                _ => self.dynamics(&xs, &vs, Some(&mut acc), &mut cs),
            };
            if let Err(e) = step {
                result = Err(e);
                break;
            }
            let (dx, dv) = &mut ks[stage];
            dx.copy_from_slice(&vs);
            dv.copy_from_slice(&acc);
        }
        let mut x = x0;
        let mut v = v0;
        if result.is_ok() {
            for k in 0..nt {
                x[k] += h / 6.0 * (ks[0].0[k] + 2.0 * ks[1].0[k] + 2.0 * ks[2].0[k] + ks[3].0[k]);
                v[k] += h / 6.0 * (ks[0].1[k] + 2.0 * ks[1].1[k] + 2.0 * ks[2].1[k] + ks[3].1[k]);
            }
        }
        self.x = x;
        self.v = v;
        self.xs = xs;
        self.vs = vs;
        self.acc = acc;
        let [a, b, c, d] = ks;
        self.k1 = a;
        self.k2 = b;
        self.k3 = c;
        self.k4 = d;
        result
    }

    /// Fill `meas` with the current state and the contact forces (world, on the object).
    pub fn measure(&self, meas: &mut Measurement) {
        measure_state(self.t, &self.x, &self.v, meas);
        for i in 0..self.hands() {
            meas.f[2 * i] = self.contacts[i].force[0];
            meas.f[2 * i + 1] = self.contacts[i].force[1];
        }
    }

    /// Total mechanical energy, J: kinetic (arms with pads, object) + contact springs.
    pub fn energy(&self) -> f64 {
        let nq = self.nq();
        let mut e = 0.0;
        for i in 0..self.hands() {
            let o = self.offs[i];
            let n = self.ns[i];
            e += self.arms[i].kinetic_energy(
                &self.x[o..o + n],
                &self.v[o..o + n],
                self.contact.pad_mass,
            );
        }
        for c in 0..3 {
            e += 0.5 * self.obj.inertia_diag()[c] * self.v[nq + c] * self.v[nq + c];
        }
        for cs in &self.contacts {
            e += 0.5 * self.contact.k_stiff * cs.delta * cs.delta;
        }
        e
    }

    /// Largest tangential constraint residual `|g_i|`, m.
    pub fn residual(&self) -> f64 {
        self.contacts[1..]
            .iter()
            .fold(self.contacts[0].residual.abs(), |m, c| {
                m.max(c.residual.abs())
            })
    }
}

/// Set a plant's positions `x = (q, phi)` and velocities `v = (q_dot, phi_dot)` from the
/// stacked joint values and the object's, checked for length (`x` holds `q.len() + 3`) and
/// finiteness first (a refused state changes nothing). Shared by both closed chains.
pub(crate) fn set_state(
    x: &mut [f64],
    v: &mut [f64],
    q: &[f64],
    qd: &[f64],
    phi: [f64; 3],
    phi_dot: [f64; 3],
) -> Result<()> {
    let n = x.len() - 3;
    check_len("q", q, n)?;
    check_len("qd", qd, n)?;
    check_finite("q", q)?;
    check_finite("qd", qd)?;
    check_finite("phi", &phi)?;
    check_finite("phi_dot", &phi_dot)?;
    x[..n].copy_from_slice(q);
    x[n..].copy_from_slice(&phi);
    v[..n].copy_from_slice(qd);
    v[n..].copy_from_slice(&phi_dot);
    Ok(())
}

/// The state part of a measurement (`t`, `q`, `q_dot`, `phi`, `phi_dot`) from a plant's
/// time, positions and velocities. Shared by both closed chains.
pub(crate) fn measure_state(t: f64, x: &[f64], v: &[f64], meas: &mut Measurement) {
    let nq = x.len() - 3;
    meas.t = t;
    meas.q.copy_from_slice(&x[..nq]);
    meas.qd.copy_from_slice(&v[..nq]);
    meas.pose.copy_from_slice(&x[nq..]);
    meas.twist.copy_from_slice(&v[nq..]);
}

/// A contact site's `(nu_b . d, t_b . d)` (m, `t_b = S nu_b`): what the penetration and the
/// tangential residual subtract (`-a` and 0 for the default sites).
pub(crate) fn site_depth(s: &crate::model::ContactSite) -> [f64; 2] {
    let (d, n) = (s.at, s.normal);
    [n[0] * d[0] + n[1] * d[1], -n[1] * d[0] + n[0] * d[1]]
}

/// The Schur complement `S = G M^-1 G^T` of one evaluation, ready to solve: two arms `S`
/// itself and `det S` (the closed form: the paper pair's bits), more its LU factors by
/// Gaussian elimination with partial pivoting (factored once, allocation-free).
#[derive(Debug, Clone, Copy)]
struct Schur {
    /// `S` (two arms), or `L` below the diagonal (unit diagonal) and `U` on and above it.
    m: [[f64; H]; H],
    /// The row swapped into place at each elimination step (more than two arms).
    piv: [usize; H],
    /// `det S` (two arms), or the smallest pivot's magnitude (0 or NaN: singular).
    det: f64,
    nh: usize,
}

impl Schur {
    fn factor(sm: [[f64; H]; H], nh: usize) -> Schur {
        let mut s = Schur {
            m: sm,
            piv: [0; H],
            det: 0.0,
            nh,
        };
        if nh == 2 {
            s.det = sm[0][0] * sm[1][1] - sm[0][1] * sm[1][0];
            return s;
        }
        let a = &mut s.m;
        let mut smallest = f64::INFINITY;
        for c in 0..nh {
            let p = (c..nh)
                .max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))
                .unwrap_or(c);
            a.swap(c, p);
            s.piv[c] = p;
            smallest = smallest.min(a[c][c].abs());
            if !(a[c][c].abs() > 0.0) {
                return s; // singular: det stays 0
            }
            for r in c + 1..nh {
                let f = a[r][c] / a[c][c];
                for k in c + 1..nh {
                    a[r][k] -= f * a[c][k];
                }
                a[r][c] = f;
            }
        }
        s.det = smallest;
        s
    }

    /// `S x = rhs` (first `nh` entries).
    fn solve(&self, rhs: &[f64; H]) -> [f64; H] {
        let (a, nh) = (&self.m, self.nh);
        let mut x = [0.0; H];
        if nh == 2 {
            x[0] = (a[1][1] * rhs[0] - a[0][1] * rhs[1]) / self.det;
            x[1] = (-a[1][0] * rhs[0] + a[0][0] * rhs[1]) / self.det;
            return x;
        }
        let mut b = *rhs;
        for c in 0..nh {
            b.swap(c, self.piv[c]);
            for r in c + 1..nh {
                b[r] -= a[r][c] * b[c];
            }
        }
        for r in (0..nh).rev() {
            let mut s = b[r];
            for k in r + 1..nh {
                s -= a[r][k] * x[k];
            }
            x[r] = s / a[r][r];
        }
        x
    }
}

/// Lower Cholesky factor of the SPD matrix `a` into `l` (allocation-free).
pub(crate) fn cholesky(a: &DMatrix<f64>, l: &mut DMatrix<f64>) -> std::result::Result<(), ()> {
    let n = a.nrows();
    l.fill(0.0);
    for j in 0..n {
        let mut s = a[(j, j)];
        for k in 0..j {
            s -= l[(j, k)] * l[(j, k)];
        }
        if !(s > 0.0) {
            return Err(());
        }
        let d = s.sqrt();
        l[(j, j)] = d;
        for i in (j + 1)..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s / d;
        }
    }
    Ok(())
}

/// Solve `L L^T x = b` in place (`L` lower triangular, column-major storage).
pub(crate) fn chol_solve(l: &DMatrix<f64>, b: &mut [f64]) {
    let n = l.nrows();
    let d = l.as_slice();
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= d[i + k * n] * b[k];
        }
        b[i] = s / d[i + i * n];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in (i + 1)..n {
            s -= d[k + i * n] * b[k];
        }
        b[i] = s / d[i + i * n];
    }
}

/// The closed loop's view of the plant ([`crate::run::run`]).
impl Plant for ClosedChain {
    fn measure(&mut self, meas: &mut Measurement) -> std::result::Result<(), Stop> {
        ClosedChain::measure(self, meas);
        Ok(())
    }
    fn step(&mut self, tau: &[f64]) -> std::result::Result<(), Stop> {
        ClosedChain::step(self, tau).map_err(Stop::plant)
    }
    fn delta(&self) -> Vec<f64> {
        self.contacts.iter().map(|c| c.delta).collect()
    }
    fn residual(&self) -> f64 {
        ClosedChain::residual(self)
    }
}
