//! Decomposed joint space of one arm (eqs. 6-9): the SVD split `V = [R | N]` of the task
//! Jacobian, the null basis `Z` of eq. (9) with its time derivative, and the two operators of
//! eq. (7): `R (J R)^-1` (= `J^+`) and `N (Z N)^-1`.
//!
//! Invariants (tested): `J Z^T = 0`; `J R (J R)^-1 = I`; `Z N (Z N)^-1 = I`; eq. (7) rebuilds
//! `q_dot` from `p_dot = J q_dot` and `n_dot = Z q_dot`. Both operators are independent of the
//! signs the SVD picks for `R` and `N`.
//!
//! Singularity (docs/equations.md): for `r = 1` eq. (9) is the generalised cross product of the rows
//! of `J` and loses rank only with `J`; for `r >= 2` the `-det(J_m) I` block makes `Z` lose rank
//! where `det(J_m) = 0`. When `c = sigma_min(J) / sigma_max(J)` (or, for `r >= 2`,
//! `|det J_m| / sigma_max^m`) falls below the threshold `c_0`
//! ([`SingularOptions::cond_threshold`]), the fallback engages and
//! [`Decomposition::fallback`] is set:
//! - `R (J R)^-1` becomes the damped pseudo-inverse `sum_k v_k u_k^T sigma_k / (sigma_k^2 +
//!   lambda^2)` with the smoothly growing damping `lambda^2 = (d sigma_max)^2 (1 - (c/c_0)^2)`
//!   (`d` = [`SingularOptions::damping`]; zero at the threshold, so the torques do not jump);
//! - for `r = 1`, `Z` stays eq. (9) (continuous, zero only where `J` is singular) and
//!   `N (Z N)^-1 = Z^T / |Z|^2` is damped the same way, `Z^T / (|Z|^2 + mu^2)` with
//!   `mu^2 = (d sigma_max^m)^2 (1 - (c/c_0)^2)`;
//! - for `r >= 2`, `Z = N^T` (orthonormal, so `N (Z N)^-1 = N`) and `Z_dot = 0`.
//!
//! Every output stays finite, also exactly at the singularity.
//!
//! Rigid grasp (`m = 3`): `J`'s angle row is in rad, its position rows in m; the decomposition
//! runs on `diag(1, 1, l) J` with the arm's characteristic length `l`, so that `cond` is
//! dimensionless ([`Decomposition::with_angle_scale`]).
//!
//! The SVD is a one-sided Jacobi iteration on a copy of `J` in this workspace: accurate to
//! machine precision for these small matrices and free of allocation.

use nalgebra::DMatrix;

use crate::geometry::{Dim, GraspType};
use crate::model::SingularOptions;
use crate::model::MAX_LINKS;

/// Workspace and result of the decomposition of one arm's `m x n` Jacobian.
#[derive(Debug, Clone)]
pub struct Decomposition {
    /// Task dimension `m`.
    pub m: usize,
    /// Joint count `n`.
    pub n: usize,
    /// Singular values of `J`, descending (`m` entries).
    pub sigma: Vec<f64>,
    /// `R` (`n x m`): right singular vectors of the non-zero singular values.
    pub r_basis: DMatrix<f64>,
    /// `N` (`n x r`): orthonormal basis of the null space of `J`.
    pub n_basis: DMatrix<f64>,
    /// `R (J R)^-1` (`n x m`) = `J^+`; damped in the fallback.
    pub jpinv: DMatrix<f64>,
    /// Null basis `Z` (`r x n`) of eq. (9); `N^T` in the fallback.
    pub z: DMatrix<f64>,
    /// `Z_dot` (`r x n`); zero in the fallback.
    pub zdot: DMatrix<f64>,
    /// `N (Z N)^-1` (`n x r`); `N` in the fallback.
    pub nzn_inv: DMatrix<f64>,
    /// `sigma_min / sigma_max` of `J`.
    pub cond: f64,
    /// Whether the singular fallback was used.
    pub fallback: bool,
    /// With angle rows (the rigid grasps): the length `l` (m) they are multiplied by before
    /// the decomposition, so that `sigma`, `cond` and the fallback's damping are in one unit
    /// (metres); 1 without. See [`Decomposition::with_angle_scale`].
    pub angle_scale: f64,
    /// The rows of `J` in rad per joint rate, scaled by `angle_scale`: the first and how many.
    angle_rows: (usize, usize),
    a: DMatrix<f64>,
    v: DMatrix<f64>,
    js: DMatrix<f64>,
    jds: DMatrix<f64>,
}

