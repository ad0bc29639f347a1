//! Run a scenario: a controller in the loop of a [`Plant`], recorded in a [`Trace`].
//!
//! Each period `k` (time `t_k = k dt`): the plant's [`Measurement`] (state at `t_k`, sensor
//! forces with the torque of period `k - 1`), the controller's torque `tau_k`, held over
//! `[t_k, t_k+1)`, and the diagnostics are recorded as row `k`; then the plant steps. The run
//! stops early, with [`Trace::failure`] set, when the plant or the controller fails or the run
//! diverges (object pose error above [`DIVERGED_POSE_ERROR`] or a joint rate above
//! [`DIVERGED_JOINT_RATE`]).

use crate::control::{self, Controller};
use crate::error::Result;
use crate::grasp::initial_grasp;
use crate::model::Scenario;
use crate::signals::{Diagnostics, Measurement, Plant};
use crate::sim::ClosedChain;
use crate::sim_rigid::RigidChain;

/// Object pose error (m or rad, any component) beyond which a run counts as diverged.
pub const DIVERGED_POSE_ERROR: f64 = 0.5;
/// Joint rate (rad/s) beyond which a run counts as diverged.
pub const DIVERGED_JOINT_RATE: f64 = 100.0;

impl Plant for ClosedChain {
    fn measure(&self, meas: &mut Measurement) {
        ClosedChain::measure(self, meas)
    }
    fn step(&mut self, tau: &[f64]) -> Result<()> {
        ClosedChain::step(self, tau)
    }
    fn delta(&self) -> [f64; 2] {
        [self.contacts[0].delta, self.contacts[1].delta]
    }
    fn residual(&self) -> f64 {
        ClosedChain::residual(self)
    }
}

/// A recorded run: one row per control period, row-major flat arrays with the widths given.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trace {
    /// Scenario name.
    pub scenario: String,
    /// Rows recorded.
    pub len: usize,
    /// Joints per arm.
    pub ns: [usize; 2],
    /// Width of `f` (2m).
    pub m2: usize,
    /// Width of `v_i` (1 point, 3 rigid).
    pub nb: usize,
    /// Width of `n_dot` (`r_1 + r_2`).
    pub nr: usize,
    /// Time, s (1).
    pub t: Vec<f64>,
    /// Joint angles, rad (`n_1 + n_2`).
    pub q: Vec<f64>,
    /// Joint rates, rad/s.
    pub qd: Vec<f64>,
    /// Torques applied over the period, N m.
    pub tau: Vec<f64>,
    /// Object pose, m, rad (3).
    pub phi: Vec<f64>,
    /// Object velocity (3).
    pub phi_dot: Vec<f64>,
    /// Measured contact forces on the object, world, N (2m).
    pub f: Vec<f64>,
    /// Measured internal force (nb).
    pub v_i: Vec<f64>,
    /// Desired internal force (nb).
    pub v_id: Vec<f64>,
    /// Penetration per contact, m (2).
    pub delta: Vec<f64>,
    /// Pose error `phi_d - phi` (3).
    pub e: Vec<f64>,
    /// Null velocities (nr).
    pub n_dot: Vec<f64>,
    /// Desired null velocities (nr).
    pub n_dot_d: Vec<f64>,
    /// Manipulability per arm, m^2 (2).
    pub w: Vec<f64>,
    /// Singular fallback per arm, 0 or 1 (2).
    pub fallback: Vec<f64>,
    /// Constraint residual, m (1).
    pub residual: Vec<f64>,
    /// Why the run stopped early, if it did (with the time).
    pub failure: Option<String>,
}

impl Trace {
    /// An empty trace for scenario `s` with room for `rows` rows, widths from `meas` and `d`.
    pub fn with_capacity(s: &Scenario, rows: usize, meas: &Measurement, d: &Diagnostics) -> Trace {
        let n = meas.q.len();
        Trace {
            scenario: s.name.clone(),
            len: 0,
            ns: [s.model.arms[0].n(), s.model.arms[1].n()],
            m2: meas.f.len(),
            nb: d.v_i.len(),
            nr: d.n_dot.len(),
            t: Vec::with_capacity(rows),
            q: Vec::with_capacity(rows * n),
            qd: Vec::with_capacity(rows * n),
            tau: Vec::with_capacity(rows * n),
            phi: Vec::with_capacity(rows * 3),
            phi_dot: Vec::with_capacity(rows * 3),
            f: Vec::with_capacity(rows * meas.f.len()),
            v_i: Vec::with_capacity(rows * d.v_i.len()),
            v_id: Vec::with_capacity(rows * d.v_i.len()),
            delta: Vec::with_capacity(rows * 2),
            e: Vec::with_capacity(rows * 3),
            n_dot: Vec::with_capacity(rows * d.n_dot.len()),
            n_dot_d: Vec::with_capacity(rows * d.n_dot.len()),
            w: Vec::with_capacity(rows * 2),
            fallback: Vec::with_capacity(rows * 2),
            residual: Vec::with_capacity(rows),
            failure: None,
        }
    }

