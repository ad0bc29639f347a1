//! Shared helpers of the integration tests: random arms and an independent RNEA.
#![allow(dead_code)]

use dualarm_core::arm::Arm;
use dualarm_core::geometry::GraspType;
use dualarm_core::model::ArmParams;
use proptest::prelude::*;

/// A random planar arm: 3..=6 links, lengths 0.1..0.5 m, masses 0.5..20 kg, random base.
pub fn arb_arm() -> impl Strategy<Value = Arm> {
    arb_arm_links(3..=6)
}

/// A random planar arm with a link count drawn from `links`.
pub fn arb_arm_links(links: std::ops::RangeInclusive<usize>) -> impl Strategy<Value = Arm> {
    links
        .prop_flat_map(|n| {
            (
                prop::collection::vec(0.1f64..0.5, n),
                prop::collection::vec(0.5f64..20.0, n),
                prop::collection::vec(0.5f64..1.5, n),
                (-1.0f64..1.0, -1.0f64..1.0, -3.0f64..3.0),
            )
        })
        .prop_map(|(lengths, masses, iscale, (bx, by, beta))| {
            let inertias = masses
                .iter()
                .zip(&lengths)
                .zip(&iscale)
                .map(|((m, l), s)| s * m * l * l / 12.0)
                .collect();
            Arm::new(ArmParams {
                base: [bx, by],
                base_angle: beta,
                lengths,
                masses,
                inertias,
            })
        })
}

/// An arm with a random joint state `(q, q_dot, q_dd)` of matching length.
pub fn arb_arm_state() -> impl Strategy<Value = (Arm, Vec<f64>, Vec<f64>, Vec<f64>)> {
    arb_arm_state_links(3..=6)
}

/// As [`arb_arm_state`] with the link count drawn from `links`.
pub fn arb_arm_state_links(
    links: std::ops::RangeInclusive<usize>,
) -> impl Strategy<Value = (Arm, Vec<f64>, Vec<f64>, Vec<f64>)> {
    arb_arm_links(links).prop_flat_map(|arm| {
        let n = arm.n();
        (
            Just(arm),
            prop::collection::vec(-3.1f64..3.1, n),
            prop::collection::vec(-3.0f64..3.0, n),
            prop::collection::vec(-5.0f64..5.0, n),
        )
    })
}

fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// Recursive Newton-Euler for the planar chain, written independently of `arm.rs`:
/// torques for `(q, q_dot, q_dd)` with a point mass `pad` at the tip. No gravity.
pub fn rnea(arm: &Arm, q: &[f64], qd: &[f64], qdd: &[f64], pad: f64) -> Vec<f64> {
    let p = &arm.params;
    let n = arm.n();
    let mut th = p.base_angle;
    let (mut w, mut al) = (0.0, 0.0);
    let mut a_joint = [0.0, 0.0];
    let mut acom = vec![[0.0; 2]; n];
    let mut alpha = vec![0.0; n];
    let mut rc = vec![[0.0; 2]; n];
    let mut rl = vec![[0.0; 2]; n];
    for k in 0..n {
        th += q[k];
        w += qd[k];
        al += qdd[k];
        let u = [th.cos(), th.sin()];
        let s = [-u[1], u[0]];
        let l = p.lengths[k];
        rc[k] = [0.5 * l * u[0], 0.5 * l * u[1]];
        rl[k] = [l * u[0], l * u[1]];
        acom[k] = [
            a_joint[0] + al * 0.5 * l * s[0] - w * w * rc[k][0],
            a_joint[1] + al * 0.5 * l * s[1] - w * w * rc[k][1],
        ];
        a_joint = [
            a_joint[0] + al * l * s[0] - w * w * rl[k][0],
            a_joint[1] + al * l * s[1] - w * w * rl[k][1],
        ];
        alpha[k] = al;
    }
    // Force and moment that link k+1 (or the pad) exerts back: start with the pad.
    let mut f_next = [pad * a_joint[0], pad * a_joint[1]];
    let mut n_next = 0.0;
    let mut tau = vec![0.0; n];
    for k in (0..n).rev() {
        let m = p.masses[k];
        let fm = [m * acom[k][0], m * acom[k][1]];
        let f = [fm[0] + f_next[0], fm[1] + f_next[1]];
        let nk = p.inertias[k] * alpha[k] + cross(rc[k], fm) + cross(rl[k], f_next) + n_next;
        tau[k] = nk;
        f_next = f;
        n_next = nk;
    }
    tau
}

use dualarm_core::spatial::{BodyParams, JointKind, JointParams, SpatialArm, SpatialParams};

