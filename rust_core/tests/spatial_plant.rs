//! The 3-D reference plant (`dualarm_core::spatial_plant`): two Panda-like arms holding a box
//! by sprung pads. Without damping or input its energy (arms, object, springs, gravity) is
//! conserved by RK4 to the order of the step; with damping it only falls; at rest in its
//! springs' rest pose without gravity nothing moves; the state round-trips through the
//! composite's coordinates; the sensed wrenches obey the object's Newton-Euler equation and
//! each arm's eq. 1; a point grasp passes no moment.

mod common;

use approx::assert_relative_eq;
use dualarm_core::spatial::SpatialArm;
use dualarm_core::spatial_object::{Pose, SpatialGrasp};
use dualarm_core::spatial_plant::{Compliance, Pad, SpatialPlant, SpatialScene, SpatialState};
use nalgebra::{Matrix3, UnitQuaternion, Vector3, Vector6};

/// Two arms facing each other across the y axis, a 1.2 kg box held between their hands in
/// the hands' own poses at `q` (the springs at rest there).
fn scene(grasp: SpatialGrasp, damped: bool, gravity: bool) -> (SpatialScene, SpatialState) {
    let s2 = std::f64::consts::FRAC_1_SQRT_2;
    let mut arms: [SpatialArm; 2] = [
        common::panda_like_at([0.0, -0.55, 0.0], [s2, 0.0, 0.0, s2]),
        common::panda_like_at([0.0, 0.55, 0.0], [s2, 0.0, 0.0, -s2]),
    ];
    let g = if gravity { [0.0, 0.0, -9.81] } else { [0.0; 3] };
    for a in &mut arms {
        let mut p = a.params().clone();
        p.gravity = g;
        if !damped {
            for j in &mut p.joints {
                j.damping = 0.0; // the arm joints' own damping off
            }
        }
        *a = SpatialArm::new(p).unwrap();
    }
    let q = [
        vec![0.2, 0.5, -0.3, 0.05, 0.4, -0.6, 0.3],
        vec![-0.2, 0.5, 0.3, 0.05, -0.4, -0.6, -0.3],
    ];
    let hands: Vec<(Vector3<f64>, Matrix3<f64>)> = (0..2)
        .map(|i| {
            let mut ws = arms[i].work();
            let mut t = arms[i].terms_buffer();
            arms[i].terms(&q[i], &[0.0; 7], &mut ws, &mut t).unwrap();
            (t.hand_pos, t.hand_rot)
        })
        .collect();
    let centre = (hands[0].0 + hands[1].0) / 2.0;
    let att = UnitQuaternion::from_scaled_axis(Vector3::new(0.1, -0.2, 0.3));
    let ro = att.to_rotation_matrix();
    let pads = [0, 1].map(|i| Pad {
        pos: ro.transpose() * (hands[i].0 - centre),
        rot: ro.transpose().matrix() * hands[i].1,
        mass: 0.05,
        inertia: Matrix3::identity() * 2e-5,
    });
    let rot = if grasp == SpatialGrasp::Rigid {
        1.0
    } else {
        0.0
    };
    let d = if damped { 1.0 } else { 0.0 };
    let c = Compliance {
        k_lin: 5e3,
        d_lin: 20.0 * d,
        k_rot: 40.0 * rot,
        d_rot: 0.2 * rot * d,
    };
    let inertia = Matrix3::new(4e-3, 1e-4, 0.0, 1e-4, 6e-3, -2e-4, 0.0, -2e-4, 5e-3);
    let sc = SpatialScene::new(arms, 1.2, inertia, grasp, pads, [c, c], Vector3::from(g)).unwrap();
    let state = SpatialState {
        q: q.clone(),
        qd: [vec![0.0; 7], vec![0.0; 7]],
        pose: Pose { p: centre, q: att },
        twist: Vector6::zeros(),
    };
    (sc, state)
}

