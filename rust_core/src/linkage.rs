//! The internal forces of `n >= 2` hands on one object, in the plane and in space, named as a
//! virtual linkage (after Williams and Khatib, "The virtual linkage", 1993): the columns of a
//! basis `B` of the null space of the grasp matrix `W = [W_1 ... W_n]` (eqs. 2, 4, 5 for any
//! number of contacts), each a pattern of hand forces (and moments) that the object feels as no
//! net wrench.
//!
//! Frames and layout as the two-hand models ([`crate::object`], [`crate::spatial_object`]):
//! hand `i` holds the object at `d_i` (m, object frame; in the plane `d_i = (x, y, 0)`), `F`
//! stacks what each hand applies **on the object**, per hand a force (point grasp: 2 rows in the
//! plane, 3 in space) and, for a rigid grasp, a moment about the hand point (1 row in the plane,
//! about `z`; 3 in space), world frame; `W F` is the object's wrench about its reference point.
//!
//! The components, in this order (hands numbered from 1 in names; with two hands the pair
//! suffix is left out, so the names are those of [`GraspType::internal_names`]):
//!
//! - **compression `i-j`** (N), one per member of the linkage: `f_i = e_ij`, `f_j = -e_ij`, `e_ij`
//!   the unit vector from hand `i` to hand `j` (each hand pushes toward the other). Members are
//!   taken over the pairs in order `(1,2), (1,3), ..., (2,3), ...`, each kept when it is not a
//!   combination of those kept (three hands: all three; four hands not in one plane: all six);
//! - rigid grasps, **shear** (N) of pair `1-j`: `f_1 = s`, `f_j = -s` across the line (`s` = `u`
//!   or `v` of the pair's line frame in space, `u = z x e` in the plane), its couple taken by both
//!   hands' moments, `n_1 = n_j = (r_j - r_1) x s / 2`; kept as the members are, until the
//!   space is full (two hands: `u` and `v`; three or more in space: three);
//! - rigid grasps, internal **moments** (N m) of pair `1-j`: `n_1 = s`, `n_j = -s`, `s` = `e`
//!   (**torsion**), `u`, `v` (**bending** `u`, `v`) in space, `z` (**bending**) in the plane;
//! - where the hands' placement leaves internal forces that no member carries (four or more
//!   point contacts in one plane, in space: forces across that plane), **other `k`**: an
//!   orthonormal completion of the null space.
//!
//! The pair `1-j`'s line frame `(e, u, v)`: `e` from hand 1 to hand `j`, `u` the object axis
//! least aligned with `e` made orthogonal to it, `v = e x u` (object frame; the two-hand 3-D
//! model's frame). `V_I = (B^T B)^-1 B^T F` is then each member's compression in N and each
//! moment in N m. Everything here is built once in the object frame; [`Linkage::basis`] and
//! [`Linkage::grasp_matrix`] turn it to an attitude without allocating.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use crate::error::{Error, Result};
use crate::geometry::{Dim, GraspType};

/// One component's pattern: per hand the force and moment it asks, object frame.
type Pattern = Vec<(Vector3<f64>, Vector3<f64>)>;

/// The internal-force basis of `n` hands (module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct Linkage {
    dim: Dim,
    grasp: GraspType,
    /// Where the hands hold the object, object frame, m.
    hands: Vec<Vector3<f64>>,
    /// `B` in the object frame (`wrench_len x n_internal`).
    basis0: DMatrix<f64>,
    names: Vec<String>,
}