impl Decomposition {
    /// Workspace for an `m x n` Jacobian (`m <= n`, `n <= MAX_LINKS`) with no angle rows:
    /// `sigma` and `cond` in the Jacobian's own units. A controller's workspace comes from its
    /// grasp ([`Decomposition::for_hand`]).
    pub fn new(m: usize, n: usize) -> Decomposition {
        assert!(m >= 1 && m <= n && n <= MAX_LINKS);
        Decomposition::alloc(m, n, (m, 0))
    }

    /// Workspace for an arm of `n` joints holding the object by `grasp` in `dim`, as the
    /// controllers decompose it: `m = grasp.per_hand(dim)` task rows (a point grasp in space:
    /// the hand's translational rows; a rigid grasp: position over angle rows), the angle rows
    /// (`grasp.angle_rows(dim)`) multiplied by the arm's characteristic length `l` (m) so that
    /// `sigma`, `cond` and the fallback's damping are in metres
    /// ([`Decomposition::with_angle_scale`]). `m <= n <= MAX_LINKS` (`r = n - m >= 0`).
    pub fn for_hand(grasp: GraspType, dim: Dim, n: usize, l: f64) -> Decomposition {
        let m = grasp.per_hand(dim);
        assert!(m <= n && n <= MAX_LINKS);
        Decomposition::alloc(m, n, grasp.angle_rows(dim)).with_angle_scale(l)
    }

    fn alloc(m: usize, n: usize, angle_rows: (usize, usize)) -> Decomposition {
        let r = n - m;
        Decomposition {
            m,
            n,
            sigma: vec![0.0; m],
            r_basis: DMatrix::zeros(n, m),
            n_basis: DMatrix::zeros(n, r),
            jpinv: DMatrix::zeros(n, m),
            z: DMatrix::zeros(r, n),
            zdot: DMatrix::zeros(r, n),
            nzn_inv: DMatrix::zeros(n, r),
            cond: 1.0,
            fallback: false,
            angle_scale: 1.0,
            angle_rows,
            a: DMatrix::zeros(m, n),
            v: DMatrix::zeros(n, n),
            js: DMatrix::zeros(m, n),
            jds: DMatrix::zeros(m, n),
        }
    }

    /// [`Decomposition::for_hand`] of a planar `arm`.
    pub fn for_arm(grasp: GraspType, arm: &crate::arm::Arm) -> Decomposition {
        Decomposition::for_hand(grasp, Dim::Plane, arm.n(), arm.characteristic_length())
    }

    /// `m = 3` (rigid grasp): decompose `S J` with `S = diag(1, 1, l)`, the tip-angle row
    /// (rad) turned into metres by the arm's characteristic length `l` (m;
    /// [`crate::arm::Arm::characteristic_length`]). The row space and null space of `J` do not
    /// change, nor do the operators once unscaled (`R (J R)^-1` gets its angle column times
    /// `l`, `Z` and `Z_dot` are divided by `l`, `N (Z N)^-1` multiplied by it, so they are
    /// eq. (9)'s `Z` and its inverse for `J` itself), but `sigma`, `cond` and the fallback's
    /// damping are then in one unit. Without it the angle row of ones (norm `sqrt(n)`)
    /// dominates the position rows (norm ~ the reach) and `cond` falls below the threshold
    /// far from any singularity (measured: 0.03 on a sweep sample whose scaled `cond` stays
    /// above 0.07). Ignored without angle rows (the point grasps).
    pub fn with_angle_scale(mut self, l: f64) -> Decomposition {
        assert!(l > 0.0 && l.is_finite(), "angle scale must be positive");
        if self.angle_rows.1 > 0 {
            self.angle_scale = l;
        }
        self
    }

