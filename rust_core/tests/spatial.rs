//! The spatial chain (`dualarm_core::spatial`) against the planar arm (`dualarm_core::arm`):
//! the paper's arms, written as spatial chains of hinges about z, reproduce the planar FK, `J`,
//! `J_dot q_dot`, `M` and `h` to round-off on random arms and states; and the spatial arm's own
//! identities (M symmetric positive definite, `h` without gravity quadratic in `q_dot`).

mod common;

use approx::assert_relative_eq;
use dualarm_core::arm::Arm;
use dualarm_core::spatial::{BodyParams, JointKind, JointParams, SpatialArm, SpatialParams};
use nalgebra::DMatrix;
use proptest::prelude::*;

const PAD: f64 = 0.01;

/// The planar arm as a spatial chain: link `k` a body at the previous link's end (the first at
/// the base, turned by the base angle), a hinge about z at its origin, its COM at `l_k / 2` on
/// x, `I_zz` as given (the other principal moments do not act in the plane), and the pad as a
/// point mass at the tip, in the plane z = 0 without gravity.
fn spatial_of(arm: &Arm) -> SpatialArm {
    let p = &arm.params;
    let n = p.lengths.len();
    let mut bodies = Vec::new();
    let mut joints = Vec::new();
    let (h, c) = ((p.base_angle / 2.0).cos(), (p.base_angle / 2.0).sin());
    for k in 0..n {
        let pos = if k == 0 {
            [p.base[0], p.base[1], 0.0]
        } else {
            [p.lengths[k - 1], 0.0, 0.0]
        };
        bodies.push(BodyParams {
            name: format!("link{k}"),
            parent: k.checked_sub(1),
            pos,
            quat: if k == 0 {
                [h, 0.0, 0.0, c]
            } else {
                [1.0, 0.0, 0.0, 0.0]
            },
            mass: p.masses[k],
            ipos: [p.lengths[k] / 2.0, 0.0, 0.0],
            iquat: [1.0, 0.0, 0.0, 0.0],
            inertia: [0.3 * p.inertias[k], 0.7 * p.inertias[k], p.inertias[k]],
        });
        joints.push(JointParams {
            name: format!("q{k}"),
            kind: JointKind::Hinge,
            body: k,
            axis: [0.0, 0.0, 1.0],
            anchor: [0.0, 0.0, 0.0],
            q0: 0.0,
            armature: 0.0,
            damping: 0.0,
            stiffness: 0.0,
            springref: 0.0,
        });
    }
    bodies.push(BodyParams {
        name: "pad".into(),
        parent: Some(n - 1),
        pos: [p.lengths[n - 1], 0.0, 0.0],
        quat: [1.0, 0.0, 0.0, 0.0],
        mass: PAD,
        ipos: [0.0; 3],
        iquat: [1.0, 0.0, 0.0, 0.0],
        inertia: [0.0; 3],
    });
    SpatialArm::new(SpatialParams {
        source: "planar".into(),
        hand_body: n,
        bodies,
        joints,
        hand_pos: [0.0; 3],
        hand_quat: [1.0, 0.0, 0.0, 0.0],
        gravity: [0.0; 3],
        base_pos: [0.0; 3],
        base_quat: [1.0, 0.0, 0.0, 0.0],
    })
    .unwrap()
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
