//! The closed loop, one for every plant and both dimensions ([`closed_loop`]): a controller
//! in the loop of a [`Plant`], recorded in a trace (a planar [`Trace`], [`crate::trace`]; a
//! 3-D [`crate::spatial_run::SpatialTrace`]).
//!
//! Each period `k` (time `t_k = k dt`): the plant's measurement (state at `t_k`, sensor
//! forces with the torque of period `k - 1`), the controller's torque `tau_k`, held over
//! `[t_k, t_k+1)`, and the diagnostics are recorded as row `k`; then the plant steps. The run
//! stops early, the rows so far kept and the [`Stop`] said (planar: [`Trace::failure`]), when
//! the plant or the controller fails, a poll asks it to, or the run diverges (an object pose
//! error the grasp holds above [`DIVERGED_POSE_ERROR`] or a joint rate above
//! [`DIVERGED_JOINT_RATE`]).

use crate::control::{self, Controller};
use crate::error::Result;
use crate::geometry::GraspType;
use crate::grasp::initial_grasp;
use crate::model::Scenario;
use crate::signals::{Diagnosed, Diagnostics, Measured, Measurement, Plant, Record, Stop};
use crate::sim::ClosedChain;
use crate::sim_rigid::RigidChain;
use crate::trace::Trace;

/// Object pose error (m or rad, any component) beyond which a run counts as diverged.
pub const DIVERGED_POSE_ERROR: f64 = 0.5;
/// Joint rate (rad/s) beyond which a run counts as diverged.
pub const DIVERGED_JOINT_RATE: f64 = 100.0;

/// The rigid-grasp closed chain of `plant_model` (its grasp `rigid`) at its grasp by IK, at
/// rest, with the scenario's period and substeps (the rigid counterpart of
/// [`initial_plant_of`]).
pub fn initial_rigid_plant_of(
    s: &Scenario,
    plant_model: &crate::model::Model,
) -> Result<RigidChain> {
    let (q, qd, phi) = initial_state(plant_model)?;
    let mut plant = RigidChain::new(plant_model, s.dt, s.substeps)?;
    plant.reset(&q, &qd, phi, [0.0; 3])?;
    Ok(plant)
}

/// The grasp of `plant_model` by IK, at rest: stacked `q`, `q_dot = 0` and the object pose.
fn initial_state(plant_model: &crate::model::Model) -> Result<(Vec<f64>, Vec<f64>, [f64; 3])> {
    let (qs, phi) = initial_grasp(plant_model, &plant_model.grasp)?;
    let q: Vec<f64> = qs.concat();
    let qd = vec![0.0; q.len()];
    Ok((q, qd, phi))
}

/// A Rust closed chain of either grasp ([`ClosedChain`] for a point grasp, [`RigidChain`]
/// for a rigid one) beyond the loop's [`Plant`]: what open-loop use needs (the bindings'
/// `RustPlant`, the harness's L2).
pub trait ChainPlant: Plant + Send + Sync {
    /// Set the state (joint angles `q`, rad; rates `qd`, rad/s; object pose `phi` and rate
    /// `phi_dot`, world, m and rad); the rates are projected onto the constraints; time 0.
    fn reset(&mut self, q: &[f64], qd: &[f64], phi: [f64; 3], phi_dot: [f64; 3]) -> Result<()>;
    /// One control period under the stacked torques `tau` (N m, held), its error as the core's.
    fn advance(&mut self, tau: &[f64]) -> Result<()>;
    /// Total mechanical energy, J: kinetic (arms with pads, object) and the contact springs'.
    fn energy(&self) -> f64;
}

impl ChainPlant for ClosedChain {
    fn reset(&mut self, q: &[f64], qd: &[f64], phi: [f64; 3], phi_dot: [f64; 3]) -> Result<()> {
        ClosedChain::reset(self, q, qd, phi, phi_dot)
    }
    fn advance(&mut self, tau: &[f64]) -> Result<()> {
        ClosedChain::step(self, tau)
    }
    fn energy(&self) -> f64 {
        ClosedChain::energy(self)
    }
}

impl ChainPlant for RigidChain {
    fn reset(&mut self, q: &[f64], qd: &[f64], phi: [f64; 3], phi_dot: [f64; 3]) -> Result<()> {
        RigidChain::reset(self, q, qd, phi, phi_dot)
    }
    fn advance(&mut self, tau: &[f64]) -> Result<()> {
        RigidChain::step(self, tau)
    }
    fn energy(&self) -> f64 {
        RigidChain::energy(self)
    }
}

/// The Rust closed chain of `plant_model`'s grasp (the one dispatch on the grasp type), at
/// that model's grasp by IK, at rest, with the scenario's period and substeps.
pub fn initial_chain(
    s: &Scenario,
    plant_model: &crate::model::Model,
) -> Result<Box<dyn ChainPlant>> {
    Ok(match plant_model.object.grasp {
        GraspType::Rigid => Box::new(initial_rigid_plant_of(s, plant_model)?),
        GraspType::Point => Box::new(initial_plant_of(s, plant_model)?),
    })
}

/// The scenario's initial measurement on the closed chain: grasp by IK, at rest.
pub fn initial_plant(s: &Scenario) -> Result<ClosedChain> {
    initial_plant_of(s, &s.model)
}

/// The closed chain of the physical model `plant_model` (which may differ from the
/// controller's `s.model`: the harness's parameter sensitivities perturb the plant alone), at
/// the grasp of `plant_model` by IK, at rest, with the scenario's period and substeps.
pub fn initial_plant_of(s: &Scenario, plant_model: &crate::model::Model) -> Result<ClosedChain> {
    let (q, qd, phi) = initial_state(plant_model)?;
    let mut plant = ClosedChain::new(plant_model, s.dt, s.substeps)?;
    plant.reset(&q, &qd, phi, [0.0; 3])?;
    Ok(plant)
}

