//! The spatial chain (`dualarm_core::spatial`) against the planar arm (`dualarm_core::arm`):
//! the paper's arms, written as spatial chains of hinges about z, reproduce the planar FK, `J`,
//! `J_dot q_dot`, `M` and `h` to round-off on random arms and states; and the spatial arm's own
//! identities (M symmetric positive definite, `h` without gravity quadratic in `q_dot`).

mod common;

use approx::assert_relative_eq;
use dualarm_core::arm::Arm;
use dualarm_core::geometry::{Dim, GraspType};
use dualarm_core::spatial::{SpatialArm, SpatialParams};
use nalgebra::DMatrix;
use proptest::prelude::*;

const PAD: f64 = 0.01;

fn spatial_of(arm: &Arm) -> SpatialArm {
    SpatialArm::new(SpatialParams::planar(&arm.params, PAD)).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn the_planar_arms_are_one_case_of_the_spatial_chain(
        (arm, q, qd, _) in common::arb_arm_state()
    ) {
        let sp = spatial_of(&arm);
        let mut ws = sp.work();
        let n = arm.n();
        sp.kinematics(&q, &mut ws).unwrap();
        let (tip, rot) = sp.hand(&ws);
        let planar = arm.tip(&q);
        assert_relative_eq!(tip[0], planar[0], epsilon = 1e-14);
        assert_relative_eq!(tip[1], planar[1], epsilon = 1e-14);
        assert_relative_eq!(tip[2], 0.0, epsilon = 1e-15);
        assert_relative_eq!(rot[(1, 0)].atan2(rot[(0, 0)]), planar[2].sin().atan2(planar[2].cos()), epsilon = 1e-13);

        let mut j6 = DMatrix::zeros(6, n);
        sp.jacobian(&q, &mut ws, &mut j6).unwrap();
        let mut j3 = DMatrix::zeros(3, n);
        arm.jacobian_into(&q, &mut j3);
        for c in 0..n {
            assert_relative_eq!(j6[(0, c)], j3[(0, c)], epsilon = 1e-14);
            assert_relative_eq!(j6[(1, c)], j3[(1, c)], epsilon = 1e-14);
            assert_relative_eq!(j6[(5, c)], j3[(2, c)], epsilon = 1e-14);
            assert_relative_eq!(j6[(2, c)], 0.0, epsilon = 1e-15);
        }
        let jd = sp.jdot_qdot(&q, &qd, &mut ws).unwrap();
        let jdp = arm.jdot_qdot(&q, &qd);
        assert_relative_eq!(jd[0], jdp[0], epsilon = 1e-12, max_relative = 1e-12);
        assert_relative_eq!(jd[1], jdp[1], epsilon = 1e-12, max_relative = 1e-12);
        assert_relative_eq!(jd[5], 0.0, epsilon = 1e-15); // hinges about one fixed axis

        let mut ms = DMatrix::zeros(n, n);
        sp.mass_matrix(&q, &mut ws, &mut ms).unwrap();
        let mut mp = DMatrix::zeros(n, n);
        arm.mass_matrix_into(&q, PAD, &mut mp);
        assert_relative_eq!(ms, mp, epsilon = 1e-12, max_relative = 1e-12);
        assert_relative_eq!(ms.clone(), ms.transpose(), epsilon = 0.0);
        prop_assert!(ms.clone().cholesky().is_some()); // SPD

        let mut hs = vec![0.0; n];
        sp.bias(&q, &qd, &mut ws, &mut hs).unwrap();
        let mut hp = vec![0.0; n];
        arm.bias_into(&q, &qd, PAD, &mut hp);
        for k in 0..n {
            assert_relative_eq!(hs[k], hp[k], epsilon = 1e-11, max_relative = 1e-11);
        }
        // without gravity the bias is quadratic in q_dot
        let qd2: Vec<f64> = qd.iter().map(|x| 2.0 * x).collect();
        let mut h2 = vec![0.0; n];
        sp.bias(&q, &qd2, &mut ws, &mut h2).unwrap();
        for k in 0..n {
            assert_relative_eq!(h2[k], 4.0 * hs[k], epsilon = 1e-11, max_relative = 1e-11);
        }
        let mut g = vec![0.0; n];
        let w = sp.manipulability(&q, 3, &mut ws, Some(&mut g)).unwrap();
        prop_assert!(w.abs() < 1e-12); // three rows, but the chain moves in a plane: rank 2
    }
}

