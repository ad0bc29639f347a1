//! Controller output against a direct, dense evaluation of eqs. (12) and (17) written here
//! independently (nalgebra, finite differences for grad w, H_w and Z_dot), for random states;
//! and the controllers' handling of bad input.

use dualarm_core::arm::Arm;
use dualarm_core::control;
use dualarm_core::error::Error;
use dualarm_core::grasp::initial_grasp;
use dualarm_core::model::{ControllerParams, Scenario};
use dualarm_core::signals::{Diagnostics, Measurement};
use nalgebra::{DMatrix, DVector};

fn scenario(name: &str) -> Scenario {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(name);
    Scenario::load(p).unwrap()
}

/// Deterministic pseudo-random numbers in [-1, 1).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

fn random_measurement(s: &Scenario, rng: &mut Lcg) -> Measurement {
    let (qs, phi) = initial_grasp(&s.model, &s.model.grasp).unwrap();
    let mut m = Measurement::zeros(&s.model);
    for (k, q) in qs[0].iter().chain(qs[1].iter()).enumerate() {
        m.q[k] = q + 0.2 * rng.next();
        m.qd[k] = 0.5 * rng.next();
    }
    for c in 0..3 {
        m.pose[c] = phi[c] + 0.01 * rng.next();
        m.twist[c] = 0.05 * rng.next();
    }
    for f in m.f.iter_mut() {
        *f = 8.0 * rng.next();
    }
    m.t = 0.7;
    m
}

struct Dense {
    j: DMatrix<f64>,
    jd: DMatrix<f64>,
    mm: DMatrix<f64>,
    h: DVector<f64>,
    jpinv: DMatrix<f64>,
    nzn: DMatrix<f64>,
    z: DMatrix<f64>,
    zdot: DMatrix<f64>,
    grad: DVector<f64>,
    hess: DMatrix<f64>,
    p: DVector<f64>,
}

fn z_eq9(j: &DMatrix<f64>) -> DVector<f64> {
    // Z = [J_3^T adj(J_m)^T | -det(J_m)] for m = 2, n = 3
    let (a, b, c, d) = (j[(0, 0)], j[(0, 1)], j[(1, 0)], j[(1, 1)]);
    let adj = DMatrix::from_row_slice(2, 2, &[d, -b, -c, a]);
    let j3 = DVector::from_vec(vec![j[(0, 2)], j[(1, 2)]]);
    let first = adj * j3; // (J_3^T adj^T)^T = adj J_3
    DVector::from_vec(vec![first[0], first[1], -(a * d - b * c)])
}

