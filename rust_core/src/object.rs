//! The held object: dynamics (eqs. 2, 4), grasp matrix `W`, its pseudo-inverse `W^+` (eq. 3),
//! internal-force basis `B` (eq. 5), the complement `B_perp`, and the contact Jacobian `J_o` with
//! its time derivative (eqs. 6, 10).
//!
//! Conventions (docs/equations.md): object pose `phi = (x, y, theta)` in the world; contact `i` at body
//! offset `d_i`, world offset `r_i = R(theta) d_i`, inward body normal `nu_b,i`
//! ([`crate::model::ContactSite`]): by default two arms at `d_1 = (-a, 0)`, `d_2 = (+a, 0)` with
//! `nu_1 = +x_obj`, `nu_2 = -x_obj`; a model's `object.contacts` places two to eight. `F` stacks
//! the forces (and, for a rigid grasp, moments) that the arms apply **on the object**: point
//! `F = [f1x, f1y, f2x, f2y, ...]`, rigid `F = [f1x, f1y, n1, f2x, f2y, n2, ...]`. Then
//! `I_o phi_dd = W F` (no gravity in the plane). With two arms `B` is the paper's (compression,
//! shear, bending); with three or more the virtual linkage's ([`crate::linkage`]).

use nalgebra::{DMatrix, Matrix3, Rotation3, Vector3};

use std::sync::Arc;

use crate::geometry::{Dim, GraspType};
use crate::linkage::Linkage;
use crate::model::{site_linkage, ContactSite, ObjectParams};

/// The object (immutable model part).
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    /// The object's parameters, shared with the [`crate::model::Model`] they come from.
    pub params: Arc<ObjectParams>,
    /// Where the arms hold it ([`ObjectParams::sites`]), in arm order.
    sites: Vec<ContactSite>,
    /// Three or more arms: the virtual linkage that names the internal forces.
    linkage: Option<Linkage>,
}

impl Object {
    /// Wrap validated parameters: a model's shared ones (`model.object.clone()`, an [`Arc`]
    /// clone) or an `ObjectParams` of its own. Panics on contacts the model loader refuses
    /// (two at one point, a number that is not finite).
    pub fn new(params: impl Into<Arc<ObjectParams>>) -> Object {
        let params: Arc<ObjectParams> = params.into();
        let sites = params.sites();
        let linkage = (sites.len() > 2).then(|| {
            site_linkage(params.grasp, &sites, "object.contacts")
                .expect("object.contacts are checked by the model loader")
        });
        Object {
            params,
            sites,
            linkage,
        }
    }

    /// Number of arms holding the object (contacts).
    pub fn hands(&self) -> usize {
        self.sites.len()
    }

    /// Where each arm holds the object, object frame ([`ContactSite`]), in arm order.
    pub fn sites(&self) -> &[ContactSite] {
        &self.sites
    }

    /// Rows of `F`: the contacts times [`Object::m`].
    pub fn wrench_len(&self) -> usize {
        self.hands() * self.m()
    }

    /// The internal components' names in `B`'s column order: the paper's for two arms
    /// ([`GraspType::internal_names`]), the virtual linkage's for more.
    pub fn internal_names(&self) -> Vec<String> {
        match &self.linkage {
            Some(l) => l.names().to_vec(),
            None => self
                .params
                .grasp
                .internal_names(Dim::Plane)
                .iter()
                .map(|s| s.to_string())
                .collect(),
        }
    }

    /// Rows of `F` per contact: 2 (point) or 3 (rigid).
    pub fn m(&self) -> usize {
        self.params.grasp.per_hand(Dim::Plane)
    }

    /// Number of internal-force components (columns of `B`): two arms 1 (point: compression)
    /// or 3 (rigid); `n` arms `2 n - 3` (point) or `3 n - 3` (rigid).
    pub fn n_internal(&self) -> usize {
        match &self.linkage {
            Some(l) => l.len(),
            None => self.params.grasp.n_internal(Dim::Plane),
        }
    }

    /// Inward unit normal `nu_i = R(theta) nu_b,i` of contact `i` in the world frame at
    /// orientation `theta` (rad): the direction of its compressive normal force on the object.
    pub fn contact_normal(&self, i: usize, theta: f64) -> [f64; 2] {
        let (s, c) = theta.sin_cos();
        let n = self.sites[i].normal;
        [c * n[0] - s * n[1], s * n[0] + c * n[1]]
    }

    /// World offset `r_i = R(theta) d_i` of contact `i` from the object centre, m.
    pub fn contact_offset(&self, i: usize, theta: f64) -> [f64; 2] {
        let (s, c) = theta.sin_cos();
        let d = self.sites[i].at;
        [c * d[0] - s * d[1], s * d[0] + c * d[1]]
    }