#[test]
fn invalid_parameters_are_named() {
    let arm = Arm::new(dualarm_core::model::ArmParams {
        base: [0.0, 0.0],
        base_angle: 0.0,
        lengths: vec![0.3; 3],
        masses: vec![1.0; 3],
        inertias: vec![0.01; 3],
    });
    let mut p = spatial_of(&arm).params().clone();
    p.joints[1].axis = [0.0, 0.0, 2.0];
    let e = SpatialArm::new(p).unwrap_err().to_string();
    assert!(
        e.contains("joints[1] (q1).axis") && e.contains("not a unit axis"),
        "{e}"
    );
    let mut p = spatial_of(&arm).params().clone();
    p.bodies[2].mass = -1.0;
    let e = SpatialArm::new(p).unwrap_err().to_string();
    assert!(e.contains("bodies[2] (link2)") && e.contains(">= 0"), "{e}");
    let mut p = spatial_of(&arm).params().clone();
    p.joints.swap(0, 2);
    let e = SpatialArm::new(p).unwrap_err().to_string();
    assert!(e.contains("chain order"), "{e}");
}

/// `terms` is each method's result from one pass; `J_dot` matches `J_dot q_dot` and the
/// central difference of `J` along `q_dot`; `q_dot^T M_dot q_dot = 2 q_dot^T C q_dot` (the
/// skew-symmetry of `M_dot - 2C`, which catches a wrong sign in the velocity terms); and the
/// gravity forces are the gradient of the potential energy of every body (off-chain included).
#[test]
fn spatial_identities_on_a_panda_like_chain() {
    let arm = common::panda_like();
    assert_eq!(arm.links(), 7); // eight bodies on the path, one a fixed link; fingers lumped
    let n = arm.n();
    let mut ws = arm.work();
    let mut t = arm.terms_buffer();
    let (mut j, mut jd, mut m) = (
        DMatrix::zeros(6, n),
        DMatrix::zeros(6, n),
        DMatrix::zeros(n, n),
    );
    let mut h = vec![0.0; n];
    for seed in 0..50 {
        let (q, qd) = common::spatial_state(seed, n);
        arm.terms(&q, &qd, &mut ws, &mut t).unwrap();
        arm.jacobian(&q, &mut ws, &mut j).unwrap();
        arm.mass_matrix(&q, &mut ws, &mut m).unwrap();
        arm.bias(&q, &qd, &mut ws, &mut h).unwrap();
        let jdq = arm.jdot_qdot(&q, &qd, &mut ws).unwrap();
        assert_eq!(t.jac, j);
        assert_eq!(t.mass, m);
        assert_eq!(t.bias, h);
        for r in 0..6 {
            assert_relative_eq!(
                t.jdot_qdot[r],
                jdq[r],
                epsilon = 1e-13,
                max_relative = 1e-13
            );
        }
        assert!(m.clone().cholesky().is_some());

        arm.jacobian_dot(&q, &qd, &mut ws, &mut jd).unwrap();
        let prod = &jd * nalgebra::DVector::from_column_slice(&qd);
        for r in 0..6 {
            assert_relative_eq!(prod[r], jdq[r], epsilon = 1e-12, max_relative = 1e-12);
        }
        let eps = 1e-6;
        let shift = |s: f64| -> Vec<f64> { q.iter().zip(&qd).map(|(a, b)| a + s * b).collect() };
        let (mut jp, mut jm) = (DMatrix::zeros(6, n), DMatrix::zeros(6, n));
        arm.jacobian(&shift(eps), &mut ws, &mut jp).unwrap();
        arm.jacobian(&shift(-eps), &mut ws, &mut jm).unwrap();
        let fd = (jp - jm) / (2.0 * eps);
        assert_relative_eq!(fd, jd.clone(), epsilon = 1e-7);

        // q_dot^T M_dot q_dot = 2 q_dot^T (h(q, q_dot) - h(q, 0))
        let (mut mp, mut mm) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
        arm.mass_matrix(&shift(eps), &mut ws, &mut mp).unwrap();
        arm.mass_matrix(&shift(-eps), &mut ws, &mut mm).unwrap();
        let v = nalgebra::DVector::from_column_slice(&qd);
        let mdot = (mp - mm) / (2.0 * eps);
        let lhs = v.dot(&(&mdot * &v));
        let mut g = vec![0.0; n];
        arm.bias(&q, &vec![0.0; n], &mut ws, &mut g).unwrap();
        let rhs: f64 = 2.0 * (0..n).map(|k| qd[k] * (h[k] - g[k])).sum::<f64>();
        assert_relative_eq!(lhs, rhs, epsilon = 1e-6, max_relative = 1e-7);

        // g = dV/dq, V = -sum m_b gravity . c_b over every body
        let potential = |q: &[f64], ws: &mut dualarm_core::spatial::SpatialWork| -> f64 {
            arm.kinematics(q, ws).unwrap();
            arm.params()
                .bodies
                .iter()
                .enumerate()
                .map(|(b, body)| {
                    let c =
                        ws.pos[b] + ws.rot[b] * nalgebra::Vector3::from_column_slice(&body.ipos);
                    -body.mass * (-9.81 * c[2])
                })
                .sum()
        };
        for k in 0..n {
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[k] += eps;
            qm[k] -= eps;
            let dv = (potential(&qp, &mut ws) - potential(&qm, &mut ws)) / (2.0 * eps);
            assert_relative_eq!(g[k], dv, epsilon = 1e-7, max_relative = 1e-7);
        }
    }
}

