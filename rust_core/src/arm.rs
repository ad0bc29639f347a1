//! Planar serial arm with `n` revolute joints about z: forward kinematics, Jacobian and its time
//! derivative, joint-space inertia `M(q)`, bias `h(q, q_dot)`, manipulability with gradient and
//! Hessian.
//!
//! Frames and conventions: all positions, Jacobians and forces are in the world frame (the
//! horizontal plane; gravity is normal to it and does no work, so `h` holds only Coriolis and
//! centrifugal terms). Joint `k` sits at the start of link `k`; `theta_k = beta + q_1 + ... + q_k`
//! is the world angle of link `k`. Each link is a bar with its COM at `l_k / 2` and inertia
//! `I_k` about the COM. An optional point mass `pad_mass` rides at the tip (the MuJoCo pad).
//!
//! Eq. (1) of the paper is `tau = M q_dd + h + J^T f`, with `f` the force the tip applies on the
//! object. Every call here works on stack storage (at most [`MAX_LINKS`] links) and writes into
//! caller-owned buffers: nothing allocates, except the free-arm integrator (`free_acceleration`,
//! `free_rk4_step`), which factors a heap matrix and serves only the open-loop check.

use nalgebra::DMatrix;

use std::sync::Arc;

use crate::model::{ArmParams, MAX_LINKS};

#[inline]
fn u(th: f64) -> [f64; 2] {
    [th.cos(), th.sin()]
}

/// Positions along the chain: joint origins `p_k`, link COMs `c_k`, link angles and the tip.
struct Chain {
    n: usize,
    theta: [f64; MAX_LINKS],
    e: [[f64; 2]; MAX_LINKS],
    joint: [[f64; 2]; MAX_LINKS],
    com: [[f64; 2]; MAX_LINKS],
    tip: [f64; 2],
}

/// One planar arm (immutable model part).
#[derive(Debug, Clone, PartialEq)]
pub struct Arm {
    /// The arm's parameters (base pose, lengths, masses, inertias), shared with the
    /// [`crate::model::Model`] they come from.
    pub params: Arc<ArmParams>,
}

impl Arm {
    /// Wrap validated parameters: a model's shared ones (`model.arms[i].clone()`, an [`Arc`]
    /// clone) or an `ArmParams` of its own. Panics if the arm has more than [`MAX_LINKS`] links
    /// (the model loader rejects those first).
    pub fn new(params: impl Into<Arc<ArmParams>>) -> Arm {
        let params = params.into();
        assert!(params.n() <= MAX_LINKS, "at most {MAX_LINKS} links");
        Arm { params }
    }

    /// Number of joints `n`.
    pub fn n(&self) -> usize {
        self.params.n()
    }

    /// The arm's characteristic length, m: the mean link length `sum l_j / n`. It turns the
    /// tip-angle row of the rigid grasp's `J` (rad) into metres for the conditioning
    /// ([`crate::decompose::Decomposition::with_angle_scale`]).
    pub fn characteristic_length(&self) -> f64 {
        self.params.lengths.iter().sum::<f64>() / self.n() as f64
    }

    fn chain(&self, q: &[f64]) -> Chain {
        let n = self.n();
        debug_assert_eq!(q.len(), n);
        let p = &self.params;
        let mut c = Chain {
            n,
            theta: [0.0; MAX_LINKS],
            e: [[0.0; 2]; MAX_LINKS],
            joint: [[0.0; 2]; MAX_LINKS],
            com: [[0.0; 2]; MAX_LINKS],
            tip: [0.0; 2],
        };
        let mut th = p.base_angle;
        let mut pos = p.base;
        for k in 0..n {
            th += q[k];
            let e = u(th);
            c.theta[k] = th;
            c.e[k] = e;
            c.joint[k] = pos;
            c.com[k] = [
                pos[0] + 0.5 * p.lengths[k] * e[0],
                pos[1] + 0.5 * p.lengths[k] * e[1],
            ];
            pos = [pos[0] + p.lengths[k] * e[0], pos[1] + p.lengths[k] * e[1]];
        }
        c.tip = pos;
        c
    }

