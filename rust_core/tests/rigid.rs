//! The rigid grasp on the Rust plant (`sim_rigid::RigidChain`): its invariants, and the
//! controllers with the three internal-force components.

use approx::assert_relative_eq;
use dualarm_core::model::{Model, Scenario};
use dualarm_core::run::initial_rigid_plant_of;

fn data(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(name)
}

fn scenario(name: &str) -> Scenario {
    Scenario::load(data(name)).unwrap()
}

fn undamped(model: &Model) -> Model {
    let mut m = model.clone();
    let c = std::sync::Arc::make_mut(&mut m.contact);
    (c.d_stiff, c.d_shear, c.d_rot) = (0.0, 0.0, 0.0);
    m
}

fn energy_drift(substeps: usize) -> f64 {
    let mut s = scenario("paper_rigid_rac.json");
    s.substeps = substeps;
    let m = undamped(&s.model);
    let mut p = initial_rigid_plant_of(&s, &m).unwrap();
    let (x, mut v) = (p.x.clone(), p.v.clone());
    let n = x.len() - 3;
    for (k, vk) in v.iter_mut().enumerate() {
        *vk = 0.05 * ((k as f64) * 0.7).sin();
    }
    p.reset(
        &x[..n],
        &v[..n],
        [x[n], x[n + 1], x[n + 2]],
        [v[n], v[n + 1], v[n + 2]],
    )
    .unwrap();
    let e0 = p.energy();
    let tau = vec![0.0; n];
    let mut worst = 0.0_f64;
    for _ in 0..2000 {
        p.step(&tau).unwrap();
        worst = worst.max((p.energy() - e0).abs() / e0);
    }
    println!("substeps {substeps}: energy drift {worst:e} of {e0} J");
    worst
}

#[test]
fn energy_is_conserved_without_input_or_damping() {
    // the drift is RK4's: it falls as h^4 (16x per halving), so the forces derive from the
    // potential the energy counts
    let (d1, d2, d4) = (energy_drift(1), energy_drift(2), energy_drift(4));
    assert!(d4 < 1e-7, "{d4}");
    assert!(d1 / d2 > 10.0 && d2 / d4 > 10.0, "{d1} {d2} {d4}");
}

#[test]
fn damping_only_dissipates() {
    let s = scenario("paper_rigid_rac.json");
    let mut p = initial_rigid_plant_of(&s, &s.model).unwrap();
    let n = p.x.len() - 3;
    let tau = vec![0.0; n];
    let mut e = p.energy();
    for _ in 0..500 {
        p.step(&tau).unwrap();
        let e1 = p.energy();
        assert!(e1 <= e + 1e-12, "{e1} > {e}");
        e = e1;
    }
}

#[test]
fn the_holding_torque_balances_the_initial_grasp() {
    let s = scenario("paper_rigid_rac.json");
    let p = initial_rigid_plant_of(&s, &s.model).unwrap();
    let mut meas = dualarm_core::signals::Measurement::zeros(&s.model);
    p.measure(&mut meas);
    // F = compression only: f_1 = +K delta_0 x, f_2 = -K delta_0 x, no moment
    assert_relative_eq!(meas.f[0], 5.0, epsilon = 1e-9);
    assert_relative_eq!(meas.f[3], -5.0, epsilon = 1e-9);
    for k in [1, 2, 4, 5] {
        assert!(meas.f[k].abs() < 1e-9, "{k}: {}", meas.f[k]);
    }
}

fn run(name: &str) -> dualarm_core::trace::Trace {
    dualarm_core::run::simulate(&scenario(name)).unwrap()
}

fn run_with(name: &str, edit: impl Fn(&mut serde_json::Value)) -> dualarm_core::trace::Trace {
    let path = data(name);
    let mut doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut doc);
    let s = Scenario::from_json_str(&doc.to_string(), "edited", path.parent().unwrap()).unwrap();
    dualarm_core::run::simulate(&s).unwrap()
}

/// `V_I` row `k` (3 components).
fn v_i(tr: &dualarm_core::trace::Trace, k: usize) -> [f64; 3] {
    [tr.v_i[3 * k], tr.v_i[3 * k + 1], tr.v_i[3 * k + 2]]
}