impl Linkage {
    /// The linkage of hands at `hands` (object frame, m; in the plane `z = 0`) for a `grasp`
    /// in `dim`: an error naming `source` for fewer than two hands, a number that is not
    /// finite, two hands at one point, or a plane hand off `z = 0`.
    pub fn new(
        dim: Dim,
        grasp: GraspType,
        hands: &[Vector3<f64>],
        source: &str,
    ) -> Result<Linkage> {
        let err = |value: String, reason: &str| Error::Model {
            file: source.into(),
            path: "grasp.hands".into(),
            value,
            reason: reason.into(),
        };
        let n = hands.len();
        if n < 2 {
            return Err(err(n.to_string(), "at least two hands"));
        }
        if !hands.iter().all(|h| h.iter().all(|x| x.is_finite())) {
            return Err(err(format!("{hands:?}"), "not finite"));
        }
        if dim == Dim::Plane && hands.iter().any(|h| h[2] != 0.0) {
            return Err(err(format!("{hands:?}"), "a planar hand has z = 0"));
        }
        for i in 0..n {
            for j in i + 1..n {
                if !((hands[j] - hands[i]).norm() > 1e-9) {
                    return Err(err(
                        format!("{hands:?}"),
                        &format!("hands {} and {} hold the object at one point", i + 1, j + 1),
                    ));
                }
            }
        }
        let mut l = Linkage {
            dim,
            grasp,
            hands: hands.to_vec(),
            basis0: DMatrix::zeros(0, 0),
            names: Vec::new(),
        };
        let rows = l.wrench_len();
        let null = rows - rank(&l.grasp_matrix_owned(&Matrix3::identity()));
        let suffix = |i: usize, j: usize| {
            if n == 2 {
                String::new()
            } else {
                format!(" {}-{}", i + 1, j + 1)
            }
        };
        let mut kept: Vec<DVector<f64>> = Vec::new(); // orthonormalised, for independence
        let mut cols: Vec<DVector<f64>> = Vec::new();
        let mut names = Vec::new();
        let mut offer = |l: &Linkage, p: Pattern, name: String, kept: &mut Vec<DVector<f64>>| {
            let x = l.flatten(&p);
            let mut r = x.clone();
            for k in kept.iter() {
                r -= k * k.dot(&r);
            }
            if r.norm() > 1e-9 * x.norm() {
                kept.push(r.normalize());
                cols.push(x);
                names.push(name);
            }
        };
        let zero = Vector3::zeros();
        for i in 0..n {
            for j in i + 1..n {
                let e = (hands[j] - hands[i]).normalize();
                let mut p = vec![(zero, zero); n];
                p[i].0 = e;
                p[j].0 = -e;
                offer(&l, p, format!("compression{}", suffix(i, j)), &mut kept);
            }
        }
        if grasp.has_moment() {
            let frames: Vec<[Vector3<f64>; 3]> = (1..n).map(|j| l.line_frame(0, j)).collect();
            let across: &[(usize, &str)] = match dim {
                Dim::Plane => &[(1, "shear")],
                Dim::Space => &[(1, "shear u"), (2, "shear v")],
            };
            let moments: &[(usize, &str)] = match dim {
                Dim::Plane => &[(3, "bending")],
                Dim::Space => &[(0, "torsion"), (1, "bending u"), (2, "bending v")],
            };
            let before = kept.len();
            let shears = null.saturating_sub(before + moments.len() * (n - 1));
            for j in 1..n {
                for (axis, name) in across {
                    if kept.len() - before == shears {
                        break;
                    }
                    let s = frames[j - 1][*axis];
                    let c = (hands[j] - hands[0]).cross(&s) * 0.5;
                    let mut p = vec![(zero, zero); n];
                    p[0] = (s, c);
                    p[j] = (-s, c);
                    offer(&l, p, format!("{name}{}", suffix(0, j)), &mut kept);
                }
            }
            for j in 1..n {
                for (axis, name) in moments {
                    let s = if *axis == 3 {
                        Vector3::z()
                    } else {
                        frames[j - 1][*axis]
                    };
                    let mut p = vec![(zero, zero); n];
                    p[0].1 = s;
                    p[j].1 = -s;
                    offer(&l, p, format!("{name}{}", suffix(0, j)), &mut kept);
                }
            }
        }
        // what no member, shear or moment carries: the null space's orthonormal completion
        if kept.len() < null {
            let w = l.grasp_matrix_owned(&Matrix3::identity());
            let wwt = &w * w.transpose();
            let pinv = wwt.pseudo_inverse(1e-12).expect("W W^T is symmetric");
            let mut extra = 0;
            for a in 0..rows {
                if kept.len() == null {
                    break;
                }
                // the unit vector of row a projected onto null(W), then off what is kept
                let mut x = DVector::zeros(rows);
                x[a] = 1.0;
                x -= w.transpose() * (&pinv * (&w * &x));
                for k in kept.iter() {
                    x -= k * k.dot(&x);
                }
                if x.norm() > 1e-6 {
                    let u = x.normalize();
                    kept.push(u.clone());
                    cols.push(u);
                    extra += 1;
                    names.push(format!("other {extra}"));
                }
            }
        }
        l.basis0 = DMatrix::from_columns(&cols);
        l.names = names;
        Ok(l)
    }