/// The decomposition of eqs. 6-9 for a spatial hand Jacobian (`m = 6`, `r = 1`; `m = 3`,
/// `r = 4`): `J Z^T = 0`, `Z N (Z N)^-1 = I`, and away from the damped pseudo-inverse `J R (J
/// R)^-1 = I` and eq. 7 rebuilding `q_dot`; where eq. 9's `Z` holds (no fallback), `Z_dot` is
/// the central difference of `Z` along `q_dot` (a wrong sign in any determinant's derivative
/// fails it). For `r >= 2` eq. 9 needs `det J_m` (the first `m` columns) away from zero, which
/// the chain's translational block rarely gives: the fallback's `Z = N^T` is checked there.
#[test]
fn the_spatial_decomposition_keeps_eq_7_and_eq_9() {
    use dualarm_core::decompose::Decomposition;
    use dualarm_core::model::SingularOptions;
    let arm = common::panda_like();
    let n = arm.n();
    let l = arm.characteristic_length();
    assert!(l > 0.1 && l < 0.5, "{l}");
    let mut ws = arm.work();
    let opts = SingularOptions::default();
    let (mut j6, mut jd6) = (DMatrix::zeros(6, n), DMatrix::zeros(6, n));
    for grasp in [GraspType::Rigid, GraspType::Point] {
        let m = grasp.per_hand(Dim::Space);
        let (mut eq9, mut fallback) = (0, 0);
        let mut dec = Decomposition::for_hand(grasp, Dim::Space, n, l);
        let mut dec_p = Decomposition::for_hand(grasp, Dim::Space, n, l);
        let mut dec_m = Decomposition::for_hand(grasp, Dim::Space, n, l);
        for seed in 100..140 {
            let (q, qd) = common::spatial_state(seed, n);
            let mut jz = |q: &[f64]| {
                arm.jacobian(q, &mut ws, &mut j6).unwrap();
                arm.jacobian_dot(q, &qd, &mut ws, &mut jd6).unwrap();
                (j6.rows(0, m).clone_owned(), jd6.rows(0, m).clone_owned())
            };
            let (j, jd) = jz(&q);
            dec.compute(&j, &jd, &opts);
            let r = n - m;
            assert_relative_eq!(
                &j * dec.z.transpose(),
                DMatrix::zeros(m, r),
                epsilon = 1e-12
            );
            if !(r == 1 && dec.fallback) {
                // (r = 1 damps N (Z N)^-1 in the fallback, by design)
                assert_relative_eq!(
                    &dec.z * &dec.nzn_inv,
                    DMatrix::identity(r, r),
                    epsilon = 1e-10
                );
            }
            if dec.cond >= opts.cond_threshold {
                let v = nalgebra::DVector::from_column_slice(&qd);
                assert_relative_eq!(&j * &dec.jpinv, DMatrix::identity(m, m), epsilon = 1e-10);
                let rebuilt = &dec.jpinv * (&j * &v) + &dec.nzn_inv * (&dec.z * &v);
                assert_relative_eq!(rebuilt, v, epsilon = 1e-10);
            }
            if dec.fallback {
                fallback += 1;
                continue;
            }
            eq9 += 1;
            let eps = 1e-6;
            let shift =
                |s: f64| -> Vec<f64> { q.iter().zip(&qd).map(|(a, b)| a + s * b).collect() };
            let (jp, jdp) = jz(&shift(eps));
            dec_p.compute(&jp, &jdp, &opts);
            let (jm, jdm) = jz(&shift(-eps));
            dec_m.compute(&jm, &jdm, &opts);
            let fd = (&dec_p.z - &dec_m.z) / (2.0 * eps);
            let scale = dec.zdot.abs().max().max(1e-3);
            assert_relative_eq!(fd / scale, dec.zdot.clone() / scale, epsilon = 1e-6);
        }
        eprintln!("m = {m}: {eq9} states with eq. 9, {fallback} in the fallback");
        assert!(
            eq9 >= 20 || m == 3,
            "m = {m}: only {eq9} states away from the fallback"
        );
        assert_eq!(eq9 + fallback, 40);
    }
}

