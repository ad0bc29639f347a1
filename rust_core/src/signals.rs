//! The values that pass between a plant and a controller, and the plant's side of the loop:
//! each control period the plant gives a [`Measurement`], the controller returns the torques
//! and fills [`Diagnostics`]; a [`Plant`] is whatever the controller drives (the closed-chain
//! simulator, MuJoCo through the bindings, hardware). Neither the simulator nor the
//! controllers depend on each other: both depend on this module.

use crate::error::{check_finite, Result};
use crate::geometry::Dim;
use nalgebra::Vector6;

use crate::model::Model;
use crate::spatial_object::Pose;

/// What a controller sees each period, whichever plant (docs/equations.md "Measurement"), in
/// the plane ([`Measurement`]: `P`, `V` = `[f64; 3]`) or in space ([`SpatialMeasurement`]: the
/// object frame's [`Pose`] and twist): one record, one name per quantity (world frame, SI).
#[derive(Debug, Clone, PartialEq)]
pub struct MeasurementOf<P, V> {
    /// Time, s.
    pub t: f64,
    /// Joint angles of arm 1 then arm 2, rad (m: slides) (`n_1 + n_2`).
    pub q: Vec<f64>,
    /// Joint rates, rad/s (m/s: slides) (`n_1 + n_2`).
    pub qd: Vec<f64>,
    /// Object pose: planar `(x, y, theta)`, m, rad (the trace's `phi`); 3-D the object
    /// frame's position and attitude (`pos`, `quat`).
    pub pose: P,
    /// Object velocity: planar `(x_dot, y_dot, theta_dot)`, m/s, rad/s (`phi_dot`); 3-D the
    /// object frame's twist `[v; omega]`, `v` of its origin (`twist`).
    pub twist: V,
    /// `F`, the force (and moment) each hand applies on the object, world frame, N (N m), as
    /// a wrist sensor reads it at this state with the previous torque: planar `2m` entries
    /// (`[f1x, f1y, f2x, f2y]` for point contacts); 3-D 6 (point) or 12 (rigid; the moment
    /// about each hand's pad origin).
    pub f: Vec<f64>,
}

/// A planar measurement.
pub type Measurement = MeasurementOf<[f64; 3], [f64; 3]>;
/// A 3-D measurement ([`crate::spatial_control`]).
pub type SpatialMeasurement = MeasurementOf<Pose, Vector6<f64>>;

impl Measurement {
    /// A zero measurement sized for `model`.
    pub fn zeros(model: &Model) -> Measurement {
        let n: usize = model.arms.iter().map(|a| a.n()).sum();
        Measurement {
            t: 0.0,
            q: vec![0.0; n],
            qd: vec![0.0; n],
            pose: [0.0; 3],
            twist: [0.0; 3],
            f: vec![0.0; model.arms.len() * model.object.grasp.per_hand(Dim::Plane)],
        }
    }

    /// Check sizes against `(n_total, 2m)`, finiteness of every entry, and the plausibility
    /// bounds [`BOUND_POSITION`], [`BOUND_RATE`], [`BOUND_FORCE`], [`BOUND_TIME`] (a refused
    /// measurement leaves the controller as it was).
    pub fn validate(&self, n_total: usize, m2: usize) -> Result<()> {
        crate::error::check_len("measurement.q", &self.q, n_total)?;
        crate::error::check_len("measurement.qd", &self.qd, n_total)?;
        crate::error::check_len("measurement.f", &self.f, m2)?;
        check_finite("measurement.t", &[self.t])?;
        check_finite("measurement.q", &self.q)?;
        check_finite("measurement.qd", &self.qd)?;
        check_finite("measurement.phi", &self.pose)?;
        check_finite("measurement.phi_dot", &self.twist)?;
        check_finite("measurement.f", &self.f)?;
        crate::error::check_bound("measurement.t", &[self.t], BOUND_TIME)?;
        crate::error::check_bound("measurement.q", &self.q, BOUND_POSITION)?;
        crate::error::check_bound("measurement.qd", &self.qd, BOUND_RATE)?;
        crate::error::check_bound("measurement.phi", &self.pose, BOUND_POSITION)?;
        crate::error::check_bound("measurement.phi_dot", &self.twist, BOUND_RATE)?;
        crate::error::check_bound("measurement.f", &self.f, BOUND_FORCE)
    }
}