    /// Rows of `F`: the hands times their rows each ([`GraspType::per_hand`]).
    pub fn wrench_len(&self) -> usize {
        self.hands.len() * self.grasp.per_hand(self.dim)
    }

    /// Number of internal components (columns of `B`): the dimension of `W`'s null space.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether there is no internal component (never: two hands always squeeze).
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// The components' names, in `B`'s column order (module doc).
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The pair `i-j`'s line frame `[e, u, v]` in the object frame (module doc; in the plane
    /// `u = z x e`, `v = z`).
    pub fn line_frame(&self, i: usize, j: usize) -> [Vector3<f64>; 3] {
        let e = (self.hands[j] - self.hands[i]).normalize();
        if self.dim == Dim::Plane {
            return [e, Vector3::z().cross(&e), Vector3::z()];
        }
        let axis = (0..3)
            .min_by(|&a, &b| e[a].abs().total_cmp(&e[b].abs()))
            .expect("three axes");
        let mut u = Vector3::zeros();
        u[axis] = 1.0;
        u = (u - e * e.dot(&u)).normalize();
        [e, u, e.cross(&u)]
    }

    /// Rows of the object's wrench: 3 in the plane (`f_x, f_y, n_z`), 6 in space.
    fn wrench_rows(&self) -> usize {
        match self.dim {
            Dim::Plane => 3,
            Dim::Space => 6,
        }
    }

    /// A pattern as the rows of `F` (object frame).
    fn flatten(&self, p: &[(Vector3<f64>, Vector3<f64>)]) -> DVector<f64> {
        let k = self.grasp.per_hand(self.dim);
        let mut x = DVector::zeros(self.wrench_len());
        for (i, (f, m)) in p.iter().enumerate() {
            let o = i * k;
            let t = self.dim.translations();
            for a in 0..t {
                x[o + a] = f[a];
            }
            if self.grasp.has_moment() {
                match self.dim {
                    Dim::Plane => x[o + 2] = m[2],
                    Dim::Space => {
                        for a in 0..3 {
                            x[o + 3 + a] = m[a];
                        }
                    }
                }
            }
        }
        x
    }

    fn grasp_matrix_owned(&self, rot: &Matrix3<f64>) -> DMatrix<f64> {
        let mut w = DMatrix::zeros(self.wrench_rows(), self.wrench_len());
        self.grasp_matrix(rot, &mut w);
        w
    }

    /// `W` (`3 x wrench_len` in the plane, `6 x wrench_len` in space) at attitude `rot`
    /// (object to world; in the plane a rotation about `z`) into `out`: the object's wrench
    /// about its reference point from `F`, `[sum f_i; sum (n_i + r_i x f_i)]`, `r_i = rot d_i`.
    /// `out` must have that size (a wrong one is left as it is).
    pub fn grasp_matrix(&self, rot: &Matrix3<f64>, out: &mut DMatrix<f64>) {
        if out.shape() != (self.wrench_rows(), self.wrench_len()) {
            return;
        }
        let k = self.grasp.per_hand(self.dim);
        out.fill(0.0);
        for (i, d) in self.hands.iter().enumerate() {
            let r = rot * d;
            let c = i * k;
            match self.dim {
                Dim::Plane => {
                    out[(0, c)] = 1.0;
                    out[(1, c + 1)] = 1.0;
                    out[(2, c)] = -r[1];
                    out[(2, c + 1)] = r[0];
                    if self.grasp.has_moment() {
                        out[(2, c + 2)] = 1.0;
                    }
                }
                Dim::Space => {
                    for a in 0..3 {
                        out[(a, c + a)] = 1.0;
                        if self.grasp.has_moment() {
                            out[(3 + a, c + 3 + a)] = 1.0;
                        }
                    }
                    let rx = Matrix3::new(0.0, -r[2], r[1], r[2], 0.0, -r[0], -r[1], r[0], 0.0);
                    for a in 0..3 {
                        for b in 0..3 {
                            out[(3 + a, c + b)] = rx[(a, b)];
                        }
                    }
                }
            }
        }
    }

