//! [`External`]: a controller whose torques come from outside the core, observed by the core.
//! A source that rebuilds the measurement from the protocol's flat vectors and steps the
//! built-in controller must reproduce the built-in run bit for bit, in the plane and in 3-D
//! (the vectors carry everything, in the documented order); a source's failed reset fails the
//! first step; a refused step leaves the torques and the diagnostics as they were.

mod common;

use dualarm_core::control;
use dualarm_core::error::{Error, Result};
use dualarm_core::external::{External, Flat, TorqueSource};
use dualarm_core::geometry::GraspType;
use dualarm_core::model::Scenario;
use dualarm_core::run::{simulate, simulate_with};
use dualarm_core::signals::{Controller, Diagnostics, Measurement};
use dualarm_core::spatial_control::{
    controller, SpatialController, SpatialDiagnostics, SpatialMeasurement, SpatialObserver,
    SpatialScenario,
};
use dualarm_core::spatial_object::Pose;
use dualarm_core::spatial_plant::SpatialPlant;
use dualarm_core::spatial_run::run;
use nalgebra::{Quaternion, UnitQuaternion, Vector3, Vector6};

fn scenario(name: &str) -> Scenario {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(name);
    Scenario::load(p).unwrap()
}

/// The built-in planar controller behind the protocol: `x = [q, phi]`, `v = [q_dot, phi_dot]`.
struct Planar {
    inner: Box<dyn Controller + Send + Sync>,
    meas: Measurement,
    diag: Diagnostics,
}

impl TorqueSource for Planar {
    fn reset(&mut self) -> Option<String> {
        self.inner.reset();
        None
    }

    fn step(&mut self, t: f64, x: &[f64], v: &[f64], f: &[f64], tau: &mut [f64]) -> Result<()> {
        let n = self.meas.q.len();
        let m = &mut self.meas;
        m.t = t;
        m.q.copy_from_slice(&x[..n]);
        m.pose.copy_from_slice(&x[n..]);
        m.qd.copy_from_slice(&v[..n]);
        m.twist.copy_from_slice(&v[n..]);
        m.f.copy_from_slice(f);
        self.inner.step(&self.meas, tau, &mut self.diag)
    }
}

#[test]
fn a_planar_source_of_the_built_in_controller_runs_as_it_to_the_bit() {
    for name in [
        "paper_rac.json",
        "paper_impedance.json",
        "paper_rigid_rac.json",
    ] {
        let s = scenario(name);
        let want = simulate(&s).unwrap();
        let n = s.model.arms[0].n() + s.model.arms[1].n();
        let src = Planar {
            inner: control::from_scenario(&s),
            meas: Measurement::zeros(&s.model),
            diag: Diagnostics::zeros(&s.model),
        };
        let mut ext = External::new::<Measurement>(control::Observer::new(&s), src, n, s.dt);
        let got = simulate_with(&s, &s.model, &mut ext).unwrap();
        assert!(want.len > 1000 && want.stop.is_none(), "{name}");
        assert_eq!(got, want, "{name}");
    }
}

/// The built-in 3-D controller behind the protocol: `x = [q, p, quat]`, `v = [q_dot, v, w]`.
struct Spatial(Box<dyn SpatialController + Send + Sync>, SpatialDiagnostics);

impl TorqueSource for Spatial {
    fn reset(&mut self) -> Option<String> {
        self.0.reset();
        None
    }

    fn step(&mut self, t: f64, x: &[f64], v: &[f64], f: &[f64], tau: &mut [f64]) -> Result<()> {
        let n = tau.len();
        let q = Quaternion::new(x[n + 3], x[n + 4], x[n + 5], x[n + 6]);
        let meas = SpatialMeasurement {
            t,
            q: x[..n].to_vec(),
            qd: v[..n].to_vec(),
            pose: Pose {
                p: Vector3::new(x[n], x[n + 1], x[n + 2]),
                q: UnitQuaternion::new_unchecked(q),
            },
            twist: Vector6::from_column_slice(&v[n..]),
            f: f.to_vec(),
        };
        self.0.step(&meas, tau, &mut self.1)
    }
}

fn spatial_scenario(grasp: GraspType) -> SpatialScenario {
    common::spatial_scenario(grasp, common::RAC, [1.0, 0.2, 0.8, 0.2])
}

#[test]
fn a_spatial_source_of_the_built_in_controller_runs_as_it_to_the_bit() {
    for grasp in [GraspType::Rigid, GraspType::Point] {
        let (sc, st) = common::two_arm_scene(grasp, true, true);
        let s = spatial_scenario(grasp);
        let mut built_in = controller(&sc, &s, st.pose).unwrap();
        let want = run(
            &mut SpatialPlant::new(sc.clone(), &st).unwrap(),
            built_in.as_mut(),
            1000,
            2,
        )
        .unwrap();
        let inner = controller(&sc, &s, st.pose).unwrap();
        let diag = SpatialDiagnostics::zeros(inner.kinematics());
        let obs = SpatialObserver::new(&sc, &s, st.pose).unwrap();
        let n = obs.kin.n_total();
        let mut ext = External::new::<SpatialMeasurement>(obs, Spatial(inner, diag), n, s.dt);
        let got = run(&mut SpatialPlant::new(sc, &st).unwrap(), &mut ext, 1000, 2).unwrap();
        assert_eq!(want.rows, 1000);
        assert_eq!(got, want, "{grasp:?}");
    }
}

/// A source whose reset fails, or whose step refuses after writing part of `tau`.
struct Faulty {
    reset: Option<String>,
}

impl TorqueSource for Faulty {
    fn reset(&mut self) -> Option<String> {
        self.reset.clone()
    }

    fn step(&mut self, _: f64, _: &[f64], _: &[f64], _: &[f64], _: &mut [f64]) -> Result<()> {
        Err(Error::External {
            reason: "refused".into(),
        })
    }
}

#[test]
fn a_failed_reset_fails_the_first_step_and_a_refusal_changes_nothing() {
    let s = scenario("paper_rac.json");
    let n = s.model.arms[0].n() + s.model.arms[1].n();
    let obs = control::Observer::new(&s);
    let src = Faulty {
        reset: Some("reset raised".into()),
    };
    let mut ext = External::new::<Measurement>(obs, src, n, s.dt);
    let mut meas = Measurement::zeros(&s.model);
    meas.pose = [0.1, 0.2, 0.3];
    let (mut tau, mut diag) = (vec![7.0; n], Diagnostics::zeros(&s.model));
    Controller::reset(&mut ext);
    let e = ext.step(&meas, &mut tau, &mut diag).unwrap_err();
    assert!(e.to_string().contains("reset raised"), "{e}");
    ext.source.reset = None;
    Controller::reset(&mut ext);
    let before = diag.clone();
    let e = ext.step(&meas, &mut tau, &mut diag).unwrap_err();
    assert!(e.to_string().contains("refused"), "{e}");
    assert_eq!((tau, diag), (vec![7.0; n], before));
    // the protocol's sizes: the pose and twist in the plane and in space
    assert_eq!((Measurement::POSE, Measurement::TWIST), (3, 3));
    assert_eq!(
        (SpatialMeasurement::POSE, SpatialMeasurement::TWIST),
        (7, 6)
    );
}
