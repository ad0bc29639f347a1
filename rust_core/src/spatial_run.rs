//! A 3-D scenario in closed loop on the Rust plant, and the record of a run: each control
//! period the plant's state and sensed wrenches become a [`SpatialMeasurement`], the
//! controller's torques are held over the period (zero-order hold, `substeps` RK4 steps of the
//! plant), and one row per field is appended to a [`SpatialTrace`].
//!
//! The trace's fields are named once, in [`crate::trace::SPATIAL_FIELDS`] (the one vocabulary
//! of both dimensions' traces); their widths follow from the scene's [`Shape`]. The MuJoCo side
//! of the harness records the same fields under the same names.

use crate::error::{Error, Result};
use crate::geometry::Dim;
use crate::run::closed_loop;
use crate::signals::{Plant, Record, Stop};
use crate::spatial_control::{SpatialController, SpatialDiagnostics, SpatialMeasurement};
use crate::spatial_object::MAX_HANDS;
use crate::spatial_plant::{SpatialPlant, SpatialState};
use crate::trace::{Shape, Width, SPATIAL_FIELDS};

/// One run's record: per field a row-major `rows x width` table.
#[derive(Debug, Clone, PartialEq)]
pub struct SpatialTrace {
    /// Per field (as [`crate::trace::SPATIAL_FIELDS`]) its width.
    pub widths: [usize; 15],
    /// Per field the values, row after row.
    pub data: [Vec<f64>; 15],
    /// Rows recorded.
    pub rows: usize,
}

impl SpatialTrace {
    /// An empty trace of `shape` (its `dim` space) with room for `rows` rows.
    pub fn new(shape: Shape, rows: usize) -> SpatialTrace {
        let widths = SPATIAL_FIELDS.map(|f| shape.width(f.width));
        SpatialTrace {
            data: widths.map(|w| Vec::with_capacity(w * rows)),
            widths,
            rows: 0,
        }
    }

    /// Append one period.
    pub fn push(&mut self, meas: &SpatialMeasurement, tau: &[f64], diag: &SpatialDiagnostics) {
        let p = &meas.pose;
        let q = p.q.as_ref();
        let mut fallback = [0.0; MAX_HANDS];
        for (x, f) in fallback.iter_mut().zip(&diag.fallback) {
            *x = *f as u8 as f64;
        }
        let rows: [&[f64]; 15] = [
            &[meas.t],
            &meas.q,
            &meas.qd,
            tau,
            p.p.as_slice(),
            &[q.w, q.i, q.j, q.k],
            meas.twist.as_slice(),
            &meas.f,
            &diag.v_i,
            &diag.v_id,
            &diag.pose_error,
            &diag.n_dot,
            &diag.n_dot_d,
            &diag.w,
            &fallback[..diag.fallback.len()],
        ];
        for (k, r) in rows.iter().enumerate() {
            debug_assert_eq!(r.len(), self.widths[k]);
            self.data[k].extend_from_slice(r);
        }
        self.rows += 1;
    }
}

/// The measurement of `plant` at its current state (the wrench its springs apply), into
/// `meas` (sized for the plant) using `state` as scratch.
pub fn measure(
    plant: &mut SpatialPlant,
    state: &mut SpatialState,
    meas: &mut SpatialMeasurement,
) -> Result<()> {
    plant.wrenches()?;
    plant.state_into(state);
    let mut o = 0;
    for (q, qd) in state.q.iter().zip(&state.qd) {
        meas.q[o..o + q.len()].copy_from_slice(q);
        meas.qd[o..o + q.len()].copy_from_slice(qd);
        o += q.len();
    }
    meas.pose = state.pose;
    meas.twist = state.twist;
    let grasp = plant.scene().body.grasp;
    let k = grasp.per_hand(Dim::Space);
    let f = plant.last_wrenches();
    for i in 0..f.len() {
        meas.f[i * k..i * k + 3].copy_from_slice(&f[i].as_slice()[..3]);
        if grasp.has_moment() {
            meas.f[i * k + 3..i * k + 6].copy_from_slice(&f[i].as_slice()[3..]);
        }
    }
    meas.t = plant.time();
    Ok(())
}

/// A measurement sized for `plant`'s scene, at rest.
pub fn measurement_for(plant: &SpatialPlant) -> SpatialMeasurement {
    let sc = plant.scene();
    SpatialMeasurement::zeros(sc.arms.iter().map(|a| a.n()).sum(), sc.body.wrench_len())
}

/// The loop's 3-D record ([`crate::run::closed_loop`]): the row, its attitude the plant's own
/// where it holds one ([`Plant::attitude`]).
impl Record<SpatialMeasurement, SpatialDiagnostics> for SpatialTrace {
    fn push(
        &mut self,
        plant: &dyn Plant<SpatialMeasurement>,
        meas: &SpatialMeasurement,
        tau: &[f64],
        diag: &SpatialDiagnostics,
    ) {
        const QUAT: usize = 5;
        debug_assert_eq!(SPATIAL_FIELDS[QUAT].name, "quat");
        SpatialTrace::push(self, meas, tau, diag);
        if let Some(q) = plant.attitude() {
            let end = self.data[QUAT].len();
            self.data[QUAT][end - 4..].copy_from_slice(&q);
        }
    }
}

