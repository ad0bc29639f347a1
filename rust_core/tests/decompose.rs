//! Property tests of `decompose.rs`: eq. (9) null basis, eq. (7) reconstruction, `Z_dot`
//! against finite differences, and the singular fallback.

mod common;

use approx::assert_abs_diff_eq;
use common::arb_arm_state;
use dualarm_core::arm::Arm;
use dualarm_core::decompose::Decomposition;
use dualarm_core::geometry::{Dim, GraspType};
use dualarm_core::model::{ArmParams, SingularOptions};
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

fn decompose(arm: &Arm, q: &[f64], qd: &[f64], m: usize) -> (DMatrix<f64>, Decomposition) {
    let n = arm.n();
    let mut j = DMatrix::zeros(m, n);
    let mut jd = DMatrix::zeros(m, n);
    arm.jacobian_into(q, &mut j);
    arm.jacobian_dot_into(q, qd, &mut jd);
    let mut d = Decomposition::new(m, n);
    d.compute(&j, &jd, &SingularOptions::default());
    (j, d)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn null_basis_and_eq7((arm, q, qd, _qdd) in arb_arm_state(), rigid in any::<bool>()) {
        let m = if rigid { 3 } else { 2 };
        let (j, d) = decompose(&arm, &q, &qd, m);
        prop_assume!(!d.fallback);
        let n = arm.n();
        let scale = j.amax().max(1.0);
        // J Z^T = 0 (eq. 9)
        assert_abs_diff_eq!((&j * d.z.transpose()).amax() / scale.powi(m as i32), 0.0, epsilon = 1e-13);
        // J R (J R)^-1 = I and Z N (Z N)^-1 = I
        assert_abs_diff_eq!((&j * &d.jpinv - DMatrix::<f64>::identity(m, m)).amax(), 0.0, epsilon = 1e-9);
        if n > m {
            assert_abs_diff_eq!((&d.z * &d.nzn_inv - DMatrix::<f64>::identity(n - m, n - m)).amax(), 0.0, epsilon = 1e-8);
        }
        // J^+ equals nalgebra's pseudo-inverse
        let pinv = j.clone().pseudo_inverse(1e-14).unwrap();
        assert_abs_diff_eq!((&d.jpinv - pinv).amax(), 0.0, epsilon = 1e-8);
        // [R | N] orthogonal
        let mut v = DMatrix::zeros(n, n);
        v.columns_mut(0, m).copy_from(&d.r_basis);
        v.columns_mut(m, n - m).copy_from(&d.n_basis);
        assert_abs_diff_eq!((v.transpose() * &v - DMatrix::<f64>::identity(n, n)).amax(), 0.0, epsilon = 1e-12);
        // eq. (7): q_dot = R (J R)^-1 p_dot + N (Z N)^-1 n_dot
        let qdv = DVector::from_column_slice(&qd);
        let pd = &j * &qdv;
        let nd = &d.z * &qdv;
        let rebuilt = &d.jpinv * pd + &d.nzn_inv * nd;
        assert_abs_diff_eq!((rebuilt - qdv).amax(), 0.0, epsilon = 1e-9);
    }

    #[test]
    fn z_dot_matches_central_differences((arm, q, qd, _qdd) in arb_arm_state(), rigid in any::<bool>()) {
        let m = if rigid { 3 } else { 2 };
        let h = 1e-6;
        let (_, d) = decompose(&arm, &q, &qd, m);
        prop_assume!(!d.fallback);
        let qp: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a + h * b).collect();
        let qm: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a - h * b).collect();
        let (_, dp) = decompose(&arm, &qp, &qd, m);
        let (_, dm) = decompose(&arm, &qm, &qd, m);
        let fd = (&dp.z - &dm.z) / (2.0 * h);
        assert_abs_diff_eq!((&d.zdot - fd).amax(), 0.0, epsilon = 1e-7);
    }
}

fn paper_arm() -> Arm {
    Arm::new(ArmParams {
        base: [-0.45, 0.0],
        base_angle: 0.0,
        lengths: vec![0.3, 0.25, 0.2],
        masses: vec![20.0, 10.0, 10.0],
        inertias: vec![0.15, 0.052, 0.033],
    })
}