fn dense(s: &Scenario, meas: &Measurement) -> Dense {
    let pad = s.model.contact.pad_mass;
    let mut out = Dense {
        j: DMatrix::zeros(4, 6),
        jd: DMatrix::zeros(4, 6),
        mm: DMatrix::zeros(6, 6),
        h: DVector::zeros(6),
        jpinv: DMatrix::zeros(6, 4),
        nzn: DMatrix::zeros(6, 2),
        z: DMatrix::zeros(2, 6),
        zdot: DMatrix::zeros(2, 6),
        grad: DVector::zeros(6),
        hess: DMatrix::zeros(6, 6),
        p: DVector::zeros(4),
    };
    let eps = 1e-6;
    for i in 0..2 {
        let arm = Arm::new(s.model.arms[i].clone());
        let q: Vec<f64> = meas.q[3 * i..3 * i + 3].to_vec();
        let qd: Vec<f64> = meas.qd[3 * i..3 * i + 3].to_vec();
        let jac = |q: &[f64]| {
            let mut j = DMatrix::zeros(2, 3);
            arm.jacobian_into(q, &mut j);
            j
        };
        let j = jac(&q);
        let qp: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a + eps * b).collect();
        let qm: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a - eps * b).collect();
        let jd = (jac(&qp) - jac(&qm)) / (2.0 * eps);
        let mut mm = DMatrix::zeros(3, 3);
        arm.mass_matrix_into(&q, pad, &mut mm);
        let mut h = vec![0.0; 3];
        arm.bias_into(&q, &qd, pad, &mut h);
        let z = z_eq9(&j);
        let zdot = (z_eq9(&jac(&qp)) - z_eq9(&jac(&qm))) / (2.0 * eps);
        let w = |q: &[f64]| {
            let j = jac(q);
            (&j * j.transpose()).determinant().sqrt()
        };
        let gradf = |q: &[f64]| {
            DVector::from_fn(3, |k, _| {
                let mut a = q.to_vec();
                let mut b = q.to_vec();
                a[k] += 1e-6;
                b[k] -= 1e-6;
                (w(&a) - w(&b)) / 2e-6
            })
        };
        let grad = gradf(&q);
        let hess = DMatrix::from_fn(3, 3, |r, k| {
            let mut a = q.clone();
            let mut b = q.clone();
            a[k] += 1e-4;
            b[k] -= 1e-4;
            (gradf(&a)[r] - gradf(&b)[r]) / 2e-4
        });
        let o = 3 * i;
        out.j.view_mut((2 * i, o), (2, 3)).copy_from(&j);
        out.jd.view_mut((2 * i, o), (2, 3)).copy_from(&jd);
        out.mm.view_mut((o, o), (3, 3)).copy_from(&mm);
        out.h.rows_mut(o, 3).copy_from(&DVector::from_vec(h));
        out.jpinv
            .view_mut((o, 2 * i), (3, 2))
            .copy_from(&j.clone().pseudo_inverse(1e-12).unwrap());
        // r = 1: N (Z N)^-1 = Z^T / |Z|^2 (N = Z^T / |Z| up to sign)
        out.nzn
            .view_mut((o, i), (3, 1))
            .copy_from(&(&z / z.norm_squared()));
        out.z.view_mut((i, o), (1, 3)).copy_from(&z.transpose());
        out.zdot
            .view_mut((i, o), (1, 3))
            .copy_from(&zdot.transpose());
        out.grad.rows_mut(o, 3).copy_from(&grad);
        out.hess.view_mut((o, o), (3, 3)).copy_from(&hess);
        let tip = arm.tip(&q);
        out.p[2 * i] = tip[0];
        out.p[2 * i + 1] = tip[1];
    }
    out
}

fn object_mats(s: &Scenario, th: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let a = s.model.object.half_length;
    let (sn, c) = th.sin_cos();
    let r1 = [-a * c, -a * sn];
    let r2 = [a * c, a * sn];
    let w = DMatrix::from_row_slice(
        3,
        4,
        &[1., 0., 1., 0., 0., 1., 0., 1., -r1[1], r1[0], -r2[1], r2[0]],
    );
    let b = DMatrix::from_column_slice(4, 1, &[c, sn, -c, -sn]);
    (w, b)
}