/// Largest plausible joint angle or object pose entry, rad or m (a 1e6 m sensor glitch drove
/// 8e8 N m before this bound).
pub const BOUND_POSITION: f64 = 1e3;
/// Largest plausible joint or object rate, rad/s or m/s.
pub const BOUND_RATE: f64 = 1e4;
/// Largest plausible contact force component, N.
pub const BOUND_FORCE: f64 = 1e7;
/// Largest plausible time, s.
pub const BOUND_TIME: f64 = 1e9;

/// What a controller reports each period besides the torques, in the plane (`E = 3`:
/// [`Diagnostics`]) or in space (`E = 6`: [`SpatialDiagnostics`]): one record, one name per
/// quantity (the trace fields `V_I`, `V_Id`, `e`, `n_dot`, `n_dot_d`, `w`, `fallback`).
#[derive(Debug, Clone, PartialEq)]
pub struct DiagnosticsOf<const E: usize> {
    /// Measured internal force `V_I = (B^T B)^-1 B^T F` (N; N m for moments: a rigid grasp's
    /// components, in 3-D `crate::geometry::GraspType::internal_names`).
    pub v_i: Vec<f64>,
    /// Desired internal force `V_Id`, the same units.
    pub v_id: Vec<f64>,
    /// Object pose error: planar `phi_d - phi` (m, m, rad); 3-D `[p_d - p; log(q_d q^-1)]`
    /// of the object frame (m; rad, world).
    pub pose_error: [f64; E],
    /// Null velocities `n_dot = Z q_dot`, arm 1 then arm 2 (`r_1 + r_2`, per s).
    pub n_dot: Vec<f64>,
    /// Desired null velocities `kappa Z grad w`.
    pub n_dot_d: Vec<f64>,
    /// Manipulability of each arm's task rows, `sqrt(det(J J^T))` (m^2 planar point grasp;
    /// m^3 for three position rows; with angle rows times rad per row).
    pub w: Vec<f64>,
    /// Whether each arm's decomposition used the singular fallback.
    pub fallback: Vec<bool>,
    /// How many leading components of `pose_error` the grasp holds: all in the plane and for
    /// a 3-D rigid grasp; 3 for a 3-D point grasp (the spin about the line through the hands
    /// is free, its attitude error no sign of divergence). What the loop's divergence test
    /// reads ([`Diagnosed::held_error`]).
    pub held: usize,
}

/// A planar controller's diagnostics.
pub type Diagnostics = DiagnosticsOf<3>;
/// A 3-D controller's diagnostics ([`crate::spatial_control`]).
pub type SpatialDiagnostics = DiagnosticsOf<6>;

impl<const E: usize> DiagnosticsOf<E> {
    /// Zeros for `nb` internal components, `r` null velocities and `arms` arms, `held`
    /// pose-error components held.
    pub fn sized(nb: usize, r: usize, held: usize, arms: usize) -> DiagnosticsOf<E> {
        DiagnosticsOf {
            v_i: vec![0.0; nb],
            v_id: vec![0.0; nb],
            pose_error: [0.0; E],
            n_dot: vec![0.0; r],
            n_dot_d: vec![0.0; r],
            w: vec![0.0; arms],
            fallback: vec![false; arms],
            held,
        }
    }

    /// Each arm's manipulability `w` (m^2 planar, m^3 in 3-D) and singular-fallback flag (its
    /// decomposition in `decs`, eqs. 7-9) into these diagnostics: what every controller and
    /// observer records last.
    pub fn record_arms(&mut self, w: &[f64], decs: &[crate::decompose::Decomposition]) {
        self.w.copy_from_slice(w);
        for (f, d) in self.fallback.iter_mut().zip(decs) {
            *f = d.fallback;
        }
    }