    /// Tip pose in the world: `(x, y)` in m and the last link's world angle `theta_n` in rad.
    pub fn tip(&self, q: &[f64]) -> [f64; 3] {
        let c = self.chain(q);
        [c.tip[0], c.tip[1], c.theta[self.n() - 1]]
    }

    /// World positions of the joints and the tip, `(n + 1)` points, m (for drawing).
    pub fn joint_positions(&self, q: &[f64], out: &mut [[f64; 2]]) {
        let c = self.chain(q);
        out[..c.n].copy_from_slice(&c.joint[..c.n]);
        out[c.n] = c.tip;
    }

    /// Tip Jacobian `J` (`rows x n`, rows = 2: `d(tip xy)/dq`; rows = 3 adds `d(theta_n)/dq`),
    /// world frame, m/rad and rad/rad. Column `j` is `S (tip - p_j)` with `S` the 90-degree turn.
    pub fn jacobian_into(&self, q: &[f64], out: &mut DMatrix<f64>) {
        let c = self.chain(q);
        self.jacobian_c(&c, out)
    }

    fn jacobian_c(&self, c: &Chain, out: &mut DMatrix<f64>) {
        let rows = out.nrows();
        for j in 0..c.n {
            out[(0, j)] = -(c.tip[1] - c.joint[j][1]);
            out[(1, j)] = c.tip[0] - c.joint[j][0];
            if rows > 2 {
                out[(2, j)] = 1.0;
            }
        }
    }

    /// Time derivative of the tip Jacobian, `J_dot(q, q_dot)`, same shape as [`Arm::jacobian_into`]:
    /// column `j` is `-sum_{k >= j} l_k omega_k u(theta_k)`, `omega_k` the world rate of link `k`.
    pub fn jacobian_dot_into(&self, q: &[f64], qd: &[f64], out: &mut DMatrix<f64>) {
        let c = self.chain(q);
        self.jacobian_dot_c(&c, qd, out)
    }

    fn jacobian_dot_c(&self, c: &Chain, qd: &[f64], out: &mut DMatrix<f64>) {
        let l = &self.params.lengths;
        let rows = out.nrows();
        let mut omega = 0.0;
        let mut term = [[0.0; 2]; MAX_LINKS];
        for k in 0..c.n {
            omega += qd[k];
            let e = c.e[k];
            term[k] = [-l[k] * omega * e[0], -l[k] * omega * e[1]];
        }
        let mut acc = [0.0, 0.0];
        for j in (0..c.n).rev() {
            acc[0] += term[j][0];
            acc[1] += term[j][1];
            out[(0, j)] = acc[0];
            out[(1, j)] = acc[1];
            if rows > 2 {
                out[(2, j)] = 0.0;
            }
        }
    }

    /// `J_dot q_dot` of the tip position, m/s^2 (world): `-sum_k l_k omega_k^2 u(theta_k)`.
    /// The angle row of a rigid grasp has `J_dot q_dot = 0`.
    pub fn jdot_qdot(&self, q: &[f64], qd: &[f64]) -> [f64; 2] {
        let c = self.chain(q);
        self.jdot_qdot_c(&c, qd)
    }

    fn jdot_qdot_c(&self, c: &Chain, qd: &[f64]) -> [f64; 2] {
        let l = &self.params.lengths;
        let mut omega = 0.0;
        let mut a = [0.0, 0.0];
        for k in 0..c.n {
            omega += qd[k];
            let e = c.e[k];
            a[0] -= l[k] * omega * omega * e[0];
            a[1] -= l[k] * omega * omega * e[1];
        }
        a
    }

    /// Joint-space inertia `M(q)` (`n x n`, kg m^2), with a point mass `pad_mass` (kg) at the tip:
    /// `M_ij = sum_{k >= max(i,j)} [m_k (c_k - p_i).(c_k - p_j) + I_k] + m_pad (t - p_i).(t - p_j)`.
    pub fn mass_matrix_into(&self, q: &[f64], pad_mass: f64, out: &mut DMatrix<f64>) {
        let c = self.chain(q);
        self.mass_matrix_c(&c, pad_mass, out)
    }

