//! The object in 3-D and its grasp (`dualarm_core::spatial_object`): `W B = 0` with the named
//! components, the pseudo-inverse's Moore-Penrose conditions (the point grasp's rank 5 and its
//! uncontrolled axis), `J_o = W^T` against finite differences of the hand points, the planar
//! rigid grasp's `B` recovered in the plane, Newton-Euler against Euler's equations in the body
//! frame, energy and angular momentum of the free object, and the attitude's exponential map.

use approx::assert_relative_eq;
use dualarm_core::geometry::{Dim, GraspType};
use dualarm_core::linkage::Linkage;
use dualarm_core::model::ObjectParams;
use dualarm_core::object::Object;
use dualarm_core::spatial_object::{
    attitude_rate, integrate_attitude, orientation_error, Pose, SpatialObject,
};
use nalgebra::{DMatrix, Matrix3, UnitQuaternion, Vector3, Vector6};
use proptest::prelude::*;

fn object(grasp: GraspType) -> SpatialObject {
    let inertia = Matrix3::new(
        0.02, 0.001, -0.002, 0.001, 0.035, 0.0015, -0.002, 0.0015, 0.05,
    );
    SpatialObject::new(
        1.7,
        inertia,
        grasp,
        &[
            Vector3::new(-0.15, 0.02, 0.01),
            Vector3::new(0.14, -0.01, 0.03),
        ],
        "test",
    )
    .unwrap()
}

fn arb_pose() -> impl Strategy<Value = Pose> {
    (
        prop::array::uniform3(-1.0f64..1.0),
        prop::array::uniform3(-3.0f64..3.0),
    )
        .prop_map(|(p, r)| Pose {
            p: Vector3::from(p),
            q: UnitQuaternion::from_scaled_axis(Vector3::from(r)),
        })
}

