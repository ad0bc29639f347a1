//! The 3-D controllers (`dualarm_core::spatial_control`) in closed loop on the 3-D Rust plant:
//! two Panda-like arms carrying a box, rigid and point grasps, RAC and impedance. Each run lifts
//! the box 10 cm and turns it 0.3 rad while squeezing it; over the last 0.5 s every internal
//! component stays within 1 % of its setpoint and the pose error within 0.5 mm and 1 mrad
//! (for a point grasp, the rotation about the line through the hands, which it cannot control,
//! left out). Squeeze damping off, the rigid RAC fails; null motion raises the manipulability
//! over `kappa = 0`. The shared quantities obey their identities (`W B = 0`, `J Z^T = 0`, the
//! hands' task acceleration `J_o a + J_o_dot V` the derivative of their velocity `J_o V`); a
//! refused step changes nothing; scenario files are strict.

mod common;

use approx::{assert_abs_diff_eq, assert_relative_eq};
use dualarm_core::geometry::GraspType;
use dualarm_core::spatial_control::{
    controller, SpatialController, SpatialDiagnostics, SpatialKinematics, SpatialMeasurement,
    SpatialObserver, SpatialScenario,
};
use dualarm_core::spatial_object::{integrate_attitude, Pose};
use dualarm_core::spatial_plant::{SpatialPlant, SpatialScene, SpatialState};
use dualarm_core::spatial_run::{measure, measurement_for, run, SpatialTrace};
use nalgebra::{Vector3, Vector6};

use common::{IMPEDANCE, RAC};

fn scenario(grasp: GraspType, gains: &str) -> SpatialScenario {
    common::spatial_scenario(grasp, gains, [4.0, 0.5, 2.0, 0.5])
}

fn run_case(
    grasp: GraspType,
    gains: &str,
) -> (SpatialTrace, Box<dyn SpatialController + Send + Sync>) {
    let (sc, st) = common::two_arm_scene(grasp, true, true);
    let s = scenario(grasp, gains);
    let mut c = controller(&sc, &s, st.pose).unwrap();
    let mut plant = SpatialPlant::new(sc, &st).unwrap();
    let tr = run(&mut plant, c.as_mut(), 4000, 4).unwrap();
    (tr, c)
}

/// Field `k`'s rows from `from` on.
fn rows(tr: &SpatialTrace, k: usize, from: usize) -> impl Iterator<Item = &[f64]> {
    tr.data[k].chunks(tr.widths[k]).skip(from)
}

/// Over the last 0.5 s: the largest internal-force error relative to each setpoint, the
/// largest position error (m) and orientation error (rad) without the uncontrolled axis.
fn settled(tr: &SpatialTrace, axis: Option<Vector3<f64>>) -> (f64, f64, f64) {
    let from = tr.rows - 500;
    let mut f = 0.0f64;
    for (vi, vid) in rows(tr, 8, from).zip(rows(tr, 9, from)) {
        for c in 0..vi.len() {
            f = f.max((vi[c] - vid[c]).abs() / vid[c].abs());
        }
    }
    let (mut p, mut o) = (0.0f64, 0.0f64);
    for e in rows(tr, 10, from) {
        p = p.max(Vector3::new(e[0], e[1], e[2]).norm());
        let mut eo = Vector3::new(e[3], e[4], e[5]);
        if let Some(a) = axis {
            eo -= a * a.dot(&eo);
        }
        o = o.max(eo.norm());
    }
    (f, p, o)
}

/// The run held its object (`settled` over the last 0.5 s): every internal component within
/// 1 %, the pose within 0.5 mm and 1 mrad (`axis`: a point grasp's free spin left out).
fn assert_held(tr: &SpatialTrace, axis: Option<Vector3<f64>>, what: &str) {
    let (f, p, o) = settled(tr, axis);
    println!("{what}: force {f:.2e}, position {p:.2e} m, angle {o:.2e} rad");
    assert!(f < 0.01, "{what}: internal force off by {f:.3e}");
    assert!(p < 5e-4, "{what}: position off by {p:.3e} m");
    assert!(o < 1e-3, "{what}: orientation off by {o:.3e} rad");
}

#[test]
fn both_controllers_track_every_internal_component_and_the_pose_on_both_grasps() {
    for grasp in [GraspType::Rigid, GraspType::Point] {
        for gains in [RAC, IMPEDANCE] {
            let (tr, c) = run_case(grasp, gains);
            let what = format!("{grasp:?} {}", &gains[10..14]);
            assert_held(&tr, c.kinematics().uncontrolled(), &what);
        }
    }
}