    fn mass_matrix_c(&self, c: &Chain, pad_mass: f64, out: &mut DMatrix<f64>) {
        let p = &self.params;
        for i in 0..c.n {
            for j in i..c.n {
                let mut s = 0.0;
                for k in j..c.n {
                    let di = [c.com[k][0] - c.joint[i][0], c.com[k][1] - c.joint[i][1]];
                    let dj = [c.com[k][0] - c.joint[j][0], c.com[k][1] - c.joint[j][1]];
                    s += p.masses[k] * (di[0] * dj[0] + di[1] * dj[1]) + p.inertias[k];
                }
                let ti = [c.tip[0] - c.joint[i][0], c.tip[1] - c.joint[i][1]];
                let tj = [c.tip[0] - c.joint[j][0], c.tip[1] - c.joint[j][1]];
                s += pad_mass * (ti[0] * tj[0] + ti[1] * tj[1]);
                out[(i, j)] = s;
                out[(j, i)] = s;
            }
        }
    }

    /// Bias torques `h(q, q_dot) = C(q, q_dot) q_dot` (`n`, N m): Coriolis and centrifugal terms
    /// of eq. (1), `h_i = sum_{k >= i} m_k (S (c_k - p_i)) . a_k` with `a_k` the COM acceleration
    /// at `q_dd = 0`; plus the tip point mass `pad_mass`. No gravity (horizontal plane).
    pub fn bias_into(&self, q: &[f64], qd: &[f64], pad_mass: f64, out: &mut [f64]) {
        let c = self.chain(q);
        self.bias_c(&c, qd, pad_mass, out)
    }

    fn bias_c(&self, c: &Chain, qd: &[f64], pad_mass: f64, out: &mut [f64]) {
        let l = &self.params.lengths;
        let m = &self.params.masses;
        // Bias accelerations of the COMs and of the tip.
        let mut acom = [[0.0; 2]; MAX_LINKS];
        let mut acc = [0.0, 0.0];
        let mut omega = 0.0;
        for k in 0..c.n {
            omega += qd[k];
            let e = c.e[k];
            let w2 = omega * omega;
            acom[k] = [
                acc[0] - 0.5 * l[k] * w2 * e[0],
                acc[1] - 0.5 * l[k] * w2 * e[1],
            ];
            acc = [acc[0] - l[k] * w2 * e[0], acc[1] - l[k] * w2 * e[1]];
        }
        for i in 0..c.n {
            let mut s = 0.0;
            for k in i..c.n {
                let d = [c.com[k][0] - c.joint[i][0], c.com[k][1] - c.joint[i][1]];
                s += m[k] * (-d[1] * acom[k][0] + d[0] * acom[k][1]);
            }
            let d = [c.tip[0] - c.joint[i][0], c.tip[1] - c.joint[i][1]];
            s += pad_mass * (-d[1] * acc[0] + d[0] * acc[1]);
            out[i] = s;
        }
    }

    /// Joint torques `J(q)^T f` (N m) that balance a force `f` (N, world) exerted by the tip
    /// (the static part of eq. 1: `tau = ... + J^T f`, `f` the force on the object).
    pub fn jacobian_transpose_times(&self, q: &[f64], f: [f64; 2], out: &mut [f64]) {
        let n = self.n();
        let mut j = DMatrix::zeros(2, n);
        self.jacobian_into(q, &mut j);
        for k in 0..n {
            out[k] = j[(0, k)] * f[0] + j[(1, k)] * f[1];
        }
    }

    /// Joint accelerations of the free arm (no object, no contact): `q_dd = M^-1 (tau - h)`
    /// (eq. 1 with `f = 0`), rad/s^2, for the tip point mass `pad_mass` (kg). Returns `false`
    /// (and leaves `out` unspecified) when `M` does not factor.
    pub fn free_acceleration(
        &self,
        q: &[f64],
        qd: &[f64],
        tau: &[f64],
        pad_mass: f64,
        out: &mut [f64],
    ) -> bool {
        let n = self.n();
        let c = self.chain(q);
        let mut m = DMatrix::zeros(n, n);
        self.mass_matrix_c(&c, pad_mass, &mut m);
        let mut h = [0.0; MAX_LINKS];
        self.bias_c(&c, qd, pad_mass, &mut h[..n]);
        let Some(ch) = m.cholesky() else {
            return false;
        };
        let rhs = nalgebra::DVector::from_iterator(n, (0..n).map(|i| tau[i] - h[i]));
        let a = ch.solve(&rhs);
        out[..n].copy_from_slice(a.as_slice());
        true
    }

