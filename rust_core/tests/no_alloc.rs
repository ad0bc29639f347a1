//! A control step and a plant step allocate nothing (a counting global allocator; this binary
//! runs without the test harness, `harness = false`, so no other thread of libtest's can
//! allocate while it counts).

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use dualarm_core::control;
use dualarm_core::geometry::GraspType;
use dualarm_core::model::Scenario;
use dualarm_core::run::initial_plant;
use dualarm_core::signals::{Diagnostics, Measurement};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The allocations so far.
fn start() -> usize {
    ALLOCS.load(Ordering::SeqCst)
}

/// The allocations since `before`.
fn stop(before: usize) -> usize {
    ALLOCS.load(Ordering::SeqCst) - before
}

/// Allocations in 200 periods of the scenario `name` (under `dir`) on its plant.
fn allocations(dir: &str, name: &str, rigid: bool) -> usize {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(dir)
        .join(name);
    let s = Scenario::load(p).unwrap();
    let mut point;
    let mut rigid_plant;
    let plant: &mut dyn dualarm_core::signals::Plant = if rigid {
        rigid_plant = dualarm_core::run::initial_rigid_plant_of(&s, &s.model).unwrap();
        &mut rigid_plant
    } else {
        point = initial_plant(&s).unwrap();
        &mut point
    };
    let mut ctrl = control::from_scenario(&s);
    let mut meas = Measurement::zeros(&s.model);
    let mut diag = Diagnostics::zeros(&s.model);
    let mut tau = vec![0.0; meas.q.len()];
    let before = start();
    for _ in 0..200 {
        plant.measure(&mut meas).unwrap();
        ctrl.step(&meas, &mut tau, &mut diag).unwrap();
        plant.step(&tau).unwrap();
    }
    stop(before)
}

fn main() {
    control_and_plant_steps_allocate_nothing();
    println!("no_alloc: the control, plant and spatial steps allocate nothing");
}

fn control_and_plant_steps_allocate_nothing() {
    // one test: the counter is global, so a second test running in parallel would count these
    for (name, rigid) in [
        ("paper_rac.json", false),
        ("paper_impedance.json", false),
        ("paper_rigid_rac.json", true),
        ("paper_rigid_impedance.json", true),
    ] {
        let n = allocations("../models", name, rigid);
        assert_eq!(n, 0, "{name}: {n} allocations in 200 periods");
    }
    let n = spatial_allocations();
    assert_eq!(n, 0, "spatial arm: {n} allocations in 200 evaluations");
    let n = spatial_plant_allocations();
    assert_eq!(n, 0, "spatial plant: {n} allocations in 100 RK4 steps");
}

/// Allocations of 100 RK4 steps of the 3-D plant: two 7-joint arms, a box, rigid grasp.
fn spatial_plant_allocations() -> usize {
    use dualarm_core::spatial_object::Pose;
    use dualarm_core::spatial_plant::{Compliance, Pad, SpatialPlant, SpatialScene, SpatialState};
    use nalgebra::{Matrix3, UnitQuaternion, Vector3, Vector6};
    let s2 = std::f64::consts::FRAC_1_SQRT_2;
    let arms = vec![
        common::panda_like_at([0.0, -0.55, 0.0], [s2, 0.0, 0.0, s2]),
        common::panda_like_at([0.0, 0.55, 0.0], [s2, 0.0, 0.0, -s2]),
    ];
    let pad = |y: f64| Pad {
        pos: Vector3::new(0.0, y, 0.0),
        rot: Matrix3::identity(),
        mass: 0.05,
        inertia: Matrix3::identity() * 2e-5,
    };
    let c = Compliance {
        k_lin: 5e3,
        d_lin: 20.0,
        k_rot: 40.0,
        d_rot: 0.2,
    };
    let g = Vector3::new(0.0, 0.0, -9.81);
    let scene = SpatialScene::new(
        arms,
        1.2,
        Matrix3::identity() * 5e-3,
        GraspType::Rigid,
        &[pad(-0.1), pad(0.1)],
        vec![c, c],
        g,
    )
    .unwrap();
    let state = SpatialState {
        q: vec![vec![0.2; 7], vec![-0.2; 7]],
        qd: vec![vec![0.1; 7], vec![-0.1; 7]],
        pose: Pose {
            p: Vector3::new(0.0, 0.0, 0.6),
            q: UnitQuaternion::identity(),
        },
        twist: Vector6::zeros(),
    };
    let mut plant = SpatialPlant::new(scene, &state).unwrap();
    let tau = [0.0; 7];
    let before = start();
    for _ in 0..100 {
        plant.step(&[&tau, &tau], 1e-4).unwrap();
    }
    stop(before)
}