    /// Decompose `j` (`m x n`) with time derivative `jdot`; results in the public fields.
    ///
    /// For the paper's case `m = 2, r = 1` away from the fallback this uses closed forms
    /// (`J^+ = J^T (J J^T)^-1`, `N = Z^T / |Z|`, `N (Z N)^-1 = Z^T / |Z|^2`, singular values
    /// from the 2x2 `J J^T`); otherwise, and whenever the fallback engages, the Jacobi SVD
    /// ([`Decomposition::compute_svd`]). Both give the same operators (tested).
    pub fn compute(&mut self, j: &DMatrix<f64>, jdot: &DMatrix<f64>, opts: &SingularOptions) {
        if self.m == 2 && self.n == 3 && self.compute_closed_form(j, jdot, opts) {
            return;
        }
        if self.angle_scale != 1.0 {
            self.compute_scaled(j, jdot, opts);
            return;
        }
        self.compute_svd(j, jdot, opts);
    }

    /// [`Decomposition::with_angle_scale`]: the SVD path on `S J`, `S J_dot`, then the
    /// operators unscaled back to `J`.
    fn compute_scaled(&mut self, j: &DMatrix<f64>, jdot: &DMatrix<f64>, opts: &SingularOptions) {
        let l = self.angle_scale;
        let (first, count) = self.angle_rows;
        let (mut js, mut jds) = (std::mem::take(&mut self.js), std::mem::take(&mut self.jds));
        js.copy_from(j);
        jds.copy_from(jdot);
        for row in first..first + count {
            for c in 0..self.n {
                js[(row, c)] *= l;
                jds[(row, c)] *= l;
            }
        }
        self.compute_svd(&js, &jds, opts);
        (self.js, self.jds) = (js, jds);
        for i in 0..self.n {
            for row in first..first + count {
                self.jpinv[(i, row)] *= l;
            }
        }
        // eq. (9)'s Z is m x m determinants: each scaled row multiplies it by l
        let lk = l.powi(count as i32);
        self.z.unscale_mut(lk);
        self.zdot.unscale_mut(lk);
        self.nzn_inv.scale_mut(lk);
    }

    /// Closed forms for `m = 2, n = 3` (also in the damped fallback); returns false (nothing
    /// final written) only when `J` is exactly rank-deficient, so the caller takes the SVD path.
    fn compute_closed_form(
        &mut self,
        j: &DMatrix<f64>,
        jdot: &DMatrix<f64>,
        opts: &SingularOptions,
    ) -> bool {
        let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
        for k in 0..3 {
            a += j[(0, k)] * j[(0, k)];
            b += j[(0, k)] * j[(1, k)];
            c += j[(1, k)] * j[(1, k)];
        }
        let det = a * c - b * b;
        let tr = a + c;
        let s2max = 0.5 * (tr + ((a - c) * (a - c) + 4.0 * b * b).sqrt());
        if !(s2max > 0.0) {
            return false;
        }
        let s2min = det / s2max;
        let cond = (s2min.max(0.0) / s2max).sqrt();
        let f = damping_factor(cond, opts.cond_threshold);
        if !(s2min > 0.0) || !(a > 0.0) {
            return false;
        }
        self.cond = cond;
        self.fallback = f > 0.0;
        self.sigma[0] = s2max.sqrt();
        self.sigma[1] = s2min.max(0.0).sqrt();
        // J^+ = J^T (J J^T + lambda^2 I)^-1 (lambda = 0 away from the fallback)
        let lam2 = (opts.damping * self.sigma[0]).powi(2) * f;
        let detl = (a + lam2) * (c + lam2) - b * b;
        let (ia, ib, ic) = ((c + lam2) / detl, -b / detl, (a + lam2) / detl);
        for k in 0..3 {
            let (x, y) = (j[(0, k)], j[(1, k)]);
            self.jpinv[(k, 0)] = x * ia + y * ib;
            self.jpinv[(k, 1)] = x * ib + y * ic;
        }
        // Eq. (9) with m = 2, r = 1: Z = [adj(J_m) J_3 ; -det J_m], and its derivative.
        let (p, q, r_, s) = (j[(0, 0)], j[(0, 1)], j[(1, 0)], j[(1, 1)]);
        let (pd, qd, rd, sd) = (jdot[(0, 0)], jdot[(0, 1)], jdot[(1, 0)], jdot[(1, 1)]);
        let (u, v) = (j[(0, 2)], j[(1, 2)]);
        let (ud, vd) = (jdot[(0, 2)], jdot[(1, 2)]);
        let z = [s * u - q * v, -r_ * u + p * v, -(p * s - q * r_)];
        let zd = [
            sd * u + s * ud - qd * v - q * vd,
            -rd * u - r_ * ud + pd * v + p * vd,
            -(pd * s + p * sd - qd * r_ - q * rd),
        ];
        let z2 = z[0] * z[0] + z[1] * z[1] + z[2] * z[2];
        let zn = z2.sqrt();
        let mu2 = (opts.damping * s2max).powi(2) * f;
        for k in 0..3 {
            self.z[(0, k)] = z[k];
            self.zdot[(0, k)] = zd[k];
            self.n_basis[(k, 0)] = z[k] / zn;
            self.nzn_inv[(k, 0)] = z[k] / (z2 + mu2);
        }
        // R: orthonormal basis of the row space of J (Gram-Schmidt on its rows).
        let r0n = a.sqrt();
        let mut r1 = [0.0; 3];
        for k in 0..3 {
            self.r_basis[(k, 0)] = j[(0, k)] / r0n;
        }
        let proj = b / r0n;
        for k in 0..3 {
            r1[k] = j[(1, k)] - proj * self.r_basis[(k, 0)];
        }
        let r1n = (r1[0] * r1[0] + r1[1] * r1[1] + r1[2] * r1[2]).sqrt();
        for k in 0..3 {
            self.r_basis[(k, 1)] = r1[k] / r1n;
        }
        true
    }

