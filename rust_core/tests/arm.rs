//! Property tests of `arm.rs`: kinematics against finite differences, dynamics against an
//! independent recursive Newton-Euler, and the structural identities of eq. (1).

mod common;

use approx::assert_abs_diff_eq;
use common::{arb_arm_state, rnea};
use dualarm_core::arm::Arm;
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

const H: f64 = 1e-6;

fn shifted(q: &[f64], dir: &[f64], s: f64) -> Vec<f64> {
    q.iter().zip(dir).map(|(a, b)| a + s * b).collect()
}

fn jac(arm: &Arm, q: &[f64], rows: usize) -> DMatrix<f64> {
    let mut j = DMatrix::zeros(rows, arm.n());
    arm.jacobian_into(q, &mut j);
    j
}

fn mass(arm: &Arm, q: &[f64], pad: f64) -> DMatrix<f64> {
    let mut m = DMatrix::zeros(arm.n(), arm.n());
    arm.mass_matrix_into(q, pad, &mut m);
    m
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn jacobian_matches_central_differences((arm, q, _qd, _qdd) in arb_arm_state()) {
        let n = arm.n();
        let j = jac(&arm, &q, 3);
        for k in 0..n {
            let mut e = vec![0.0; n];
            e[k] = 1.0;
            let tp = arm.tip(&shifted(&q, &e, H));
            let tm = arm.tip(&shifted(&q, &e, -H));
            for r in 0..3 {
                assert_abs_diff_eq!(j[(r, k)], (tp[r] - tm[r]) / (2.0 * H), epsilon = 1e-8);
            }
        }
    }

    #[test]
    fn jacobian_dot_matches_central_differences((arm, q, qd, _qdd) in arb_arm_state()) {
        let mut jd = DMatrix::zeros(3, arm.n());
        arm.jacobian_dot_into(&q, &qd, &mut jd);
        let fd = (jac(&arm, &shifted(&q, &qd, H), 3) - jac(&arm, &shifted(&q, &qd, -H), 3)) / (2.0 * H);
        assert_abs_diff_eq!((&jd - fd).amax(), 0.0, epsilon = 1e-7);
        let jdqd = &jd * DVector::from_column_slice(&qd);
        let a = arm.jdot_qdot(&q, &qd);
        assert_abs_diff_eq!(jdqd[0], a[0], epsilon = 1e-12);
        assert_abs_diff_eq!(jdqd[1], a[1], epsilon = 1e-12);
        assert_abs_diff_eq!(jdqd[2], 0.0, epsilon = 1e-15);
    }

    #[test]
    fn mass_matrix_spd_and_equals_rnea_columns((arm, q, _qd, _qdd) in arb_arm_state(), pad in 0.0f64..0.1) {
        let n = arm.n();
        let m = mass(&arm, &q, pad);
        assert_abs_diff_eq!((&m - m.transpose()).amax(), 0.0, epsilon = 1e-15);
        let eig = m.clone().symmetric_eigenvalues();
        prop_assert!(eig.min() > 0.0, "M not positive definite: {eig}");
        let zero = vec![0.0; n];
        for k in 0..n {
            let mut e = vec![0.0; n];
            e[k] = 1.0;
            let col = rnea(&arm, &q, &zero, &e, pad);
            for i in 0..n {
                assert_abs_diff_eq!(m[(i, k)], col[i], epsilon = 1e-12);
            }
        }
    }

    #[test]
    fn bias_equals_rnea_and_full_inverse_dynamics((arm, q, qd, qdd) in arb_arm_state(), pad in 0.0f64..0.1) {
        let n = arm.n();
        let mut h = vec![0.0; n];
        arm.bias_into(&q, &qd, pad, &mut h);
        let zero = vec![0.0; n];
        let hr = rnea(&arm, &q, &qd, &zero, pad);
        for i in 0..n {
            assert_abs_diff_eq!(h[i], hr[i], epsilon = 1e-12);
        }
        let tau = rnea(&arm, &q, &qd, &qdd, pad);
        let tau2 = mass(&arm, &q, pad) * DVector::from_column_slice(&qdd) + DVector::from_column_slice(&h);
        for i in 0..n {
            assert_abs_diff_eq!(tau[i], tau2[i], epsilon = 1e-10);
        }
    }

    #[test]
    fn energy_and_skew_symmetry((arm, q, qd, _qdd) in arb_arm_state(), pad in 0.0f64..0.1) {
        let n = arm.n();
        let v = DVector::from_column_slice(&qd);
        let m = mass(&arm, &q, pad);
        let t = arm.kinetic_energy(&q, &qd, pad);
        assert_abs_diff_eq!((v.transpose() * &m * &v)[0], 2.0 * t, epsilon = 1e-11);
        // q_dot^T (M_dot - 2 C) q_dot = 0 with C q_dot = h and M_dot by central differences.
        let mdot = (mass(&arm, &shifted(&q, &qd, H), pad) - mass(&arm, &shifted(&q, &qd, -H), pad)) / (2.0 * H);
        let mut h = vec![0.0; n];
        arm.bias_into(&q, &qd, pad, &mut h);
        let s = (v.transpose() * mdot * &v)[0] - 2.0 * v.dot(&DVector::from_column_slice(&h));
        let scale = 1.0 + (v.transpose() * &m * &v)[0];
        prop_assert!(s.abs() / scale < 1e-7, "q_dot^T (M_dot - 2C) q_dot = {s}");
    }

    #[test]
    fn manipulability_gradient_and_hessian((arm, q, _qd, _qdd) in arb_arm_state()) {
        let n = arm.n();
        let w = arm.manipulability(&q);
        prop_assume!(w > 1e-3);
        let mut g = vec![0.0; n];
        let w2 = arm.manipulability_grad(&q, &mut g);
        assert_abs_diff_eq!(w, w2, epsilon = 1e-15);
        let j = jac(&arm, &q, 2);
        assert_abs_diff_eq!(w, (&j * j.transpose()).determinant().sqrt(), epsilon = 1e-12);
        let mut hs = DMatrix::zeros(n, n);
        arm.manipulability_hessian_into(&q, &mut hs);
        let hh = 1e-4;
        for k in 0..n {
            let mut e = vec![0.0; n];
            e[k] = 1.0;
            let fd = (arm.manipulability(&shifted(&q, &e, H)) - arm.manipulability(&shifted(&q, &e, -H))) / (2.0 * H);
            assert_abs_diff_eq!(g[k], fd, epsilon = 1e-7 * (1.0 + g[k].abs()));
            // Hessian column k against central differences of the analytic gradient ...
            let (mut gp, mut gm) = (vec![0.0; n], vec![0.0; n]);
            arm.manipulability_grad(&shifted(&q, &e, H), &mut gp);
            arm.manipulability_grad(&shifted(&q, &e, -H), &mut gm);
            for i in 0..n {
                let fd = (gp[i] - gm[i]) / (2.0 * H);
                assert_abs_diff_eq!(hs[(i, k)], fd, epsilon = 1e-6 * (1.0 + hs[(i, k)].abs()));
                // ... and against second differences of w itself (coarser, independent).
                let mut ei = vec![0.0; n];
                ei[i] = 1.0;
                let f = |a: f64, b: f64| arm.manipulability(&shifted(&shifted(&q, &e, a), &ei, b));
                let second = (f(hh, hh) - f(hh, -hh) - f(-hh, hh) + f(-hh, -hh)) / (4.0 * hh * hh);
                assert_abs_diff_eq!(hs[(i, k)], second, epsilon = 1e-4 * (1.0 + hs[(i, k)].abs()));
            }
        }
    }
}