    /// The common tail of a control step, either dimension: [`DiagnosticsOf::record_arms`],
    /// then the torques `buf` into `tau` only if every one is finite (a controller never
    /// returns NaN torques; on error `tau` is left as it was).
    pub fn finish_step(
        &mut self,
        w: &[f64],
        decs: &[crate::decompose::Decomposition],
        buf: &[f64],
        tau: &mut [f64],
    ) -> Result<()> {
        self.record_arms(w, decs);
        check_finite("tau (controller output)", buf)?;
        tau.copy_from_slice(buf);
        Ok(())
    }
}

impl Diagnostics {
    /// Zero diagnostics sized for `model`.
    pub fn zeros(model: &Model) -> Diagnostics {
        let nb = crate::object::Object::new(model.object.clone()).n_internal();
        let m = model.object.grasp.per_hand(Dim::Plane);
        let r = model.arms.iter().map(|a| a.n() - m).sum();
        Diagnostics::sized(nb, r, 3, model.arms.len())
    }
}

/// Why a run ended before its last period: the one record of a stop, whichever plant ran
/// ([`crate::run::run`] makes the first three; a plant's [`Plant::step`] any of the last four).
#[derive(Debug, Clone, PartialEq)]
pub enum Stop {
    /// The controller refused the measurement at `t` (s): its error.
    Controller {
        /// Time of the measurement, s.
        t: f64,
        /// The controller's error.
        message: String,
    },
    /// The runner's divergence test failed at `t` (s): an object pose error beyond
    /// [`crate::run::DIVERGED_POSE_ERROR`] or a joint rate beyond
    /// [`crate::run::DIVERGED_JOINT_RATE`].
    Diverged {
        /// Time of the row that failed the test, s.
        t: f64,
    },
    /// The plant could not step: its error.
    Plant {
        /// The plant's error.
        message: String,
    },
    /// A MuJoCo warning (`mjtWarning` index `index`, its `lastinfo`) in control period
    /// `period` (1-based), the physics step from `t` (s).
    Warning {
        /// `mjtWarning` index.
        index: i32,
        /// Control period, 1-based.
        period: usize,
        /// Time the physics step started from, s.
        t: f64,
        /// MuJoCo's `lastinfo` (the DOF or count the warning names).
        info: i32,
    },
    /// A MuJoCo error (`mju_error`) in control period `period` (1-based), the physics step
    /// from `t` (s): MuJoCo's message.
    Error {
        /// Control period, 1-based.
        period: usize,
        /// Time the physics step started from, s.
        t: f64,
        /// MuJoCo's message.
        message: String,
    },
    /// Ctrl-C or a cancel request.
    Interrupted,
}

impl Stop {
    /// A plant's error as a stop.
    pub fn plant(e: impl std::fmt::Display) -> Stop {
        Stop::Plant {
            message: e.to_string(),
        }
    }

    /// The kind as the bindings name it: `controller`, `diverged`, `plant`, `warning`,
    /// `error`, `interrupted`.
    pub fn kind(&self) -> &'static str {
        match self {
            Stop::Controller { .. } => "controller",
            Stop::Diverged { .. } => "diverged",
            Stop::Plant { .. } => "plant",
            Stop::Warning { .. } => "warning",
            Stop::Error { .. } => "error",
            Stop::Interrupted => "interrupted",
        }
    }
}

impl std::fmt::Display for Stop {
    /// The trace's `failure` text. A MuJoCo warning's is the harness's
    /// (`dualarm.reference.mujoco_plant.warning_message`: it knows the warning's name and MuJoCo's text).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Stop::Controller { t, message } => write!(f, "controller at t = {t:.4} s: {message}"),
            Stop::Diverged { t } => write!(f, "diverged at t = {t:.4} s"),
            Stop::Plant { message } => write!(f, "plant: {message}"),
            Stop::Warning {
                index,
                period,
                t,
                info,
            } => write!(
                f,
                "MuJoCo warning {index} in control period {period} (the physics step from \
                 t = {t:.6} s; info/DOF {info})"
            ),
            Stop::Error { period, t, message } => write!(
                f,
                "MuJoCo error in control period {period} (the physics step from t = {t:.6} s): \
                 {}",
                message.trim()
            ),
            Stop::Interrupted => write!(f, "interrupted"),
        }
    }
}