    /// The general path: Jacobi SVD of `J`, eq. (9) for any `m` in {2, 3} and `r`, fallback.
    pub fn compute_svd(&mut self, j: &DMatrix<f64>, jdot: &DMatrix<f64>, opts: &SingularOptions) {
        let (m, n) = (self.m, self.n);
        let r = n - m;
        self.jacobi_svd(j);
        // Order columns by singular value (descending).
        let mut idx = [0usize; MAX_LINKS];
        let mut sv = [0.0f64; MAX_LINKS];
        for k in 0..n {
            idx[k] = k;
            let mut s = 0.0;
            for i in 0..m {
                s += self.a[(i, k)] * self.a[(i, k)];
            }
            sv[k] = s.sqrt();
        }
        idx[..n].sort_by(|&x, &y| sv[y].total_cmp(&sv[x]));
        let smax = sv[idx[0]];
        let smin = sv[idx[m - 1]];
        for k in 0..m {
            self.sigma[k] = sv[idx[k]];
            for i in 0..n {
                self.r_basis[(i, k)] = self.v[(i, idx[k])];
            }
        }
        for k in 0..r {
            for i in 0..n {
                self.n_basis[(i, k)] = self.v[(i, idx[m + k])];
            }
        }
        self.cond = if smax > 0.0 { smin / smax } else { 0.0 };

        // Eq. (9): Z = [J_{n-m}^T adj(J_m)^T | -det(J_m) I_r] and its derivative.
        let det = if m <= 3 {
            self.null_basis_adjugate(j, jdot)
        } else {
            self.null_basis_cramer(j, jdot)
        };
        let det_rel = if smax > 0.0 {
            det.abs() / smax.powi(m as i32)
        } else {
            0.0
        };
        let f_cond = damping_factor(self.cond, opts.cond_threshold);
        let f_det = if r >= 2 {
            damping_factor(det_rel, opts.cond_threshold)
        } else {
            0.0
        };
        self.fallback = f_cond > 0.0 || f_det > 0.0;

        // R (J R)^-1 = sum_k v_k u_k^T / sigma_k, u_k = a_k / sigma_k (damped in the fallback).
        let lam2 = (opts.damping * smax).powi(2) * f_cond;
        for i in 0..n {
            for c in 0..m {
                let mut s = 0.0;
                for k in 0..m {
                    let sk = sv[idx[k]];
                    let inv2 = if lam2 > 0.0 {
                        1.0 / (sk * sk + lam2)
                    } else if sk > 0.0 {
                        1.0 / (sk * sk)
                    } else {
                        0.0
                    };
                    // v_k u_k^T / sigma_k = v_k a_k^T / sigma_k^2
                    s += self.v[(i, idx[k])] * self.a[(c, idx[k])] * inv2;
                }
                self.jpinv[(i, c)] = s;
            }
        }

        if r == 0 {
            return;
        }
        if r == 1 && self.fallback {
            // Z of eq. (9) stays; N (Z N)^-1 = Z^T / |Z|^2 damped to Z^T / (|Z|^2 + mu^2).
            let mut z2 = 0.0;
            for i in 0..n {
                z2 += self.z[(0, i)] * self.z[(0, i)];
            }
            let mu2 = (opts.damping * smax.powi(m as i32)).powi(2) * f_cond;
            for i in 0..n {
                self.nzn_inv[(i, 0)] = if z2 + mu2 > 0.0 {
                    self.z[(0, i)] / (z2 + mu2)
                } else {
                    0.0
                };
            }
            return;
        }
        if self.fallback {
            // Z = N^T with each row's sign aligned to eq. (9)'s Z where that is non-zero.
            for row in 0..r {
                let mut dot = 0.0;
                for i in 0..n {
                    dot += self.z[(row, i)] * self.n_basis[(i, row)];
                }
                let sgn = if dot < 0.0 { -1.0 } else { 1.0 };
                for i in 0..n {
                    self.z[(row, i)] = sgn * self.n_basis[(i, row)];
                    self.zdot[(row, i)] = 0.0;
                    self.nzn_inv[(i, row)] = sgn * self.n_basis[(i, row)];
                }
            }
            return;
        }
        // N (Z N)^-1 by Gauss-Jordan on the r x r matrix Z N (stack storage).
        let mut zn = [[0.0; MAX_LINKS]; MAX_LINKS];
        for a in 0..r {
            for b in 0..r {
                let mut s = 0.0;
                for i in 0..n {
                    s += self.z[(a, i)] * self.n_basis[(i, b)];
                }
                zn[a][b] = s;
            }
        }
        let mut inv = [[0.0; MAX_LINKS]; MAX_LINKS];
        invert_small(&mut zn, &mut inv, r);
        for i in 0..n {
            for b in 0..r {
                let mut s = 0.0;
                for a in 0..r {
                    s += self.n_basis[(i, a)] * inv[a][b];
                }
                self.nzn_inv[(i, b)] = s;
            }
        }
    }

