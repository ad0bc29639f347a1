//! Fuzz target: the model and scenario loaders never panic on any input, and whatever they
//! accept gives a finite initial grasp (or a named error) and finite first torques.
#![no_main]

use libfuzzer_sys::fuzz_target;

use dualarm_core::control;
use dualarm_core::signals::{Diagnostics, Measurement};
use dualarm_core::model::{Model, Scenario};
use dualarm_core::run::initial_plant;
use dualarm_core::grasp::initial_grasp;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(m) = Model::from_json_str(text, "fuzz.json") {
        if let Ok((qs, phi)) = initial_grasp(&m, &m.grasp) {
            assert!(qs.iter().flatten().chain(phi.iter()).all(|x| x.is_finite()));
        }
    }
    // A scenario with an inline model (no file access).
    if let Ok(s) = Scenario::from_json_str(text, "fuzz.json", std::path::Path::new("/nonexistent")) {
        if s.steps() > 100_000 {
            return;
        }
        if let Ok(plant) = initial_plant(&s) {
            let mut meas = Measurement::zeros(&s.model);
            plant.measure(&mut meas);
            let mut ctrl = control::from_scenario(&s);
            let mut tau = vec![0.0; meas.q.len()];
            let mut diag = Diagnostics::zeros(&s.model);
            if ctrl.step(&meas, &mut tau, &mut diag).is_ok() {
                assert!(tau.iter().all(|x| x.is_finite()));
            }
        }
    }
});
