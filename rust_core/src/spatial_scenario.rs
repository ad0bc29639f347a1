//! The 3-D scenario file (JSON, strict keys; `docs/scenes.md`): how long, the control period,
//! the object's trajectory ([`crate::trajectory::SpatialTrajectory`]), the internal-wrench
//! setpoint and the controller with its gains, read by serde and checked against the scene's
//! grasp ([`SpatialScenario::check_grasp`]).

use serde::Deserialize;

use crate::error::{Error, Result};
use crate::model::SingularOptions;
use crate::spatial_object::SpatialObject;
use crate::trajectory::{InternalSetpoint, SpatialTrajectory};

/// A 3-D scenario (JSON, strict keys; `docs/scenes.md`): how long, the control period, the
/// object's trajectory, the internal-wrench setpoint and the controller.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SpatialScenario {
    /// A name for reports.
    #[serde(default)]
    pub name: String,
    /// The scene file (read by the harness, relative to the scenario's folder).
    #[serde(default)]
    pub scene: String,
    /// Duration, s.
    pub duration: f64,
    /// Control period, s (torques held over it).
    #[serde(default = "default_dt")]
    pub dt: f64,
    /// Desired object motion.
    pub trajectory: SpatialTrajectory,
    /// Desired internal wrench.
    pub internal: InternalSetpoint,
    /// The controller and its gains.
    pub controller: SpatialControllerParams,
    /// Singularity handling of the decomposition.
    #[serde(default)]
    pub singular: SingularSettings,
}

fn default_dt() -> f64 {
    1e-3
}

/// [`SingularOptions`] as a scenario file writes them.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SingularSettings {
    /// Fallback below this `sigma_min / sigma_max`.
    #[serde(default = "default_cond")]
    pub cond_threshold: f64,
    /// The damped pseudo-inverse's largest damping, in units of `sigma_max`.
    #[serde(default = "default_cond")]
    pub damping: f64,
}

fn default_cond() -> f64 {
    0.05
}

impl Default for SingularSettings {
    fn default() -> Self {
        SingularSettings {
            cond_threshold: default_cond(),
            damping: default_cond(),
        }
    }
}

/// Which controller, with its gains.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum SpatialControllerParams {
    /// RAC (eq. 12).
    Rac(SpatialRacGains),
    /// Impedance (eq. 17).
    Impedance(SpatialImpedanceGains),
}

/// RAC gains (module doc): pose `kp` (1/s^2), `kd` (1/s), `ki` (1/s^3) on all six pose
/// components; internal force `kfp` (1), `kfi` (1/s); squeeze damping `kdi` (1/s); null
/// motion `kappa` (1/s per unit of `grad w`), `knull` (1/s), `knull_i` (1/s^2).
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SpatialRacGains {
    /// Pose stiffness, 1/s^2.
    pub kp: f64,
    /// Pose damping, 1/s.
    pub kd: f64,
    /// Pose integral, 1/s^3.
    pub ki: f64,
    /// Internal-force proportional gain.
    pub kfp: f64,
    /// Internal-force integral gain, 1/s.
    pub kfi: f64,
    /// Squeeze damping, 1/s.
    pub kdi: f64,
    /// Null-motion gain on `grad w`.
    pub kappa: f64,
    /// Null-velocity gain, 1/s.
    pub knull: f64,
    /// Null-velocity integral gain, 1/s^2.
    pub knull_i: f64,
}

/// Impedance gains (module doc): internal subspace `m_i` (kg), `b_i` (N s/m), `k_i` (N/m),
/// force gain `g` (1); object subspace `m_o`, `b_o`, `k_o`; null motion `kappa`, `b_null` (1/s);
/// the switch `load_push`.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SpatialImpedanceGains {
    /// Internal-subspace inertia.
    pub m_i: f64,
    /// Internal-subspace damping.
    pub b_i: f64,
    /// Internal-subspace stiffness.
    pub k_i: f64,
    /// Internal-force error gain.
    pub g: f64,
    /// Object-subspace inertia.
    pub m_o: f64,
    /// Object-subspace damping.
    pub b_o: f64,
    /// Object-subspace stiffness.
    pub k_o: f64,
    /// Null-motion gain on `grad w`.
    pub kappa: f64,
    /// Null-velocity gain, 1/s.
    pub b_null: f64,
    /// Push the desired hands by the compliance under the whole desired wrench `B V_Id + W^+
    /// L_d` (default); `false`: under `B V_Id` alone, the planar form, which leaves the object
    /// hanging by its weight's spring deflection (module doc, `docs/equations.md`).
    #[serde(default = "yes")]
    pub load_push: bool,
}