/// What the closed loop ([`crate::run::closed_loop`]) reads of a measurement, planar
/// ([`Measurement`]) or 3-D ([`crate::spatial_control::SpatialMeasurement`]).
pub trait Measured {
    /// Time of the measurement, s.
    fn time(&self) -> f64;
    /// Joint rates, arm 1 then arm 2, rad/s (m/s: slides).
    fn rates(&self) -> &[f64];
}

/// What the closed loop reads of a controller's diagnostics, planar ([`Diagnostics`]) or 3-D
/// ([`crate::spatial_control::SpatialDiagnostics`]).
pub trait Diagnosed {
    /// The components of the object pose error the grasp holds (m, rad; world): what the
    /// divergence test reads (planar: all three; 3-D: `SpatialDiagnostics::held` of them).
    fn held_error(&self) -> &[f64];
}

impl<P, V> Measured for MeasurementOf<P, V> {
    fn time(&self) -> f64 {
        self.t
    }
    fn rates(&self) -> &[f64] {
        &self.qd
    }
}

impl<const E: usize> Diagnosed for DiagnosticsOf<E> {
    fn held_error(&self) -> &[f64] {
        &self.pose_error[..self.held]
    }
}

/// Whatever a controller drives, in the plane (`M` = [`Measurement`]) or in space
/// ([`crate::spatial_control::SpatialMeasurement`]): the Rust closed chains, MuJoCo through the
/// bindings, hardware. The one plant trait of the one loop ([`crate::run::closed_loop`]).
pub trait Plant<M = Measurement> {
    /// The measurement at the current state (sensor forces with the torque held over the last
    /// period) into `meas` (sized for the plant); the [`Stop`] that ends the run, if any.
    fn measure(&mut self, meas: &mut M) -> std::result::Result<(), Stop>;
    /// Advance one control period under `tau` (N m, arm 1 then arm 2; held); the [`Stop`]
    /// that ends the run, if any.
    fn step(&mut self, tau: &[f64]) -> std::result::Result<(), Stop>;
    /// Penetration of each contact at the last measurement, m (planar traces; empty: none,
    /// recorded as 0).
    fn delta(&self) -> Vec<f64> {
        Vec::new()
    }
    /// Constraint residual at the last measurement, m (planar traces; 0: none).
    fn residual(&self) -> f64 {
        0.0
    }
    /// The object's attitude `(w, x, y, z)` to record for the last measurement when the plant
    /// holds it otherwise than the measurement's unit quaternion (MuJoCo's own, not
    /// renormalised; 3-D traces); `None`: the measurement's.
    fn attitude(&self) -> Option<[f64; 4]> {
        None
    }
}

/// A joint-torque controller of the two arms, in the plane (`M`, `D` = [`Measurement`],
/// [`Diagnostics`]) or in space ([`crate::spatial_control::SpatialController`]).
pub trait Controller<M = Measurement, D = Diagnostics> {
    /// Clear the integral states (and anything else that depends on history).
    fn reset(&mut self);
    /// One control step: stacked torques `tau` (`n_1 + n_2`, N m) for `meas`, diagnostics in
    /// `diag`. A non-finite or wrongly sized measurement is an error and leaves `tau` unchanged.
    fn step(&mut self, meas: &M, tau: &mut [f64], diag: &mut D) -> Result<()>;
    /// Control period, s (the integrators use it).
    fn dt(&self) -> f64;
}

/// The record the closed loop appends a row to each period: a planar [`crate::trace::Trace`]
/// or a 3-D [`crate::spatial_run::SpatialTrace`].
pub trait Record<M, D> {
    /// Append the period's row: the measurement, the torques held over it, the diagnostics
    /// and what `plant` holds beside the measurement ([`Plant::delta`], [`Plant::attitude`]).
    fn push(&mut self, plant: &dyn Plant<M>, meas: &M, tau: &[f64], diag: &D);
}