#[test]
fn the_rigid_rac_needs_its_squeeze_damping() {
    let gains = RAC.replace(r#""kdi": 10"#, r#""kdi": 0"#);
    let (tr, _) = run_case(GraspType::Rigid, &gains);
    let (f, _, _) = settled(&tr, None);
    assert!(
        f > 0.1,
        "without squeeze damping the internal force still settled ({f:.3e})"
    );
}

#[test]
fn the_impedance_needs_its_load_push_under_gravity() {
    // the planar form pushes the desired hands by B V_Id alone: the box then hangs by its
    // weight's spring deflection (about 1.2 mm here), far outside the 0.5 mm of the claim
    let gains = IMPEDANCE.replace(r#""b_null": 10"#, r#""b_null": 10, "load_push": false"#);
    let (tr, _) = run_case(GraspType::Rigid, &gains);
    let (_, p, _) = settled(&tr, None);
    assert!(
        p > 1e-3,
        "without the load push the object still settled at {p:.3e} m"
    );
}

#[test]
fn null_motion_raises_the_manipulability() {
    let w_end = |gains: &str| {
        let (tr, _) = run_case(GraspType::Rigid, gains);
        let w = rows(&tr, 13, tr.rows - 1).next().unwrap().to_vec();
        w
    };
    let with = w_end(RAC);
    let without = w_end(&RAC.replace(r#""kappa": 1"#, r#""kappa": 0"#));
    for i in 0..2 {
        assert!(
            with[i] > without[i] * 1.001,
            "arm {i}: w {} vs {} without",
            with[i],
            without[i]
        );
    }
}

/// A measurement of the plant at a moving state.
fn moving(grasp: GraspType, seed: u64) -> (SpatialScene, SpatialMeasurement, SpatialState) {
    let (sc, mut st) = common::two_arm_scene(grasp, true, true);
    for i in 0..2 {
        let (dq, qd) = common::spatial_state(seed + i as u64, 7);
        for j in 0..7 {
            st.q[i][j] += 0.05 * dq[j];
        }
        st.qd[i] = qd;
    }
    st.twist = Vector6::new(0.1, -0.2, 0.05, 0.3, -0.2, 0.4);
    let mut plant = SpatialPlant::new(sc.clone(), &st).unwrap();
    let mut meas = measurement_for(&plant);
    let mut scratch = st.clone();
    measure(&mut plant, &mut scratch, &mut meas).unwrap();
    (sc, meas, st)
}

#[test]
fn shared_quantities_obey_their_identities() {
    for grasp in [GraspType::Rigid, GraspType::Point] {
        let (sc, meas, _) = moving(grasp, 3);
        let mut k = SpatialKinematics::new(&sc, Default::default());
        k.update(&meas, 1.0).unwrap();
        let wb = &k.wm * &k.b;
        assert!(wb.amax() < 1e-14, "W B = {wb}");
        for i in 0..2 {
            let d = &k.dec[i];
            let j = k.terms[i].jac.rows(0, k.m).clone_owned();
            assert!((&j * d.z.transpose()).amax() < 1e-12);
        }
        // J_o a + J_o_dot V is the time derivative of J_o V along the motion
        let acc = Vector6::new(0.3, -0.1, 0.2, -0.5, 0.4, 0.1);
        let mut pdd = vec![0.0; 2 * k.m];
        k.hand_acc(&acc, &mut pdd);
        let h = 1e-6;
        let vel_at = |s: f64| {
            let mut kk = k.clone();
            let w = Vector3::new(kk.twist[3], kk.twist[4], kk.twist[5]);
            kk.pose = Pose {
                p: k.pose.p + Vector3::new(k.twist[0], k.twist[1], k.twist[2]) * s,
                q: integrate_attitude(&k.pose.q, &w, s),
            };
            let tw = k.twist + acc * s;
            let mut out = vec![0.0; 2 * k.m];
            kk.hand_vel(&tw, &mut out);
            out
        };
        let (a, b) = (vel_at(h), vel_at(-h));
        for r in 0..2 * k.m {
            assert_relative_eq!(pdd[r], (a[r] - b[r]) / (2.0 * h), epsilon = 1e-7);
        }
    }
}

#[test]
fn a_refused_step_changes_nothing() {
    let (sc, mut meas, st) = moving(GraspType::Rigid, 5);
    let s = scenario(GraspType::Rigid, RAC);
    let mut c = controller(&sc, &s, st.pose).unwrap();
    let mut diag = SpatialDiagnostics::zeros(c.kinematics());
    let mut tau = vec![0.0; 14];
    c.step(&meas, &mut tau, &mut diag).unwrap();
    let mut clone_tau = tau.clone();
    let mut twin = controller(&sc, &s, st.pose).unwrap();
    twin.step(&meas, &mut clone_tau, &mut diag).unwrap();
    let good = meas.clone();
    meas.f[3] = f64::NAN;
    let before = tau.clone();
    assert!(c.step(&meas, &mut tau, &mut diag).is_err());
    assert_eq!(tau, before);
    // the integrals too: the next good step matches a twin that never saw the bad one
    let (mut t1, mut t2) = (vec![0.0; 14], vec![0.0; 14]);
    c.step(&good, &mut t1, &mut diag).unwrap();
    twin.step(&good, &mut t2, &mut diag).unwrap();
    assert_eq!(t1, t2);
}

#[test]
fn the_observer_reports_what_the_controllers_report() {
    // a user's controller computes no diagnostics: the observer's must be the built-in ones
    // for the same measurement (at t = 1.2 s: mid-trajectory, the setpoint ramped up)
    for grasp in [GraspType::Rigid, GraspType::Point] {
        for gains in [RAC, IMPEDANCE] {
            let (sc, mut meas, st) = moving(grasp, 7);
            meas.t = 1.2;
            for (k, f) in meas.f.iter_mut().enumerate() {
                *f = 3.0 * (k as f64 + 1.0).sin();
            }
            let s = scenario(grasp, gains);
            let mut c = controller(&sc, &s, st.pose).unwrap();
            let mut want = SpatialDiagnostics::zeros(c.kinematics());
            let mut tau = vec![0.0; 14];
            c.step(&meas, &mut tau, &mut want).unwrap();
            let mut obs = SpatialObserver::new(&sc, &s, st.pose).unwrap();
            let mut got = SpatialDiagnostics::zeros(&obs.kin);
            obs.observe(&meas, &mut got).unwrap();
            assert_eq!(got, want, "{grasp:?}");
            assert!(want.v_id.iter().any(|v| *v != 0.0) && want.n_dot.iter().any(|v| *v != 0.0));
            assert!(want.v_i.iter().any(|v| *v != 0.0) && want.pose_error[2] != 0.0);
            // and not what a step at another time reports
            meas.t = 0.3;
            obs.observe(&meas, &mut got).unwrap();
            assert_ne!(got.v_id, want.v_id);
        }
    }
}

#[test]
fn scenario_files_are_strict() {
    let ok = scenario(GraspType::Rigid, RAC);
    let (point, _) = common::two_arm_scene(GraspType::Point, true, true);
    assert!(
        ok.check_grasp(&point.body, "s").is_err(),
        "6 setpoints on a point grasp"
    );
    let (three, _) = common::three_arm_scene(GraspType::Rigid, true, true);
    let e = ok.check_grasp(&three.body, "s").unwrap_err().to_string();
    assert!(
        e.contains("12 internal components") && e.contains("compression 2-3"),
        "{e}"
    );
    let bad = r#"{"duration": 1, "trajectory": {"lift": [0,0,0], "turn": [0,0,0], "start": 0,
        "end": 1}, "internal": {"setpoint": [1], "ramp": 0}, "controller": {"type": "rac",
        "kp": 1, "kd": 1, "ki": 0, "kfp": 0, "kfi": 0, "kdi": 0, "kappa": 0, "knull": 0,
        "knull_i": 0, "kq": 3}}"#;
    let e = SpatialScenario::from_json(bad, "s.json")
        .unwrap_err()
        .to_string();
    assert!(e.contains("kq"), "{e}");
    let neg = bad
        .replace(r#", "kq": 3"#, "")
        .replace(r#""kp": 1"#, r#""kp": -1"#);
    let e = SpatialScenario::from_json(&neg, "s.json")
        .unwrap_err()
        .to_string();
    assert!(e.contains("controller.kp"), "{e}");
}

/// The Rust plant with a fault planted from period `at` on: the measured joint rates offset
/// by `qd_offset` (rad/s), or the step refused.
struct Faulty<'a> {
    inner: dualarm_core::spatial_run::RustScene<'a>,
    k: usize,
    at: usize,
    qd_offset: f64,
}

impl dualarm_core::signals::Plant<SpatialMeasurement> for Faulty<'_> {
    fn measure(
        &mut self,
        meas: &mut SpatialMeasurement,
    ) -> Result<(), dualarm_core::signals::Stop> {
        self.inner.measure(meas)?;
        if self.k >= self.at {
            meas.qd[0] += self.qd_offset;
        }
        Ok(())
    }
    fn step(&mut self, tau: &[f64]) -> Result<(), dualarm_core::signals::Stop> {
        self.k += 1;
        if self.k > self.at && self.qd_offset == 0.0 {
            return Err(dualarm_core::signals::Stop::plant("planted"));
        }
        self.inner.step(tau)
    }
}

fn faulty_run(
    grasp: GraspType,
    at: usize,
    qd_offset: f64,
) -> (SpatialTrace, Option<dualarm_core::signals::Stop>) {
    use dualarm_core::signals::Plant as _;
    let (sc, st) = common::two_arm_scene(grasp, true, true);
    let s = scenario(grasp, RAC);
    let mut c = controller(&sc, &s, st.pose).unwrap();
    let mut plant = SpatialPlant::new(sc, &st).unwrap();
    let mut f = Faulty {
        inner: dualarm_core::spatial_run::RustScene::new(&mut plant, 1e-3, 4).unwrap(),
        k: 0,
        at,
        qd_offset,
    };
    let _ = f.delta(); // the planar extras default to none in 3-D
    dualarm_core::spatial_run::run_scene(&mut f, c.as_mut(), 600, &mut || false)
}

#[test]
fn the_loop_keeps_the_rows_before_a_stop_and_tests_divergence() {
    use dualarm_core::run::DIVERGED_JOINT_RATE;
    use dualarm_core::signals::Stop;
    // the plant refuses its 301st step: 301 rows recorded (the row of the refused period too)
    let (tr, stop) = faulty_run(GraspType::Rigid, 300, 0.0);
    assert!(matches!(stop, Some(Stop::Plant { .. })), "{stop:?}");
    assert_eq!(tr.rows, 301);
    assert!(tr
        .data
        .iter()
        .zip(tr.widths)
        .all(|(d, w)| d.len() == w * 301));
    // a joint rate beyond the bound diverges at that row, its row kept; unfaulted, the run
    // goes through
    for grasp in [GraspType::Rigid, GraspType::Point] {
        let (tr, stop) = faulty_run(grasp, 200, DIVERGED_JOINT_RATE * 1.001);
        assert!(
            matches!(stop, Some(Stop::Diverged { t }) if (t - 0.2).abs() < 1e-9),
            "{stop:?}"
        );
        assert_eq!(tr.rows, 201);
        let (tr, stop) = faulty_run(grasp, usize::MAX, 1.0);
        assert!(stop.is_none(), "{stop:?}");
        assert_eq!(tr.rows, 600);
    }
}

#[test]
fn the_divergence_test_reads_the_pose_error_the_grasp_holds() {
    use dualarm_core::run::{diverged, DIVERGED_JOINT_RATE, DIVERGED_POSE_ERROR};
    let (sc, st) = common::two_arm_scene(GraspType::Point, true, true);
    let k = SpatialKinematics::new(&sc, Default::default());
    let mut meas = measurement_for(&SpatialPlant::new(sc, &st).unwrap());
    let mut d = SpatialDiagnostics::zeros(&k);
    meas.qd[3] = -DIVERGED_JOINT_RATE * 0.999; // the joint-rate bound, both sides
    assert!(!diverged(&meas, &d));
    meas.qd[3] = -DIVERGED_JOINT_RATE * 1.001;
    assert!(diverged(&meas, &d));
    meas.qd[3] = 0.0;
    // a point grasp leaves the spin about the line through the hands free: an attitude error
    // of any size is no divergence, a position error beyond the bound is
    d.pose_error[3..].copy_from_slice(&[2.5, -2.5, 2.5]);
    assert!(!diverged(&meas, &d));
    d.pose_error[2] = DIVERGED_POSE_ERROR * 1.001;
    assert!(diverged(&meas, &d));
    let (sc, _) = common::two_arm_scene(GraspType::Rigid, true, true);
    let k = SpatialKinematics::new(&sc, Default::default());
    let mut d = SpatialDiagnostics::zeros(&k);
    d.pose_error[5] = DIVERGED_POSE_ERROR * 1.001; // a rigid grasp holds the attitude
    assert!(diverged(&meas, &d));
}

/// The shipped waypoint scenario's path (`trajectory.waypoints`): from rest at the initial
/// pose through every waypoint's pose at its time, at rest at the last; its twist and twist
/// rate the pose's derivatives (central differences), continuous across every waypoint.
#[test]
fn waypoint_path_passes_its_poses_smoothly() {
    use dualarm_core::spatial_control::SpatialPath;
    use nalgebra::UnitQuaternion;
    let f = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models/scenes/two_pandas_box_rigid_rac_waypoints.json");
    let s = SpatialScenario::from_json(&std::fs::read_to_string(f).unwrap(), "wp").unwrap();
    let path = s.trajectory.path().unwrap();
    assert!(matches!(path, SpatialPath::Waypoints { .. }));
    let pose0 = Pose {
        p: Vector3::new(0.4, -0.1, 0.3),
        q: UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
    };
    let at = |t: f64| path.eval(&pose0, t);
    for w in s.trajectory.waypoints.as_ref().unwrap() {
        let r = at(w.t);
        assert_abs_diff_eq!(r.pose.p, pose0.p + Vector3::from(w.lift), epsilon = 1e-15);
        let q = UnitQuaternion::from_scaled_axis(Vector3::from(w.turn)) * pose0.q;
        assert!(r.pose.q.angle_to(&q) < 1e-14);
        // continuous across the waypoint: both sides' twist and twist rate meet
        let (l, rr) = (at(w.t - 1e-9), at(w.t + 1e-9));
        assert_abs_diff_eq!(l.twist, rr.twist, epsilon = 1e-7);
        assert_abs_diff_eq!(l.acc, rr.acc, epsilon = 1e-5);
    }
    for t in [0.0, 0.5, path.end(), s.duration] {
        assert_abs_diff_eq!(at(t).twist.norm() + at(t).acc.norm(), 0.0);
    }
    let h = 1e-6;
    for t in [0.7, 1.49, 1.8, 2.51, 3.2] {
        let (a, b, c) = (at(t - h), at(t), at(t + h));
        let v = (c.pose.p - a.pose.p) / (2.0 * h);
        let w = (c.pose.q * a.pose.q.inverse()).scaled_axis() / (2.0 * h);
        assert_abs_diff_eq!(
            b.twist,
            Vector6::new(v[0], v[1], v[2], w[0], w[1], w[2]),
            epsilon = 1e-8
        );
        assert_abs_diff_eq!(b.acc, (c.twist - a.twist) / (2.0 * h), epsilon = 1e-6);
    }
}

/// Three arms around one box (the virtual linkage's internal forces, `dualarm_core::linkage`):
/// both controllers on both grasps track every member's compression (and, rigid, the shears
/// and internal moments) within 1 % over the last 0.5 s and the lifted and turned pose within
/// 0.5 mm and 1 mrad, with the two-arm tests' gains (6 s: the rigid RAC's twelve integrals
/// settle by about 4.5 s; measured at 6 s 4.1e-4 of the setpoints, at 4 s 1.9e-2).
#[test]
fn three_arms_hold_the_box_with_both_controllers() {
    for grasp in [GraspType::Rigid, GraspType::Point] {
        let setpoint = match grasp {
            GraspType::Point => "[10.0, 10.0, 10.0]".to_string(),
            GraspType::Rigid => {
                "[10.0, 10.0, 10.0, 1.0, -1.0, 0.5, 0.05, 0.1, -0.1, -0.05, 0.08, 0.06]".into()
            }
        };
        for gains in [RAC, IMPEDANCE] {
            let text = format!(
                r#"{{"duration": 6.0, "dt": 0.001,
                    "trajectory": {{"lift": [0.0, 0.0, 0.1], "turn": [0.0, 0.0, 0.3],
                                    "start": 0.5, "end": 2.0}},
                    "internal": {{"setpoint": {setpoint}, "ramp": 0.5}},
                    "controller": {gains}}}"#
            );
            let s = SpatialScenario::from_json(&text, "three").unwrap();
            let (sc, st) = common::three_arm_scene(grasp, true, true);
            assert_eq!(
                sc.body.n_internal(),
                if grasp == GraspType::Rigid { 12 } else { 3 }
            );
            let mut c = controller(&sc, &s, st.pose).unwrap();
            assert!(c.kinematics().uncontrolled().is_none());
            let mut plant = SpatialPlant::new(sc, &st).unwrap();
            let tr = run(&mut plant, c.as_mut(), 6000, 4).unwrap();
            assert_eq!(tr.widths[13], 3, "w: one per arm");
            assert_held(
                &tr,
                None,
                &format!("three arms, {grasp:?} {}", &gains[10..14]),
            );
        }
    }
}