fn matrices(o: &SpatialObject) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let k = o.wrench_len();
    (
        DMatrix::zeros(6, k),
        DMatrix::zeros(k, 6),
        DMatrix::zeros(k, o.grasp.n_internal(Dim::Space)),
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn w_b_is_zero_and_the_pseudo_inverse_is_moore_penrose(pose in arb_pose(), rigid in any::<bool>()) {
        let grasp = if rigid { GraspType::Rigid } else { GraspType::Point };
        let o = object(grasp);
        let (mut w, mut wp, mut b) = matrices(&o);
        o.grasp_matrix(&pose, &mut w).unwrap();
        o.grasp_pinv(&pose, &w, &mut wp).unwrap();
        o.internal_basis(&pose, &mut b).unwrap();
        let k = o.wrench_len();
        assert_relative_eq!(&w * &b, DMatrix::zeros(6, b.ncols()), epsilon = 1e-14);
        // B's columns are independent: B^T B invertible, and they span W's whole null space
        let btb = b.transpose() * &b;
        prop_assert!(btb.clone().cholesky().is_some());
        prop_assert_eq!(b.ncols() + w.rank(1e-10), k);
        // Moore-Penrose: W W+ W = W, W+ W W+ = W+, both products symmetric
        assert_relative_eq!(&w * &wp * &w, w.clone(), epsilon = 1e-12);
        assert_relative_eq!(&wp * &w * &wp, wp.clone(), epsilon = 1e-12);
        let ww = &w * &wp;
        assert_relative_eq!(ww.clone(), ww.transpose(), epsilon = 1e-12);
        let pw = &wp * &w;
        assert_relative_eq!(pw.clone(), pw.transpose(), epsilon = 1e-12);
        match grasp {
            GraspType::Rigid => {
                assert_relative_eq!(ww, DMatrix::identity(6, 6), epsilon = 1e-12);
                prop_assert!(o.uncontrolled(&pose).is_none());
            }
            GraspType::Point => {
                prop_assert_eq!(w.rank(1e-10), 5);
                let y = o.uncontrolled(&pose).unwrap();
                let yv = DMatrix::from_column_slice(6, 1, y.as_slice());
                assert_relative_eq!(w.transpose() * &yv, DMatrix::zeros(k, 1), epsilon = 1e-14);
                // the wrench the grasp can produce is everything but y: W W+ = I - y y^T
                let proj = DMatrix::identity(6, 6) - &yv * yv.transpose();
                assert_relative_eq!(ww, proj, epsilon = 1e-12);
            }
        }
    }

    #[test]
    fn the_hands_move_with_w_transpose(pose in arb_pose(), t in prop::array::uniform6(-2.0f64..2.0)) {
        // J_o = W^T: the hand points' velocities (and, rigid, their angular velocities)
        let o = object(GraspType::Rigid);
        let twist = Vector6::from(t);
        let (v, w) = (twist.fixed_rows::<3>(0).into_owned(), twist.fixed_rows::<3>(3).into_owned());
        let (mut wm, _, _) = matrices(&o);
        o.grasp_matrix(&pose, &mut wm).unwrap();
        let hv = wm.transpose() * DMatrix::from_column_slice(6, 1, twist.as_slice());
        let h = 1e-6;
        let moved = |s: f64| Pose { p: pose.p + v * s, q: integrate_attitude(&pose.q, &w, s) };
        for i in 0..2 {
            let (a, b) = (o.hand_point(&moved(h), i), o.hand_point(&moved(-h), i));
            let fd = (a - b) / (2.0 * h);
            for c in 0..3 {
                assert_relative_eq!(hv[(6 * i + c, 0)], fd[c], epsilon = 1e-7);
                assert_relative_eq!(hv[(6 * i + 3 + c, 0)], w[c], epsilon = 1e-15);
            }
        }
    }

    #[test]
    fn newton_euler_is_eulers_equations_in_the_body(pose in arb_pose(), t in prop::array::uniform6(-3.0f64..3.0), l in prop::array::uniform6(-5.0f64..5.0)) {
        let o = object(GraspType::Rigid);
        let (twist, l) = (Vector6::from(t), Vector6::from(l));
        let g = Vector3::new(0.0, 0.0, -9.81);
        let acc = o.acceleration(&pose, &twist, &l, &g);
        let r = pose.q.to_rotation_matrix();
        let wb = r.transpose() * twist.fixed_rows::<3>(3).into_owned();
        let nb = r.transpose() * l.fixed_rows::<3>(3).into_owned();
        let alpha_b = o.inertia.try_inverse().unwrap() * (nb - wb.cross(&(o.inertia * wb)));
        let alpha = r * alpha_b;
        let a = l.fixed_rows::<3>(0) / o.mass + g;
        for c in 0..3 {
            assert_relative_eq!(acc[c], a[c], epsilon = 1e-12);
            assert_relative_eq!(acc[3 + c], alpha[c], epsilon = 1e-9, max_relative = 1e-11);
        }
    }
}

#[test]
fn the_planar_rigid_grasp_is_the_spatial_one_in_the_plane() {
    // hands on the object's x axis at +-a, rotation about z by theta: the spatial B's
    // compression, shear u (= y) and bending v (= z) columns, restricted to (f_x, f_y, n_z) per
    // hand, are the planar rigid grasp's compression, shear and bending
    let a = 0.1;
    let o = SpatialObject::new(
        2.0,
        Matrix3::from_diagonal(&Vector3::new(0.001, 0.006, 0.007)),
        GraspType::Rigid,
        &[Vector3::new(-a, 0.0, 0.0), Vector3::new(a, 0.0, 0.0)],
        "plane",
    )
    .unwrap();
    let planar = Object::new(ObjectParams {
        mass: 2.0,
        inertia: 0.007,
        half_length: a,
        size: [0.2, 0.05],
        grasp: GraspType::Rigid,
        contacts: None,
    });
    let mut bp = DMatrix::zeros(6, 3);
    let (_, _, mut b) = matrices(&o);
    for theta in [-2.0, -0.3, 0.0, 0.7, 2.9] {
        let pose = Pose {
            p: Vector3::new(0.3, -0.1, 0.0),
            q: UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, theta)),
        };
        o.internal_basis(&pose, &mut b).unwrap();
        planar.internal_basis_into(theta, &mut bp);
        for (pc, sc) in [(0, 0), (1, 1), (2, 5)] {
            for hand in 0..2 {
                for (pr, sr) in [(0, 0), (1, 1), (2, 5)] {
                    assert_relative_eq!(
                        bp[(3 * hand + pr, pc)],
                        b[(6 * hand + sr, sc)],
                        epsilon = 1e-15
                    );
                }
            }
        }
    }
    assert_eq!(
        GraspType::Rigid.internal_names(Dim::Space),
        [
            "compression",
            "shear u",
            "shear v",
            "torsion",
            "bending u",
            "bending v"
        ]
    );
}