fn final_pose_error(tr: &dualarm_core::trace::Trace) -> f64 {
    let k = tr.len - 1;
    (0..3).map(|c| tr.e[3 * k + c].abs()).fold(0.0, f64::max)
}

#[test]
fn each_internal_force_component_tracks_its_own_setpoint() {
    // RAC: compression, shear and bending at (10 N, 2 N, 0.2 N m) within 0.1 % at the end
    let tr = run("paper_rigid_shear_rac.json");
    assert!(tr.failure().is_none(), "{:?}", tr.failure());
    let v = v_i(&tr, tr.len - 1);
    assert_relative_eq!(v[0], 10.0, max_relative = 1e-3);
    assert_relative_eq!(v[1], 2.0, max_relative = 1e-3);
    assert_relative_eq!(v[2], 0.2, max_relative = 1e-3);
    assert!(final_pose_error(&tr) < 2e-4, "{}", final_pose_error(&tr));
    // impedance: all three within 0.1 % at the end, and already within 0.5 % at 0.35 s (the
    // weighted force error: each component settles as the compression does)
    let tr = run("paper_rigid_shear_impedance.json");
    assert!(tr.failure().is_none(), "{:?}", tr.failure());
    for (k, tol) in [(350, 5e-3), (tr.len - 1, 1e-3)] {
        let v = v_i(&tr, k);
        println!("impedance V_I at row {k}: {v:?}");
        assert_relative_eq!(v[0], 10.0, max_relative = tol);
        assert_relative_eq!(v[1], 2.0, max_relative = tol);
        assert_relative_eq!(v[2], 0.2, max_relative = tol);
    }
    // and with no shear or bending asked, none appears
    for name in ["paper_rigid_rac.json", "paper_rigid_impedance.json"] {
        let tr = run(name);
        assert!(tr.failure().is_none(), "{name}: {:?}", tr.failure());
        let v = v_i(&tr, tr.len - 1);
        assert_relative_eq!(v[0], 10.0, max_relative = 1e-3);
        assert!(v[1].abs() < 1e-2 && v[2].abs() < 1e-3, "{name}: {v:?}");
        assert!(
            final_pose_error(&tr) < 2e-4,
            "{name}: {}",
            final_pose_error(&tr)
        );
    }
}

#[test]
fn a_shear_step_with_the_compression_held() {
    // the hands start squeezing at 10 N (delta_0 = 1 mm); shear steps 0 -> 2 N at t = 0 while
    // the compression setpoint stays at 10 N, and the object holds its pose
    let edit = |d: &mut serde_json::Value| {
        d["force"]["V_Id"] = serde_json::json!([10.0, 2.0, 0.0]);
        d["trajectory"]["goal"] = serde_json::json!([0.0, 0.35, 0.0]);
        let mut model: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(data("paper_rigid.json")).unwrap())
                .unwrap();
        model["grasp"]["delta_0"] = serde_json::json!(0.001);
        d["model"] = model;
    };
    let tr = run_with("paper_rigid_rac.json", edit);
    assert!(tr.failure().is_none(), "{:?}", tr.failure());
    let v0 = v_i(&tr, 0);
    assert_relative_eq!(v0[0], 10.0, max_relative = 1e-6);
    assert!(v0[1].abs() < 1e-9);
    let mut worst = 0.0_f64;
    for k in 50..tr.len {
        worst = worst.max((v_i(&tr, k)[0] - 10.0).abs());
    }
    let vend = v_i(&tr, tr.len - 1);
    println!("compression within {worst} N after 50 ms; final {vend:?}");
    assert!(worst < 0.1, "{worst}");
    assert_relative_eq!(vend[1], 2.0, max_relative = 1e-3);
    assert!(vend[2].abs() < 1e-3);
}