#[test]
fn rac_equals_direct_eq12() {
    let s = scenario("paper_rac.json");
    let ControllerParams::Rac(g) = s.controller.clone() else {
        panic!()
    };
    let mut rng = Lcg(7);
    for _ in 0..5 {
        let meas = random_measurement(&s, &mut rng);
        let mut ctrl = control::from_scenario(&s);
        let mut tau = vec![0.0; 6];
        let mut diag = Diagnostics::zeros(&s.model);
        ctrl.step(&meas, &mut tau, &mut diag).unwrap();

        let d = dense(&s, &meas);
        let (w, b) = object_mats(&s, meas.pose[2]);
        let wpinv = w.transpose() * (&w * w.transpose()).try_inverse().unwrap();
        let jo = w.transpose();
        let wd = meas.twist[2];
        let a = s.model.object.half_length;
        let (sn, c) = meas.pose[2].sin_cos();
        let jod = DMatrix::from_row_slice(
            4,
            3,
            &[
                0.,
                0.,
                wd * a * c,
                0.,
                0.,
                wd * a * sn,
                0.,
                0.,
                -wd * a * c,
                0.,
                0.,
                -wd * a * sn,
            ],
        );
        let f = DVector::from_column_slice(&meas.f);
        let qd = DVector::from_column_slice(&meas.qd);
        let vi = ((b.transpose() * &b).try_inverse().unwrap() * b.transpose() * &f)[0];
        let rf = s.object_trajectory().eval(meas.t);
        let vid = 10.0;
        let dt = s.dt;
        let ef = vid - vi;
        let fterm = &b * (vid + g.kfp * ef + g.kfi * ef * dt);
        let phi = DVector::from_column_slice(&meas.pose);
        let e = DVector::from_column_slice(&rf.pose) - &phi;
        let phid_tip = (&w * w.transpose()).try_inverse().unwrap() * &w * &d.j * &qd;
        let edot = DVector::from_column_slice(&rf.vel) - phid_tip;
        let acc = DVector::from_column_slice(&rf.acc) + g.kd * edot + g.kp * &e + g.ki * &e * dt;
        let pb = &b * (b.transpose() * &b).try_inverse().unwrap() * b.transpose();
        let task = &jo * acc + &jod * DVector::from_column_slice(&meas.twist)
            - &d.jd * &qd
            - g.kdi * pb * &d.j * &qd;
        let ndot = &d.z * &qd;
        let ndot_d = g.kappa * &d.z * &d.grad;
        let ndd_d = g.kappa * (&d.zdot * &d.grad + &d.z * &d.hess * &qd);
        let en = &ndot_d - &ndot;
        let null = ndd_d + g.knull * &en + g.knull_i * &en * dt - &d.zdot * &qd;
        let io = DMatrix::from_diagonal(&DVector::from_vec(vec![
            s.model.object.mass,
            s.model.object.mass,
            s.model.object.inertia,
        ]));
        let load = &wpinv * (io * DVector::from_column_slice(&rf.acc));
        let expected = d.j.transpose() * fterm
            + &d.mm * (&d.jpinv * task + &d.nzn * null)
            + &d.h
            + d.j.transpose() * load;
        for k in 0..6 {
            assert!(
                (tau[k] - expected[k]).abs() < 1e-5 * (1.0 + expected[k].abs()),
                "joint {k}: {} vs {}",
                tau[k],
                expected[k]
            );
        }
        assert!((diag.v_i[0] - vi).abs() < 1e-12);
        for k in 0..2 {
            assert!((diag.n_dot[k] - ndot[k]).abs() < 1e-9);
            assert!((diag.n_dot_d[k] - ndot_d[k]).abs() < 1e-6 * (1.0 + ndot_d[k].abs()));
        }
    }
}

#[test]
fn impedance_equals_direct_eq17() {
    let s = scenario("paper_impedance.json");
    let ControllerParams::Impedance(g) = s.controller.clone() else {
        panic!()
    };
    let mut rng = Lcg(11);
    for _ in 0..5 {
        let meas = random_measurement(&s, &mut rng);
        let mut ctrl = control::from_scenario(&s);
        let mut tau = vec![0.0; 6];
        let mut diag = Diagnostics::zeros(&s.model);
        ctrl.step(&meas, &mut tau, &mut diag).unwrap();

        let d = dense(&s, &meas);
        let (w, b) = object_mats(&s, meas.pose[2]);
        let bperp = w.transpose().qr().q(); // orthonormal basis of range(W^T)
        let f = DVector::from_column_slice(&meas.f);
        let qd = DVector::from_column_slice(&meas.qd);
        let fi = ((b.transpose() * &b).try_inverse().unwrap() * b.transpose() * &f)[0];
        let fid = 10.0;
        let rf = s.object_trajectory().eval(meas.t);
        // desired contact points pushed in by f_Id / K, and their derivatives (finite differences)
        let traj = s.object_trajectory();
        let pd_at = |t: f64| {
            let r = traj.eval(t);
            let ell = s.model.object.half_length - fid / s.model.contact.k_stiff;
            let (sn, c) = r.pose[2].sin_cos();
            DVector::from_vec(vec![
                r.pose[0] - ell * c,
                r.pose[1] - ell * sn,
                r.pose[0] + ell * c,
                r.pose[1] + ell * sn,
            ])
        };
        let hh = 1e-4;
        let pd = pd_at(meas.t);
        let pdd = (pd_at(meas.t + hh) - pd_at(meas.t - hh)) / (2.0 * hh);
        let pddd = (pd_at(meas.t + hh) - 2.0 * &pd + pd_at(meas.t - hh)) / (hh * hh);
        let ep = &pd - &d.p;
        let epd = &pdd - &d.j * &qd;
        let ei = (b.transpose() * &ep)[0];
        let eid = (b.transpose() * &epd)[0];
        let eo = bperp.transpose() * &ep;
        let eod = bperp.transpose() * &epd;
        let proj = &b * (b.transpose() * &b).try_inverse().unwrap();
        let internal =
            &proj * ((b.transpose() * &pddd)[0] + (g.b_i * eid + g.k_i * ei + (fid - fi)) / g.m_i);
        let ortho = &bperp * (bperp.transpose() * &pddd + (g.b_o * eod + g.k_o * eo) / g.m_o);
        let task = internal + ortho - &d.jd * &qd;
        let en = g.kappa * &d.z * &d.grad - &d.z * &qd;
        let ndd_d = g.kappa * (&d.zdot * &d.grad + &d.z * &d.hess * &qd);
        let null = ndd_d + g.b_null / g.m_null * en - &d.zdot * &qd;
        let expected = &d.mm * (&d.jpinv * task + &d.nzn * null) + &d.h + d.j.transpose() * &f;
        let _ = rf;
        for k in 0..6 {
            assert!(
                (tau[k] - expected[k]).abs() < 1e-4 * (1.0 + expected[k].abs()),
                "joint {k}: {} vs {}",
                tau[k],
                expected[k]
            );
        }
    }
}