    /// `B` (`wrench_len x len`, `W B = 0`) at attitude `rot` into `out`: each hand's force and
    /// moment of every component turned by `rot` (module doc). `out` must have that size (a
    /// wrong one is left as it is).
    pub fn basis(&self, rot: &Matrix3<f64>, out: &mut DMatrix<f64>) {
        if out.shape() != self.basis0.shape() {
            return;
        }
        let k = self.grasp.per_hand(self.dim);
        for c in 0..self.basis0.ncols() {
            for i in 0..self.hands.len() {
                let o = i * k;
                match self.dim {
                    Dim::Plane => {
                        let (x, y) = (self.basis0[(o, c)], self.basis0[(o + 1, c)]);
                        out[(o, c)] = rot[(0, 0)] * x + rot[(0, 1)] * y;
                        out[(o + 1, c)] = rot[(1, 0)] * x + rot[(1, 1)] * y;
                        if self.grasp.has_moment() {
                            out[(o + 2, c)] = self.basis0[(o + 2, c)];
                        }
                    }
                    Dim::Space => {
                        let blocks = if self.grasp.has_moment() { 2 } else { 1 };
                        for b in 0..blocks {
                            let s = o + 3 * b;
                            let v = Vector3::new(
                                self.basis0[(s, c)],
                                self.basis0[(s + 1, c)],
                                self.basis0[(s + 2, c)],
                            );
                            let w = rot * v;
                            for a in 0..3 {
                                out[(s + a, c)] = w[a];
                            }
                        }
                    }
                }
            }
        }
    }
}

