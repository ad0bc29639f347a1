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
}

criterion_group!(core, benches);
criterion_main!(core);