#[test]
fn three_link_arms_run_the_rigid_grasp_without_null_motion() {
    for name in ["paper_rigid3_rac.json", "paper_rigid3_impedance.json"] {
        let tr = run(name);
        assert!(tr.failure().is_none(), "{name}: {:?}", tr.failure());
        assert_eq!(tr.shape.nr, 0, "{name}: r = 0, no null velocity");
        assert!(tr.n_dot.is_empty() && tr.len == 4000);
        assert!(tr.tau.iter().all(|x| x.is_finite()));
        let v = v_i(&tr, tr.len - 1);
        assert_relative_eq!(v[0], 10.0, max_relative = 1e-3);
        assert_relative_eq!(v[1], 2.0, max_relative = 1e-3);
    }
}

#[test]
fn the_paper_literal_forms_on_the_rigid_grasp() {
    // RAC as printed (no tip-velocity feedback, no squeeze damping) diverges, as on the point
    // grasp
    let lit = run_with("paper_rigid_rac.json", |d| {
        d["controller"]["switches"] = serde_json::json!({
            "tip_velocity_feedback": false, "squeeze_damping": false,
            "weighted_force_feedback": false});
    });
    assert!(
        lit.failure()
            .as_deref()
            .unwrap_or("")
            .starts_with("diverged"),
        "{:?}",
        lit.failure()
    );
    // K_fp = 5 on V_I itself (changes 1, 2 on, change 4 off) diverges on the rigid grasp: the
    // fed-back contact stiffness (I + K_fp B (B^T B)^-1 B^T) K_c is not symmetric; the run with
    // change 4 (the scenario) tracks, and K_fp = 1 on V_I still runs
    for (name, at) in [
        ("paper_rigid_rac.json", 0.689),
        ("paper_rigid_shear_rac.json", 0.248),
    ] {
        let plain = run_with(name, |d| {
            d["controller"]["switches"]["weighted_force_feedback"] = serde_json::json!(false);
        });
        let f = plain.failure().unwrap_or_default();
        println!("{name}: RAC K_fp = 5 on V_I: {f}");
        assert!(f.starts_with("diverged"), "{f}");
        let t = plain.t[plain.len - 1];
        assert!(
            (t - at).abs() < 0.02,
            "{name}: diverged at {t}, measured {at}"
        );
        let kfp1 = run_with(name, |d| {
            d["controller"]["switches"]["weighted_force_feedback"] = serde_json::json!(false);
            d["controller"]["gains"]["K_fp"] = serde_json::json!(1.0);
        });
        assert!(kfp1.failure().is_none(), "{name}: {:?}", kfp1.failure());
        assert!(run(name).failure().is_none());
    }
    // impedance on the raw force error: bending settles slowly (eq. 14's M_I, B_I, K_I meet the
    // rotational contact's K_rot = K_stiff a^2): 30 % of the setpoint still missing at 1 s,
    // where the weighted error is within 0.1 %
    let raw = run_with("paper_rigid_shear_impedance.json", |d| {
        d["controller"]["switches"]["weighted_force_error"] = serde_json::json!(false);
    });
    assert!(raw.failure().is_none(), "{:?}", raw.failure());
    let weighted = run("paper_rigid_shear_impedance.json");
    let (b_raw, b_w) = (v_i(&raw, 1000)[2], v_i(&weighted, 1000)[2]);
    println!("bending at 1 s: raw {b_raw}, weighted {b_w}");
    assert!((b_raw - 0.2).abs() > 0.3 * 0.2, "{b_raw}");
    assert!((b_w - 0.2).abs() < 1e-3 * 0.2, "{b_w}");
    // impedance with the printed force sign (positive feedback) diverges
    let imp = run_with("paper_rigid_impedance.json", |d| {
        d["controller"]["switches"] = serde_json::json!({"corrected_force_sign": false});
    });
    assert!(
        imp.failure()
            .as_deref()
            .unwrap_or("")
            .starts_with("diverged"),
        "{:?}",
        imp.failure()
    );
    // and without the pushed desired points the compression settles low
    let low = run_with("paper_rigid_impedance.json", |d| {
        d["controller"]["switches"] = serde_json::json!({"push_desired": false});
    });
    assert!(low.failure().is_none());
    let v = v_i(&low, low.len - 1)[0];
    assert!(v < 9.9 && v > 9.0, "{v}");
}