fn yes() -> bool {
    true
}

impl SpatialScenario {
    /// Parse a scenario from JSON text; `file` names it in errors.
    /// A key, type or value serde refuses names its JSON path, the value there and, for an
    /// unknown key, the nearest valid one ([`crate::strict::from_json`]).
    pub fn from_json(text: &str, file: &str) -> Result<SpatialScenario> {
        let s: SpatialScenario = crate::strict::from_json(text, file)?;
        s.validate(file)?;
        Ok(s)
    }

    fn validate(&self, file: &str) -> Result<()> {
        let bad = |path: &str, value: String, reason: &str| {
            Err(Error::Model {
                file: file.into(),
                path: path.into(),
                value,
                reason: reason.into(),
            })
        };
        if !(self.duration.is_finite() && self.duration > 0.0) {
            return bad("duration", self.duration.to_string(), "finite, > 0");
        }
        if !(self.dt.is_finite() && self.dt > 0.0 && self.dt <= self.duration) {
            return bad("dt", self.dt.to_string(), "finite, 0 < dt <= duration");
        }
        // the planar scenarios' bound (a run records every period: memory)
        if self.duration / self.dt > crate::model::MAX_STEPS as f64 {
            return bad(
                "duration",
                self.duration.to_string(),
                &format!(
                    "duration / dt = {:.3e} control periods; at most {:.0e} are allowed",
                    self.duration / self.dt,
                    crate::model::MAX_STEPS as f64
                ),
            );
        }
        if let Err((key, value, why)) = self.trajectory.path() {
            let path = if key.is_empty() {
                "trajectory".to_string()
            } else {
                format!("trajectory.{key}")
            };
            return bad(&path, value, &why);
        }
        let i = &self.internal;
        if !(i.setpoint.iter().all(|x| x.is_finite()) && i.ramp.is_finite() && i.ramp >= 0.0) {
            return bad("internal", format!("{i:?}"), "finite; ramp >= 0");
        }
        let gains: Vec<(&str, f64)> = match &self.controller {
            SpatialControllerParams::Rac(g) => vec![
                ("kp", g.kp),
                ("kd", g.kd),
                ("ki", g.ki),
                ("kfp", g.kfp),
                ("kfi", g.kfi),
                ("kdi", g.kdi),
                ("kappa", g.kappa),
                ("knull", g.knull),
                ("knull_i", g.knull_i),
            ],
            SpatialControllerParams::Impedance(g) => vec![
                ("m_i", g.m_i),
                ("b_i", g.b_i),
                ("k_i", g.k_i),
                ("g", g.g),
                ("m_o", g.m_o),
                ("b_o", g.b_o),
                ("k_o", g.k_o),
                ("kappa", g.kappa),
                ("b_null", g.b_null),
            ],
        };
        for (k, v) in gains {
            if !(v.is_finite() && v >= 0.0) {
                return bad(&format!("controller.{k}"), v.to_string(), "finite, >= 0");
            }
        }
        if let SpatialControllerParams::Impedance(g) = &self.controller {
            if g.m_i <= 0.0 || g.m_o <= 0.0 {
                return bad(
                    "controller.m_i, m_o",
                    format!("{}, {}", g.m_i, g.m_o),
                    "> 0",
                );
            }
        }
        let s = &self.singular;
        if !(s.cond_threshold > 0.0 && s.cond_threshold < 1.0 && s.damping > 0.0) {
            return bad(
                "singular",
                format!("{s:?}"),
                "0 < cond_threshold < 1, damping > 0",
            );
        }
        Ok(())
    }

    /// The number of internal components the setpoint must have for the grasp of `body` (its
    /// hands and grasp type); an error naming the scenario and the components when it has
    /// another.
    pub fn check_grasp(&self, body: &SpatialObject, file: &str) -> Result<()> {
        let n = body.n_internal();
        if self.internal.setpoint.len() != n {
            return Err(Error::Model {
                file: file.into(),
                path: "internal.setpoint".into(),
                value: format!("{:?}", self.internal.setpoint),
                reason: format!(
                    "the grasp has {n} internal components ({})",
                    body.internal_names().join(", ")
                ),
            });
        }
        Ok(())
    }
}

/// The decomposition's singular options of scenario `s`.
pub(crate) fn singular_options(s: &SpatialScenario) -> SingularOptions {
    SingularOptions {
        cond_threshold: s.singular.cond_threshold,
        damping: s.singular.damping,
    }
}
