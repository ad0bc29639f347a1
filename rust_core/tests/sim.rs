//! Closed-chain simulator: energy conservation, constraint residual, contact forces and the
//! equations of motion of each body.

use dualarm_core::model::Scenario;
use dualarm_core::object::Object;
use dualarm_core::run::initial_plant;
use dualarm_core::signals::Measurement;
use dualarm_core::sim::ClosedChain;

fn scenario() -> Scenario {
    scenario_named("paper_rac.json")
}

/// The paper's pair, or with `paper_three_rac.json` three arms (the third from below).
fn scenario_named(name: &str) -> Scenario {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(name);
    Scenario::load(p).unwrap()
}

const THREE: &str = "paper_three_rac.json";

/// The paper grasp with joint rates of ~1 rad/s (projected onto the constraints; the object
/// starts with what the projection gives it, `phi_dot_0`).
fn moving_plant_with(damping: f64, substeps: usize, phi_dot: [f64; 3]) -> ClosedChain {
    moving_plant_of(scenario(), damping, substeps, phi_dot)
}

/// `s`'s grasp with joint rates of ~1 rad/s (the first six as the pair's, then alternating).
fn moving_plant_of(
    mut s: Scenario,
    damping: f64,
    substeps: usize,
    phi_dot: [f64; 3],
) -> ClosedChain {
    std::sync::Arc::make_mut(&mut std::sync::Arc::make_mut(&mut s.model).contact).d_stiff = damping;
    s.substeps = substeps;
    let mut plant = initial_plant(&s).unwrap();
    let mut meas = Measurement::zeros(&s.model);
    plant.measure(&mut meas);
    let pair = [0.8, -0.5, 0.3, -0.6, 0.4, 0.9];
    let qd: Vec<f64> = (0..meas.q.len())
        .map(|k| {
            pair.get(k)
                .copied()
                .unwrap_or(if k % 2 == 0 { 0.5 } else { -0.7 })
        })
        .collect();
    plant.reset(&meas.q, &qd, meas.pose, phi_dot).unwrap();
    plant
}

fn moving_plant(damping: f64) -> ClosedChain {
    moving_plant_with(damping, 1, [0.0; 3])
}

/// Max relative energy drift over `steps` periods without input.
fn drift(plant: &mut ClosedChain, steps: usize) -> f64 {
    let e0 = plant.energy();
    let mut worst = 0.0f64;
    for _ in 0..steps {
        plant.step(&[0.0; 6]).unwrap();
        worst = worst.max((plant.energy() - e0).abs() / e0);
    }
    worst
}

#[test]
fn energy_is_conserved_without_input_or_damping() {
    energy_is_conserved(moving_plant(0.0));
    energy_is_conserved(moving_plant_of(scenario_named(THREE), 0.0, 1, [0.0; 3]));
}

fn energy_is_conserved(mut plant: ClosedChain) {
    let e0 = plant.energy();
    assert!(e0 > 0.1, "test needs a moving chain, E0 = {e0}");
    let tau = vec![0.0; plant.nx() - 3];
    let mut worst = 0.0f64;
    let mut resid = 0.0f64;
    for _ in 0..10_000 {
        plant.step(&tau).unwrap();
        worst = worst.max((plant.energy() - e0).abs() / e0);
        resid = resid.max(plant.residual());
    }
    assert!((plant.t - 10.0).abs() < 1e-9);
    assert!(worst < 1e-6, "relative energy drift {worst:e} over 10 s");
    assert!(resid < 1e-9, "constraint residual {resid:e} m");
}

#[test]
fn energy_drift_is_rk4_truncation_and_shrinks_with_the_step() {
    // An object velocity that the grasp does not follow excites the stiff contact modes
    // (~100 rad/s): at 1 ms RK4 loses ~(w h)^6 / 72 of their energy per step. Four substeps
    // must cut the drift by far more than 4^4.
    let coarse = drift(&mut moving_plant_with(0.0, 1, [0.05, -0.02, 0.3]), 2000);
    let fine = drift(&mut moving_plant_with(0.0, 4, [0.05, -0.02, 0.3]), 2000);
    assert!(
        coarse > 1e-8,
        "excited case should show RK4 loss: {coarse:e}"
    );
    assert!(
        fine < coarse / 256.0,
        "drift {coarse:e} (1 substep) vs {fine:e} (4)"
    );
}

#[test]
fn damping_dissipates() {
    let mut plant = moving_plant(5.0);
    let e0 = plant.energy();
    let mut prev = e0;
    for _ in 0..2000 {
        plant.step(&[0.0; 6]).unwrap();
        let e = plant.energy();
        assert!(
            e <= prev + 1e-9 * e0,
            "energy rose with damping: {prev} -> {e}"
        );
        prev = e;
    }
    assert!(prev < e0);
}

#[test]
fn initial_squeeze_force_is_k_delta0_along_the_normal() {
    let s = scenario();
    let plant = initial_plant(&s).unwrap();
    let mut meas = Measurement::zeros(&s.model);
    plant.measure(&mut meas);
    // Arm 1 pushes +x, arm 2 pushes -x, 5 N each (K = 1e4, delta_0 = 0.5 mm), object at theta 0.
    assert!((meas.f[0] - 5.0).abs() < 1e-9, "{:?}", meas.f);
    assert!((meas.f[2] + 5.0).abs() < 1e-9, "{:?}", meas.f);
    assert!(plant.contacts[0].delta - 5e-4 < 1e-12);
}

#[test]
fn each_body_obeys_its_equation_of_motion() {
    each_body_obeys(scenario());
    each_body_obeys(scenario_named(THREE));
}