    /// One classical RK4 step of length `h` (s) of the free arm under the held torque `tau`
    /// (N m): updates `q` (rad) and `qd` (rad/s) in place. Returns `false` when `M` did not
    /// factor at a stage (the state is then left unchanged). The open-loop level compares this
    /// with MuJoCo's RK4 on the same arm.
    pub fn free_rk4_step(
        &self,
        q: &mut [f64],
        qd: &mut [f64],
        tau: &[f64],
        pad_mass: f64,
        h: f64,
    ) -> bool {
        let n = self.n();
        let mut k = [[[0.0; MAX_LINKS]; 2]; 4];
        let mut qs = [0.0; MAX_LINKS];
        let mut vs = [0.0; MAX_LINKS];
        let c = [0.0, 0.5 * h, 0.5 * h, h];
        for st in 0..4 {
            for i in 0..n {
                let (dq, dv) = if st == 0 {
                    (0.0, 0.0)
                } else {
                    (k[st - 1][0][i], k[st - 1][1][i])
                };
                qs[i] = q[i] + c[st] * dq;
                vs[i] = qd[i] + c[st] * dv;
            }
            k[st][0][..n].copy_from_slice(&vs[..n]);
            let mut a = [0.0; MAX_LINKS];
            if !self.free_acceleration(&qs[..n], &vs[..n], tau, pad_mass, &mut a[..n]) {
                return false;
            }
            k[st][1][..n].copy_from_slice(&a[..n]);
        }
        for i in 0..n {
            q[i] += h / 6.0 * (k[0][0][i] + 2.0 * k[1][0][i] + 2.0 * k[2][0][i] + k[3][0][i]);
            qd[i] += h / 6.0 * (k[0][1][i] + 2.0 * k[1][1][i] + 2.0 * k[2][1][i] + k[3][1][i]);
        }
        true
    }

    /// Kinetic energy `0.5 q_dot^T M q_dot`, J, computed from link velocities (not from `M`).
    pub fn kinetic_energy(&self, q: &[f64], qd: &[f64], pad_mass: f64) -> f64 {
        let c = self.chain(q);
        let p = &self.params;
        let mut v = [0.0, 0.0];
        let mut omega = 0.0;
        let mut t = 0.0;
        for k in 0..c.n {
            omega += qd[k];
            let e = c.e[k];
            let vc = [
                v[0] - 0.5 * p.lengths[k] * omega * e[1],
                v[1] + 0.5 * p.lengths[k] * omega * e[0],
            ];
            t += 0.5 * p.masses[k] * (vc[0] * vc[0] + vc[1] * vc[1])
                + 0.5 * p.inertias[k] * omega * omega;
            v = [
                v[0] - p.lengths[k] * omega * e[1],
                v[1] + p.lengths[k] * omega * e[0],
            ];
        }
        t + 0.5 * pad_mass * (v[0] * v[0] + v[1] * v[1])
    }

    /// Manipulability `w = sqrt(det(J J^T))` of the tip position rows, m^2.
    pub fn manipulability(&self, q: &[f64]) -> f64 {
        let c = self.chain(q);
        let (a, b, cc) = jjt(&c);
        (a * cc - b * b).max(0.0).sqrt()
    }