/// Run `controller` on `plant` for the scenario's duration; see the module docs.
pub fn run(s: &Scenario, plant: &mut dyn Plant, controller: &mut dyn Controller) -> Trace {
    run_for(s, s.steps(), plant, controller, &mut || false)
}

/// [`run`] for `steps` periods, asking `poll` every [`POLL_PERIODS`] periods whether to end
/// ([`Stop::Interrupted`]): the controller reset, then [`closed_loop`] into a planar
/// [`Trace`] (its stop, if any, recorded in it).
pub fn run_for(
    s: &Scenario,
    steps: usize,
    plant: &mut dyn Plant,
    controller: &mut dyn Controller,
    poll: &mut dyn FnMut() -> bool,
) -> Trace {
    let mut meas = Measurement::zeros(&s.model);
    let mut diag = Diagnostics::zeros(&s.model);
    let mut tau = vec![0.0; meas.q.len()];
    let mut trace = Trace::with_capacity(s, steps, &diag);
    controller.reset();
    let signals = (&mut meas, &mut diag, &mut tau[..]);
    if let Some(stop) = closed_loop(plant, controller, &mut trace, signals, steps, poll) {
        trace.stop(stop);
    }
    trace
}

/// Control periods between two calls of [`closed_loop`]'s `poll`.
pub const POLL_PERIODS: usize = 256;

/// The one closed loop, of either dimension and whatever the plant: for each of `periods`
/// control periods (each [`POLL_PERIODS`]-th first asking `poll` whether to end:
/// [`Stop::Interrupted`]) the plant's measurement, the controller's torques, one row into
/// `trace`, the divergence test on it ([`diverged`]), one plant period. The first stop ends
/// the run and is returned; the rows up to it stay in `trace`. A refused control step is
/// [`Stop::Controller`] at the measurement's time (no row for it). `signals`: the
/// measurement, diagnostics and torque buffers, sized for the plant and the controller.
pub fn closed_loop<M: Measured, D: Diagnosed>(
    plant: &mut dyn Plant<M>,
    controller: &mut dyn Controller<M, D>,
    trace: &mut dyn Record<M, D>,
    signals: (&mut M, &mut D, &mut [f64]),
    periods: usize,
    poll: &mut dyn FnMut() -> bool,
) -> Option<Stop> {
    let (meas, diag, tau) = signals;
    for period in 0..periods {
        if period % POLL_PERIODS == 0 && poll() {
            return Some(Stop::Interrupted);
        }
        if let Err(stop) = plant.measure(meas) {
            return Some(stop);
        }
        if let Err(e) = controller.step(meas, tau, diag) {
            return Some(Stop::Controller {
                t: meas.time(),
                message: e.to_string(),
            });
        }
        trace.push(&*plant, meas, tau, diag);
        if diverged(meas, diag) {
            return Some(Stop::Diverged { t: meas.time() });
        }
        if let Err(stop) = plant.step(tau) {
            return Some(stop);
        }
    }
    None
}

/// The divergence test on a recorded row: an object pose error beyond
/// [`DIVERGED_POSE_ERROR`] or a joint rate beyond [`DIVERGED_JOINT_RATE`].
pub fn diverged(meas: &impl Measured, diag: &impl Diagnosed) -> bool {
    diag.held_error()
        .iter()
        .any(|x| x.abs() > DIVERGED_POSE_ERROR)
        || meas.rates().iter().any(|x| x.abs() > DIVERGED_JOINT_RATE)
}

/// Run a scenario on the Rust closed-chain plant with the controller it names.
pub fn simulate(s: &Scenario) -> Result<Trace> {
    simulate_on(s, &s.model)
}

/// Run a scenario's controller (built on `s.model`) on the Rust closed-chain plant of another
/// physical model `plant_model` (see [`initial_plant_of`]); `simulate_on(s, &s.model)` is
/// [`simulate`].
pub fn simulate_on(s: &Scenario, plant_model: &crate::model::Model) -> Result<Trace> {
    let mut ctrl = control::from_scenario(s);
    simulate_with(s, plant_model, ctrl.as_mut())
}

/// Run `controller` (any [`Controller`], e.g. a user's through the bindings) on the Rust
/// closed-chain plant of `plant_model` (`sim::ClosedChain` for a point grasp,
/// `sim_rigid::RigidChain` for a rigid one), recorded as [`run`] records the scenario's own.
pub fn simulate_with(
    s: &Scenario,
    plant_model: &crate::model::Model,
    controller: &mut dyn Controller,
) -> Result<Trace> {
    let links = |m: &crate::model::Model| m.arms.iter().map(|a| a.n()).collect::<Vec<_>>();
    if links(plant_model) != links(&s.model) {
        let l = links(plant_model)
            .iter()
            .map(|n| n.to_string())
            .collect::<Vec<_>>();
        return Err(crate::Error::Model {
            file: plant_model.file.clone(),
            path: "arms".into(),
            value: format!("{} links", l.join(" + ")),
            reason: "the plant model must have as many arms and links as the controller's".into(),
        });
    }
    if plant_model.object.grasp != s.model.object.grasp {
        return Err(crate::Error::Model {
            file: plant_model.file.clone(),
            path: "object.grasp".into(),
            value: format!("{:?}", plant_model.object.grasp),
            reason: "the plant model must have the controller's grasp type".into(),
        });
    }
    let mut plant = initial_chain(s, plant_model)?;
    Ok(run(s, plant.as_mut(), controller))
}
