//! A control step and a plant step allocate nothing (counting global allocator; this test
//! binary has the allocator to itself).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use dualarm_core::control;
use dualarm_core::model::Scenario;
use dualarm_core::run::initial_plant;
use dualarm_core::signals::{Diagnostics, Measurement};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations in 200 periods of the scenario `name` (under `dir`) on its plant.
fn allocations(dir: &str, name: &str, rigid: bool) -> usize {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(dir)
        .join(name);
    let s = Scenario::load(p).unwrap();
    let mut point;
    let mut rigid_plant;
    let plant: &mut dyn dualarm_core::signals::Plant = if rigid {
        rigid_plant = dualarm_core::run::initial_rigid_plant_of(&s, &s.model).unwrap();
        &mut rigid_plant
    } else {
        point = initial_plant(&s).unwrap();
        &mut point
    };
    let mut ctrl = control::from_scenario(&s);
    let mut meas = Measurement::zeros(&s.model);
    let mut diag = Diagnostics::zeros(&s.model);
    let mut tau = vec![0.0; meas.q.len()];
    let before = ALLOCS.load(Ordering::SeqCst);
    for _ in 0..200 {
        plant.measure(&mut meas);
        ctrl.step(&meas, &mut tau, &mut diag).unwrap();
        plant.step(&tau).unwrap();
    }
    ALLOCS.load(Ordering::SeqCst) - before
}

#[test]
fn control_and_plant_steps_allocate_nothing() {
    // one test: the counter is global, so a second test running in parallel would count these
    for (name, rigid) in [
        ("paper_rac.json", false),
        ("paper_impedance.json", false),
        ("paper_rigid_rac.json", true),
        ("paper_rigid_impedance.json", true),
    ] {
        let n = allocations("../models", name, rigid);
        assert_eq!(n, 0, "{name}: {n} allocations in 200 periods");
    }
}