    /// Gradient `dw/dq` (`n`, m^2/rad): `dw/dq_i = tr(adj(J J^T) dJ/dq_i J^T) / w`, which equals
    /// `w tr(J^+ dJ/dq_i)`; `dJ/dq_i` has column `j` equal to `-(tip - p_max(i,j))`. At `w = 0`
    /// (gradient undefined) the division uses `max(w, 1e-12)` so the result stays finite.
    /// Returns `w`.
    pub fn manipulability_grad(&self, q: &[f64], out: &mut [f64]) -> f64 {
        let c = self.chain(q);
        let (a, b, cc) = jjt(&c);
        let w = (a * cc - b * b).max(0.0).sqrt();
        // adj(JJ^T) = [[cc, -b], [-b, a]]
        let g = [[cc, -b], [-b, a]];
        for (i, o) in out.iter_mut().enumerate().take(c.n) {
            // tr(G D J^T) = sum_{r,s} G_rs sum_j D_sj J_rj
            let mut tr = 0.0;
            for j in 0..c.n {
                let k = i.max(j);
                let d = [-(c.tip[0] - c.joint[k][0]), -(c.tip[1] - c.joint[k][1])];
                let jj = [-(c.tip[1] - c.joint[j][1]), c.tip[0] - c.joint[j][0]];
                for r in 0..2 {
                    for s in 0..2 {
                        tr += g[r][s] * d[s] * jj[r];
                    }
                }
            }
            *o = tr / w.max(1e-12);
        }
        w
    }

    /// Hessian of `w` (`n x n`, m^2/rad^2), analytic. With `d_j = tip - p_j`,
    /// `P = sum_j d_j d_j^T` (so `w^2 = det P`), `dd_j/dq_i = S d_max(i,j)` and
    /// `d2d_j/dq_i dq_k = -d_max(i,j,k)`: `w_ik = D_ik / (2w) - D_i D_k / (4 w^3)` with
    /// `D = det P`. Checked against second differences of `w` in the tests.
    pub fn manipulability_hessian_into(&self, q: &[f64], out: &mut DMatrix<f64>) {
        let c = self.chain(q);
        let mut g = [0.0; MAX_LINKS];
        self.manipulability_all_c(&c, &mut g, out);
    }

    /// `w`, its gradient (into `grad`) and its Hessian (into `hess`) from one chain pass.
    pub fn manipulability_all(&self, q: &[f64], grad: &mut [f64], hess: &mut DMatrix<f64>) -> f64 {
        let c = self.chain(q);
        self.manipulability_all_c(&c, grad, hess)
    }

    fn manipulability_all_c(&self, c: &Chain, grad: &mut [f64], hess: &mut DMatrix<f64>) -> f64 {
        let n = c.n;
        let mut d = [[0.0; 2]; MAX_LINKS];
        for j in 0..n {
            d[j] = [c.tip[0] - c.joint[j][0], c.tip[1] - c.joint[j][1]];
        }
        // P entries (xx, xy, yy) and first derivatives.
        let (mut pxx, mut pxy, mut pyy) = (0.0, 0.0, 0.0);
        for dj in d.iter().take(n) {
            pxx += dj[0] * dj[0];
            pxy += dj[0] * dj[1];
            pyy += dj[1] * dj[1];
        }
        let mut p1 = [[0.0; 3]; MAX_LINKS];
        for i in 0..n {
            let (mut a, mut b, mut cc) = (0.0, 0.0, 0.0);
            for j in 0..n {
                let dm = d[i.max(j)];
                let di = [-dm[1], dm[0]]; // S d_max(i,j)
                a += 2.0 * di[0] * d[j][0];
                b += di[0] * d[j][1] + d[j][0] * di[1];
                cc += 2.0 * di[1] * d[j][1];
            }
            p1[i] = [a, b, cc];
        }
        let det = pxx * pyy - pxy * pxy;
        let w = det.max(0.0).sqrt();
        let wg = w.max(1e-12);
        let mut d1 = [0.0; MAX_LINKS];
        for i in 0..n {
            let [a, b, cc] = p1[i];
            d1[i] = a * pyy + pxx * cc - 2.0 * pxy * b;
            grad[i] = d1[i] / (2.0 * wg);
        }
        for i in 0..n {
            for k in i..n {
                let (mut a, mut b, mut cc) = (0.0, 0.0, 0.0);
                for j in 0..n {
                    let mi = d[i.max(j)];
                    let mk = d[k.max(j)];
                    let di = [-mi[1], mi[0]];
                    let dk = [-mk[1], mk[0]];
                    let mm = d[i.max(j).max(k)];
                    let dik = [-mm[0], -mm[1]];
                    a += 2.0 * (dik[0] * d[j][0] + di[0] * dk[0]);
                    b += dik[0] * d[j][1] + di[0] * dk[1] + dk[0] * di[1] + d[j][0] * dik[1];
                    cc += 2.0 * (dik[1] * d[j][1] + di[1] * dk[1]);
                }
                let dik2 = a * pyy + p1[i][0] * p1[k][2] + p1[k][0] * p1[i][2] + pxx * cc
                    - 2.0 * (p1[k][1] * p1[i][1] + pxy * b);
                let hv = dik2 / (2.0 * wg) - d1[i] * d1[k] / (4.0 * wg * wg * wg);
                hess[(i, k)] = hv;
                hess[(k, i)] = hv;
            }
        }
        w
    }

