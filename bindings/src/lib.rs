//! `dualarm._core`: thin PyO3 + numpy bindings of `dualarm-core`. No logic lives here: each
//! function checks its arguments (shape, length, finiteness), converts, calls the core and maps
//! its errors onto the exception tree of `dualarm.errors`.

mod callback;
mod compiled;
mod control;
mod controller;
mod controller_box;
mod convert;
mod model;
mod mujoco_abi;
mod mujoco_bench;
mod mujoco_planar;
mod mujoco_spatial;
mod spatial;
mod spatial_plant;
mod stops;

use pyo3::prelude::*;

/// The native module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // NumPy's C API now, while the module is imported: rust-numpy otherwise imports it on the
    // first array it makes, and a signal handler raising in that import (the CLI's SIGTERM
    // handler, Ctrl-C) made it panic instead of interrupting
    numpy::PyArray1::<f64>::zeros(m.py(), 0, false);
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add(
        "DIVERGED_POSE_ERROR",
        dualarm_core::run::DIVERGED_POSE_ERROR,
    )?;
    m.add(
        "DIVERGED_JOINT_RATE",
        dualarm_core::run::DIVERGED_JOINT_RATE,
    )?;
    m.add("MAX_HANDS", dualarm_core::spatial_object::MAX_HANDS)?;
    m.add_class::<model::PyModel>()?;
    m.add_class::<spatial_plant::PySpatialPlant>()?;
    m.add_class::<spatial_plant::PySpatialGrasp>()?;
    m.add_class::<stops::PyStop>()?;
    m.add_function(wrap_pyfunction!(control::spatial_trace_fields, m)?)?;
    m.add_class::<model::PyArm>()?;
    m.add_class::<model::PyObjectModel>()?;
    m.add_class::<spatial::PySpatialArm>()?;
    m.add_function(wrap_pyfunction!(model::load_model, m)?)?;
    m.add_function(wrap_pyfunction!(model::model_from_json, m)?)?;
    m.add_function(wrap_pyfunction!(model::json_schema, m)?)?;
    m.add_class::<control::PyScenario>()?;
    m.add_class::<controller::PyController>()?;
    m.add_class::<compiled::PyControllerLibrary>()?;
    m.add_class::<compiled::PyCompiled>()?;
    m.add_function(wrap_pyfunction!(compiled::simulate_compiled, m)?)?;
    m.add_class::<control::PyRustPlant>()?;
    m.add_function(wrap_pyfunction!(control::load_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(control::scenario_from_json, m)?)?;
    m.add_function(wrap_pyfunction!(control::simulate_trace, m)?)?;
    m.add_function(wrap_pyfunction!(control::trace_fields, m)?)?;
    m.add_function(wrap_pyfunction!(control::write_trace_csv, m)?)?;
    m.add_function(wrap_pyfunction!(control::time_rust_split, m)?)?;
    m.add_function(wrap_pyfunction!(mujoco_abi::load_mujoco, m)?)?;
    m.add_function(wrap_pyfunction!(mujoco_abi::header_version, m)?)?;
    m.add_function(wrap_pyfunction!(mujoco_abi::profiling_timer_active, m)?)?;
    m.add_function(wrap_pyfunction!(mujoco_planar::mujoco_run, m)?)?;
    m.add_function(wrap_pyfunction!(mujoco_spatial::mujoco_spatial_run, m)?)?;
    m.add_function(wrap_pyfunction!(mujoco_bench::mujoco_bare_steps, m)?)?;
    m.add_function(wrap_pyfunction!(mujoco_bench::mujoco_arm_terms, m)?)?;
    m.add_function(wrap_pyfunction!(mujoco_planar::mujoco_replay, m)?)?;
    m.add_function(wrap_pyfunction!(stops::cancel, m)?)?;
    m.add_function(wrap_pyfunction!(stops::cancelled, m)?)?;
    m.add_function(wrap_pyfunction!(controller_box::enter_controller_box, m)?)?;
    m.add_function(wrap_pyfunction!(controller_box::set_undumpable, m)?)?;
    m.add_function(wrap_pyfunction!(controller_box::die_with_parent, m)?)?;
    Ok(())
}