#[test]
fn z_norm_equals_manipulability_for_r1() {
    let arm = paper_arm();
    let q = [0.7, 1.6, -0.9];
    let (_, d) = decompose(&arm, &q, &[0.0; 3], 2);
    assert!(!d.fallback);
    assert_abs_diff_eq!(d.z.norm(), arm.manipulability(&q), epsilon = 1e-14);
}

#[test]
fn det_jm_zero_is_harmless_for_r1() {
    // det(J_m) = cross(tip - p1, tip - p2) vanishes when the tip lies on link 1's line
    // (l2 sin q2 + l3 sin(q2 + q3) = 0); J itself keeps full rank there.
    let arm = paper_arm();
    let q3 = (-(0.25 * 0.5f64.sin()) / 0.2).asin() - 0.5;
    let q = [0.3, 0.5, q3];
    let (j, d) = decompose(&arm, &q, &[0.1, 0.2, 0.3], 2);
    assert!(j.columns(0, 2).determinant().abs() < 1e-12);
    assert!(!d.fallback, "cond = {}", d.cond);
    assert_abs_diff_eq!((&j * d.z.transpose()).amax(), 0.0, epsilon = 1e-14);
    assert!(d.nzn_inv.iter().all(|x| x.is_finite()));
}

#[test]
fn stretched_arm_uses_fallback_and_stays_finite() {
    let arm = paper_arm();
    for eps in [0.0, 1e-9, 1e-6] {
        let q = [0.4, eps, -eps];
        let (j, d) = decompose(&arm, &q, &[1.0, -0.5, 0.2], 2);
        assert!(d.fallback, "eps = {eps}: cond = {}", d.cond);
        for v in d
            .jpinv
            .iter()
            .chain(d.z.iter())
            .chain(d.zdot.iter())
            .chain(d.nzn_inv.iter())
        {
            assert!(v.is_finite());
        }
        // Damped pseudo-inverse stays bounded: |J^+|_2 <= 1 / (2 lambda), lambda ~ d sigma_max
        // at full stretch (cond ~ 0); the Frobenius norm of the rank-2 J^+ is at most sqrt(2)x.
        let lambda = SingularOptions::default().damping * d.sigma[0];
        assert!(
            d.jpinv.norm() <= 2f64.sqrt() / (2.0 * lambda) + 1e-9,
            "{}",
            d.jpinv.norm()
        );
        // r = 1: Z stays eq. (9), orthogonal to J's rows, and N (Z N)^-1 is damped, bounded.
        assert_abs_diff_eq!((&j * d.z.transpose()).amax(), 0.0, epsilon = 1e-8);
        assert!(d.nzn_inv.norm() < 1e6);
    }
}

#[test]
fn fallback_damping_is_continuous_at_the_threshold() {
    // Approach the stretched pose: J^+ and N (Z N)^-1 must not jump where the fallback engages.
    let arm = paper_arm();
    let opts = SingularOptions::default();
    let mut prev: Option<(bool, DMatrix<f64>, DMatrix<f64>)> = None;
    let mut switched = false;
    for k in 0..4000 {
        let bend = 0.6 * (1.0 - k as f64 / 4000.0);
        let q = [0.4, bend, -0.5 * bend];
        let mut j = DMatrix::zeros(2, 3);
        arm.jacobian_into(&q, &mut j);
        let mut d = Decomposition::new(2, 3);
        d.compute(&j, &DMatrix::zeros(2, 3), &opts);
        if let Some((fb, pj, pn)) = &prev {
            if *fb != d.fallback {
                switched = true;
                let dj = (&d.jpinv - pj).amax() / pj.amax();
                let dn = (&d.nzn_inv - pn).amax() / pn.amax();
                assert!(dj < 1e-2 && dn < 1e-2, "jump at the threshold: {dj} {dn}");
            }
        }
        prev = Some((d.fallback, d.jpinv.clone(), d.nzn_inv.clone()));
    }
    assert!(switched, "the sweep should cross the fallback threshold");
}