/// Numerical rank of `w` (singular values above `1e-9` of the largest).
fn rank(w: &DMatrix<f64>) -> usize {
    let s = w.singular_values();
    let top = s.max();
    s.iter().filter(|x| **x > 1e-9 * top).count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;
    use nalgebra::UnitQuaternion;

    /// A reproducible number in `[-1, 1)` (xorshift).
    fn noise(state: &mut u64) -> f64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        (*state >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    fn rot_z(a: f64) -> Matrix3<f64> {
        *nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), a).matrix()
    }

    fn sized(l: &Linkage, rot: &Matrix3<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
        let mut w = DMatrix::zeros(l.wrench_rows(), l.wrench_len());
        let mut b = DMatrix::zeros(l.wrench_len(), l.len());
        l.grasp_matrix(rot, &mut w);
        l.basis(rot, &mut b);
        (w, b)
    }

    /// `W B = 0` and `B` spans all of `W`'s null space, for 2 to 5 hands at random points and
    /// attitudes, both grasps, both dimensions.
    #[test]
    fn basis_is_the_null_space_of_w() {
        let mut st = 0x9e37_79b9_7f4a_7c15;
        for dim in [Dim::Plane, Dim::Space] {
            for grasp in [GraspType::Point, GraspType::Rigid] {
                for n in 2..=5 {
                    for _ in 0..5 {
                        let hands: Vec<Vector3<f64>> = (0..n)
                            .map(|_| {
                                let z = if dim == Dim::Space {
                                    noise(&mut st)
                                } else {
                                    0.0
                                };
                                Vector3::new(noise(&mut st), noise(&mut st), z) * 0.3
                            })
                            .collect();
                        let l = Linkage::new(dim, grasp, &hands, "t").unwrap();
                        let rot = match dim {
                            Dim::Plane => rot_z(noise(&mut st) * 3.0),
                            Dim::Space => *UnitQuaternion::from_scaled_axis(Vector3::new(
                                noise(&mut st),
                                noise(&mut st),
                                noise(&mut st),
                            ))
                            .to_rotation_matrix()
                            .matrix(),
                        };
                        let (w, b) = sized(&l, &rot);
                        assert!((&w * &b).abs().max() < 1e-14, "{dim:?} {grasp:?} {n}");
                        assert_eq!(rank(&b), l.len());
                        assert_eq!(l.len(), l.wrench_len() - rank(&w), "{:?}", l.names());
                        // a random placement needs no "other" component
                        assert!(l.names().iter().all(|x| !x.starts_with("other")));
                    }
                }
            }
        }
    }

    /// Three hands: the three members' compressions; hands pushing toward the centre of an
    /// equilateral triangle with 10 N each compress each member by 10 / sqrt(3) N.
    #[test]
    fn three_hands_squeeze_their_members() {
        let hands: Vec<Vector3<f64>> = (0..3)
            .map(|k| {
                let a = 2.0 * std::f64::consts::PI * k as f64 / 3.0;
                Vector3::new(a.cos(), a.sin(), 0.0) * 0.2
            })
            .collect();
        let l = Linkage::new(Dim::Space, GraspType::Point, &hands, "t").unwrap();
        assert_eq!(
            l.names(),
            ["compression 1-2", "compression 1-3", "compression 2-3"]
        );
        let (_, b) = sized(&l, &Matrix3::identity());
        let mut f = DVector::zeros(9);
        for (i, h) in hands.iter().enumerate() {
            let push = -h.normalize() * 10.0;
            f.rows_mut(3 * i, 3).copy_from(&push);
        }
        let v = (b.transpose() * &b).try_inverse().unwrap() * b.transpose() * f;
        for x in v.iter() {
            assert_abs_diff_eq!(*x, 10.0 / 3f64.sqrt(), epsilon = 1e-12);
        }
        let r = Linkage::new(Dim::Space, GraspType::Rigid, &hands, "t").unwrap();
        let names: Vec<&str> = r.names().iter().map(String::as_str).collect();
        assert_eq!(r.len(), 12);
        assert_eq!(
            names[3..],
            [
                "shear u 1-2",
                "shear v 1-2",
                "shear u 1-3",
                "torsion 1-2",
                "bending u 1-2",
                "bending v 1-2",
                "torsion 1-3",
                "bending u 1-3",
                "bending v 1-3"
            ]
        );
        let p = Linkage::new(Dim::Plane, GraspType::Point, &hands, "t").unwrap();
        assert_eq!(p.len(), 3);
    }

    /// Four point contacts in one plane (in space): five members carry what is in the plane,
    /// one component across it is left to "other 1"; refused placements are named.
    #[test]
    fn coplanar_hands_and_refusals() {
        let sq: Vec<Vector3<f64>> = [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
            .iter()
            .map(|(x, y)| Vector3::new(*x, *y, 0.0) * 0.1)
            .collect();
        let l = Linkage::new(Dim::Space, GraspType::Point, &sq, "t").unwrap();
        assert_eq!(l.len(), 6);
        assert_eq!(
            l.names()
                .iter()
                .filter(|x| x.starts_with("compression"))
                .count(),
            5
        );
        assert_eq!(l.names()[5], "other 1");
        let (w, b) = sized(&l, &Matrix3::identity());
        assert!((&w * &b).abs().max() < 1e-14);
        let one = Linkage::new(Dim::Space, GraspType::Point, &sq[..1], "s.json").unwrap_err();
        assert!(one.to_string().contains("at least two hands"), "{one}");
        let same = [sq[0], sq[1], sq[0]];
        let e = Linkage::new(Dim::Space, GraspType::Rigid, &same, "s.json").unwrap_err();
        assert!(e.to_string().contains("hands 1 and 3"), "{e}");
    }
}
