//! The initial grasp: inverse kinematics of each arm for the object pose the model names, and
//! the joint angles of every arm that holds it (point grasp: the tips on the contact points,
//! pushed in by `delta_0`).
//!
//! The IK rule (docs/equations.md, "The reference scenario"): each tip is placed on its contact
//! point pushed inward by `delta_0`; the world angles of links 3..n are given
//! (`grasp.tail_angles`, for the paper "last links horizontal"), which fixes the wrist; the
//! first two links reach the wrist with the elbow sign `grasp.elbow` (the sign of `q_2`).

use crate::arm::Arm;
use crate::error::{Error, Result};
use crate::model::{GraspParams, Model};
use crate::object::Object;
use crate::trajectory::wrap;

/// Analytic planar IK of one arm for a tip position, with the world angles of links 3..n given
/// and the elbow sign. Returns `q` (n) or [`Error::Unreachable`].
pub fn arm_ik(
    arm: &Arm,
    arm_index: usize,
    tip: [f64; 2],
    tail_angles: &[f64],
    elbow: f64,
) -> Result<Vec<f64>> {
    let p = &arm.params;
    let n = arm.n();
    let mut wrist = tip;
    for (k, th) in tail_angles.iter().enumerate() {
        let l = p.lengths[k + 2];
        wrist[0] -= l * th.cos();
        wrist[1] -= l * th.sin();
    }
    let (l1, l2) = (p.lengths[0], p.lengths[1]);
    let d = [wrist[0] - p.base[0], wrist[1] - p.base[1]];
    let dist = (d[0] * d[0] + d[1] * d[1]).sqrt();
    let (rmin, rmax) = ((l1 - l2).abs(), l1 + l2);
    if !(dist > rmin && dist < rmax) {
        return Err(Error::Unreachable {
            arm: arm_index,
            distance: dist,
            reach_min: rmin,
            reach_max: rmax,
        });
    }
    let c2 = ((dist * dist - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)).clamp(-1.0, 1.0);
    let q2 = elbow * c2.acos();
    let q1 = d[1].atan2(d[0]) - (l2 * q2.sin()).atan2(l1 + l2 * q2.cos()) - p.base_angle;
    let mut q = vec![0.0; n];
    q[0] = wrap(q1);
    q[1] = q2;
    let mut prev = p.base_angle + q1 + q2;
    for (k, th) in tail_angles.iter().enumerate() {
        q[k + 2] = wrap(th - prev);
        prev = *th;
    }
    Ok(q)
}

/// Initial grasp: joint angles of every arm (in model order) and the object pose `phi_0`. Each
/// tip sits on its contact point pushed inward by `delta_0` (so each contact carries
/// `K_stiff delta_0`).
pub fn initial_grasp(model: &Model, grasp: &GraspParams) -> Result<(Vec<Vec<f64>>, [f64; 3])> {
    let obj = Object::new(model.object.clone());
    let qs = (0..model.arms.len())
        .map(|i| {
            let arm = Arm::new(model.arms[i].clone());
            let tip = obj.contact_point(i, &grasp.object_pose, grasp.delta_0);
            arm_ik(&arm, i, tip, &grasp.tail_angles[i], grasp.elbow[i])
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((qs, grasp.object_pose))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn ik_round_trip_and_unreachable() {
        let model =
            Model::from_json_str(include_str!("../../models/paper.json"), "paper.json").unwrap();
        let (qs, phi) = initial_grasp(&model, &model.grasp).unwrap();
        let obj = Object::new(model.object.clone());
        for i in 0..2 {
            let pt = obj.contact_point(i, &phi, model.grasp.delta_0);
            let arm = Arm::new(model.arms[i].clone());
            let tip = arm.tip(&qs[i]);
            assert_abs_diff_eq!(tip[0], pt[0], epsilon = 1e-14);
            assert_abs_diff_eq!(tip[1], pt[1], epsilon = 1e-14);
            assert_abs_diff_eq!(
                wrap(tip[2] - model.grasp.tail_angles[i][0]),
                0.0,
                epsilon = 1e-14
            );
        }
        // docs/equations.md: q2 = +1.62 rad at the start, w = 0.096.
        assert_abs_diff_eq!(qs[0][1], 1.62, epsilon = 0.005);
        let arm = Arm::new(model.arms[0].clone());
        assert_abs_diff_eq!(arm.manipulability(&qs[0]), 0.096, epsilon = 0.001);
        let mut far = model.grasp.clone();
        far.object_pose = [0.0, 1.5, 0.0];
        match initial_grasp(&model, &far) {
            Err(Error::Unreachable { arm: 0, .. }) => {}
            other => panic!("{other:?}"),
        }
    }
}