    /// Append one row.
    pub fn push(
        &mut self,
        meas: &Measurement,
        tau: &[f64],
        d: &Diagnostics,
        delta: [f64; 2],
        residual: f64,
    ) {
        self.t.push(meas.t);
        self.q.extend_from_slice(&meas.q);
        self.qd.extend_from_slice(&meas.qd);
        self.tau.extend_from_slice(tau);
        self.phi.extend_from_slice(&meas.phi);
        self.phi_dot.extend_from_slice(&meas.phi_dot);
        self.f.extend_from_slice(&meas.f);
        self.v_i.extend_from_slice(&d.v_i);
        self.v_id.extend_from_slice(&d.v_id);
        self.delta.extend_from_slice(&delta);
        self.e.extend_from_slice(&d.pose_error);
        self.n_dot.extend_from_slice(&d.n_dot);
        self.n_dot_d.extend_from_slice(&d.n_dot_d);
        self.w.extend_from_slice(&d.w);
        self.fallback
            .extend(d.fallback.iter().map(|&b| if b { 1.0 } else { 0.0 }));
        self.residual.push(residual);
        self.len += 1;
    }

    /// Width of the `q`, `qd`, `tau` rows.
    pub fn n(&self) -> usize {
        self.ns[0] + self.ns[1]
    }

    /// Whether the run diverged or failed.
    pub fn diverged(&self) -> bool {
        self.failure.is_some()
    }

    /// The trace's columns in [`FIELDS`] order: each field with its row-major values and its
    /// width (values per row).
    pub fn columns(&self) -> [(&'static Field, &[f64], usize); 16] {
        let n = self.n();
        let widths = [
            1, n, n, n, 3, 3, self.m2, self.nb, self.nb, 2, 3, self.nr, self.nr, 2, 2, 1,
        ];
        let values: [&[f64]; 16] = [
            &self.t,
            &self.q,
            &self.qd,
            &self.tau,
            &self.phi,
            &self.phi_dot,
            &self.f,
            &self.v_i,
            &self.v_id,
            &self.delta,
            &self.e,
            &self.n_dot,
            &self.n_dot_d,
            &self.w,
            &self.fallback,
            &self.residual,
        ];
        std::array::from_fn(|k| (&FIELDS[k], values[k], widths[k]))
    }

    /// The value vectors of every field, mutably, in [`FIELDS`] order (the order of
    /// [`Trace::columns`]): for filling a trace from columns read elsewhere.
    pub fn values_mut(&mut self) -> [&mut Vec<f64>; 16] {
        [
            &mut self.t,
            &mut self.q,
            &mut self.qd,
            &mut self.tau,
            &mut self.phi,
            &mut self.phi_dot,
            &mut self.f,
            &mut self.v_i,
            &mut self.v_id,
            &mut self.delta,
            &mut self.e,
            &mut self.n_dot,
            &mut self.n_dot_d,
            &mut self.w,
            &mut self.fallback,
            &mut self.residual,
        ]
    }

    /// The CSV header cells, one per column: [`Field::column_of`] of every component.
    pub fn csv_header(&self) -> Vec<String> {
        self.columns()
            .iter()
            .flat_map(|(f, _, w)| (0..*w).map(move |k| f.column_of(k, self.m2 == 6)))
            .collect()
    }

    /// Write the trace as CSV: the [`Trace::csv_header`] line, then one line per row, each
    /// value in Rust's shortest round-trip form (`{:e}`, read back bit for bit).
    pub fn write_csv(&self, out: &mut dyn std::io::Write) -> std::io::Result<()> {
        writeln!(out, "{}", self.csv_header().join(","))?;
        let cols = self.columns();
        let mut line = String::new();
        for r in 0..self.len {
            line.clear();
            for (_, v, w) in &cols {
                for x in &v[r * w..(r + 1) * w] {
                    if !line.is_empty() {
                        line.push(',');
                    }
                    line.push_str(&format!("{x:e}"));
                }
            }
            writeln!(out, "{line}")?;
        }
        Ok(())
    }
}

/// One field of a [`Trace`]: the name it has everywhere (the Python dict, the `.npz` file, the
/// CSV header), its unit per component, and what it holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Field {
    /// Name in the Python dict, the `.npz` and the CSV header.
    pub name: &'static str,
    /// Unit of each component; the last one repeats for wider fields ("1": dimensionless).
    pub units: &'static [&'static str],
    /// Units of a rigid-grasp trace where they differ (`F` and `V_I` hold moments); empty:
    /// those of `units`.
    pub rigid_units: &'static [&'static str],
    /// Whether the field is one value per row (`t`, `residual`: 1-D arrays in Python).
    pub scalar: bool,
    /// What the field holds (frame, components).
    pub doc: &'static str,
}