fn moving(mut s: SpatialState) -> SpatialState {
    s.qd = [
        vec![0.3, -0.2, 0.4, 0.05, -0.5, 0.2, 0.6],
        vec![-0.1, 0.3, -0.2, -0.05, 0.4, -0.3, 0.2],
    ];
    s.twist = Vector6::new(0.05, -0.02, 0.03, 0.2, -0.1, 0.3);
    // the springs stretched: the object 2.7 cm and 0.06 rad off its rest pose (~100 N)
    s.pose.p += Vector3::new(0.01, -0.02, 0.015);
    s.pose.q = UnitQuaternion::from_scaled_axis(Vector3::new(0.03, 0.04, -0.03)) * s.pose.q;
    s
}

#[test]
fn energy_is_conserved_without_damping_or_input() {
    for grasp in [SpatialGrasp::Rigid, SpatialGrasp::Point] {
        let (sc, st) = scene(grasp, false, true);
        let mut p = SpatialPlant::new(sc, &moving(st)).unwrap();
        let e0 = p.energy().unwrap();
        let zero = [0.0; 7];
        let mut worst: f64 = 0.0;
        for _ in 0..3000 {
            p.step([&zero, &zero], 1e-4).unwrap();
            worst = worst.max((p.energy().unwrap() - e0).abs());
        }
        // the kinetic energy is ~0.1 J; RK4's error at dt = 1e-4 with the springs' ~300 rad/s
        eprintln!("{grasp:?}: energy drift {worst:e} J (e0 = {e0} J)");
        // measured 3.9e-6 J (rigid), 1.2e-6 J (point) at dt = 1e-4 over 0.3 s with the
        // springs stretched by 2.7 cm (~130 N). (Without damping the slide force is parallel
        // to x_p - x_h, so the hand's reaction moment term is zero here: the next test, with
        // damping, is the one that fails when its sign is wrong.)
        assert!(
            worst < 2e-5,
            "{grasp:?}: energy drifts by {worst:e} J (e0 = {e0})"
        );
    }
}

#[test]
fn with_damping_the_energy_only_falls() {
    let (sc, st) = scene(SpatialGrasp::Rigid, true, false);
    let mut p = SpatialPlant::new(sc, &moving(st)).unwrap();
    let zero = [0.0; 7];
    let mut last = p.energy().unwrap();
    let first = last;
    for _ in 0..2000 {
        p.step([&zero, &zero], 1e-4).unwrap();
        let e = p.energy().unwrap();
        assert!(e <= last + 1e-12, "{e} > {last}");
        last = e;
    }
    assert!(last < 0.9 * first, "{last} vs {first}");
}

#[test]
fn at_rest_in_the_springs_rest_pose_nothing_moves_and_the_state_round_trips() {
    let (sc, st) = scene(SpatialGrasp::Rigid, true, false);
    let mut p = SpatialPlant::new(sc, &st).unwrap();
    let w = p.wrenches().unwrap();
    assert!(w[0].norm() < 1e-9 && w[1].norm() < 1e-9, "{w:?}");
    let zero = [0.0; 7];
    for _ in 0..100 {
        p.step([&zero, &zero], 1e-3).unwrap();
    }
    let mut out = st.clone();
    p.state_into(&mut out);
    for i in 0..2 {
        for (a, b) in out.q[i].iter().zip(&st.q[i]) {
            assert_relative_eq!(a, b, epsilon = 1e-9);
        }
    }
    assert_relative_eq!(out.pose.p, st.pose.p, epsilon = 1e-9);
    // the object frame's state survives the composite's coordinates
    let m = moving(st);
    p.set_state(&m).unwrap();
    p.state_into(&mut out);
    assert_relative_eq!(out.pose.p, m.pose.p, epsilon = 1e-15);
    assert_relative_eq!(out.twist, m.twist, epsilon = 1e-15);
}