    /// World point `x + R(theta) (d_i + depth nu_b,i)` of contact `i` for the pose `phi`, m: the
    /// material point of the undeformed surface (`depth = 0`) or the point pushed inward by
    /// `depth`.
    pub fn contact_point(&self, i: usize, phi: &[f64], depth: f64) -> [f64; 2] {
        let (s, c) = phi[2].sin_cos();
        let ContactSite { at, normal } = self.sites[i];
        let d = [at[0] + depth * normal[0], at[1] + depth * normal[1]];
        [
            phi[0] + (c * d[0] - s * d[1]),
            phi[1] + (s * d[0] + c * d[1]),
        ]
    }

    /// Generalised inertia `I_o = diag(m_o, m_o, I_o)` (kg, kg, kg m^2).
    pub fn inertia_diag(&self) -> [f64; 3] {
        [self.params.mass, self.params.mass, self.params.inertia]
    }

    /// Grasp matrix `W` (eq. 4; `3 x n m`) at orientation `theta`: the wrench on the object about
    /// its centre produced by `F`. Point, two arms: `[[1,0,1,0],[0,1,0,1],[-r1y, r1x, -r2y, r2x]]`.
    pub fn grasp_matrix_into(&self, theta: f64, out: &mut DMatrix<f64>) {
        let m = self.m();
        out.fill(0.0);
        for i in 0..self.hands() {
            let r = self.contact_offset(i, theta);
            let o = i * m;
            out[(0, o)] = 1.0;
            out[(1, o + 1)] = 1.0;
            out[(2, o)] = -r[1];
            out[(2, o + 1)] = r[0];
            if self.params.grasp.has_moment() {
                out[(2, o + 2)] = 1.0;
            }
        }
    }

    /// Right pseudo-inverse `W^+ = W^T (W W^T)^-1` (`2m x 3`, eq. 3): the minimum-norm contact
    /// forces that produce a given object wrench. `w` must hold `W` at the same orientation.
    pub fn grasp_pinv_into(&self, w: &DMatrix<f64>, out: &mut DMatrix<f64>) {
        let mut g = Matrix3::zeros();
        for r in 0..3 {
            for c in 0..3 {
                let mut s = 0.0;
                for k in 0..w.ncols() {
                    s += w[(r, k)] * w[(c, k)];
                }
                g[(r, c)] = s;
            }
        }
        // W W^T is positive definite for a = half_length > 0 (rank 3 always).
        let gi = g.try_inverse().unwrap_or_else(Matrix3::zeros);
        for k in 0..w.ncols() {
            for c in 0..3 {
                let mut s = 0.0;
                for r in 0..3 {
                    s += w[(r, k)] * gi[(r, c)];
                }
                out[(k, c)] = s;
            }
        }
    }

    /// Internal-force basis `B` (eq. 5; `W B = 0`) at orientation `theta`.
    /// Two arms, point (`4 x 1`): `[cos, sin, -cos, -sin]^T`, the compression; rigid (`6 x 3`):
    /// the paper's columns compression, shear, bending. Three or more: the virtual linkage's
    /// columns ([`crate::linkage`]). `V_I = (B^T B)^-1 B^T F` is then in N (and N m).
    pub fn internal_basis_into(&self, theta: f64, out: &mut DMatrix<f64>) {
        if let Some(l) = &self.linkage {
            l.basis(
                &Rotation3::from_axis_angle(&Vector3::z_axis(), theta).into_inner(),
                out,
            );
            return;
        }
        let (s, c) = theta.sin_cos();
        out.fill(0.0);
        match self.params.grasp {
            GraspType::Point => {
                out[(0, 0)] = c;
                out[(1, 0)] = s;
                out[(2, 0)] = -c;
                out[(3, 0)] = -s;
            }
            GraspType::Rigid => {
                let a = self.params.half_length;
                let col = [
                    [c, s, 0.0, -c, -s, 0.0],
                    [-s, c, a, s, -c, a],
                    [0.0, 0.0, 1.0, 0.0, 0.0, -1.0],
                ];
                for (j, cj) in col.iter().enumerate() {
                    for (i, v) in cj.iter().enumerate() {
                        out[(i, j)] = *v;
                    }
                }
            }
        }
    }

    /// `B_perp`: an orthonormal basis (`2m x 3`) of `range(W^T)`, the complement of `range(B)`,
    /// by Gram-Schmidt on the columns of `W^T` (in the order x, y, theta). `w` holds `W`.
    pub fn complement_basis_into(&self, w: &DMatrix<f64>, out: &mut DMatrix<f64>) {
        let rows = w.ncols();
        for j in 0..3 {
            for i in 0..rows {
                out[(i, j)] = w[(j, i)];
            }
            for k in 0..j {
                let mut d = 0.0;
                for i in 0..rows {
                    d += out[(i, j)] * out[(i, k)];
                }
                for i in 0..rows {
                    out[(i, j)] -= d * out[(i, k)];
                }
            }
            let mut nrm = 0.0;
            for i in 0..rows {
                nrm += out[(i, j)] * out[(i, j)];
            }
            let nrm = nrm.sqrt();
            for i in 0..rows {
                out[(i, j)] /= nrm;
            }
        }
    }