    /// Eq. (9) for `m <= 3` through the adjugate of `J_m`: `Z`, `Z_dot`; returns `det J_m`.
    fn null_basis_adjugate(&mut self, j: &DMatrix<f64>, jdot: &DMatrix<f64>) -> f64 {
        let (m, n) = (self.m, self.n);
        let r = n - m;
        let mut jm = [[0.0; 3]; 3];
        let mut jmd = [[0.0; 3]; 3];
        for i in 0..m {
            for c in 0..m {
                jm[i][c] = j[(i, c)];
                jmd[i][c] = jdot[(i, c)];
            }
        }
        let (adj, det) = adjugate(&jm, m);
        let (adjd, detd) = adjugate_dot(&jm, &jmd, m);
        for row in 0..r {
            let col = m + row; // column of J_{n-m}
                               // (J_{n-m}^T adj^T)[row, c] = sum_i J[i, col] adj[c][i]
            for c in 0..m {
                let mut s = 0.0;
                let mut sd = 0.0;
                for i in 0..m {
                    s += j[(i, col)] * adj[c][i];
                    sd += jdot[(i, col)] * adj[c][i] + j[(i, col)] * adjd[c][i];
                }
                self.z[(row, c)] = s;
                self.zdot[(row, c)] = sd;
            }
            for k in 0..r {
                self.z[(row, m + k)] = if k == row { -det } else { 0.0 };
                self.zdot[(row, m + k)] = if k == row { -detd } else { 0.0 };
            }
        }
        det
    }