/// A 3-D scenario's closed loop on any plant ([`crate::run::closed_loop`], the one loop):
/// `periods` control periods of `ctl`, polling `poll` every [`crate::run::POLL_PERIODS`]
/// periods. The trace of the rows recorded, and the stop that ended the run early, if any
/// (the divergence test included: [`crate::run::diverged`] on the position error, and the
/// attitude error where the grasp holds it).
pub fn run_scene(
    plant: &mut dyn Plant<SpatialMeasurement>,
    ctl: &mut dyn SpatialController,
    periods: usize,
    poll: &mut dyn FnMut() -> bool,
) -> (SpatialTrace, Option<Stop>) {
    let k = ctl.kinematics();
    let shape = Shape {
        dim: Dim::Space,
        grasp: k.body.grasp,
        joints: k.n_total(),
        arms: k.ns.len(),
        internal: k.nb,
        nr: k.r_total(),
    };
    let (n, nf) = (shape.width(Width::Joints), shape.width(Width::Wrench));
    let mut diag = SpatialDiagnostics::zeros(k);
    let mut trace = SpatialTrace::new(shape, periods);
    let mut meas = SpatialMeasurement::zeros(n, nf);
    let mut tau = vec![0.0; n];
    let signals = (&mut meas, &mut diag, &mut tau[..]);
    let stop = closed_loop(plant, ctl, &mut trace, signals, periods, poll);
    (trace, stop)
}

/// The Rust closed chain as the loop's [`Plant`]: each period `substeps` RK4 steps of `dt /
/// substeps` under the held torques; its errors are [`Stop::Plant`].
pub struct RustScene<'a> {
    plant: &'a mut SpatialPlant,
    state: SpatialState,
    /// Where each arm's torques start in the stacked vector, and the total.
    offs: Vec<usize>,
    substeps: usize,
    h: f64,
}

impl<'a> RustScene<'a> {
    /// `plant` stepped at `dt` (s) per control period in `substeps` (`>= 1`) steps.
    pub fn new(plant: &'a mut SpatialPlant, dt: f64, substeps: usize) -> Result<RustScene<'a>> {
        if substeps == 0 {
            return Err(Error::Dimension {
                what: "substeps (>= 1)".into(),
                expected: 1,
                got: 0,
            });
        }
        let ns: Vec<usize> = plant.scene().arms.iter().map(|a| a.n()).collect();
        let state = SpatialState::zeros(&ns);
        let mut offs = vec![0];
        for n in &ns {
            offs.push(offs[offs.len() - 1] + n);
        }
        Ok(RustScene {
            plant,
            state,
            offs,
            substeps,
            h: dt / substeps as f64,
        })
    }
}

impl Plant<SpatialMeasurement> for RustScene<'_> {
    fn measure(&mut self, meas: &mut SpatialMeasurement) -> std::result::Result<(), Stop> {
        measure(self.plant, &mut self.state, meas).map_err(Stop::plant)
    }

    fn step(&mut self, tau: &[f64]) -> std::result::Result<(), Stop> {
        let arms = self.offs.len() - 1;
        if tau.len() != self.offs[arms] {
            return Err(Stop::plant(Error::Dimension {
                what: "tau".into(),
                expected: self.offs[arms],
                got: tau.len(),
            }));
        }
        let mut per: [&[f64]; MAX_HANDS] = [&[]; MAX_HANDS];
        for (i, p) in per.iter_mut().enumerate().take(arms) {
            *p = &tau[self.offs[i]..self.offs[i + 1]];
        }
        for _ in 0..self.substeps {
            self.plant.step(&per[..arms], self.h).map_err(Stop::plant)?;
        }
        Ok(())
    }
}

/// Run `ctl` on `plant` for `periods` control periods of `ctl.dt()`, `substeps` plant steps
/// each (`>= 1`), through [`run_scene`]. A refused control step or a failed plant step ends the
/// run with [`Error::Simulation`] naming the time; the trace up to there is lost with it (a run
/// either completes or says why not; the bindings keep it: [`run_scene`]).
pub fn run(
    plant: &mut SpatialPlant,
    ctl: &mut dyn SpatialController,
    periods: usize,
    substeps: usize,
) -> Result<SpatialTrace> {
    let dt = ctl.dt();
    let mut scene = RustScene::new(plant, dt, substeps)?;
    match run_scene(&mut scene, ctl, periods, &mut || false) {
        (trace, None) => Ok(trace),
        (_, Some(Stop::Controller { t, message })) => Err(Error::Simulation { t, reason: message }),
        (_, Some(stop)) => Err(Error::Simulation {
            t: plant.time(),
            reason: match stop {
                Stop::Plant { message } => message,
                other => other.to_string(),
            },
        }),
    }
}