#[test]
fn the_free_object_keeps_its_energy_and_angular_momentum() {
    // RK4 on Euler's equations in the body frame, the attitude by the exponential map at each
    // stage: no input, no gravity, an asymmetric body tumbling near its intermediate axis
    let o = object(GraspType::Point);
    let mut pose = Pose {
        p: Vector3::zeros(),
        q: UnitQuaternion::identity(),
    };
    let mut twist = Vector6::new(0.1, -0.2, 0.3, 0.05, 4.0, 0.08);
    let (e0, l0) = (
        o.kinetic_energy(&pose, &twist),
        o.world_inertia(&pose) * twist.fixed_rows::<3>(3),
    );
    let dt = 1e-3;
    let zero = Vector6::zeros();
    let g = Vector3::zeros();
    for _ in 0..5000 {
        let f = |p: &Pose, t: &Vector6<f64>| o.acceleration(p, t, &zero, &g);
        let at = |s: f64, t: &Vector6<f64>| Pose {
            p: pose.p + t.fixed_rows::<3>(0) * s,
            q: integrate_attitude(&pose.q, &t.fixed_rows::<3>(3).into_owned(), s),
        };
        let k1 = f(&pose, &twist);
        let t2 = twist + k1 * (dt / 2.0);
        let k2 = f(&at(dt / 2.0, &twist), &t2);
        let t3 = twist + k2 * (dt / 2.0);
        let k3 = f(&at(dt / 2.0, &t2), &t3);
        let t4 = twist + k3 * dt;
        let k4 = f(&at(dt, &t3), &t4);
        let tn = twist + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0);
        let mid = (twist + tn) * 0.5;
        pose = at(dt, &mid);
        twist = tn;
    }
    let (e1, l1) = (
        o.kinetic_energy(&pose, &twist),
        o.world_inertia(&pose) * twist.fixed_rows::<3>(3),
    );
    assert_relative_eq!(e1, e0, max_relative = 1e-6);
    assert_relative_eq!(l1, l0, epsilon = 1e-5 * l0.norm());
    assert_relative_eq!(pose.p, Vector3::new(0.5, -1.0, 1.5), epsilon = 1e-12); // v constant
}

#[test]
fn the_attitude_map_is_exact_and_does_not_drift() {
    let w = Vector3::new(0.3, -1.2, 2.0);
    let q0 = UnitQuaternion::from_scaled_axis(Vector3::new(0.4, 0.1, -0.7));
    let mut q = q0;
    let dt = 1e-4;
    for _ in 0..100_000 {
        q = integrate_attitude(&q, &w, dt);
    }
    assert_relative_eq!(q.into_inner().norm(), 1.0, epsilon = 1e-15);
    let exact = UnitQuaternion::from_scaled_axis(w * 10.0) * q0;
    assert!(q.angle_to(&exact) < 1e-10, "{}", q.angle_to(&exact));
    // the rate is the derivative of the map
    let h = 1e-6;
    let fd = (integrate_attitude(&q0, &w, h).into_inner()
        - integrate_attitude(&q0, &w, -h).into_inner())
        / (2.0 * h);
    let rate = attitude_rate(&q0, &w);
    assert_relative_eq!(fd.coords, rate.coords, epsilon = 1e-9);
}