fn each_body_obeys(s: Scenario) {
    // Over one short step, finite-difference accelerations of each arm satisfy
    // M q_dd + h = tau - J^T f and the object I_o phi_dd = W(actual contact points) F.
    let mut plant = moving_plant_of(s.clone(), 5.0, 1, [0.0; 3]);
    plant.dt = 1e-6;
    let nh = s.model.arms.len();
    let tau: Vec<f64> = (0..3 * nh)
        .map(|k| [1.0, -2.0, 0.5, 0.3, 1.5, -0.7][k % 6])
        .collect();
    plant.step(&tau).unwrap(); // settle the held torque into the measured forces
    let mut m0 = Measurement::zeros(&s.model);
    plant.measure(&mut m0);
    let x_obj = m0.pose;
    let v0 = plant.v.clone();
    let q0 = plant.x.clone();
    plant.step(&tau).unwrap();
    let mut m1 = Measurement::zeros(&s.model);
    plant.measure(&mut m1);
    let acc: Vec<f64> = plant
        .v
        .iter()
        .zip(&v0)
        .map(|(a, b)| (a - b) / 1e-6)
        .collect();
    // Forces at the midpoint of the step (first order is enough at 1e-6 s).
    let f: Vec<f64> = m0.f.iter().zip(&m1.f).map(|(a, b)| 0.5 * (a + b)).collect();
    let arms: Vec<_> = s
        .model
        .arms
        .iter()
        .map(|a| dualarm_core::arm::Arm::new(a.clone()))
        .collect();
    let pad = s.model.contact.pad_mass;
    for i in 0..nh {
        let o = 3 * i;
        let q = &q0[o..o + 3];
        let qd = &v0[o..o + 3];
        let mut mm = nalgebra::DMatrix::zeros(3, 3);
        let mut h = vec![0.0; 3];
        let mut j = nalgebra::DMatrix::zeros(2, 3);
        arms[i].mass_matrix_into(q, pad, &mut mm);
        arms[i].bias_into(q, qd, pad, &mut h);
        arms[i].jacobian_into(q, &mut j);
        for a in 0..3 {
            let mut lhs = h[a];
            for b in 0..3 {
                lhs += mm[(a, b)] * acc[o + b];
            }
            let rhs = tau[o + a] - (j[(0, a)] * f[2 * i] + j[(1, a)] * f[2 * i + 1]);
            assert!(
                (lhs - rhs).abs() < 1e-3,
                "arm {i} joint {a}: {lhs} vs {rhs}"
            );
        }
    }
    // Object: forces applied at the tips (actual contact points).
    let obj = Object::new(s.model.object.clone());
    let io = obj.inertia_diag();
    let mut wrench = [0.0; 3];
    for i in 0..nh {
        let tip = arms[i].tip(&q0[3 * i..3 * i + 3]);
        let r = [tip[0] - x_obj[0], tip[1] - x_obj[1]];
        wrench[0] += f[2 * i];
        wrench[1] += f[2 * i + 1];
        wrench[2] += r[0] * f[2 * i + 1] - r[1] * f[2 * i];
    }
    for c in 0..3 {
        let lhs = io[c] * acc[3 * nh + c];
        assert!(
            (lhs - wrench[c]).abs() < 1e-3,
            "object axis {c}: {lhs} vs {}",
            wrench[c]
        );
    }
}

#[test]
fn nan_torque_is_refused() {
    let mut plant = moving_plant(5.0);
    assert!(plant.step(&[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0]).is_err());
    assert!(plant.step(&[0.0; 5]).is_err());
}

#[test]
fn paper_run_projection_count_and_residual() {
    use dualarm_core::control;
    use dualarm_core::signals::Diagnostics;
    let s = scenario();
    let mut plant = initial_plant(&s).unwrap();
    let mut ctrl = control::from_scenario(&s);
    let mut meas = Measurement::zeros(&s.model);
    let mut diag = Diagnostics::zeros(&s.model);
    let mut tau = vec![0.0; 6];
    let mut worst = 0.0f64;
    for _ in 0..4000 {
        plant.measure(&mut meas);
        ctrl.step(&meas, &mut tau, &mut diag).unwrap();
        plant.step(&tau).unwrap();
        worst = worst.max(plant.residual());
    }
    eprintln!(
        "projections: {} of 4000, worst residual {worst:e}",
        plant.projections
    );
    assert!(worst < 1e-9);
}

/// A failed period (a finite torque that blows the state up) is an error and leaves the plant
/// exactly where it was; the next sane period then matches a plant that never saw it.
#[test]
fn a_failed_period_leaves_the_plant_untouched() {
    let s = scenario();
    let mut used = initial_plant(&s).unwrap();
    let mut fresh = initial_plant(&s).unwrap();
    let n = used.tau.len();
    let (x0, v0, t0) = (used.x.clone(), used.v.clone(), used.t);
    assert!(used.step(&vec![1e300; n]).is_err());
    assert!(used.step(&vec![f64::NAN; n]).is_err());
    assert_eq!((used.x.clone(), used.v.clone(), used.t), (x0, v0, t0));
    let tau = vec![0.3; n];
    used.step(&tau).unwrap();
    fresh.step(&tau).unwrap();
    assert_eq!(used.x, fresh.x);
    assert_eq!(used.v, fresh.v);
}

#[test]
fn zero_substeps_or_a_bad_period_are_refused_by_name() {
    // one rule for both plants (the rigid grasp's refuses the same): no silent substeps = 1
    let s = scenario();
    for (dt, sub) in [(s.dt, 0), (0.0, 4), (f64::NAN, 4)] {
        let Err(e) = ClosedChain::new(&s.model, dt, sub) else {
            panic!("dt {dt}, {sub} substeps: accepted")
        };
        assert!(e.to_string().contains("substeps >= 1"), "{e}");
    }
    assert!(ClosedChain::new(&s.model, s.dt, 1).is_ok());
}
