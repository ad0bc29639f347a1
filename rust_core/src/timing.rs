//! Wall-clock split of a planar run for `dualarm bench` (not used by any test): the Rust plant
//! alone, the controller alone, and the loop.

use crate::control;
use crate::error::Result;
use crate::model::Scenario;
use crate::run::initial_plant;
use crate::signals::{Diagnostics, Measurement};

/// Wall-clock split of one run of a scenario: per-period seconds of the Rust plant alone
/// (replaying the run's torques) and of the controller alone (replaying its measurements),
/// each the median over `repeats` replays. For `dualarm bench`; not used by any test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// Median seconds per plant period (RK4 steps + contact forces).
    pub plant_step: f64,
    /// Median seconds per controller step (both arms).
    pub controller_step: f64,
    /// Median seconds per period of the full loop ([`crate::run::simulate`] without the trace setup).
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
