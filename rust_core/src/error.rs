//! The crate's one error type.
//!
//! Every variant carries structured fields so that callers (and the Python layer, which maps
//! variants onto an exception tree rooted at `dualarm.DualArmError`) can say exactly what was
//! wrong: which file, which JSON path, which value.

use thiserror::Error;

/// Errors of model loading, scenario set-up and control.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// A model or scenario file could not be read from disk.
    #[error("{file}: cannot read: {reason}")]
    Io {
        /// Path of the file as given.
        file: String,
        /// The operating system's reason.
        reason: String,
    },
    /// A model or scenario file is not valid JSON.
    #[error("{file}: malformed JSON at line {line}, column {column}: {reason}")]
    Json {
        /// Path of the file as given.
        file: String,
        /// 1-based line of the syntax error.
        line: usize,
        /// 1-based column of the syntax error.
        column: usize,
        /// serde_json's message.
        reason: String,
    },
    /// A file is valid JSON but not of its schema: an unknown or missing key, a value of the
    /// wrong type (serde's message, with the line and column).
    #[error("{file}: {reason}")]
    Schema {
        /// Path of the file as given.
        file: String,
        /// What is wrong and where.
        reason: String,
    },
    /// A field of a model or scenario file is missing, has the wrong type or an invalid value.
    #[error("{file}: {path} = {value}: {reason}")]
    Model {
        /// Path of the file as given (or `<string>` for in-memory JSON).
        file: String,
        /// JSON path of the field, e.g. `arms[0].masses[2]`.
        path: String,
        /// The offending value as JSON text (`<missing>` when absent).
        value: String,
        /// What is wrong with it.
        reason: String,
    },
    /// An initial grasp cannot be reached by an arm.
    #[error("arm {arm}: grasp unreachable: wrist at distance {distance:.6} m from the base, reach {reach_min:.6}..{reach_max:.6} m")]
    Unreachable {
        /// Arm index (0 or 1).
        arm: usize,
        /// Distance from the base to the wrist point that the first two links must reach, m.
        distance: f64,
        /// Smallest reachable distance |l1 - l2|, m.
        reach_min: f64,
        /// Largest reachable distance l1 + l2, m.
        reach_max: f64,
    },
    /// A spatial arm cannot reach a hand pose (inverse kinematics did not converge).
    #[error("{what}: hand pose unreachable from the seed: {position_error:.3e} m and {angle_error:.3e} rad off after {iterations} iterations")]
    PoseUnreachable {
        /// Which arm or pose (for the message).
        what: String,
        /// Remaining distance of the hand origin from the target, m.
        position_error: f64,
        /// Remaining rotation angle of the hand from the target, rad.
        angle_error: f64,
        /// Iterations run.
        iterations: usize,
    },
    /// A NaN or infinite value was given where a finite number is required.
    #[error("non-finite value in {what}[{index}]")]
    NonFinite {
        /// Name of the vector, e.g. `measurement.q`.
        what: String,
        /// Index of the first non-finite entry.
        index: usize,
    },
    /// A finite value beyond the documented plausibility bound of its kind (a sensor glitch or
    /// a unit error that would drive the controller to absurd torques).
    #[error("{what}[{index}] = {value:e}: beyond the plausible bound +-{bound:e}")]
    OutOfRange {
        /// Name of the vector, e.g. `measurement.q`.
        what: String,
        /// Index of the first offending entry.
        index: usize,
        /// Its value.
        value: f64,
        /// The bound, in the vector's unit.
        bound: f64,
    },
    /// A vector or matrix has the wrong size.
    #[error("{what}: expected {expected} values, got {got}")]
    Dimension {
        /// Name of the argument.
        what: String,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// A controller the core does not own (a user's, through the bindings) failed.
    #[error("{reason}")]
    External {
        /// What the controller reported.
        reason: String,
    },
    /// The closed-chain simulation left its valid region (contact lost badly, or non-finite state).
    #[error("simulation failed at t = {t:.4} s: {reason}")]
    Simulation {
        /// Simulated time, s.
        t: f64,
        /// What happened.
        reason: String,
    },
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, Error>;

/// Check that every entry of `v` is finite; `what` names the vector in the error.
pub fn check_finite(what: &str, v: &[f64]) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(Error::NonFinite {
            what: what.to_string(),
            index,
        }),
        None => Ok(()),
    }
}

/// Check that every entry of `v` lies within `+-bound`; `what` names the vector in the error.
pub fn check_bound(what: &str, v: &[f64], bound: f64) -> Result<()> {
    match v.iter().position(|x| x.abs() > bound) {
        Some(index) => Err(Error::OutOfRange {
            what: what.to_string(),
            index,
            value: v[index],
            bound,
        }),
        None => Ok(()),
    }
}

/// Check that `v` has `expected` entries; `what` names the vector in the error.
pub fn check_len(what: &str, v: &[f64], expected: usize) -> Result<()> {
    if v.len() == expected {
        Ok(())
    } else {
        Err(Error::Dimension {
            what: what.to_string(),
            expected,
            got: v.len(),
        })
    }
}