    /// Eq. (9) for any `m` (the spatial `m = 6`) by Cramer's rule: `(adj(J_m) b)_c` is the
    /// determinant of `J_m` with column `c` replaced by `b`, so every entry of `Z` is an
    /// `m x m` determinant and of `Z_dot` the sum of those with one column differentiated.
    /// Returns `det J_m`. Valid also where `J_m` is singular (no inverse is formed).
    fn null_basis_cramer(&mut self, j: &DMatrix<f64>, jdot: &DMatrix<f64>) -> f64 {
        let (m, n) = (self.m, self.n);
        // det of J_m with column c replaced by J's column `with` (`rep`; None: J_m itself),
        // the column `dot_at` taken from J_dot
        let det_of = |rep: Option<(usize, usize)>, dot_at: Option<usize>| -> f64 {
            det_small(m, |i, k| {
                let jc = match rep {
                    Some((c, with)) if k == c => with,
                    _ => k,
                };
                if dot_at == Some(k) {
                    jdot[(i, jc)]
                } else {
                    j[(i, jc)]
                }
            })
        };
        let det = det_of(None, None);
        let det_d: f64 = (0..m).map(|k| det_of(None, Some(k))).sum();
        for row in 0..n - m {
            for c in 0..m {
                let rep = Some((c, m + row));
                self.z[(row, c)] = det_of(rep, None);
                self.zdot[(row, c)] = (0..m).map(|k| det_of(rep, Some(k))).sum();
            }
            for k in 0..n - m {
                self.z[(row, m + k)] = if k == row { -det } else { 0.0 };
                self.zdot[(row, m + k)] = if k == row { -det_d } else { 0.0 };
            }
        }
        det
    }

    /// One-sided (Hestenes) Jacobi: rotate columns of `A = J` until pairwise orthogonal;
    /// accumulate the rotations in `V` so that `J V = A`.
    fn jacobi_svd(&mut self, j: &DMatrix<f64>) {
        let (m, n) = (self.m, self.n);
        self.a.copy_from(j);
        self.v.fill(0.0);
        for k in 0..n {
            self.v[(k, k)] = 1.0;
        }
        // Columns whose inner product is below eps * |J|_F^2 count as orthogonal: a null column
        // (norm ~1e-17) must not keep the sweep alive.
        let tiny = 1e-15 * self.a.norm_squared();
        for _sweep in 0..30 {
            let mut rotated = false;
            for p in 0..n {
                for q in (p + 1)..n {
                    let (mut alpha, mut beta, mut gamma) = (0.0, 0.0, 0.0);
                    for i in 0..m {
                        let ap = self.a[(i, p)];
                        let aq = self.a[(i, q)];
                        alpha += ap * ap;
                        beta += aq * aq;
                        gamma += ap * aq;
                    }
                    if gamma.abs() <= tiny || gamma.abs() <= 1e-15 * (alpha * beta).sqrt() {
                        continue;
                    }
                    rotated = true;
                    let zeta = (beta - alpha) / (2.0 * gamma);
                    let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                    let c = 1.0 / (1.0 + t * t).sqrt();
                    let s = c * t;
                    for i in 0..m {
                        let ap = self.a[(i, p)];
                        let aq = self.a[(i, q)];
                        self.a[(i, p)] = c * ap - s * aq;
                        self.a[(i, q)] = s * ap + c * aq;
                    }
                    for i in 0..n {
                        let vp = self.v[(i, p)];
                        let vq = self.v[(i, q)];
                        self.v[(i, p)] = c * vp - s * vq;
                        self.v[(i, q)] = s * vp + c * vq;
                    }
                }
            }
            if !rotated {
                break;
            }
        }
    }
}

/// The controllers' shared terms in the decomposed joint space, planar and 3-D alike, for
/// every arm holding the object (module doc; eqs. 1, 9, 11). Vectors are stacked arm after
/// arm: joints (`n_i` each), task rows (`m_i`), null rows (`r_i = n_i - m_i`).
///
/// Null velocities `n_dot = Z q_dot`, desired `n_dot_d = kappa Z grad w` and the feedforward
/// `n_dd_d = kappa (Z_dot grad w + Z H_w q_dot)` (per s, per s^2) of the arms `decs`, from the
/// joint rates `qd`, each arm's manipulability gradient `grad(i)` and `hq(i) = H_w q_dot`
/// (`n_i` each).
#[allow(clippy::too_many_arguments)]
pub fn null_terms<'a>(
    decs: &[Decomposition],
    qd: &[f64],
    grad: impl Fn(usize) -> &'a [f64],
    hq: impl Fn(usize) -> &'a [f64],
    kappa: f64,
    n_dot: &mut [f64],
    n_dot_d: &mut [f64],
    ndd_d: &mut [f64],
) {
    let (mut o, mut row) = (0, 0);
    for (i, d) in decs.iter().enumerate() {
        let (g, h) = (grad(i), hq(i));
        for k in 0..d.n - d.m {
            let (mut nd, mut zg, mut zdg, mut zhq) = (0.0, 0.0, 0.0, 0.0);
            for c in 0..d.n {
                nd += d.z[(k, c)] * qd[o + c];
                zg += d.z[(k, c)] * g[c];
                zdg += d.zdot[(k, c)] * g[c];
                zhq += d.z[(k, c)] * h[c];
            }
            n_dot[row + k] = nd;
            n_dot_d[row + k] = kappa * zg;
            ndd_d[row + k] = kappa * (zdg + zhq);
        }
        (o, row) = (o + d.n, row + d.n - d.m);
    }
}