#[test]
fn the_sensed_wrenches_drive_the_object_and_the_arms() {
    // over one tiny step from a moving state with gravity, the object's momentum changes by
    // (sum f + m g) dt and each arm's by eq. 1 with the hand wrench -F (first order in dt)
    for grasp in [SpatialGrasp::Rigid, SpatialGrasp::Point] {
        let (sc, st) = scene(grasp, true, true);
        let st = moving(st);
        let mut p = SpatialPlant::new(sc.clone(), &st).unwrap();
        let w = p.wrenches().unwrap();
        if grasp == SpatialGrasp::Point {
            assert!(w[0].fixed_rows::<3>(3).norm() == 0.0);
        }
        let tau = [[0.5, -0.3, 0.2, 1.0, 0.1, -0.2, 0.05], [0.1; 7]];
        let dt = 1e-8;
        let mut before = st.clone();
        p.state_into(&mut before);
        p.step([&tau[0], &tau[1]], dt).unwrap();
        let mut after = st.clone();
        p.state_into(&mut after);
        // the composite's centre of mass: m a = f1 + f2 + m g
        let body = &sc.body;
        let vcom = |s: &SpatialState| {
            let wv = s.twist.fixed_rows::<3>(3).into_owned();
            s.twist.fixed_rows::<3>(0) + wv.cross(&(s.pose.q * sc.com))
        };
        let a = (vcom(&after) - vcom(&before)) / dt;
        let f = w[0].fixed_rows::<3>(0) + w[1].fixed_rows::<3>(0) + sc.gravity * body.mass;
        assert_relative_eq!(a * body.mass, f, epsilon = 1e-4 * f.norm().max(1.0));
        // each arm: M q_dd = tau - h + passive + J^T [-f; -n - (x_p - x_h) x f]
        for i in 0..2 {
            let arm = &sc.arms[i];
            let mut ws = arm.work();
            let mut t = arm.terms_buffer();
            arm.terms(&before.q[i], &before.qd[i], &mut ws, &mut t)
                .unwrap();
            let mut pas = vec![0.0; 7];
            arm.passive(&before.q[i], &before.qd[i], &mut pas).unwrap();
            let xp = body.hand_points(&Pose {
                p: before.pose.p + before.pose.q * sc.com,
                q: before.pose.q,
            })[i];
            let fp = w[i].fixed_rows::<3>(0).into_owned();
            let np = w[i].fixed_rows::<3>(3).into_owned();
            let nh = -np - (xp - t.hand_pos).cross(&fp);
            let wh =
                nalgebra::DVector::from_row_slice(&[-fp[0], -fp[1], -fp[2], nh[0], nh[1], nh[2]]);
            let gen = t.jac.transpose() * wh;
            let qdd: Vec<f64> = (0..7)
                .map(|k| (after.qd[i][k] - before.qd[i][k]) / dt)
                .collect();
            let lhs = &t.mass * nalgebra::DVector::from_vec(qdd);
            for k in 0..7 {
                let rhs = tau[i][k] - t.bias[k] + pas[k] + gen[k];
                assert_relative_eq!(lhs[k], rhs, epsilon = 1e-4 * rhs.abs().max(1.0));
            }
        }
    }
}

#[test]
fn a_point_grasp_with_rotational_compliance_or_another_gravity_is_refused() {
    let (sc, _) = scene(SpatialGrasp::Rigid, true, false);
    let c = sc.compliance[0];
    let pads = [0, 1].map(|i| Pad {
        pos: sc.body.hands[i] + sc.com,
        rot: sc.pad_rot[i],
        mass: 0.05,
        inertia: Matrix3::identity() * 2e-5,
    });
    let e = SpatialScene::new(
        sc.arms.clone(),
        1.2,
        Matrix3::identity() * 1e-3,
        SpatialGrasp::Point,
        pads,
        [c, c],
        Vector3::zeros(),
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("point grasp passes no moment"),
        "{e}"
    );
    let e = SpatialScene::new(
        sc.arms.clone(),
        1.2,
        Matrix3::identity() * 1e-3,
        SpatialGrasp::Rigid,
        pads,
        [c, c],
        Vector3::new(0.0, 0.0, -9.81),
    )
    .unwrap_err();
    assert!(e.to_string().contains("gravity"), "{e}");
}