#[test]
fn the_orientation_error_is_the_rotation_that_closes_it() {
    let q = UnitQuaternion::from_scaled_axis(Vector3::new(0.4, 0.1, -0.7));
    for a in [
        Vector3::new(0.01, 0.0, 0.0),
        Vector3::new(-0.5, 1.0, 0.3),
        Vector3::new(0.0, 0.0, 3.0),
    ] {
        let qd = UnitQuaternion::from_scaled_axis(a) * q;
        assert_relative_eq!(orientation_error(&qd, &q), a, epsilon = 1e-12);
        // the quaternion's sign does not matter
        let neg = UnitQuaternion::new_unchecked(-qd.into_inner());
        assert_relative_eq!(orientation_error(&neg, &q), a, epsilon = 1e-12);
    }
    // past pi the short way round is taken
    let qd = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 3.5)) * q;
    let e = orientation_error(&qd, &q);
    assert_relative_eq!(
        e,
        Vector3::new(0.0, 0.0, 3.5 - 2.0 * std::f64::consts::PI),
        epsilon = 1e-12
    );
}

#[test]
fn invalid_objects_and_buffers_are_named() {
    let i = Matrix3::identity() * 0.01;
    let h = [Vector3::new(-0.1, 0.0, 0.0), Vector3::new(0.1, 0.0, 0.0)];
    let e = SpatialObject::new(1.0, i, GraspType::Point, &[h[0], h[0]], "s.json").unwrap_err();
    assert!(e.to_string().contains("one point"), "{e}");
    let e = SpatialObject::new(1.0, -i, GraspType::Point, &h, "s.json").unwrap_err();
    assert!(e.to_string().contains("positive definite"), "{e}");
    let e = SpatialObject::new(0.0, i, GraspType::Point, &h, "s.json").unwrap_err();
    assert!(e.to_string().contains("object.mass"), "{e}");
    let o = SpatialObject::new(1.0, i, GraspType::Rigid, &h, "s.json").unwrap();
    let pose = Pose {
        p: Vector3::zeros(),
        q: UnitQuaternion::identity(),
    };
    let mut wrong = DMatrix::zeros(6, 6);
    assert!(o.grasp_matrix(&pose, &mut wrong).is_err());
    assert_eq!(wrong, DMatrix::zeros(6, 6)); // refused: untouched
}

/// The virtual linkage of two hands (`dualarm_core::linkage`) is today's two-hand basis,
/// column for column, in both dimensions.
#[test]
fn two_hands_are_the_two_hand_models() {
    let hands = [
        Vector3::new(0.02, -0.125, 0.01),
        Vector3::new(-0.01, 0.125, 0.0),
    ];
    let pose = Pose {
        p: Vector3::new(0.4, 0.1, 0.3),
        q: UnitQuaternion::from_euler_angles(0.2, -0.3, 0.9),
    };
    for grasp in [GraspType::Point, GraspType::Rigid] {
        let o = SpatialObject::new(1.0, Matrix3::identity(), grasp, &hands, "t").unwrap();
        let mut want = DMatrix::zeros(o.wrench_len(), grasp.n_internal(Dim::Space));
        o.internal_basis(&pose, &mut want).unwrap();
        let l = Linkage::new(Dim::Space, grasp, &hands, "t").unwrap();
        let mut got = DMatrix::zeros(l.wrench_len(), l.len());
        l.basis(pose.q.to_rotation_matrix().matrix(), &mut got);
        approx::assert_abs_diff_eq!(got, want, epsilon = 1e-15);
        assert_eq!(l.names(), grasp.internal_names(Dim::Space));
    }
    let model: dualarm_core::model::Model =
        dualarm_core::model::Model::from_json_str(include_str!("../../models/paper.json"), "paper")
            .unwrap();
    let a = model.object.half_length;
    for grasp in [GraspType::Point, GraspType::Rigid] {
        let mut params = (*model.object).clone();
        params.grasp = grasp;
        let o = Object::new(params);
        let theta = 0.7;
        let mut want = DMatrix::zeros(2 * o.m(), o.n_internal());
        o.internal_basis_into(theta, &mut want);
        let d = [Vector3::new(-a, 0.0, 0.0), Vector3::new(a, 0.0, 0.0)];
        let l = Linkage::new(Dim::Plane, grasp, &d, "t").unwrap();
        let mut got = DMatrix::zeros(l.wrench_len(), l.len());
        let rot = *nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), theta).matrix();
        l.basis(&rot, &mut got);
        approx::assert_abs_diff_eq!(got, want, epsilon = 1e-15);
        assert_eq!(l.names(), grasp.internal_names(Dim::Plane));
    }
}
