//! # dualarm-core
//!
//! Analytic model and controllers of two cooperating redundant arms holding one object (the
//! paper's planar pair, and real arms in 3-D),
//! after "Internal Force-based Coordinated Motion Control of Dual Redundant Manipulator" (the
//! paper; the reading implemented here, with its corrections, is `docs/equations.md`).
//!
//! Modules, one algorithm each. The paper's planar pair: [`model`] (JSON files, validation),
//! [`arm`] (kinematics and dynamics, eq. 1), [`object`] (`W`, `W^+`, `B`, `B_perp`, `J_o`;
//! eqs. 2-6, 10), [`decompose`] (`R`, `N`, `Z`; eqs. 7-9), [`trajectory`] (the object's
//! quintic and the force profile), [`grasp`] (the initial grasp by inverse kinematics),
//! [`signals`] (what passes between plant and controller, in the plane and in space:
//! measurement, diagnostics, the `Plant` and `Controller` traits, the stop), [`control`] (RAC,
//! eq. 12; impedance, eq. 17; the observer), [`sim`] (the
//! point grasp's closed-chain plant, RK4) and [`sim_rigid`] (the rigid grasp's), [`run`] (the
//! one closed loop, both dimensions), [`trace`] (its record, the fields named in one table), [`timing`] (the
//! wall-clock split `dualarm bench` reports). In 3-D: [`spatial`] (spatial serial arms read from MuJoCo
//! models: FK, `J`, `J_dot q_dot`, `M`, `h` with gravity, passive forces; eq. 1 in 3-D),
//! [`spatial_object`] (the object in SE(3), the 3-D grasp matrix and internal-wrench basis;
//! eqs. 2-5 in 3-D), [`spatial_plant`] (two or more spatial arms, the object and 6-D grasp springs:
//! the 3-D reference plant), [`spatial_control`] (both controllers in 3-D, the observer), [`spatial_kinematics`] (what
//! they share each period),
//! [`spatial_scenario`] (the 3-D scenario file), [`spatial_run`] (3-D runs in the one loop, their trace). Shared:
//! [`geometry`] (the plane and space, one grasp type for both), [`linkage`] (the internal forces of any number of hands, both dimensions: the virtual-linkage basis; the 3-D object's for three or more hands), [`external`] (a controller whose torques come from outside the core, observed as the built-in ones), [`abi`] (the C ABI of compiled controllers, `include/dualarm_controller.h`), [`error`] (one error type), [`schema`] (the keys of the files and their JSON Schema), [`strict`] (files read by serde with the strict
//! reader's errors: the JSON path, the value, the nearest valid key). Units
//! are SI, frames are the world's unless a name or doc says otherwise, and `F` is always the
//! force (and moment) the arms apply **on the object**.

#![warn(missing_docs)]

pub mod abi;
pub mod arm;
pub mod control;
pub mod decompose;
pub mod error;
pub mod external;
pub mod geometry;
pub mod grasp;
pub mod linkage;
pub mod model;
pub mod object;
pub mod run;
pub mod schema;
pub mod signals;
pub mod sim;
pub mod sim_rigid;
pub mod spatial;
pub mod spatial_control;
pub mod spatial_kinematics;
pub mod spatial_object;
pub mod spatial_plant;
pub mod spatial_run;
pub mod spatial_scenario;
pub mod strict;
pub mod timing;
pub mod trace;
pub mod trajectory;

pub use error::{Error, Result};