/// The joint torques of the arms `decs` (N m): per arm eq. 11's joint accelerations `q_dd =
/// R (J R)^-1 (p_dd - J_dot q_dot) + N (Z N)^-1 (n_dd - Z_dot q_dot)` from the task
/// accelerations `pdd` and `jdqd = J_dot q_dot` (stacked task rows), the null accelerations
/// `nn` (null rows) and the joint rates `qd`, then eq. 1 solved for the torques, `tau_a =
/// base_a + sum_b M_ab q_dd_b + sum_c J_ca f_c`: `base[i]` the arm's bias forces (less the
/// passive ones in 3-D), `mass[i]` and `jac[i]` (its task rows first) its mass matrix and
/// Jacobian, `f_cmd` the wrench each hand applies on the object (stacked task rows).
#[allow(clippy::too_many_arguments)]
pub fn torques(
    decs: &[Decomposition],
    qd: &[f64],
    pdd: &[f64],
    jdqd: &[f64],
    nn: &[f64],
    f_cmd: &[f64],
    arm: &[(&[f64], &DMatrix<f64>, &DMatrix<f64>)],
    tau: &mut [f64],
) {
    let (mut o, mut task, mut row) = (0, 0, 0);
    for (d, (base, mass, jac)) in decs.iter().zip(arm) {
        let (n, m) = (d.n, d.m);
        let mut qdd = [0.0; MAX_LINKS];
        for c in 0..m {
            let a = pdd[task + c] - jdqd[task + c];
            for k in 0..n {
                qdd[k] += d.jpinv[(k, c)] * a;
            }
        }
        for kk in 0..n - m {
            let mut zq = 0.0;
            for c in 0..n {
                zq += d.zdot[(kk, c)] * qd[o + c];
            }
            let a = nn[row + kk] - zq;
            for k in 0..n {
                qdd[k] += d.nzn_inv[(k, kk)] * a;
            }
        }
        for a in 0..n {
            let mut s = base[a];
            for b in 0..n {
                s += mass[(a, b)] * qdd[b];
            }
            for c in 0..m {
                s += jac[(c, a)] * f_cmd[task + c];
            }
            tau[o + a] = s;
        }
        (o, task, row) = (o + n, task + m, row + n - m);
    }
}