#[test]
fn singular_arm_gives_finite_gradient() {
    let arm = Arm::new(dualarm_core::model::ArmParams {
        base: [0.0, 0.0],
        base_angle: 0.0,
        lengths: vec![0.3, 0.25, 0.2],
        masses: vec![20.0, 10.0, 10.0],
        inertias: vec![0.15, 0.052, 0.033],
    });
    let q = [0.2, 0.0, 0.0];
    let mut g = vec![0.0; 3];
    let w = arm.manipulability_grad(&q, &mut g);
    assert!(w.abs() < 1e-12);
    assert!(g.iter().all(|x| x.is_finite()));
}

/// The free-arm RK4 of the open-loop check conserves energy without torque (to RK4's h^4
/// error) and gains exactly the work of a constant torque on a one-link-moving start.
#[test]
fn free_rk4_conserves_energy_without_torque_and_follows_the_work_with_one() {
    let m = dualarm_core::model::Model::from_json_str(
        include_str!("../../models/paper.json"),
        "paper.json",
    )
    .unwrap();
    let arm = dualarm_core::arm::Arm::new(m.arms[0].clone());
    let mut q = vec![0.3, 1.2, -0.8];
    let mut qd = vec![1.0, -0.5, 2.0];
    let e0 = arm.kinetic_energy(&q, &qd, 0.01);
    for _ in 0..1000 {
        assert!(arm.free_rk4_step(&mut q, &mut qd, &[0.0; 3], 0.01, 1e-3));
    }
    let e1 = arm.kinetic_energy(&q, &qd, 0.01);
    approx::assert_relative_eq!(e1, e0, max_relative = 1e-8);
    // constant torque from rest: kinetic energy = tau . (q - q0)
    let q0 = vec![0.3, 1.2, -0.8];
    let mut q = q0.clone();
    let mut qd = vec![0.0; 3];
    let tau = [0.5, -0.2, 0.1];
    for _ in 0..500 {
        assert!(arm.free_rk4_step(&mut q, &mut qd, &tau, 0.0, 1e-3));
    }
    let work: f64 = (0..3).map(|i| tau[i] * (q[i] - q0[i])).sum();
    approx::assert_relative_eq!(arm.kinetic_energy(&q, &qd, 0.0), work, max_relative = 1e-8);
    assert!(work > 1e-3, "the arm moved: work {work}");
}

/// `J^T f` is the virtual work of `f` at the tip: `(J^T f) . dq = f . dp` by finite differences.
#[test]
fn jacobian_transpose_times_is_the_virtual_work_of_the_tip_force() {
    let m = dualarm_core::model::Model::from_json_str(
        include_str!("../../models/paper.json"),
        "paper.json",
    )
    .unwrap();
    let arm = dualarm_core::arm::Arm::new(m.arms[1].clone());
    let q = [0.4, -1.1, 2.0];
    let f = [3.0, -7.0];
    let mut tau = [0.0; 3];
    arm.jacobian_transpose_times(&q, f, &mut tau);
    let h = 1e-6;
    for k in 0..3 {
        let mut qp = q;
        let mut qm = q;
        qp[k] += h;
        qm[k] -= h;
        let (tp, tm) = (arm.tip(&qp), arm.tip(&qm));
        let work = f[0] * (tp[0] - tm[0]) / (2.0 * h) + f[1] * (tp[1] - tm[1]) / (2.0 * h);
        approx::assert_relative_eq!(tau[k], work, epsilon = 1e-8);
    }
}