#[test]
fn r2_arm_falls_back_where_det_jm_vanishes() {
    // n = 4, m = 2: Z of eq. (9) has the -det(J_m) I_2 block, rank-deficient at q2 = 0.
    let arm = Arm::new(ArmParams {
        base: [0.0, 0.0],
        base_angle: 0.0,
        lengths: vec![0.3, 0.25, 0.2, 0.1],
        masses: vec![5.0; 4],
        inertias: vec![0.01; 4],
    });
    // tip on link 1's line: l2 sin q2 + l3 sin(q2 + q3) + l4 sin(q2 + q3 + q4) = 0
    let (q2, q4) = (0.5f64, 0.3f64);
    // solve for q3 by bisection on [-pi, 0]
    let g = |q3: f64| 0.25 * q2.sin() + 0.2 * (q2 + q3).sin() + 0.1 * (q2 + q3 + q4).sin();
    let (mut lo, mut hi) = (-3.0, 0.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if g(lo) * g(mid) <= 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let q = [0.3, q2, 0.5 * (lo + hi), q4];
    let (j, d) = decompose(&arm, &q, &[0.0; 4], 2);
    assert!(j.columns(0, 2).determinant().abs() < 1e-12);
    assert!(d.fallback);
    assert!(d.nzn_inv.iter().all(|x| x.is_finite()));
    let (_, d) = decompose(&arm, &[0.3, 1.0, 1.0, -0.5], &[0.0; 4], 2);
    assert!(!d.fallback);
}

proptest! {
    #[test]
    fn closed_form_equals_svd_path((arm, q, qd, _qdd) in common::arb_arm_state_links(3..=3)) {
        let mut j = DMatrix::zeros(2, 3);
        let mut jd = DMatrix::zeros(2, 3);
        arm.jacobian_into(&q, &mut j);
        arm.jacobian_dot_into(&q, &qd, &mut jd);
        let opts = SingularOptions::default();
        let mut a = Decomposition::new(2, 3);
        let mut b = Decomposition::new(2, 3);
        a.compute(&j, &jd, &opts);
        b.compute_svd(&j, &jd, &opts);
        prop_assert_eq!(a.fallback, b.fallback);
        let scale = 1.0 + b.jpinv.amax();
        assert_abs_diff_eq!((&a.jpinv - &b.jpinv).amax() / scale, 0.0, epsilon = 1e-10);
        assert_abs_diff_eq!((&a.nzn_inv - &b.nzn_inv).amax() / (1.0 + b.nzn_inv.amax()), 0.0, epsilon = 1e-10);
        assert_abs_diff_eq!((&a.z - &b.z).amax(), 0.0, epsilon = 1e-14);
        assert_abs_diff_eq!((&a.zdot - &b.zdot).amax(), 0.0, epsilon = 1e-13);
        assert_abs_diff_eq!(a.cond, b.cond, epsilon = 1e-9);
        for k in 0..2 {
            assert_abs_diff_eq!(a.sigma[k], b.sigma[k], epsilon = 1e-10);
        }
        // R and N span the same spaces (signs may differ): compare projectors.
        let pa = &a.n_basis * a.n_basis.transpose();
        let pb = &b.n_basis * b.n_basis.transpose();
        assert_abs_diff_eq!((pa - pb).amax(), 0.0, epsilon = 1e-10);
        let ra = &a.r_basis * a.r_basis.transpose();
        let rb = &b.r_basis * b.r_basis.transpose();
        assert_abs_diff_eq!((ra - rb).amax(), 0.0, epsilon = 1e-10);
    }
}

/// The world contact normals point inward, opposite each other, along the object's x axis,
/// and the internal-force basis of the point grasp lies along them.
#[test]
fn contact_normals_point_inward_along_the_object_axis() {
    let m = dualarm_core::model::Model::from_json_str(
        include_str!("../../models/paper.json"),
        "paper.json",
    )
    .unwrap();
    let obj = dualarm_core::object::Object::new(m.object.clone());
    for theta in [0.0f64, 0.7, -2.5] {
        let nu = [obj.contact_normal(0, theta), obj.contact_normal(1, theta)];
        approx::assert_relative_eq!(nu[0][0], theta.cos(), epsilon = 1e-15);
        approx::assert_relative_eq!(nu[0][1], theta.sin(), epsilon = 1e-15);
        approx::assert_relative_eq!(nu[1][0], -nu[0][0], epsilon = 1e-15);
        approx::assert_relative_eq!(nu[1][1], -nu[0][1], epsilon = 1e-15);
        // each normal points from its contact point towards the centre
        let p = [0, 1].map(|i| obj.contact_point(i, &[0.0, 0.0, theta], 0.0));
        for i in 0..2 {
            assert!(-(p[i][0] * nu[i][0] + p[i][1] * nu[i][1]) > 0.0);
        }
        let mut b = nalgebra::DMatrix::zeros(4, 1);
        obj.internal_basis_into(theta, &mut b);
        let dot = b[(0, 0)] * nu[0][0] + b[(1, 0)] * nu[0][1];
        let norm = (b[(0, 0)].powi(2) + b[(1, 0)].powi(2)).sqrt();
        approx::assert_relative_eq!(dot, norm, epsilon = 1e-12);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// The rigid grasp's angle-row scaling changes the conditioning only: away from both
    /// fallbacks the operators equal the unscaled ones (eq. 9's `Z` of `J` itself).
    #[test]
    fn angle_scaling_keeps_the_operators((arm, q, qd, _qdd) in arb_arm_state()) {
        prop_assume!(arm.n() >= 3);
        let (j, plain) = decompose(&arm, &q, &qd, 3);
        let mut jd = DMatrix::zeros(3, arm.n());
        arm.jacobian_dot_into(&q, &qd, &mut jd);
        let l = arm.characteristic_length();
        let mut scaled = Decomposition::for_hand(GraspType::Rigid, Dim::Plane, arm.n(), l);
        scaled.compute(&j, &jd, &SingularOptions::default());
        prop_assume!(!plain.fallback && !scaled.fallback);
        let close = |a: &DMatrix<f64>, b: &DMatrix<f64>| (a - b).amax() / a.amax().max(1e-300);
        prop_assert!(close(&plain.jpinv, &scaled.jpinv) < 1e-9);
        prop_assert!(close(&plain.z, &scaled.z) < 1e-12);
        prop_assert!(close(&plain.zdot, &scaled.zdot) < 1e-12);
        prop_assert!(close(&plain.nzn_inv, &scaled.nzn_inv) < 1e-9);
        // and the scaled sigma are those of diag(1, 1, l) J
        let mut js = j.clone();
        for c in 0..arm.n() {
            js[(2, c)] *= l;
        }
        let sv = js.singular_values();
        let smax = sv.max();
        prop_assert!((scaled.sigma[0] - smax).abs() < 1e-12 * smax);
    }
}

#[test]
fn the_angle_row_in_radians_no_longer_trips_the_fallback() {
    // a configuration of the paper_rigid arm (0.3, 0.25, 0.1, 0.1 m) where J's angle row of
    // ones makes sigma_min / sigma_max 0.030 (below the 0.05 threshold) while, in metres
    // (l = 0.1875 m), it is 0.157: no singularity, no fallback
    let arm = Arm::new(ArmParams {
        base: [-0.45, 0.0],
        base_angle: 0.0,
        lengths: vec![0.3, 0.25, 0.1, 0.1],
        masses: vec![20.0, 10.0, 5.0, 5.0],
        inertias: vec![0.15, 0.0521, 0.00417, 0.00417],
    });
    let q = [0.71760117, -2.83306621, -0.81369286, -2.57940935];
    let (j, plain) = decompose(&arm, &q, &[0.0; 4], 3);
    assert!(plain.fallback && plain.cond < 0.031, "{}", plain.cond);
    let mut scaled = Decomposition::for_arm(GraspType::Rigid, &arm);
    scaled.compute(&j, &DMatrix::zeros(3, 4), &SingularOptions::default());
    assert!(!scaled.fallback, "{}", scaled.cond);
    assert_abs_diff_eq!(scaled.cond, 0.1571, epsilon = 1e-3);
}