/// Allocations of 200 evaluations of a 4-joint spatial arm's FK, J, J_dot, J_dot q_dot, M, h,
/// passive forces, the one-pass terms, manipulability with its gradient and the spatial
/// decomposition in reused workspaces.
fn spatial_allocations() -> usize {
    use dualarm_core::spatial::{BodyParams, JointKind, JointParams, SpatialArm, SpatialParams};
    use nalgebra::DMatrix;
    let body = |i: usize| BodyParams {
        name: format!("b{i}"),
        parent: i.checked_sub(1),
        pos: [0.0, 0.1, 0.3],
        quat: [0.9, 0.1, 0.3, 0.2_f64].map(|x| x / (0.81f64 + 0.01 + 0.09 + 0.04).sqrt()),
        mass: 1.0 + i as f64,
        ipos: [0.02, 0.0, 0.1],
        iquat: [1.0, 0.0, 0.0, 0.0],
        inertia: [0.01, 0.02, 0.03],
    };
    let joint = |i: usize| JointParams {
        name: format!("j{i}"),
        kind: if i == 2 {
            JointKind::Slide
        } else {
            JointKind::Hinge
        },
        body: i,
        axis: [0.0, 0.6, 0.8],
        anchor: [0.0, 0.0, 0.05],
        q0: 0.0,
        armature: 0.01,
        damping: 0.1,
        stiffness: 1.0,
        springref: 0.0,
    };
    let arm = SpatialArm::new(SpatialParams {
        source: "test".into(),
        bodies: (0..4).map(body).collect(),
        joints: (0..4).map(joint).collect(),
        hand_body: 3,
        hand_pos: [0.0, 0.0, 0.1],
        hand_quat: [1.0, 0.0, 0.0, 0.0],
        gravity: [0.0, 0.0, -9.81],
        base_pos: [0.0; 3],
        base_quat: [1.0, 0.0, 0.0, 0.0],
    })
    .unwrap();
    let mut ws = arm.work();
    let (mut j, mut m) = (DMatrix::zeros(6, 4), DMatrix::zeros(4, 4));
    let (mut h, mut p) = (vec![0.0; 4], vec![0.0; 4]);
    let (q, qd) = ([0.1, -0.4, 0.05, 1.2], [0.3, 0.2, -0.1, 0.5]);
    let mut t = arm.terms_buffer();
    let mut g = [0.0; 4];
    let mut jd = DMatrix::zeros(6, 4);
    let mut dec = dualarm_core::decompose::Decomposition::for_hand(
        dualarm_core::geometry::GraspType::Point,
        dualarm_core::geometry::Dim::Space,
        4,
        0.3,
    );
    let (mut j3, mut jd3) = (DMatrix::zeros(3, 4), DMatrix::zeros(3, 4));
    let opts = dualarm_core::model::SingularOptions::default();
    let before = start();
    for _ in 0..200 {
        arm.kinematics(&q, &mut ws).unwrap();
        arm.terms(&q, &qd, &mut ws, &mut t).unwrap();
        arm.jacobian_dot(&q, &qd, &mut ws, &mut jd).unwrap();
        j3.copy_from(&t.jac.rows(0, 3));
        jd3.copy_from(&jd.rows(0, 3));
        dec.compute(&j3, &jd3, &opts);
        arm.manipulability(&q, 3, &mut ws, Some(&mut g)).unwrap();
        arm.manipulability(&q, 6, &mut ws, None).unwrap();
        arm.jacobian(&q, &mut ws, &mut j).unwrap();
        arm.jdot_qdot(&q, &qd, &mut ws).unwrap();
        arm.mass_matrix(&q, &mut ws, &mut m).unwrap();
        arm.bias(&q, &qd, &mut ws, &mut h).unwrap();
        arm.passive(&q, &qd, &mut p).unwrap();
    }
    stop(before)
}
