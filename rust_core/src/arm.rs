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
//! caller-owned buffers: nothing allocates.

use nalgebra::DMatrix;

use crate::model::ArmParams;

/// Largest number of links an arm may have (stack storage of the kinematics).
pub const MAX_LINKS: usize = 16;

#[inline]
fn u(th: f64) -> [f64; 2] {
    [th.cos(), th.sin()]
}

/// Positions along the chain: joint origins `p_k`, link COMs `c_k`, link angles and the tip.
struct Chain {
    n: usize,
    theta: [f64; MAX_LINKS],
    joint: [[f64; 2]; MAX_LINKS],
    com: [[f64; 2]; MAX_LINKS],
    tip: [f64; 2],
}

/// One planar arm (immutable model part).
#[derive(Debug, Clone, PartialEq)]
pub struct Arm {
    /// The arm's parameters (base pose, lengths, masses, inertias).
    pub params: ArmParams,
}

impl Arm {
    /// Wrap validated parameters. Panics if the arm has more than [`MAX_LINKS`] links (the
    /// model loader rejects those first).
    pub fn new(params: ArmParams) -> Arm {
        assert!(params.n() <= MAX_LINKS, "at most {MAX_LINKS} links");
        Arm { params }
    }

    /// Number of joints `n`.
    pub fn n(&self) -> usize {
        self.params.n()
    }

    fn chain(&self, q: &[f64]) -> Chain {
        let n = self.n();
        debug_assert_eq!(q.len(), n);
        let p = &self.params;
        let mut c = Chain {
            n,
            theta: [0.0; MAX_LINKS],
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
        let l = &self.params.lengths;
        let rows = out.nrows();
        let mut omega = 0.0;
        let mut term = [[0.0; 2]; MAX_LINKS];
        for k in 0..c.n {
            omega += qd[k];
            let e = u(c.theta[k]);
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
        let l = &self.params.lengths;
        let mut omega = 0.0;
        let mut a = [0.0, 0.0];
        for k in 0..c.n {
            omega += qd[k];
            let e = u(c.theta[k]);
            a[0] -= l[k] * omega * omega * e[0];
            a[1] -= l[k] * omega * omega * e[1];
        }
        a
    }

    /// Joint-space inertia `M(q)` (`n x n`, kg m^2), with a point mass `pad_mass` (kg) at the tip:
    /// `M_ij = sum_{k >= max(i,j)} [m_k (c_k - p_i).(c_k - p_j) + I_k] + m_pad (t - p_i).(t - p_j)`.
    pub fn mass_matrix_into(&self, q: &[f64], pad_mass: f64, out: &mut DMatrix<f64>) {
        let c = self.chain(q);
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
        let l = &self.params.lengths;
        let m = &self.params.masses;
        // Bias accelerations of the COMs and of the tip.
        let mut acom = [[0.0; 2]; MAX_LINKS];
        let mut acc = [0.0, 0.0];
        let mut omega = 0.0;
        for k in 0..c.n {
            omega += qd[k];
            let e = u(c.theta[k]);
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

    /// Kinetic energy `0.5 q_dot^T M q_dot`, J, computed from link velocities (not from `M`).
    pub fn kinetic_energy(&self, q: &[f64], qd: &[f64], pad_mass: f64) -> f64 {
        let c = self.chain(q);
        let p = &self.params;
        let mut v = [0.0, 0.0];
        let mut omega = 0.0;
        let mut t = 0.0;
        for k in 0..c.n {
            omega += qd[k];
            let e = u(c.theta[k]);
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

    /// Hessian of `w` (`n x n`, m^2/rad^2) by central differences (step 1e-6 rad) of the
    /// analytic gradient [`Arm::manipulability_grad`], symmetrised. Accurate to ~1e-9.
    pub fn manipulability_hessian_into(&self, q: &[f64], out: &mut DMatrix<f64>) {
        let n = self.n();
        let h = 1e-6;
        let mut qp = [0.0; MAX_LINKS];
        let mut gp = [0.0; MAX_LINKS];
        let mut gm = [0.0; MAX_LINKS];
        qp[..n].copy_from_slice(q);
        for k in 0..n {
            qp[k] = q[k] + h;
            self.manipulability_grad(&qp[..n], &mut gp[..n]);
            qp[k] = q[k] - h;
            self.manipulability_grad(&qp[..n], &mut gm[..n]);
            qp[k] = q[k];
            for i in 0..n {
                out[(i, k)] = (gp[i] - gm[i]) / (2.0 * h);
            }
        }
        for i in 0..n {
            for k in (i + 1)..n {
                let s = 0.5 * (out[(i, k)] + out[(k, i)]);
                out[(i, k)] = s;
                out[(k, i)] = s;
            }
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