/// A 7-joint spatial chain shaped like a Panda (hinges alternating about z and y), with a
/// slide joint, a fixed link between two jointed ones, a two-finger hand hanging off the last
/// link (off the chain: lumped into it), gravity, armature and a tilted base.
pub fn panda_like() -> SpatialArm {
    panda_like_at([0.3, -0.2, 0.1], [0.96, 0.0, 0.28, 0.0])
}

/// [`panda_like`] with its base at `base_pos`, `base_quat` (w, x, y, z; normalised here).
pub fn panda_like_at(base_pos: [f64; 3], base_quat: [f64; 4]) -> SpatialArm {
    let nq = base_quat.iter().map(|x| x * x).sum::<f64>().sqrt();
    let s2 = std::f64::consts::FRAC_1_SQRT_2;
    let mut bodies: Vec<BodyParams> = (0..8usize)
        .map(|i| BodyParams {
            name: format!("link{i}"),
            parent: i.checked_sub(1),
            pos: [0.02 * i as f64, 0.0, if i == 0 { 0.33 } else { 0.3 }],
            quat: match i % 3 {
                0 => [1.0, 0.0, 0.0, 0.0],
                1 => [s2, -s2, 0.0, 0.0],
                _ => [s2, 0.0, s2, 0.0],
            },
            mass: 3.0 - 0.3 * i as f64,
            ipos: [0.01, -0.03, 0.12],
            iquat: [0.9, 0.1, -0.3, 0.2],
            inertia: [0.02, 0.018, 0.007],
        })
        .collect();
    // principal axes tilted: a unit quaternion
    for b in &mut bodies {
        let n = b.iquat.iter().map(|x| x * x).sum::<f64>().sqrt();
        b.iquat = b.iquat.map(|x| x / n);
    }
    for (k, y) in [(0, 0.04), (1, -0.04)] {
        bodies.push(BodyParams {
            name: format!("finger{k}"),
            parent: Some(7),
            pos: [0.0, y, 0.1],
            quat: [s2, 0.0, 0.0, s2],
            mass: 0.1,
            ipos: [0.0, 0.0, 0.02],
            iquat: [1.0, 0.0, 0.0, 0.0],
            inertia: [1e-4, 2e-4, 3e-5],
        });
    }
    let jointed = [0usize, 1, 2, 4, 5, 6, 7]; // link3 is a fixed link
    let joints = jointed
        .iter()
        .enumerate()
        .map(|(j, &b)| JointParams {
            name: format!("joint{j}"),
            kind: if j == 3 {
                JointKind::Slide
            } else {
                JointKind::Hinge
            },
            body: b,
            axis: if j % 2 == 0 {
                [0.0, 0.0, 1.0]
            } else {
                [0.0, 0.6, 0.8]
            },
            anchor: [0.01, 0.0, -0.02 * j as f64],
            q0: 0.1 * j as f64,
            armature: 0.1,
            damping: 0.2,
            stiffness: 0.0,
            springref: 0.0,
        })
        .collect();
    SpatialArm::new(SpatialParams {
        source: "panda_like".into(),
        bodies,
        joints,
        hand_body: 7,
        hand_pos: [0.0, 0.0, 0.1],
        hand_quat: [s2, 0.0, 0.0, s2],
        gravity: [0.0, 0.0, -9.81],
        base_pos,
        base_quat: base_quat.map(|x| x / nq),
    })
    .unwrap()
}