    /// Contact Jacobian `J_o` (`2m x 3`, eq. 6): velocities of the contact points (and, rigid,
    /// the contact frames' rates) from `phi_dot`. Equal to `W^T` for both grasp types.
    pub fn contact_jacobian_into(&self, theta: f64, out: &mut DMatrix<f64>) {
        let m = self.m();
        out.fill(0.0);
        for i in 0..self.hands() {
            let r = self.contact_offset(i, theta);
            let o = i * m;
            out[(o, 0)] = 1.0;
            out[(o, 2)] = -r[1];
            out[(o + 1, 1)] = 1.0;
            out[(o + 1, 2)] = r[0];
            if self.params.grasp.has_moment() {
                out[(o + 2, 2)] = 1.0;
            }
        }
    }

    /// `J_o_dot` (`2m x 3`, eq. 10) at `theta` with rate `theta_dot`: only the theta column is
    /// non-zero, `[-theta_dot r_ix, -theta_dot r_iy]` per contact.
    pub fn contact_jacobian_dot_into(&self, theta: f64, theta_dot: f64, out: &mut DMatrix<f64>) {
        let m = self.m();
        out.fill(0.0);
        for i in 0..self.hands() {
            let r = self.contact_offset(i, theta);
            let o = i * m;
            out[(o, 2)] = -theta_dot * r[0];
            out[(o + 1, 2)] = -theta_dot * r[1];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;
    use proptest::prelude::*;

    fn obj(grasp: GraspType) -> Object {
        Object::new(ObjectParams {
            mass: 2.0,
            inertia: 0.007,
            half_length: 0.1,
            size: [0.2, 0.05],
            grasp,
            contacts: None,
        })
    }

    proptest! {
        #[test]
        fn w_b_zero_and_complement(theta in -3.2f64..3.2, rigid in any::<bool>()) {
            let o = obj(if rigid { GraspType::Rigid } else { GraspType::Point });
            let m2 = 2 * o.m();
            let nb = o.n_internal();
            let mut w = DMatrix::zeros(3, m2);
            let mut b = DMatrix::zeros(m2, nb);
            let mut bp = DMatrix::zeros(m2, 3);
            let mut wp = DMatrix::zeros(m2, 3);
            o.grasp_matrix_into(theta, &mut w);
            o.internal_basis_into(theta, &mut b);
            o.complement_basis_into(&w, &mut bp);
            o.grasp_pinv_into(&w, &mut wp);
            let wb = &w * &b;
            assert_abs_diff_eq!(wb.norm(), 0.0, epsilon = 1e-14);
            // B_perp orthonormal, orthogonal to B, and W B_perp full rank (3)
            let btb = bp.transpose() * &bp;
            assert_abs_diff_eq!((btb - DMatrix::<f64>::identity(3, 3)).norm(), 0.0, epsilon = 1e-13);
            assert_abs_diff_eq!((bp.transpose() * &b).norm(), 0.0, epsilon = 1e-13);
            let wbp = &w * &bp;
            let sv = wbp.clone().svd(false, false).singular_values;
            prop_assert!(sv.min() > 1e-3);
            // W W^+ = I
            assert_abs_diff_eq!((&w * &wp - DMatrix::<f64>::identity(3, 3)).norm(), 0.0, epsilon = 1e-12);
            // J_o = W^T
            let mut jo = DMatrix::zeros(m2, 3);
            o.contact_jacobian_into(theta, &mut jo);
            assert_abs_diff_eq!((jo - w.transpose()).norm(), 0.0, epsilon = 1e-15);
        }

        #[test]
        fn contact_jacobian_dot_matches_fd(theta in -3.2f64..3.2, td in -3.0f64..3.0, rigid in any::<bool>()) {
            let o = obj(if rigid { GraspType::Rigid } else { GraspType::Point });
            let m2 = 2 * o.m();
            let h = 1e-6;
            let mut jp = DMatrix::zeros(m2, 3);
            let mut jm = DMatrix::zeros(m2, 3);
            let mut jd = DMatrix::zeros(m2, 3);
            o.contact_jacobian_into(theta + h * td, &mut jp);
            o.contact_jacobian_into(theta - h * td, &mut jm);
            o.contact_jacobian_dot_into(theta, td, &mut jd);
            let fd = (jp - jm) / (2.0 * h);
            assert_abs_diff_eq!((fd - jd).norm(), 0.0, epsilon = 1e-8);
        }
    }

    #[test]
    fn compression_is_positive_when_squeezing() {
        // Arm 1 pushes +x_obj on the left contact, arm 2 pushes -x_obj on the right: +5 N each.
        let o = obj(GraspType::Point);
        let mut b = DMatrix::zeros(4, 1);
        o.internal_basis_into(0.3, &mut b);
        let (s, c) = 0.3f64.sin_cos();
        let f = nalgebra::DVector::from_vec(vec![5.0 * c, 5.0 * s, -5.0 * c, -5.0 * s]);
        let vi = (b.transpose() * &f)[0] / (b.transpose() * &b)[(0, 0)];
        assert_abs_diff_eq!(vi, 5.0, epsilon = 1e-14);
    }
}
