//! The 3-D reference plant (`dualarm_core::spatial_plant`): two (and three) Panda-like arms
//! holding a box by sprung pads. Without damping or input its energy (arms, object, springs, gravity) is
//! conserved by RK4 to the order of the step; with damping it only falls; at rest in its
//! springs' rest pose without gravity nothing moves; the state round-trips through the
//! composite's coordinates; the sensed wrenches obey the object's Newton-Euler equation and
//! each arm's eq. 1; a point grasp passes no moment.

mod common;

use approx::assert_relative_eq;
use dualarm_core::geometry::GraspType;
use dualarm_core::spatial_object::Pose;
use dualarm_core::spatial_plant::{Pad, SpatialPlant, SpatialScene, SpatialState};
use nalgebra::{Matrix3, UnitQuaternion, Vector3, Vector6};

fn moving(mut s: SpatialState) -> SpatialState {
    let rates = [
        vec![0.3, -0.2, 0.4, 0.05, -0.5, 0.2, 0.6],
        vec![-0.1, 0.3, -0.2, -0.05, 0.4, -0.3, 0.2],
        vec![0.2, 0.1, -0.3, 0.1, 0.2, -0.4, -0.1],
    ];
    s.qd = rates[..s.q.len()].to_vec();
    s.twist = Vector6::new(0.05, -0.02, 0.03, 0.2, -0.1, 0.3);
    // the springs stretched: the object 2.7 cm and 0.06 rad off its rest pose (~100 N)
    s.pose.p += Vector3::new(0.01, -0.02, 0.015);
    s.pose.q = UnitQuaternion::from_scaled_axis(Vector3::new(0.03, 0.04, -0.03)) * s.pose.q;
    s
}

/// The scenes of two and of three arms.
type Scene = fn(GraspType, bool, bool) -> (SpatialScene, SpatialState);
const SCENES: [Scene; 2] = [common::two_arm_scene, common::three_arm_scene];

#[test]
fn energy_is_conserved_without_damping_or_input() {
    for (grasp, scene) in [GraspType::Rigid, GraspType::Point]
        .into_iter()
        .flat_map(|g| SCENES.map(|s| (g, s)))
    {
        let (sc, st) = scene(grasp, false, true);
        let arms = sc.arms.len();
        let mut p = SpatialPlant::new(sc, &moving(st)).unwrap();
        let e0 = p.energy().unwrap();
        let zero = [0.0; 7];
        let tau = vec![&zero[..]; arms];
        let mut worst: f64 = 0.0;
        for _ in 0..3000 {
            p.step(&tau, 1e-4).unwrap();
            worst = worst.max((p.energy().unwrap() - e0).abs());
        }
        // the kinetic energy is ~0.1 J; RK4's error at dt = 1e-4 with the springs' ~300 rad/s
        eprintln!("{grasp:?}, {arms} arms: energy drift {worst:e} J (e0 = {e0} J)");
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
    for scene in SCENES {
        let (sc, st) = scene(GraspType::Rigid, true, false);
        let arms = sc.arms.len();
        let mut p = SpatialPlant::new(sc, &moving(st)).unwrap();
        let zero = [0.0; 7];
        let tau = vec![&zero[..]; arms];
        let mut last = p.energy().unwrap();
        let first = last;
        for _ in 0..2000 {
            p.step(&tau, 1e-4).unwrap();
            let e = p.energy().unwrap();
            assert!(e <= last + 1e-12, "{arms} arms: {e} > {last}");
            last = e;
        }
        assert!(last < 0.9 * first, "{arms} arms: {last} vs {first}");
    }
}

#[test]
fn at_rest_in_the_springs_rest_pose_nothing_moves_and_the_state_round_trips() {
    for scene in SCENES {
        let (sc, st) = scene(GraspType::Rigid, true, false);
        let arms = sc.arms.len();
        let mut p = SpatialPlant::new(sc, &st).unwrap();
        let w = p.wrenches().unwrap();
        assert!(w.iter().all(|x| x.norm() < 1e-9), "{w:?}");
        let zero = [0.0; 7];
        let tau = vec![&zero[..]; arms];
        for _ in 0..100 {
            p.step(&tau, 1e-3).unwrap();
        }
        let mut out = st.clone();
        p.state_into(&mut out);
        for i in 0..arms {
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
}

#[test]
fn the_sensed_wrenches_drive_the_object_and_the_arms() {
    // over one tiny step from a moving state with gravity, the object's momentum changes by
    // (sum f + m g) dt and each arm's by eq. 1 with the hand wrench -F (first order in dt)
    for (grasp, scene) in [GraspType::Rigid, GraspType::Point]
        .into_iter()
        .flat_map(|g| SCENES.map(|s| (g, s)))
    {
        let (sc, st) = scene(grasp, true, true);
        let arms = sc.arms.len();
        let st = moving(st);
        let mut p = SpatialPlant::new(sc.clone(), &st).unwrap();
        let w = p.wrenches().unwrap().to_vec();
        if grasp == GraspType::Point {
            assert!(w[0].fixed_rows::<3>(3).norm() == 0.0);
        }
        let tau = [[0.5, -0.3, 0.2, 1.0, 0.1, -0.2, 0.05], [0.1; 7], [-0.2; 7]];
        let dt = 1e-8;
        let mut before = st.clone();
        p.state_into(&mut before);
        let per: Vec<&[f64]> = tau[..arms].iter().map(|t| &t[..]).collect();
        p.step(&per, dt).unwrap();
        let mut after = st.clone();
        p.state_into(&mut after);
        // the composite's centre of mass: m a = sum f + m g
        let body = &sc.body;
        let vcom = |s: &SpatialState| {
            let wv = s.twist.fixed_rows::<3>(3).into_owned();
            s.twist.fixed_rows::<3>(0) + wv.cross(&(s.pose.q * sc.com))
        };
        let a = (vcom(&after) - vcom(&before)) / dt;
        let f = w
            .iter()
            .fold(sc.gravity * body.mass, |s, x| s + x.fixed_rows::<3>(0));
        assert_relative_eq!(a * body.mass, f, epsilon = 1e-4 * f.norm().max(1.0));
        // each arm: M q_dd = tau - h + passive + J^T [-f; -n - (x_p - x_h) x f]
        for i in 0..arms {
            let arm = &sc.arms[i];
            let mut ws = arm.work();
            let mut t = arm.terms_buffer();
            arm.terms(&before.q[i], &before.qd[i], &mut ws, &mut t)
                .unwrap();
            let mut pas = vec![0.0; 7];
            arm.passive(&before.q[i], &before.qd[i], &mut pas).unwrap();
            let xp = body.hand_point(
                &Pose {
                    p: before.pose.p + before.pose.q * sc.com,
                    q: before.pose.q,
                },
                i,
            );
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
    let (sc, _) = common::two_arm_scene(GraspType::Rigid, true, false);
    let c = sc.compliance[0];
    let pads: Vec<Pad> = (0..2)
        .map(|i| Pad {
            pos: sc.body.hands[i] + sc.com,
            rot: sc.pad_rot[i],
            mass: 0.05,
            inertia: Matrix3::identity() * 2e-5,
        })
        .collect();
    let e = SpatialScene::new(
        sc.arms.clone(),
        1.2,
        Matrix3::identity() * 1e-3,
        GraspType::Point,
        &pads,
        vec![c, c],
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
        GraspType::Rigid,
        &pads,
        vec![c, c],
        Vector3::new(0.0, 0.0, -9.81),
    )
    .unwrap_err();
    assert!(e.to_string().contains("gravity"), "{e}");
}