#[test]
fn nan_measurement_is_an_error_not_torques() {
    for name in ["paper_rac.json", "paper_impedance.json"] {
        let s = scenario(name);
        let mut rng = Lcg(3);
        let mut meas = random_measurement(&s, &mut rng);
        let mut ctrl = control::from_scenario(&s);
        let mut tau = vec![7.0; 6];
        let mut diag = Diagnostics::zeros(&s.model);
        meas.qd[4] = f64::NAN;
        match ctrl.step(&meas, &mut tau, &mut diag) {
            Err(Error::NonFinite { what, index }) => {
                assert_eq!(what, "measurement.qd");
                assert_eq!(index, 4);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(tau, vec![7.0; 6], "tau must be left unchanged");
        meas.qd[4] = 0.0;
        meas.f[1] = f64::INFINITY;
        assert!(matches!(
            ctrl.step(&meas, &mut tau, &mut diag),
            Err(Error::NonFinite { .. })
        ));
        meas.f[1] = 0.0;
        meas.q.pop();
        assert!(matches!(
            ctrl.step(&meas, &mut tau, &mut diag),
            Err(Error::Dimension {
                expected: 6,
                got: 5,
                ..
            })
        ));
    }
}

#[test]
fn singular_configuration_uses_fallback_and_stays_finite() {
    for name in ["paper_rac.json", "paper_impedance.json"] {
        let s = scenario(name);
        let mut meas = Measurement::zeros(&s.model);
        // Arm 1 fully stretched (all links aligned), arm 2 at the grasp.
        let (qs, phi) = initial_grasp(&s.model, &s.model.grasp).unwrap();
        meas.q[..3].copy_from_slice(&[1.0, 0.0, 0.0]);
        meas.q[3..].copy_from_slice(&qs[1]);
        meas.qd = vec![0.3, -0.2, 0.1, 0.0, 0.0, 0.0];
        meas.pose = phi;
        meas.f = vec![5.0, 0.0, -5.0, 0.0];
        let mut ctrl = control::from_scenario(&s);
        let mut tau = vec![0.0; 6];
        let mut diag = Diagnostics::zeros(&s.model);
        ctrl.step(&meas, &mut tau, &mut diag).unwrap();
        assert_eq!(diag.fallback, [true, false]);
        assert!(tau.iter().all(|x| x.is_finite()), "{tau:?}");
        assert!(diag
            .n_dot
            .iter()
            .chain(diag.n_dot_d.iter())
            .all(|x| x.is_finite()));
    }
}

#[test]
fn reset_clears_integrators() {
    let s = scenario("paper_rac.json");
    let mut rng = Lcg(5);
    let meas = random_measurement(&s, &mut rng);
    let mut ctrl = control::from_scenario(&s);
    let mut diag = Diagnostics::zeros(&s.model);
    let (mut a, mut b) = (vec![0.0; 6], vec![0.0; 6]);
    ctrl.step(&meas, &mut a, &mut diag).unwrap();
    ctrl.step(&meas, &mut b, &mut diag).unwrap();
    assert_ne!(a, b, "integrators should act on a repeated step");
    ctrl.reset();
    ctrl.step(&meas, &mut b, &mut diag).unwrap();
    assert_eq!(a, b);
}

/// A refused step leaves the controller as it was: after a measurement that overflows the
/// torques (finite, huge forces) or one beyond the plausibility bounds, the next valid step
/// equals a fresh controller's to the bit.
#[test]
fn refused_steps_leave_the_controller_untouched() {
    for name in ["paper_rac.json", "paper_impedance.json"] {
        let s = scenario(name);
        let mut rng = Lcg(7);
        let good = random_measurement(&s, &mut rng);
        let n = good.q.len();
        let mut fresh = control::from_scenario(&s);
        let mut used = control::from_scenario(&s);
        let (mut t1, mut t2) = (vec![0.0; n], vec![0.0; n]);
        let mut d = Diagnostics::zeros(&s.model);
        let mut huge = good.clone();
        huge.f.iter_mut().for_each(|f| *f = 1e300); // finite, overflows the torques
        let mut glitch = good.clone();
        glitch.pose[0] = 1e6; // a 1e6 m sensor glitch
        for bad in [&huge, &glitch] {
            let err = used.step(bad, &mut t2, &mut d).unwrap_err();
            assert!(
                matches!(err, Error::NonFinite { .. } | Error::OutOfRange { .. }),
                "{name}: {err}"
            );
        }
        fresh.step(&good, &mut t1, &mut d).unwrap();
        used.step(&good, &mut t2, &mut d).unwrap();
        assert_eq!(t1, t2, "{name}: state changed by refused steps");
    }
}

/// The observer records exactly what each controller records, bit for bit, along a whole
/// closed-loop run on the Rust plant (its diagnostics are what a user's controller's traces
/// carry, and the checks compare them with the built-in controllers').
#[test]
fn observer_diagnostics_equal_the_controllers_own_along_a_run() {
    use dualarm_core::run::initial_plant;
    use dualarm_core::signals::Plant;
    for name in ["paper_rac.json", "paper_impedance.json"] {
        let s = scenario(name);
        let mut plant = initial_plant(&s).unwrap();
        let mut ctrl = control::from_scenario(&s);
        let mut obs = control::Observer::new(&s);
        let mut meas = Measurement::zeros(&s.model);
        let (mut dc, mut dobs) = (Diagnostics::zeros(&s.model), Diagnostics::zeros(&s.model));
        let mut tau = vec![0.0; meas.q.len()];
        for k in 0..1500 {
            Plant::measure(&mut plant, &mut meas).unwrap();
            ctrl.step(&meas, &mut tau, &mut dc).unwrap();
            obs.observe(&meas, &mut dobs).unwrap();
            assert_eq!(dc, dobs, "{name}: row {k}");
            Plant::step(&mut plant, &tau).unwrap();
        }
        // a non-finite measurement is refused and leaves the diagnostics as they were
        meas.f[0] = f64::NAN;
        let before = dobs.clone();
        assert!(obs.observe(&meas, &mut dobs).is_err());
        assert_eq!(before, dobs);
    }
}

#[test]
fn one_model_is_shared_not_copied() {
    // the scenario's model is built once: the controller's arms and object point at the very
    // parameters the model holds (Arc), as do two controllers built from the same scenario
    use std::sync::Arc;
    let s = dualarm_core::model::Scenario::load(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/paper_rac.json"),
    )
    .unwrap();
    let g = match &s.controller {
        dualarm_core::model::ControllerParams::Rac(g) => g.clone(),
        _ => unreachable!(),
    };
    let (a, b) = (
        dualarm_core::control::Rac::new(&s, g.clone()),
        dualarm_core::control::Rac::new(&s, g),
    );
    for i in 0..2 {
        assert!(Arc::ptr_eq(&a.kin.arms[i].params, &s.model.arms[i]));
        assert!(Arc::ptr_eq(&a.kin.arms[i].params, &b.kin.arms[i].params));
    }
    assert!(Arc::ptr_eq(&a.kin.obj.params, &s.model.object));
    // a scenario derived from it (the kappa = 0 twin) shares the model too
    let s2 = s.with_kappa(0.0);
    assert!(Arc::ptr_eq(&s.model, &s2.model));
}