/// Fallback weight `1 - (c / c_0)^2` below the threshold `c_0`, 0 at and above it; NaN
/// counts as fully singular (1).
fn damping_factor(c: f64, c0: f64) -> f64 {
    if c.is_nan() {
        1.0
    } else if c < c0 {
        (1.0 - (c / c0).powi(2)).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// Determinant of the `m x m` matrix with entries `a(i, k)` (`m <= 6`), by Gaussian
/// elimination with partial pivoting on a stack copy.
fn det_small(m: usize, a: impl Fn(usize, usize) -> f64) -> f64 {
    let mut w = [[0.0; 6]; 6];
    for (i, row) in w.iter_mut().enumerate().take(m) {
        for (k, x) in row.iter_mut().enumerate().take(m) {
            *x = a(i, k);
        }
    }
    let mut det = 1.0;
    for c in 0..m {
        let mut piv = c;
        for r in (c + 1)..m {
            if w[r][c].abs() > w[piv][c].abs() {
                piv = r;
            }
        }
        if w[piv][c] == 0.0 {
            return 0.0;
        }
        if piv != c {
            w.swap(piv, c);
            det = -det;
        }
        det *= w[c][c];
        for r in (c + 1)..m {
            let f = w[r][c] / w[c][c];
            for k in (c + 1)..m {
                w[r][k] -= f * w[c][k];
            }
        }
    }
    det
}

/// Adjugate and determinant of the leading `m x m` block (`m` = 2 or 3).
fn adjugate(a: &[[f64; 3]; 3], m: usize) -> ([[f64; 3]; 3], f64) {
    let mut adj = [[0.0; 3]; 3];
    if m == 2 {
        adj[0][0] = a[1][1];
        adj[0][1] = -a[0][1];
        adj[1][0] = -a[1][0];
        adj[1][1] = a[0][0];
        (adj, a[0][0] * a[1][1] - a[0][1] * a[1][0])
    } else {
        // adj[i][j] = cofactor C_ji
        for i in 0..3 {
            for j in 0..3 {
                let (r0, r1) = others(j);
                let (c0, c1) = others(i);
                let minor = a[r0][c0] * a[r1][c1] - a[r0][c1] * a[r1][c0];
                adj[i][j] = if (i + j) % 2 == 0 { minor } else { -minor };
            }
        }
        let det = a[0][0] * adj[0][0] + a[0][1] * adj[1][0] + a[0][2] * adj[2][0];
        (adj, det)
    }
}

/// Time derivatives of the adjugate and determinant, given `a` and `a_dot`.
fn adjugate_dot(a: &[[f64; 3]; 3], ad: &[[f64; 3]; 3], m: usize) -> ([[f64; 3]; 3], f64) {
    let mut adjd = [[0.0; 3]; 3];
    if m == 2 {
        adjd[0][0] = ad[1][1];
        adjd[0][1] = -ad[0][1];
        adjd[1][0] = -ad[1][0];
        adjd[1][1] = ad[0][0];
        let detd =
            ad[0][0] * a[1][1] + a[0][0] * ad[1][1] - ad[0][1] * a[1][0] - a[0][1] * ad[1][0];
        (adjd, detd)
    } else {
        for i in 0..3 {
            for j in 0..3 {
                let (r0, r1) = others(j);
                let (c0, c1) = others(i);
                let minor_d = ad[r0][c0] * a[r1][c1] + a[r0][c0] * ad[r1][c1]
                    - ad[r0][c1] * a[r1][c0]
                    - a[r0][c1] * ad[r1][c0];
                adjd[i][j] = if (i + j) % 2 == 0 { minor_d } else { -minor_d };
            }
        }
        let (adj, _) = adjugate(a, 3);
        // d det = tr(adj(A) A_dot)
        let mut detd = 0.0;
        for i in 0..3 {
            for k in 0..3 {
                detd += adj[i][k] * ad[k][i];
            }
        }
        (adjd, detd)
    }
}

fn others(k: usize) -> (usize, usize) {
    match k {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    }
}

/// Inverse of the leading `r x r` block of `a` into `inv` by Gauss-Jordan with partial
/// pivoting; `a` is destroyed. A zero pivot leaves zeros (the caller's fallback test runs first).
fn invert_small(
    a: &mut [[f64; MAX_LINKS]; MAX_LINKS],
    inv: &mut [[f64; MAX_LINKS]; MAX_LINKS],
    r: usize,
) {
    for i in 0..r {
        for k in 0..r {
            inv[i][k] = if i == k { 1.0 } else { 0.0 };
        }
    }
    for col in 0..r {
        let mut piv = col;
        for row in (col + 1)..r {
            if a[row][col].abs() > a[piv][col].abs() {
                piv = row;
            }
        }
        a.swap(col, piv);
        inv.swap(col, piv);
        let p = a[col][col];
        if p == 0.0 {
            for row in inv.iter_mut().take(r) {
                row[..r].fill(0.0);
            }
            return;
        }
        for k in 0..r {
            a[col][k] /= p;
            inv[col][k] /= p;
        }
        for row in 0..r {
            if row != col {
                let f = a[row][col];
                if f != 0.0 {
                    for k in 0..r {
                        a[row][k] -= f * a[col][k];
                        inv[row][k] -= f * inv[col][k];
                    }
                }
            }
        }
    }
}