impl Field {
    /// Unit of component `k` of a trace of the grasp `rigid` or not.
    pub fn unit_of(&self, k: usize, rigid: bool) -> &'static str {
        let u = if rigid && !self.rigid_units.is_empty() {
            self.rigid_units
        } else {
            self.units
        };
        u[k.min(u.len() - 1)]
    }

    /// CSV header cell of component `k` of a trace of the grasp `rigid` or not: `t [s]` for a
    /// scalar field, `q[0] [rad]` otherwise.
    pub fn column_of(&self, k: usize, rigid: bool) -> String {
        if self.scalar {
            format!("{} [{}]", self.name, self.unit_of(k, rigid))
        } else {
            format!("{}[{k}] [{}]", self.name, self.unit_of(k, rigid))
        }
    }
}

/// Every field of a [`Trace`], in column order.
pub const FIELDS: [Field; 16] = [
    Field {
        name: "t",
        units: &["s"],
        rigid_units: &[],
        scalar: true,
        doc: "time of the row, t_k = k dt",
    },
    Field {
        name: "q",
        units: &["rad"],
        rigid_units: &[],
        scalar: false,
        doc: "joint angles, arm 1 then arm 2",
    },
    Field {
        name: "qd",
        units: &["rad/s"],
        rigid_units: &[],
        scalar: false,
        doc: "joint rates, arm 1 then arm 2",
    },
    Field {
        name: "tau",
        units: &["N m"],
        rigid_units: &[],
        scalar: false,
        doc: "joint torques applied over [t_k, t_k+1), arm 1 then arm 2",
    },
    Field {
        name: "phi",
        units: &["m", "m", "rad"],
        rigid_units: &[],
        scalar: false,
        doc: "object pose (x, y, theta), world frame",
    },
    Field {
        name: "phi_dot",
        units: &["m/s", "m/s", "rad/s"],
        rigid_units: &[],
        scalar: false,
        doc: "object velocity (x_dot, y_dot, theta_dot), world frame",
    },
    Field {
        name: "F",
        units: &["N"],
        rigid_units: &["N", "N", "N m", "N", "N", "N m"],
        scalar: false,
        doc: "sensor forces on the object (f1x, f1y, f2x, f2y; rigid grasp f1x, f1y, n1, f2x, \
              f2y, n2 with the moments), world frame, measured with the torque of the previous \
              period",
    },
    Field {
        name: "V_I",
        units: &["N"],
        rigid_units: &["N", "N", "N m"],
        scalar: false,
        doc: "internal force (B^T B)^-1 B^T F (eq. 5; point grasp: the compression; rigid: \
              compression, shear, bending moment)",
    },
    Field {
        name: "V_Id",
        units: &["N"],
        rigid_units: &["N", "N", "N m"],
        scalar: false,
        doc: "desired internal force",
    },
    Field {
        name: "delta",
        units: &["m"],
        rigid_units: &[],
        scalar: false,
        doc: "pad penetration per contact (eq. 13), positive when squeezed",
    },
    Field {
        name: "e",
        units: &["m", "m", "rad"],
        rigid_units: &[],
        scalar: false,
        doc: "object pose error phi_d - phi, world frame",
    },
    Field {
        name: "n_dot",
        units: &["rad/s"],
        rigid_units: &[],
        scalar: false,
        doc: "null velocities Z q_dot (eq. 9), arm 1 then arm 2",
    },
    Field {
        name: "n_dot_d",
        units: &["rad/s"],
        rigid_units: &[],
        scalar: false,
        doc: "desired null velocities kappa Z grad w",
    },
    Field {
        name: "w",
        units: &["m^2"],
        rigid_units: &[],
        scalar: false,
        doc: "manipulability per arm",
    },
    Field {
        name: "fallback",
        units: &["1"],
        rigid_units: &[],
        scalar: false,
        doc: "singular fallback active per arm, 0 or 1",
    },
    Field {
        name: "residual",
        units: &["m"],
        rigid_units: &[],
        scalar: true,
        doc: "closed-chain constraint residual (0 for a plant without one)",
    },
];