#[test]
fn each_body_obeys_its_equation_of_motion_with_the_wrench_the_sensor_reads() {
    // a moving, deflected state under some torque: the plant's accelerations against eq. (1)
    // per arm (M, h, J from the arm model, the pad inertia on the last link) and the object's
    // I_o phi_dd = sum [f_i; (p_i - x_o) x f_i + n_i], with F as the sensor reports it
    let s = scenario("paper_rigid_rac.json");
    let mut p = initial_rigid_plant_of(&s, &s.model).unwrap();
    let n = p.x.len() - 3;
    let tau: Vec<f64> = (0..n).map(|k| 0.3 * ((k as f64) * 1.3).cos()).collect();
    for _ in 0..40 {
        p.step(&tau).unwrap();
    }
    let acc = p.acceleration(&tau).unwrap();
    let mut meas = dualarm_core::signals::Measurement::zeros(&s.model);
    p.measure(&mut meas);
    let c = &s.model.contact;
    let mut o = 0;
    let mut wrench = [0.0; 3];
    for (i, a) in s.model.arms.iter().enumerate() {
        let arm = dualarm_core::arm::Arm::new(a.clone());
        let k = arm.n();
        let (q, qd) = (&p.x[o..o + k], &p.v[o..o + k]);
        let mut m = nalgebra::DMatrix::zeros(k, k);
        arm.mass_matrix_into(q, c.pad_mass, &mut m);
        m.add_scalar_mut(c.pad_inertia);
        let mut h = vec![0.0; k];
        arm.bias_into(q, qd, c.pad_mass, &mut h);
        let mut j = nalgebra::DMatrix::zeros(3, k);
        arm.jacobian_into(q, &mut j);
        let f = &meas.f[3 * i..3 * i + 3];
        for r in 0..k {
            let lhs: f64 = (0..k).map(|cc| m[(r, cc)] * acc[o + cc]).sum::<f64>()
                + h[r]
                + (0..3).map(|cc| j[(cc, r)] * f[cc]).sum::<f64>();
            assert_relative_eq!(lhs, tau[o + r], epsilon = 1e-9);
        }
        let tip = arm.tip(q);
        let lever = [tip[0] - p.x[n], tip[1] - p.x[n + 1]];
        wrench[0] += f[0];
        wrench[1] += f[1];
        wrench[2] += lever[0] * f[1] - lever[1] * f[0] + f[2];
        o += k;
    }
    let mo = [
        s.model.object.mass,
        s.model.object.mass,
        s.model.object.inertia,
    ];
    for cc in 0..3 {
        assert_relative_eq!(mo[cc] * acc[n + cc], wrench[cc], epsilon = 1e-9);
    }
    // the state is deflected in every direction, so the check is not of zeros
    let cs = p.contacts[0];
    assert!(
        cs.delta[0].abs() > 1e-5 && cs.shear[0].abs() > 1e-7 && cs.rot[0].abs() > 1e-7,
        "{cs:?}"
    );
}