    /// Everything eq. (1) and the controllers need at `(q, q_dot)` from one pass over the chain:
    /// tip pose, `J`, `J_dot`, `J_dot q_dot`, `M` and `h` with the tip mass `pad_mass`.
    pub fn evaluate(&self, q: &[f64], qd: &[f64], pad_mass: f64, out: &mut ArmEval) {
        let c = self.chain(q);
        out.tip = [c.tip[0], c.tip[1], c.theta[c.n - 1]];
        self.jacobian_c(&c, &mut out.j);
        self.jacobian_dot_c(&c, qd, &mut out.jd);
        out.jdqd = self.jdot_qdot_c(&c, qd);
        self.mass_matrix_c(&c, pad_mass, &mut out.mass);
        self.bias_c(&c, qd, pad_mass, &mut out.h);
        if out.with_manipulability {
            out.w = self.manipulability_all_c(&c, &mut out.grad, &mut out.hess);
        }
    }
}

/// Output of [`Arm::evaluate`] (a reusable workspace; world frame, SI units).
#[derive(Debug, Clone)]
pub struct ArmEval {
    /// Tip `(x, y, theta_n)`.
    pub tip: [f64; 3],
    /// `J` (`rows x n`).
    pub j: DMatrix<f64>,
    /// `J_dot` (`rows x n`).
    pub jd: DMatrix<f64>,
    /// `J_dot q_dot` of the tip position.
    pub jdqd: [f64; 2],
    /// `M` (`n x n`) with the tip mass.
    pub mass: DMatrix<f64>,
    /// `h` (`n`) with the tip mass.
    pub h: Vec<f64>,
    /// Whether [`Arm::evaluate`] also fills `w`, `grad`, `hess`.
    pub with_manipulability: bool,
    /// Manipulability `w`.
    pub w: f64,
    /// `grad w`.
    pub grad: Vec<f64>,
    /// Hessian of `w`.
    pub hess: DMatrix<f64>,
}

impl ArmEval {
    /// Workspace for an arm of `n` joints and `rows` task rows (2 or 3).
    pub fn new(n: usize, rows: usize, with_manipulability: bool) -> ArmEval {
        ArmEval {
            tip: [0.0; 3],
            j: DMatrix::zeros(rows, n),
            jd: DMatrix::zeros(rows, n),
            jdqd: [0.0; 2],
            mass: DMatrix::zeros(n, n),
            h: vec![0.0; n],
            with_manipulability,
            w: 0.0,
            grad: vec![0.0; n],
            hess: DMatrix::zeros(n, n),
        }
    }
}

/// Entries `(a, b, c)` of the symmetric 2x2 `J J^T` of the tip position rows.
fn jjt(c: &Chain) -> (f64, f64, f64) {
    let (mut a, mut b, mut cc) = (0.0, 0.0, 0.0);
    for j in 0..c.n {
        let jx = -(c.tip[1] - c.joint[j][1]);
        let jy = c.tip[0] - c.joint[j][0];
        a += jx * jx;
        b += jx * jy;
        cc += jy * jy;
    }
    (a, b, cc)
}