/// Random joint positions (within +-1.5) and rates (+-2) from a seed.
pub fn spatial_state(seed: u64, n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut x = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = || {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((x >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let q = (0..n).map(|_| 1.5 * next()).collect();
    let qd = (0..n).map(|_| 2.0 * next()).collect();
    (q, qd)
}

use dualarm_core::spatial_object::Pose;
use dualarm_core::spatial_plant::{Compliance, Pad, SpatialScene, SpatialState};
use nalgebra::{Matrix3, UnitQuaternion, Vector3, Vector6};

/// Two arms facing each other across the y axis, a 1.2 kg box held between their hands in
/// the hands' own poses at `q` (the springs at rest there).
pub fn two_arm_scene(
    grasp: GraspType,
    damped: bool,
    gravity: bool,
) -> (SpatialScene, SpatialState) {
    let s2 = std::f64::consts::FRAC_1_SQRT_2;
    let arms = vec![
        panda_like_at([0.0, -0.55, 0.0], [s2, 0.0, 0.0, s2]),
        panda_like_at([0.0, 0.55, 0.0], [s2, 0.0, 0.0, -s2]),
    ];
    let q = vec![
        vec![0.2, 0.5, -0.3, 0.05, 0.4, -0.6, 0.3],
        vec![-0.2, 0.5, 0.3, 0.05, -0.4, -0.6, -0.3],
    ];
    scene_of(arms, q, grasp, damped, gravity)
}

/// Three arms at 120 degrees around the z axis, 0.55 m out, each facing the centre, a 1.2 kg
/// box held by their hands in the hands' own poses (the springs at rest there).
pub fn three_arm_scene(
    grasp: GraspType,
    damped: bool,
    gravity: bool,
) -> (SpatialScene, SpatialState) {
    let arms = (0..3)
        .map(|k| {
            let phi = -std::f64::consts::FRAC_PI_2 + 2.0 * std::f64::consts::PI * k as f64 / 3.0;
            let yaw = phi + std::f64::consts::PI;
            let (s, c) = (yaw / 2.0).sin_cos();
            panda_like_at([0.55 * phi.cos(), 0.55 * phi.sin(), 0.0], [c, 0.0, 0.0, s])
        })
        .collect();
    let q = vec![vec![0.1, 0.5, -0.1, 0.05, 0.2, -0.6, 0.1]; 3];
    scene_of(arms, q, grasp, damped, gravity)
}

/// The scene of `arms` at joint angles `q` holding the box (its centre between the hands).
fn scene_of(
    mut arms: Vec<SpatialArm>,
    q: Vec<Vec<f64>>,
    grasp: GraspType,
    damped: bool,
    gravity: bool,
) -> (SpatialScene, SpatialState) {
    let n = arms.len();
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
    let hands: Vec<(Vector3<f64>, Matrix3<f64>)> = (0..n)
        .map(|i| {
            let mut ws = arms[i].work();
            let mut t = arms[i].terms_buffer();
            arms[i].terms(&q[i], &[0.0; 7], &mut ws, &mut t).unwrap();
            (t.hand_pos, t.hand_rot)
        })
        .collect();
    let centre = hands.iter().fold(Vector3::zeros(), |s, h| s + h.0) / n as f64;
    let att = UnitQuaternion::from_scaled_axis(Vector3::new(0.1, -0.2, 0.3));
    let ro = att.to_rotation_matrix();
    let pads: Vec<Pad> = (0..n)
        .map(|i| Pad {
            pos: ro.transpose() * (hands[i].0 - centre),
            rot: ro.transpose().matrix() * hands[i].1,
            mass: 0.05,
            inertia: Matrix3::identity() * 2e-5,
        })
        .collect();
    let rot = if grasp == GraspType::Rigid { 1.0 } else { 0.0 };
    let d = if damped { 1.0 } else { 0.0 };
    let c = Compliance {
        k_lin: 5e3,
        d_lin: 20.0 * d,
        k_rot: 40.0 * rot,
        d_rot: 0.2 * rot * d,
    };
    let inertia = Matrix3::new(4e-3, 1e-4, 0.0, 1e-4, 6e-3, -2e-4, 0.0, -2e-4, 5e-3);
    let sc = SpatialScene::new(
        arms,
        1.2,
        inertia,
        grasp,
        &pads,
        vec![c; n],
        Vector3::from(g),
    )
    .unwrap();
    let state = SpatialState {
        qd: q.iter().map(|x| vec![0.0; x.len()]).collect(),
        q,
        pose: Pose { p: centre, q: att },
        twist: Vector6::zeros(),
    };
    (sc, state)
}

use dualarm_core::spatial_control::SpatialScenario;

/// The 3-D tests' RAC gains (a scenario's `controller`).
pub const RAC: &str = r#"{"type": "rac", "kp": 100, "kd": 20, "ki": 0, "kfp": 0.5, "kfi": 5,
                          "kdi": 10, "kappa": 1, "knull": 10, "knull_i": 0}"#;
/// The 3-D tests' impedance gains.
pub const IMPEDANCE: &str = r#"{"type": "impedance", "m_i": 1, "b_i": 60, "k_i": 900, "g": 1,
                                "m_o": 1, "b_o": 20, "k_o": 100, "kappa": 1, "b_null": 10}"#;

/// A 3-D scenario for `grasp` with `gains`, `duration` s long: the box lifted 10 cm and turned
/// 0.3 rad from `start` to `end` (s), the internal setpoint (10 N of compression; a rigid grasp
/// every component) ramped over `ramp` s.
pub fn spatial_scenario(
    grasp: GraspType,
    gains: &str,
    [duration, start, end, ramp]: [f64; 4],
) -> SpatialScenario {
    let setpoint = match grasp {
        GraspType::Point => "[10.0]",
        GraspType::Rigid => "[10.0, 1.0, -1.0, 0.05, 0.1, -0.1]",
    };
    let text = format!(
        r#"{{"duration": {duration}, "dt": 0.001,
            "trajectory": {{"lift": [0.0, 0.0, 0.1], "turn": [0.0, 0.0, 0.3],
                            "start": {start}, "end": {end}}},
            "internal": {{"setpoint": {setpoint}, "ramp": {ramp}}},
            "controller": {gains}}}"#
    );
    SpatialScenario::from_json(&text, "test").unwrap()
}