#[test]
fn the_weighted_internal_force_makes_the_fed_back_contact_stiffness_symmetric() {
    // K_c (world, per hand R diag(K_stiff, K_shear) R^T and K_rot), built here from the normals,
    // not from the controller's C B; a measured state with the object turned 0.3 rad
    use dualarm_core::control::Kinematics;
    use nalgebra::{DMatrix, DVector};
    let s = scenario("paper_rigid_rac.json");
    let mut kin = Kinematics::new(&s.model, s.singular.clone());
    let mut meas = dualarm_core::signals::Measurement::zeros(&s.model);
    let (qs, _) = dualarm_core::grasp::initial_grasp(&s.model, &s.model.grasp).unwrap();
    let q0: Vec<f64> = qs[0].iter().chain(qs[1].iter()).copied().collect();
    meas.q.copy_from_slice(&q0);
    meas.pose = [0.01, 0.35, 0.3];
    kin.update(&meas);
    let c = &s.model.contact;
    let mut kc = DMatrix::zeros(6, 6);
    for i in 0..2 {
        let nu = kin.obj.contact_normal(i, 0.3);
        let tg = [-nu[1], nu[0]];
        for a in 0..2 {
            for b in 0..2 {
                kc[(3 * i + a, 3 * i + b)] = c.k_stiff * nu[a] * nu[b] + c.k_shear * tg[a] * tg[b];
            }
        }
        kc[(3 * i + 2, 3 * i + 2)] = c.k_rot;
    }
    let cm = kc.clone().try_inverse().unwrap();
    let b = kin.b.clone();
    let btcb = b.transpose() * &cm * &b;
    let pw = &b * btcb.clone().try_inverse().unwrap() * b.transpose() * &cm;
    let pb = &b * (b.transpose() * &b).try_inverse().unwrap() * b.transpose();
    // the closed-loop stiffness K_c + K_fp P K_c: symmetric for P_w, not for P_B
    let sw = &pw * &kc;
    let sb = &pb * &kc;
    let asym = |m: &DMatrix<f64>| (m - m.transpose()).norm() / m.norm();
    println!("asymmetry: weighted {:e}, V_I {:e}", asym(&sw), asym(&sb));
    assert!(asym(&sw) < 1e-12, "{}", asym(&sw));
    assert!(asym(&sb) > 0.05, "{}", asym(&sb));
    // the weighted estimate is (B^T C B)^-1 B^T C F, and V_I itself for a purely internal F
    let fvec = DVector::from_vec(vec![3.0, -1.0, 0.4, -2.0, 0.5, -0.1]);
    let mut out = [0.0; 3];
    kin.internal_force_weighted(fvec.as_slice(), &mut out);
    let want = btcb.clone().try_inverse().unwrap() * b.transpose() * &cm * &fvec;
    for r in 0..3 {
        assert_relative_eq!(out[r], want[r], epsilon = 1e-12);
    }
    let v = [10.0, 2.0, 0.2];
    let internal = &b * DVector::from_row_slice(&v);
    kin.internal_force_weighted(internal.as_slice(), &mut out);
    for r in 0..3 {
        assert_relative_eq!(out[r], v[r], epsilon = 1e-12);
    }
    // the impedance's weighted force error: K_stiff (B^T B)^-1 B^T C B df; a bending error of
    // 1 N m meets the normal contact's stiffness: K_stiff / K_rot (1 / a^2 = 100 here)
    let g = (b.transpose() * &b).try_inverse().unwrap() * &btcb * c.k_stiff;
    let df = [0.3, -0.2, 1.0];
    kin.force_error_weighted(&df, &mut out);
    let want = &g * DVector::from_row_slice(&df);
    for r in 0..3 {
        assert_relative_eq!(out[r], want[r], epsilon = 1e-9);
    }
    assert_relative_eq!(g[(2, 2)], c.k_stiff / c.k_rot, max_relative = 1e-12);
    assert_relative_eq!(g[(0, 0)], 1.0, max_relative = 1e-12);
}

#[test]
fn on_the_point_grasp_the_weighted_forms_are_the_plain_ones() {
    // B^T C B = B^T B / K_stiff there: both switches change nothing (the point traces are
    // also guarded bit for bit by tests/closed_loop.rs)
    use dualarm_core::control::Kinematics;
    let s = Scenario::load(data("paper_rac.json")).unwrap();
    let mut kin = Kinematics::new(&s.model, s.singular.clone());
    let mut meas = dualarm_core::signals::Measurement::zeros(&s.model);
    let (qs, _) = dualarm_core::grasp::initial_grasp(&s.model, &s.model.grasp).unwrap();
    let q0: Vec<f64> = qs[0].iter().chain(qs[1].iter()).copied().collect();
    meas.q.copy_from_slice(&q0);
    meas.pose = [0.0, 0.35, 0.2];
    kin.update(&meas);
    let f = [3.0, -1.0, -2.0, 0.5];
    let (mut a, mut b) = ([0.0; 1], [0.0; 1]);
    kin.internal_force(&f, &mut a);
    kin.internal_force_weighted(&f, &mut b);
    assert_eq!(a, b);
    kin.force_error_weighted(&[0.7], &mut b);
    assert_eq!(b, [0.7]);
}