/// Inverse kinematics finds a pose the arm can reach from a seed 0.3 rad off (position and
/// orientation, or position alone), and names a pose out of reach.
#[test]
fn inverse_kinematics_reaches_reachable_poses_and_names_the_rest() {
    let arm = common::panda_like();
    let n = arm.n();
    let mut ws = arm.work();
    for seed in 0..20 {
        let (q, _) = common::spatial_state(200 + seed, n);
        arm.kinematics(&q, &mut ws).unwrap();
        let (p, r) = arm.hand(&ws);
        for with_rot in [true, false] {
            let mut qs: Vec<f64> = q
                .iter()
                .enumerate()
                .map(|(k, x)| x + 0.3 * (-1f64).powi(k as i32))
                .collect();
            let it = arm
                .inverse_kinematics(&p, with_rot.then_some(&r), &mut qs, &mut ws, "arm")
                .unwrap();
            assert!(it < 500);
            arm.kinematics(&qs, &mut ws).unwrap();
            let (p2, r2) = arm.hand(&ws);
            assert!((p2 - p).norm() < 1e-10);
            if with_rot {
                assert!((r2 - r).norm() < 1e-9);
            }
        }
    }
    // out of reach (hinges only: the slide would reach anything along its axis)
    let mut params = arm.params().clone();
    params.joints[3].kind = dualarm_core::spatial::JointKind::Hinge;
    let hinged = SpatialArm::new(params).unwrap();
    let mut ws = hinged.work();
    let mut qs = vec![0.1; n];
    let far = nalgebra::Vector3::new(5.0, 0.0, 0.0);
    let e = hinged
        .inverse_kinematics(&far, None, &mut qs, &mut ws, "arms[0]")
        .unwrap_err()
        .to_string();
    assert!(e.contains("arms[0]: hand pose unreachable"), "{e}");
}