impl Plant for RigidChain {
    fn measure(&self, meas: &mut Measurement) {
        RigidChain::measure(self, meas)
    }
    fn step(&mut self, tau: &[f64]) -> Result<()> {
        RigidChain::step(self, tau)
    }
    fn delta(&self) -> [f64; 2] {
        RigidChain::delta(self)
    }
    fn residual(&self) -> f64 {
        0.0
    }
}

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
    let q: Vec<f64> = qs[0].iter().chain(qs[1].iter()).copied().collect();
    let qd = vec![0.0; q.len()];
    Ok((q, qd, phi))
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
    let steps = s.steps();
    let mut meas = Measurement::zeros(&s.model);
    let mut diag = Diagnostics::zeros(&s.model);
    let mut tau = vec![0.0; meas.q.len()];
    let mut trace = Trace::with_capacity(s, steps, &meas, &diag);
    controller.reset();
    plant.measure(&mut meas);
    for _ in 0..steps {
        if let Err(e) = controller.step(&meas, &mut tau, &mut diag) {
            trace.failure = Some(format!("controller at t = {:.4} s: {e}", meas.t));
            break;
        }
        trace.push(&meas, &tau, &diag, plant.delta(), plant.residual());
        if diag
            .pose_error
            .iter()
            .any(|x| x.abs() > DIVERGED_POSE_ERROR)
            || meas.qd.iter().any(|x| x.abs() > DIVERGED_JOINT_RATE)
        {
            trace.failure = Some(format!("diverged at t = {:.4} s", meas.t));
            break;
        }
        if let Err(e) = plant.step(&tau) {
            trace.failure = Some(format!("plant: {e}"));
            break;
        }
        plant.measure(&mut meas);
    }
    trace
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
    if plant_model.arms[0].n() != s.model.arms[0].n()
        || plant_model.arms[1].n() != s.model.arms[1].n()
    {
        return Err(crate::Error::Model {
            file: plant_model.file.clone(),
            path: "arms".into(),
            value: format!(
                "{} + {} links",
                plant_model.arms[0].n(),
                plant_model.arms[1].n()
            ),
            reason: "the plant model must have as many links as the controller's".into(),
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
    if plant_model.object.grasp == crate::model::GraspType::Rigid {
        let mut plant = initial_rigid_plant_of(s, plant_model)?;
        return Ok(run(s, &mut plant, controller));
    }
    let mut plant = initial_plant_of(s, plant_model)?;
    Ok(run(s, &mut plant, controller))
}

/// Wall-clock split of one run of a scenario: per-period seconds of the Rust plant alone
/// (replaying the run's torques) and of the controller alone (replaying its measurements),
/// each the median over `repeats` replays. For `dualarm bench`; not used by any test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// Median seconds per plant period (RK4 steps + contact forces).
    pub plant_step: f64,
    /// Median seconds per controller step (both arms).
    pub controller_step: f64,
    /// Median seconds per period of the full loop ([`simulate`] without the trace setup).
    pub loop_step: f64,
}

/// Measure [`Timing`] on scenario `s` (see its docs).
pub fn time_split(s: &Scenario, repeats: usize) -> Result<Timing> {
    let steps = s.steps();
    let mut meas = Measurement::zeros(&s.model);
    let mut diag = Diagnostics::zeros(&s.model);
    let mut tau = vec![0.0; meas.q.len()];
    let mut taus = Vec::with_capacity(steps);
    let mut meass = Vec::with_capacity(steps);
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (mut tp, mut tc, mut tl) = (Vec::new(), Vec::new(), Vec::new());
    for rep in 0..repeats.max(1) {
        let mut plant = initial_plant(s)?;
        let mut ctrl = control::from_scenario(s);
        let t0 = std::time::Instant::now();
        plant.measure(&mut meas);
        for _ in 0..steps {
            ctrl.step(&meas, &mut tau, &mut diag)?;
            if rep == 0 {
                taus.push(tau.clone());
                meass.push(meas.clone());
            }
            plant.step(&tau)?;
            plant.measure(&mut meas);
        }
        tl.push(t0.elapsed().as_secs_f64() / steps as f64);
        let mut plant = initial_plant(s)?;
        let t0 = std::time::Instant::now();
        for t in &taus {
            plant.step(t)?;
        }
        tp.push(t0.elapsed().as_secs_f64() / steps as f64);
        let mut ctrl = control::from_scenario(s);
        let t0 = std::time::Instant::now();
        for m in &meass {
            ctrl.step(m, &mut tau, &mut diag)?;
        }
        tc.push(t0.elapsed().as_secs_f64() / steps as f64);
    }
    Ok(Timing {
        plant_step: median(&mut tp),
        controller_step: median(&mut tc),
        loop_step: median(&mut tl),
    })
}
