//! criterion benches: arm kinematics + dynamics, decomposition, one controller step for both
//! arms, one closed-chain RK4 period. Run with `cargo bench -p dualarm-core`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use dualarm_core::arm::Arm;
use dualarm_core::control;
use dualarm_core::decompose::Decomposition;
use dualarm_core::model::{Scenario, SingularOptions};
use dualarm_core::run::initial_plant;
use dualarm_core::signals::{Diagnostics, Measurement};
use nalgebra::DMatrix;

fn scenario(name: &str) -> Scenario {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(name);
    Scenario::load(p).unwrap()
}

fn benches(c: &mut Criterion) {
    let s = scenario("paper_rac.json");
    let arm = Arm::new(s.model.arms[0].clone());
    let q = [0.45, 1.62, -2.07];
    let qd = [0.3, -0.2, 0.5];
    let mut j = DMatrix::zeros(2, 3);
    let mut jd = DMatrix::zeros(2, 3);
    let mut m = DMatrix::zeros(3, 3);
    let mut h = [0.0; 3];
    c.bench_function("arm: J + J_dot + M + h", |b| {
        b.iter(|| {
            arm.jacobian_into(black_box(&q), &mut j);
            arm.jacobian_dot_into(&q, black_box(&qd), &mut jd);
            arm.mass_matrix_into(&q, 0.01, &mut m);
            arm.bias_into(&q, &qd, 0.01, &mut h);
        })
    });
    let mut hess = DMatrix::zeros(3, 3);
    let mut g = [0.0; 3];
    c.bench_function("arm: w + grad w + Hessian", |b| {
        b.iter(|| {
            arm.manipulability_grad(black_box(&q), &mut g);
            arm.manipulability_hessian_into(&q, &mut hess);
        })
    });
    let mut dec = Decomposition::new(2, 3);
    let opts = SingularOptions::default();
    c.bench_function("decompose (SVD, Z, Z_dot, eq. 7 operators)", |b| {
        b.iter(|| dec.compute(black_box(&j), black_box(&jd), &opts))
    });
    for name in ["paper_rac.json", "paper_impedance.json"] {
        let s = scenario(name);
        let plant = initial_plant(&s).unwrap();
        let mut meas = Measurement::zeros(&s.model);
        plant.measure(&mut meas);
        meas.qd = vec![0.3, -0.2, 0.5, -0.1, 0.2, 0.4];
        meas.t = 0.7;
        let mut ctrl = control::from_scenario(&s);
        let mut tau = vec![0.0; 6];
        let mut diag = Diagnostics::zeros(&s.model);
        c.bench_function(&format!("controller step, both arms ({})", s.name), |b| {
            b.iter(|| ctrl.step(black_box(&meas), &mut tau, &mut diag).unwrap())
        });
    }
    let mut plant = initial_plant(&s).unwrap();
    let tau = [0.1, -0.1, 0.05, 0.1, -0.1, 0.05];
    c.bench_function(
        "closed chain: one RK4 period (4 evaluations + projection)",
        |b| b.iter(|| plant.step(black_box(&tau)).unwrap()),
    );
    spatial(c);
}

/// A 7-joint spatial chain shaped like a Panda (hinges alternating about z and y, 0.3 m links,
/// offset centres of mass): J + J_dot q_dot + M + h with gravity, the quantities a controller
/// of a real arm needs each period.
fn spatial(c: &mut Criterion) {
    use dualarm_core::spatial::{BodyParams, JointKind, JointParams, SpatialArm, SpatialParams};
    let s2 = std::f64::consts::FRAC_1_SQRT_2;
    let bodies = (0..7usize)
        .map(|i| BodyParams {
            name: format!("link{i}"),
            parent: i.checked_sub(1),
            pos: [0.0, 0.0, if i == 0 { 0.33 } else { 0.3 }],
            quat: if i % 2 == 1 {
                [s2, -s2, 0.0, 0.0]
            } else {
                [s2, s2, 0.0, 0.0]
            },
            mass: 3.0 - 0.3 * i as f64,
            ipos: [0.01, -0.03, 0.12],
            iquat: [1.0, 0.0, 0.0, 0.0],
            inertia: [0.02, 0.018, 0.007],
        })
        .collect();
    let joints = (0..7)
        .map(|i| JointParams {
            name: format!("joint{i}"),
            kind: JointKind::Hinge,
            body: i,
            axis: [0.0, 0.0, 1.0],
            anchor: [0.0; 3],
            q0: 0.0,
            armature: 0.1,
            damping: 0.0,
            stiffness: 0.0,
            springref: 0.0,
        })
        .collect();
    let arm = SpatialArm::new(SpatialParams {
        source: "bench".into(),
        bodies,
        joints,
        hand_body: 6,
        hand_pos: [0.0, 0.0, 0.1],
        hand_quat: [1.0, 0.0, 0.0, 0.0],
        gravity: [0.0, 0.0, -9.81],
        base_pos: [0.0; 3],
        base_quat: [1.0, 0.0, 0.0, 0.0],
    })
    .unwrap();
    let mut ws = arm.work();
    let q = [0.1, -0.4, 0.2, -2.0, 0.3, 1.5, 0.4];
    let qd = [0.3, -0.2, 0.5, 0.1, -0.4, 0.2, 0.6];
    let mut t = arm.terms_buffer();
    c.bench_function(
        "spatial 7-joint arm: J + J_dot q_dot + M + h (gravity), one pass",
        |b| {
            b.iter(|| {
                arm.terms(black_box(&q), black_box(&qd), &mut ws, &mut t)
                    .unwrap()
            })
        },
    );
    // The planar fast path against the same arm as a spatial chain: J + J_dot + M + h.
    let s = scenario("paper_rac.json");
    let planar = Arm::new(s.model.arms[0].clone());
    let chain = SpatialArm::new(SpatialParams::planar(&s.model.arms[0], 0.01)).unwrap();
    let mut ws = chain.work();
    let mut t = chain.terms_buffer();
    let mut jd6 = DMatrix::zeros(6, 3);
    let (q, qd) = ([0.45, 1.62, -2.07], [0.3, -0.2, 0.5]);
    let (mut j, mut jd, mut m, mut h) = (
        DMatrix::zeros(2, 3),
        DMatrix::zeros(2, 3),
        DMatrix::zeros(3, 3),
        [0.0; 3],
    );
    let mut group = c.benchmark_group("planar arm, J + J_dot + M + h");
    group.bench_function("planar path", |b| {
        b.iter(|| {
            planar.jacobian_into(black_box(&q), &mut j);
            planar.jacobian_dot_into(&q, black_box(&qd), &mut jd);
            planar.mass_matrix_into(&q, 0.01, &mut m);
            planar.bias_into(&q, &qd, 0.01, &mut h);
        })
    });
    group.bench_function("as a spatial chain", |b| {
        b.iter(|| {
            chain
                .terms(black_box(&q), black_box(&qd), &mut ws, &mut t)
                .unwrap();
            chain.jacobian_dot(&q, &qd, &mut ws, &mut jd6).unwrap();
        })
    });
    group.finish();
}

criterion_group!(core, benches);
criterion_main!(core);
