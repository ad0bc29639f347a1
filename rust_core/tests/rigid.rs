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
    m.contact.d_stiff = 0.0;
    m.contact.d_shear = 0.0;
    m.contact.d_rot = 0.0;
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

fn run(name: &str) -> dualarm_core::run::Trace {
    dualarm_core::run::simulate(&scenario(name)).unwrap()
}

fn run_with(name: &str, edit: impl Fn(&mut serde_json::Value)) -> dualarm_core::run::Trace {
    let path = data(name);
    let mut doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut doc);
    let s = Scenario::from_json_str(&doc.to_string(), "edited", path.parent().unwrap()).unwrap();
    dualarm_core::run::simulate(&s).unwrap()
}

/// `V_I` row `k` (3 components).
fn v_i(tr: &dualarm_core::run::Trace, k: usize) -> [f64; 3] {
    [tr.v_i[3 * k], tr.v_i[3 * k + 1], tr.v_i[3 * k + 2]]
}

fn final_pose_error(tr: &dualarm_core::run::Trace) -> f64 {
    let k = tr.len - 1;
    (0..3).map(|c| tr.e[3 * k + c].abs()).fold(0.0, f64::max)
}

#[test]
fn each_internal_force_component_tracks_its_own_setpoint() {
    // RAC: compression, shear and bending at (10 N, 2 N, 0.2 N m) within 0.1 % at the end
    let tr = run("paper_rigid_shear_rac.json");
    assert!(tr.failure.is_none(), "{:?}", tr.failure);
    let v = v_i(&tr, tr.len - 1);
    assert_relative_eq!(v[0], 10.0, max_relative = 1e-3);
    assert_relative_eq!(v[1], 2.0, max_relative = 1e-3);
    assert_relative_eq!(v[2], 0.2, max_relative = 1e-3);
    assert!(final_pose_error(&tr) < 2e-4, "{}", final_pose_error(&tr));
    // impedance: compression and shear within 0.1 %; bending, slow in the internal subspace of
    // eq. 14 with the paper's gains (M_I, B_I, K_I act on rad there as on m), is at 97.6 % after
    // 4 s and still rising: within 3 %, closer at the end than at 2 s
    let tr = run("paper_rigid_shear_impedance.json");
    assert!(tr.failure.is_none(), "{:?}", tr.failure);
    let v = v_i(&tr, tr.len - 1);
    println!("impedance V_I at t_end {v:?}");
    assert_relative_eq!(v[0], 10.0, max_relative = 1e-3);
    assert_relative_eq!(v[1], 2.0, max_relative = 1e-3);
    assert_relative_eq!(v[2], 0.2, max_relative = 3e-2);
    assert!((v_i(&tr, 2000)[2] - 0.2).abs() > (v[2] - 0.2).abs());
    // and with no shear or bending asked, none appears
    for name in ["paper_rigid_rac.json", "paper_rigid_impedance.json"] {
        let tr = run(name);
        assert!(tr.failure.is_none(), "{name}: {:?}", tr.failure);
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
    assert!(tr.failure.is_none(), "{:?}", tr.failure);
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
        assert!(tr.failure.is_none(), "{name}: {:?}", tr.failure);
        assert_eq!(tr.nr, 0, "{name}: r = 0, no null velocity");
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
    // grasp; so does the paper's K_fp = 5 with both changes on (the scenario uses K_fp = 1)
    let lit = run_with("paper_rigid_rac.json", |d| {
        d["controller"]["switches"] =
            serde_json::json!({"tip_velocity_feedback": false, "squeeze_damping": false});
    });
    assert!(
        lit.failure.as_deref().unwrap_or("").starts_with("diverged"),
        "{:?}",
        lit.failure
    );
    let kfp5 = run_with("paper_rigid_rac.json", |d| {
        d["controller"]["gains"]["K_fp"] = serde_json::json!(5.0);
    });
    let f = kfp5.failure.clone().unwrap_or_default();
    println!("RAC K_fp = 5: {f}; as printed: {:?}", lit.failure);
    assert!(f.starts_with("diverged"), "{f}");
    // impedance with the printed force sign (positive feedback) diverges
    let imp = run_with("paper_rigid_impedance.json", |d| {
        d["controller"]["switches"] = serde_json::json!({"corrected_force_sign": false});
    });
    assert!(
        imp.failure.as_deref().unwrap_or("").starts_with("diverged"),
        "{:?}",
        imp.failure
    );
    // and without the pushed desired points the compression settles low
    let low = run_with("paper_rigid_impedance.json", |d| {
        d["controller"]["switches"] = serde_json::json!({"push_desired": false});
    });
    assert!(low.failure.is_none());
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
