//! Model and scenario files (JSON), validated field by field.
//!
//! Units are SI throughout: metres, kilograms, seconds, radians, newtons. The world frame is the
//! horizontal plane (x right, y up in the figures); gravity is normal to it and does no work.
//!
//! A *model* file holds the physical parameters: two arms (base pose, link lengths, masses,
//! optional per-link inertia about the COM), the object (mass, inertia, half-length `a`, grasp
//! type) and the contact (`K_stiff`, `D_stiff`, `pad_mass`), plus the reference initial grasp.
//! A *scenario* file names a model file (relative to itself) and adds the run: duration, period,
//! object trajectory, desired internal force and the controller with its gains and switches.
//!
//! Every accessor records the JSON path it reads, so that any error names the file, the path
//! (`arms[1].masses[2]`) and the offending value.

use serde_json::Value;
use std::sync::Arc;

use crate::schema;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::spatial_object::MAX_HANDS;

/// Largest number of links an arm may have: the loader refuses more, and the kinematics,
/// decomposition and controllers size their stack storage by it.
pub const MAX_LINKS: usize = 16;

pub use crate::geometry::{Dim, GraspType};

/// Parameters of one planar serial arm with revolute joints about z.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmParams {
    /// Base position in the world frame, m.
    pub base: [f64; 2],
    /// Base orientation: angle of the first joint's zero direction from world x, rad.
    pub base_angle: f64,
    /// Link lengths `l_j`, m (`n` entries).
    pub lengths: Vec<f64>,
    /// Link masses `m_j`, kg; each link's COM sits at `l_j / 2` on the link axis.
    pub masses: Vec<f64>,
    /// Link inertias about the COM, `I_zz`, kg m^2; a uniform bar `m l^2 / 12` unless overridden.
    pub inertias: Vec<f64>,
}

impl ArmParams {
    /// Number of joints `n`.
    pub fn n(&self) -> usize {
        self.lengths.len()
    }
}

/// Parameters of the held object.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectParams {
    /// Mass `m_o`, kg.
    pub mass: f64,
    /// Inertia about the centre, `I_o`, kg m^2 (box `m (w^2 + h^2) / 12` unless given).
    pub inertia: f64,
    /// Half distance between the two contacts, `a`, m: by default the two arms hold the object
    /// at body `(-a, 0)` and `(+a, 0)`; with [`ObjectParams::contacts`] given, the grasp's length
    /// scale only (the default rotational stiffness `K_stiff a^2` and pad inertia).
    pub half_length: f64,
    /// Box size (width along the grip, height), m; used for drawing and the MuJoCo geometry.
    pub size: [f64; 2],
    /// Grasp type.
    pub grasp: GraspType,
    /// Where each arm holds the object (`object.contacts`), one per arm; None: two arms at the
    /// end faces `(-a, 0)`, `(+a, 0)` with inward normals `+x`, `-x` ([`ObjectParams::sites`]).
    pub contacts: Option<Vec<ContactSite>>,
}

/// Where one arm holds the object: a point of the undeformed surface and the inward normal
/// there, object frame (the arm's normal force pushes along `normal`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactSite {
    /// The contact point `d_i`, object frame, m.
    pub at: [f64; 2],
    /// The inward unit normal `nu_b,i`, object frame.
    pub normal: [f64; 2],
}

/// The virtual linkage ([`crate::linkage::Linkage`]) of planar `grasp` contacts at `sites`
/// (object frame): the internal-force basis of three or more arms; an error naming `source`
/// for sites the linkage refuses (two at one point, a number that is not finite).
pub fn site_linkage(
    grasp: GraspType,
    sites: &[ContactSite],
    source: &str,
) -> Result<crate::linkage::Linkage> {
    let hands: Vec<nalgebra::Vector3<f64>> = sites
        .iter()
        .map(|s| nalgebra::Vector3::new(s.at[0], s.at[1], 0.0))
        .collect();
    crate::linkage::Linkage::new(Dim::Plane, grasp, &hands, source)
}

impl ObjectParams {
    /// The contact sites in arm order: [`ObjectParams::contacts`], or the two end faces.
    pub fn sites(&self) -> Vec<ContactSite> {
        match &self.contacts {
            Some(c) => c.clone(),
            None => {
                let a = self.half_length;
                vec![
                    ContactSite {
                        at: [-a, 0.0],
                        normal: [1.0, 0.0],
                    },
                    ContactSite {
                        at: [a, 0.0],
                        normal: [-1.0, 0.0],
                    },
                ]
            }
        }
    }
}

/// Compliant contact parameters (eq. 13).
#[derive(Debug, Clone, PartialEq)]
pub struct ContactParams {
    /// Normal stiffness `K_stiff`, N/m.
    pub k_stiff: f64,
    /// Normal damping `D_stiff`, N s/m (0 for the ideal paper contact).
    pub d_stiff: f64,
    /// Point mass carried at each tip (the MuJoCo pad), kg (0 for the ideal paper contact).
    pub pad_mass: f64,
    /// Rigid grasp: tangential (shear) stiffness of each hand's coupling, N/m (default
    /// `K_stiff`).
    pub k_shear: f64,
    /// Rigid grasp: tangential damping, N s/m (default `D_stiff`).
    pub d_shear: f64,
    /// Rigid grasp: rotational stiffness, N m/rad (default `K_stiff a^2`, `a` the object's
    /// half-length: the pair of contacts' own scale).
    pub k_rot: f64,
    /// Rigid grasp: rotational damping, N m s/rad (default `D_stiff a^2`).
    pub d_rot: f64,
    /// Rigid grasp: the pad's rotational inertia about its centre at the tip, kg m^2 (default
    /// `pad_mass a^2 / 3`: the pad's mass spread over `a` on either side of the tip, 3.3e-5 for
    /// the paper's 10 g and `a = 0.1 m`, under 1 % of the last link's. MuJoCo's weld holds the
    /// pad with a stiffness proportional to this inertia: a 2 cm cube's 6.7e-7 made the weld
    /// the largest Rust-MuJoCo difference, above the gate's ceilings on stiff contacts).
    pub pad_inertia: f64,
}

/// Rule and data of the initial grasp, solved by analytic planar IK (`grasp::initial_grasp`).
#[derive(Debug, Clone, PartialEq)]
pub struct GraspParams {
    /// Initial object pose `(x, y, theta)` in the world, m and rad.
    pub object_pose: [f64; 3],
    /// Initial penetration of each tip into the undeformed surface, m (> 0).
    pub delta_0: f64,
    /// Per arm, the world angles of links 3..n (n - 2 values each), rad: the redundancy rule.
    pub tail_angles: Vec<Vec<f64>>,
    /// Per arm, the sign of the elbow angle `q_2` (+1 or -1).
    pub elbow: Vec<f64>,
}

/// A complete physical model: the arms (two to [`crate::spatial_object::MAX_HANDS`]), object,
/// contact and reference grasp.
///
/// Built once from the model file and never changed: the arms' and the object's parameters
/// are held by [`Arc`], and every [`crate::arm::Arm`], [`crate::object::Object`], controller,
/// plant and binding getter built from the model shares them (an [`Arc`] clone, no copy).
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Name of the model (the file's `name`).
    pub name: String,
    /// File the model was read from (or `<string>`).
    pub file: String,
    /// The arms, in the order of the object's contacts.
    pub arms: Vec<Arc<ArmParams>>,
    /// The object.
    pub object: Arc<ObjectParams>,
    /// The contact, shared with every plant and controller built on this model.
    pub contact: Arc<ContactParams>,
    /// The reference initial grasp.
    pub grasp: GraspParams,
}

/// One number of a model file, by its place in the file (the names are the file's: one name per
/// parameter): what the harness perturbs to rank its suspects and to plant errors
/// ([`Model::with_value`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Parameter {
    /// `arms[arm].masses[link]`, kg.
    LinkMass {
        /// Arm, 0 or 1.
        arm: usize,
        /// Link, 0-based.
        link: usize,
    },
    /// `arms[arm].lengths[link]`, m.
    LinkLength {
        /// Arm, 0 or 1.
        arm: usize,
        /// Link, 0-based.
        link: usize,
    },
    /// `arms[arm].inertias[link]`, kg m^2.
    LinkInertia {
        /// Arm, 0 or 1.
        arm: usize,
        /// Link, 0-based.
        link: usize,
    },
    /// `arms[arm].base[axis]`, m.
    Base {
        /// Arm, 0 or 1.
        arm: usize,
        /// Axis, 0 (x) or 1 (y).
        axis: usize,
    },
    /// `arms[arm].base_angle`, rad.
    BaseAngle {
        /// Arm, 0 or 1.
        arm: usize,
    },
    /// `object.mass`, kg.
    ObjectMass,
    /// `object.inertia`, kg m^2.
    ObjectInertia,
    /// `object.half_length`, m.
    HalfLength,
    /// `contact.K_stiff`, N/m.
    KStiff,
    /// `contact.D_stiff`, N s/m.
    DStiff,
    /// `contact.pad_mass`, kg.
    PadMass,
    /// `contact.K_shear`, N/m.
    KShear,
    /// `contact.D_shear`, N s/m.
    DShear,
    /// `contact.K_rot`, N m/rad.
    KRot,
    /// `contact.D_rot`, N m s/rad.
    DRot,
    /// `contact.pad_inertia`, kg m^2.
    PadInertia,
    /// `grasp.delta_0`, m.
    Delta0,
}

impl Parameter {
    /// The parameter at a file path given as keys and indices (`["arms", 0, "masses", 2]`,
    /// `["contact", "K_stiff"]`), each an [`PathKey`]; None for a path that names no number
    /// of [`Parameter`].
    pub fn at(path: &[PathKey<'_>]) -> Option<Parameter> {
        use PathKey::{Index as I, Key as K};
        Some(match path {
            [K("arms"), I(arm), K("masses"), I(link)] => Parameter::LinkMass {
                arm: *arm,
                link: *link,
            },
            [K("arms"), I(arm), K("lengths"), I(link)] => Parameter::LinkLength {
                arm: *arm,
                link: *link,
            },
            [K("arms"), I(arm), K("inertias"), I(link)] => Parameter::LinkInertia {
                arm: *arm,
                link: *link,
            },
            [K("arms"), I(arm), K("base"), I(axis)] if *axis < 2 => Parameter::Base {
                arm: *arm,
                axis: *axis,
            },
            [K("arms"), I(arm), K("base_angle")] => Parameter::BaseAngle { arm: *arm },
            [K("object"), K("mass")] => Parameter::ObjectMass,
            [K("object"), K("inertia")] => Parameter::ObjectInertia,
            [K("object"), K("half_length")] => Parameter::HalfLength,
            [K("contact"), K("K_stiff")] => Parameter::KStiff,
            [K("contact"), K("D_stiff")] => Parameter::DStiff,
            [K("contact"), K("pad_mass")] => Parameter::PadMass,
            [K("contact"), K("K_shear")] => Parameter::KShear,
            [K("contact"), K("D_shear")] => Parameter::DShear,
            [K("contact"), K("K_rot")] => Parameter::KRot,
            [K("contact"), K("D_rot")] => Parameter::DRot,
            [K("contact"), K("pad_inertia")] => Parameter::PadInertia,
            [K("grasp"), K("delta_0")] => Parameter::Delta0,
            _ => return None,
        })
    }

    /// The JSON path as the loader's errors write it (`arms[0].masses[2]`).
    pub fn path(&self) -> String {
        match self {
            Parameter::LinkMass { arm, link } => format!("arms[{arm}].masses[{link}]"),
            Parameter::LinkLength { arm, link } => format!("arms[{arm}].lengths[{link}]"),
            Parameter::LinkInertia { arm, link } => format!("arms[{arm}].inertias[{link}]"),
            Parameter::Base { arm, axis } => format!("arms[{arm}].base[{axis}]"),
            Parameter::BaseAngle { arm } => format!("arms[{arm}].base_angle"),
            Parameter::ObjectMass => "object.mass".into(),
            Parameter::ObjectInertia => "object.inertia".into(),
            Parameter::HalfLength => "object.half_length".into(),
            Parameter::KStiff => "contact.K_stiff".into(),
            Parameter::DStiff => "contact.D_stiff".into(),
            Parameter::PadMass => "contact.pad_mass".into(),
            Parameter::KShear => "contact.K_shear".into(),
            Parameter::DShear => "contact.D_shear".into(),
            Parameter::KRot => "contact.K_rot".into(),
            Parameter::DRot => "contact.D_rot".into(),
            Parameter::PadInertia => "contact.pad_inertia".into(),
            Parameter::Delta0 => "grasp.delta_0".into(),
        }
    }

    /// The loader's rule for the value: `Some(true)` positive, `Some(false)` non-negative,
    /// None any finite number (a base position or angle).
    fn sign_rule(&self) -> Option<bool> {
        match self {
            Parameter::Base { .. } | Parameter::BaseAngle { .. } => None,
            Parameter::DStiff
            | Parameter::PadMass
            | Parameter::DShear
            | Parameter::DRot
            | Parameter::PadInertia => Some(false),
            _ => Some(true),
        }
    }
}

/// One step of a path into a model file: an object key or an array index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PathKey<'a> {
    /// An object's key.
    Key(&'a str),
    /// An array's index.
    Index(usize),
}

impl Model {
    /// This model with parameter `p` set to `value` (its unit) and `file` as its name in
    /// messages; every other number unchanged (a default the file left out stays the value it
    /// was derived as: a link's inertia does not follow its mass). The value meets the
    /// loader's rule for that field (positive, non-negative or finite), else the loader's
    /// error. The arms and the object not touched stay shared with this model. One coupling
    /// is kept: an object whose `size[0]` is `2 half_length` (gripped at its end faces) keeps
    /// that length when `half_length` moves.
    pub fn with_value(&self, p: Parameter, value: f64, file: &str) -> Result<Model> {
        let bad = |reason: &str| Error::Model {
            file: file.to_string(),
            path: p.path(),
            value: value.to_string(),
            reason: reason.to_string(),
        };
        if !value.is_finite() {
            return Err(bad("must be a finite number"));
        }
        match p.sign_rule() {
            Some(true) if value <= 0.0 => return Err(bad("must be positive")),
            Some(false) if value < 0.0 => return Err(bad("must be non-negative")),
            _ => {}
        }
        let mut m = self.clone();
        m.file = file.to_string();
        let arm_slot = |m: &mut Model, arm: usize, link: Option<usize>| -> Result<()> {
            let ok = arm < m.arms.len() && link.is_none_or(|k| k < m.arms[arm].n());
            if ok {
                Ok(())
            } else {
                Err(bad("no such link"))
            }
        };
        match p {
            Parameter::LinkMass { arm, link } => {
                arm_slot(&mut m, arm, Some(link))?;
                Arc::make_mut(&mut m.arms[arm]).masses[link] = value;
            }
            Parameter::LinkLength { arm, link } => {
                arm_slot(&mut m, arm, Some(link))?;
                Arc::make_mut(&mut m.arms[arm]).lengths[link] = value;
            }
            Parameter::LinkInertia { arm, link } => {
                arm_slot(&mut m, arm, Some(link))?;
                Arc::make_mut(&mut m.arms[arm]).inertias[link] = value;
            }
            Parameter::Base { arm, axis } => {
                arm_slot(&mut m, arm, None)?;
                Arc::make_mut(&mut m.arms[arm]).base[axis] = value;
            }
            Parameter::BaseAngle { arm } => {
                arm_slot(&mut m, arm, None)?;
                Arc::make_mut(&mut m.arms[arm]).base_angle = value;
            }
            Parameter::ObjectMass => Arc::make_mut(&mut m.object).mass = value,
            Parameter::ObjectInertia => Arc::make_mut(&mut m.object).inertia = value,
            Parameter::HalfLength => {
                // a box gripped at its end faces (size[0] = 2 half_length) keeps that length
                let o = Arc::make_mut(&mut m.object);
                if (o.size[0] - 2.0 * o.half_length).abs() < 1e-12 {
                    o.size[0] = 2.0 * value;
                }
                o.half_length = value;
            }
            Parameter::KStiff => Arc::make_mut(&mut m.contact).k_stiff = value,
            Parameter::DStiff => Arc::make_mut(&mut m.contact).d_stiff = value,
            Parameter::PadMass => Arc::make_mut(&mut m.contact).pad_mass = value,
            Parameter::KShear => Arc::make_mut(&mut m.contact).k_shear = value,
            Parameter::DShear => Arc::make_mut(&mut m.contact).d_shear = value,
            Parameter::KRot => Arc::make_mut(&mut m.contact).k_rot = value,
            Parameter::DRot => Arc::make_mut(&mut m.contact).d_rot = value,
            Parameter::PadInertia => Arc::make_mut(&mut m.contact).pad_inertia = value,
            Parameter::Delta0 => m.grasp.delta_0 = value,
        }
        Ok(m)
    }

    /// The value of parameter `p` (its unit), or None for a link or arm it does not have.
    pub fn value(&self, p: Parameter) -> Option<f64> {
        let arm = |i: usize| self.arms.get(i);
        Some(match p {
            Parameter::LinkMass { arm: a, link } => *arm(a)?.masses.get(link)?,
            Parameter::LinkLength { arm: a, link } => *arm(a)?.lengths.get(link)?,
            Parameter::LinkInertia { arm: a, link } => *arm(a)?.inertias.get(link)?,
            Parameter::Base { arm: a, axis } => *arm(a)?.base.get(axis)?,
            Parameter::BaseAngle { arm: a } => arm(a)?.base_angle,
            Parameter::ObjectMass => self.object.mass,
            Parameter::ObjectInertia => self.object.inertia,
            Parameter::HalfLength => self.object.half_length,
            Parameter::KStiff => self.contact.k_stiff,
            Parameter::DStiff => self.contact.d_stiff,
            Parameter::PadMass => self.contact.pad_mass,
            Parameter::KShear => self.contact.k_shear,
            Parameter::DShear => self.contact.d_shear,
            Parameter::KRot => self.contact.k_rot,
            Parameter::DRot => self.contact.d_rot,
            Parameter::PadInertia => self.contact.pad_inertia,
            Parameter::Delta0 => self.grasp.delta_0,
        })
    }
}

/// Which controller a scenario runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControllerKind {
    /// Resolved-acceleration control with PI internal-force control (eq. 12).
    Rac,
    /// Impedance control decoupled in three subspaces (eq. 17).
    Impedance,
}

/// Gains and switches of the RAC controller (eq. 12). Scalars act on every component.
#[derive(Debug, Clone, PartialEq)]
pub struct RacGains {
    /// Object pose proportional gain `K_p`, 1/s^2.
    pub kp: f64,
    /// Object pose derivative gain `K_d`, 1/s.
    pub kd: f64,
    /// Object pose integral gain `K_i`, 1/s^3.
    pub ki: f64,
    /// Internal force proportional gain `K_fp`, dimensionless.
    pub kfp: f64,
    /// Internal force integral gain `K_fi`, 1/s.
    pub kfi: f64,
    /// Null velocity proportional gain `K_null`, 1/s.
    pub knull: f64,
    /// Null velocity integral gain `K_null,i`, 1/s^2.
    pub knull_i: f64,
    /// Manipulability gradient gain `kappa`, 1/(m^2 s) with `w` in m^2.
    pub kappa: f64,
    /// Squeeze damping `K_dI`, 1/s (change 2 of docs/equations.md; used when `squeeze_damping`).
    pub kdi: f64,
    /// Change 1: pose-error velocity from the tips, `(W W^T)^-1 W J q_dot`, instead of `phi_dot`.
    pub tip_velocity_feedback: bool,
    /// Change 2: add `-K_dI B (B^T B)^-1 B^T J q_dot` to the task acceleration.
    pub squeeze_damping: bool,
    /// Change 4 (rigid grasp): the proportional force term feeds back the compliance-weighted
    /// internal force `(B^T C B)^-1 B^T C F` instead of `V_I`; no effect on the point grasp.
    pub weighted_force_feedback: bool,
}

impl Default for RacGains {
    /// The paper's gains (section 3.2) with the two changes of docs/equations.md switched on.
    fn default() -> Self {
        RacGains {
            kp: 140.0,
            kd: 70.0,
            ki: 50.0,
            kfp: 5.0,
            kfi: 30.0,
            knull: 100.0,
            knull_i: 10.0,
            kappa: 100.0,
            kdi: 90.0,
            tip_velocity_feedback: true,
            squeeze_damping: true,
            weighted_force_feedback: true,
        }
    }
}

/// Gains and switches of the impedance controller (eqs. 14-17).
#[derive(Debug, Clone, PartialEq)]
pub struct ImpedanceGains {
    /// Internal-space inertia `M_I`.
    pub m_i: f64,
    /// Internal-space damping `B_I`.
    pub b_i: f64,
    /// Internal-space stiffness `K_I`.
    pub k_i: f64,
    /// Orthogonal-space inertia `M_O`.
    pub m_o: f64,
    /// Orthogonal-space damping `B_O`.
    pub b_o: f64,
    /// Orthogonal-space stiffness `K_O`.
    pub k_o: f64,
    /// Null-space inertia `M_null`.
    pub m_null: f64,
    /// Null-space damping `B_null`.
    pub b_null: f64,
    /// Manipulability gradient gain `kappa`.
    pub kappa: f64,
    /// Change 3: use `+(f_Id - f_I)` (force on the object); `false` is the printed `-(f_Id - f_I)`.
    pub corrected_force_sign: bool,
    /// Use the projection `B (B^T B)^-1` (true) or the printed `B` (false) in the internal term.
    pub b_projection: bool,
    /// Push the desired contact points inward by `delta_d = f_Id / K_stiff` (true, docs/equations.md).
    pub push_desired: bool,
    /// Change 5 (rigid grasp): the force error enters as `K_stiff (B^T B)^-1 B^T C B (f_Id - f_I)`;
    /// no effect on the point grasp.
    pub weighted_force_error: bool,
}

impl Default for ImpedanceGains {
    /// The paper's gains (section 3.3) with the corrections of docs/equations.md switched on.
    fn default() -> Self {
        ImpedanceGains {
            m_i: 1.0,
            b_i: 200.0,
            k_i: 150.0,
            m_o: 10.0,
            b_o: 160.0,
            k_o: 200.0,
            m_null: 1.0,
            b_null: 100.0,
            kappa: 100.0,
            corrected_force_sign: true,
            b_projection: true,
            push_desired: true,
            weighted_force_error: true,
        }
    }
}

/// Controller settings of a scenario.
#[derive(Debug, Clone, PartialEq)]
pub enum ControllerParams {
    /// RAC (eq. 12).
    Rac(RacGains),
    /// Impedance (eq. 17).
    Impedance(ImpedanceGains),
}

impl ControllerParams {
    /// Which controller.
    pub fn kind(&self) -> ControllerKind {
        match self {
            ControllerParams::Rac(_) => ControllerKind::Rac,
            ControllerParams::Impedance(_) => ControllerKind::Impedance,
        }
    }
}

/// Options of the singularity handling of the decomposition (eq. 9 and its fallback; see
/// `decompose.rs` for the damped forms).
#[derive(Debug, Clone, PartialEq)]
pub struct SingularOptions {
    /// Fallback when `sigma_min(J) / sigma_max(J)` drops below this. Smaller values keep the
    /// exact eq. 7 longer (better tracking, larger joint rates and torques near the
    /// singularity). Default 0.05: the paper runs stay above 0.26; an arm driven to full
    /// stretch without the fallback reached 8e-3 with torques of 1e5 N m and diverged.
    pub cond_threshold: f64,
    /// Largest damping `lambda` of the damped pseudo-inverse `sigma / (sigma^2 + lambda^2)`, in
    /// units of `sigma_max` (reached at `sigma_min = 0`). Larger values bound joint rates
    /// more and track worse.
    pub damping: f64,
}

impl Default for SingularOptions {
    fn default() -> Self {
        SingularOptions {
            cond_threshold: 0.05,
            damping: 0.05,
        }
    }
}

/// A scenario: model + run settings + controller.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Name (the file's `name`).
    pub name: String,
    /// File the scenario was read from.
    pub file: String,
    /// The physical model (from the file that `model` names), built once and shared by every
    /// controller, plant and binding that uses this scenario.
    pub model: Arc<Model>,
    /// Duration of the run, s.
    pub t_end: f64,
    /// Control and integration period, s.
    pub dt: f64,
    /// Integration sub-steps of the Rust plant per control period (1 = same dt as MuJoCo).
    pub substeps: usize,
    /// Goal object pose `(x, y, theta)`, m and rad.
    pub goal: [f64; 3],
    /// Start time of the quintic motion, s.
    pub move_start: f64,
    /// Duration of the motion, s (then hold; with waypoints, from `move_start` to the last).
    pub move_duration: f64,
    /// The poses the object passes through, `(t, (x, y, theta))` (s; m, rad), times
    /// increasing after `move_start`; empty: one quintic to `goal` (the shorthand). With
    /// waypoints, `goal` is the last one's pose.
    pub waypoints: Vec<(f64, [f64; 3])>,
    /// Desired internal force `V_Id` (compression, N; for a rigid grasp also shear N, bending N m).
    pub v_id: Vec<f64>,
    /// Ramp time of the desired internal force, s (0 = step at t = 0).
    pub force_ramp: f64,
    /// Controller and gains.
    pub controller: ControllerParams,
    /// Singularity handling.
    pub singular: SingularOptions,
    /// The scenario as read, one JSON document with its model inline (the `model` file's
    /// object in place of its name): what a compiled controller is created with (its ABI's
    /// `scenario_json`). Variants the harness derives (`with_kappa`, `with_model`) keep the
    /// document of the file.
    pub document: Arc<str>,
}

/// Largest number of control periods a scenario may ask for (`t_end / dt`; 1000 s at 1 kHz).
/// A run records every period: measured at this length, `dualarm.simulate` peaks at 0.73 GB
/// (the Rust trace and its Python copy), so memory stays below 1 GB; 1e7 periods took 7 GB.
pub const MAX_STEPS: usize = 1_000_000;

/// Path-tracking reader over a JSON value: every failure names file, path and value.
struct Reader<'a> {
    file: &'a str,
}

impl Reader<'_> {
    fn err(&self, path: &str, value: Option<&Value>, reason: impl Into<String>) -> Error {
        Error::Model {
            file: self.file.to_string(),
            path: path.to_string(),
            value: value
                .map(|v| v.to_string())
                .unwrap_or_else(|| "<missing>".to_string()),
            reason: reason.into(),
        }
    }

    /// Refuse any key of the object `obj` (at `path`) that is not in `allowed`, naming the
    /// JSON path and the nearest valid key. A non-object `obj` (e.g. an absent section read as
    /// null) has no keys to check.
    fn known_keys(&self, obj: &Value, path: &str, allowed: &[&str]) -> Result<()> {
        let Some(map) = obj.as_object() else {
            return Ok(());
        };
        for key in map.keys() {
            if allowed.contains(&key.as_str()) {
                continue;
            }
            let hint = crate::strict::unknown_key(key, allowed);
            return Err(self.err(&join(path, key), map.get(key), hint));
        }
        Ok(())
    }

    fn field<'v>(&self, obj: &'v Value, path: &str, key: &str) -> Result<&'v Value> {
        let p = join(path, key);
        match obj {
            Value::Object(map) => map
                .get(key)
                .ok_or_else(|| self.err(&p, None, "required field is missing")),
            _ => Err(self.err(path, Some(obj), "expected an object")),
        }
    }

    fn opt<'v>(&self, obj: &'v Value, key: &str) -> Option<&'v Value> {
        match obj {
            Value::Object(map) => map.get(key).filter(|v| !v.is_null()),
            _ => None,
        }
    }

    fn num(&self, v: &Value, path: &str) -> Result<f64> {
        let x = v
            .as_f64()
            .ok_or_else(|| self.err(path, Some(v), "expected a number"))?;
        if !x.is_finite() {
            return Err(self.err(path, Some(v), "must be finite"));
        }
        Ok(x)
    }

    fn f64_at(&self, obj: &Value, path: &str, key: &str) -> Result<f64> {
        let v = self.field(obj, path, key)?;
        self.num(v, &join(path, key))
    }

    fn positive_at(&self, obj: &Value, path: &str, key: &str) -> Result<f64> {
        let x = self.f64_at(obj, path, key)?;
        self.positive(x, obj, path, key)
    }

    fn positive(&self, x: f64, obj: &Value, path: &str, key: &str) -> Result<f64> {
        if x > 0.0 {
            Ok(x)
        } else {
            Err(self.err(&join(path, key), self.opt(obj, key), "must be positive"))
        }
    }

    fn nonneg_at(&self, obj: &Value, path: &str, key: &str) -> Result<f64> {
        let x = self.f64_at(obj, path, key)?;
        if x >= 0.0 {
            Ok(x)
        } else {
            Err(self.err(&join(path, key), self.opt(obj, key), "must be >= 0"))
        }
    }

    fn opt_f64(&self, obj: &Value, path: &str, key: &str, default: f64) -> Result<f64> {
        match self.opt(obj, key) {
            Some(v) => self.num(v, &join(path, key)),
            None => Ok(default),
        }
    }

    fn opt_nonneg(&self, obj: &Value, path: &str, key: &str, default: f64) -> Result<f64> {
        let x = self.opt_f64(obj, path, key, default)?;
        if x >= 0.0 {
            Ok(x)
        } else {
            Err(self.err(&join(path, key), self.opt(obj, key), "must be >= 0"))
        }
    }

    fn opt_bool(&self, obj: &Value, path: &str, key: &str, default: bool) -> Result<bool> {
        match self.opt(obj, key) {
            Some(v) => v
                .as_bool()
                .ok_or_else(|| self.err(&join(path, key), Some(v), "expected true or false")),
            None => Ok(default),
        }
    }

    fn array<'v>(&self, v: &'v Value, path: &str) -> Result<&'v Vec<Value>> {
        v.as_array()
            .ok_or_else(|| self.err(path, Some(v), "expected an array"))
    }

    /// Array of numbers; `len` = Some(k) requires exactly k entries.
    fn nums(&self, v: &Value, path: &str, len: Option<usize>) -> Result<Vec<f64>> {
        let arr = self.array(v, path)?;
        if let Some(k) = len {
            if arr.len() != k {
                return Err(self.err(
                    path,
                    Some(v),
                    format!("expected {k} numbers, got {}", arr.len()),
                ));
            }
        }
        arr.iter()
            .enumerate()
            .map(|(i, x)| self.num(x, &format!("{path}[{i}]")))
            .collect()
    }

    fn nums_at(&self, obj: &Value, path: &str, key: &str, len: Option<usize>) -> Result<Vec<f64>> {
        let v = self.field(obj, path, key)?;
        self.nums(v, &join(path, key), len)
    }

    fn str_at<'v>(&self, obj: &'v Value, path: &str, key: &str) -> Result<&'v str> {
        let v = self.field(obj, path, key)?;
        v.as_str()
            .ok_or_else(|| self.err(&join(path, key), Some(v), "expected a string"))
    }

    fn arm(&self, v: &Value, path: &str) -> Result<ArmParams> {
        self.known_keys(v, path, &schema::names(schema::ARM))?;
        let base = self.nums_at(v, path, "base", Some(2))?;
        let base_angle = self.opt_f64(v, path, "base_angle", 0.0)?;
        let lengths = self.nums_at(v, path, "lengths", None)?;
        let n = lengths.len();
        if !(3..=MAX_LINKS).contains(&n) {
            return Err(self.err(
                &join(path, "lengths"),
                self.opt(v, "lengths"),
                format!(
                    "a redundant planar arm needs 3..={} links, got {n}",
                    MAX_LINKS
                ),
            ));
        }
        let masses = self.nums_at(v, path, "masses", Some(n))?;
        for (name, vals) in [("lengths", &lengths), ("masses", &masses)] {
            for (i, x) in vals.iter().enumerate() {
                if *x <= 0.0 {
                    return Err(self.err(
                        &format!("{}[{i}]", join(path, name)),
                        Some(&Value::from(*x)),
                        "must be positive",
                    ));
                }
            }
        }
        let inertias = match self.opt(v, "inertias") {
            Some(iv) => {
                let p = join(path, "inertias");
                let arr = self.array(iv, &p)?;
                if arr.len() != n {
                    return Err(self.err(
                        &p,
                        Some(iv),
                        format!("expected {n} entries (number or null), got {}", arr.len()),
                    ));
                }
                let mut out = Vec::with_capacity(n);
                for (i, x) in arr.iter().enumerate() {
                    let bar = masses[i] * lengths[i] * lengths[i] / 12.0;
                    if x.is_null() {
                        out.push(bar);
                    } else {
                        let xi = self.num(x, &format!("{p}[{i}]"))?;
                        if xi <= 0.0 {
                            return Err(self.err(
                                &format!("{p}[{i}]"),
                                Some(x),
                                "must be positive",
                            ));
                        }
                        out.push(xi);
                    }
                }
                out
            }
            None => masses
                .iter()
                .zip(&lengths)
                .map(|(m, l)| m * l * l / 12.0)
                .collect(),
        };
        Ok(ArmParams {
            base: [base[0], base[1]],
            base_angle,
            lengths,
            masses,
            inertias,
        })
    }

    fn grasp(&self, v: &Value, path: &str, arms: &[Arc<ArmParams>]) -> Result<GraspParams> {
        self.known_keys(v, path, &schema::names(schema::GRASP))?;
        let pose = self.nums_at(v, path, "object_pose", Some(3))?;
        let delta_0 = self.positive_at(v, path, "delta_0")?;
        let tails_v = self.field(v, path, "tail_angles")?;
        let tp = join(path, "tail_angles");
        let tails = self.array(tails_v, &tp)?;
        if tails.len() != arms.len() {
            return Err(self.err(
                &tp,
                Some(tails_v),
                format!("expected one array per arm ({})", arms.len()),
            ));
        }
        let tail_angles = tails
            .iter()
            .zip(arms)
            .enumerate()
            .map(|(i, (t, a))| self.nums(t, &format!("{tp}[{i}]"), Some(a.n() - 2)))
            .collect::<Result<Vec<_>>>()?;
        let elbow = self.nums_at(v, path, "elbow", Some(arms.len()))?;
        for (i, e) in elbow.iter().enumerate() {
            if *e != 1.0 && *e != -1.0 {
                return Err(self.err(
                    &format!("{}[{i}]", join(path, "elbow")),
                    Some(&Value::from(*e)),
                    "must be +1 or -1",
                ));
            }
        }
        Ok(GraspParams {
            object_pose: [pose[0], pose[1], pose[2]],
            delta_0,
            tail_angles,
            elbow,
        })
    }

    /// `object.contacts`: one site per arm, each point finite, each normal of unit length
    /// (within 1e-9), no two at one point (the linkage's rule); required for three or more
    /// arms. (In the plane two distinct contacts always hold every object wrench: `W` has rank
    /// 3.)
    fn contact_sites(
        &self,
        ov: &Value,
        n_arms: usize,
        grasp: GraspType,
    ) -> Result<Option<Vec<ContactSite>>> {
        let Some(cv) = self.opt(ov, "contacts") else {
            if n_arms > 2 {
                return Err(self.err(
                    "object.contacts",
                    None,
                    format!("{n_arms} arms: say where each holds the object (one site per arm)"),
                ));
            }
            return Ok(None);
        };
        let arr = self.array(cv, "object.contacts")?;
        if arr.len() != n_arms {
            return Err(self.err(
                "object.contacts",
                Some(cv),
                format!("expected one site per arm ({n_arms}), got {}", arr.len()),
            ));
        }
        let mut sites = Vec::with_capacity(n_arms);
        for (i, sv) in arr.iter().enumerate() {
            let p = format!("object.contacts[{i}]");
            self.known_keys(sv, &p, &schema::names(schema::CONTACT_SITE))?;
            let at = self.nums_at(sv, &p, "at", Some(2))?;
            let nv = self.nums_at(sv, &p, "normal", Some(2))?;
            if !((nv[0].hypot(nv[1]) - 1.0).abs() <= 1e-9) {
                return Err(self.err(
                    &join(&p, "normal"),
                    self.opt(sv, "normal"),
                    "must be a unit vector",
                ));
            }
            sites.push(ContactSite {
                at: [at[0], at[1]],
                normal: [nv[0], nv[1]],
            });
        }
        site_linkage(grasp, &sites, self.file).map_err(|e| match e {
            Error::Model { value, reason, .. } => {
                self.err("object.contacts", Some(cv), format!("{reason} ({value})"))
            }
            other => other,
        })?;
        Ok(Some(sites))
    }

    fn model(&self, root: &Value) -> Result<Model> {
        self.known_keys(root, "", &schema::names(schema::MODEL))?;
        let name = self.str_at(root, "", "name")?.to_string();
        let arms_v = self.field(root, "", "arms")?;
        let arms_a = self.array(arms_v, "arms")?;
        if !(2..=MAX_HANDS).contains(&arms_a.len()) {
            return Err(self.err(
                "arms",
                Some(arms_v),
                format!("expected 2..={MAX_HANDS} arms, got {}", arms_a.len()),
            ));
        }
        let arms = arms_a
            .iter()
            .enumerate()
            .map(|(i, a)| Ok(Arc::new(self.arm(a, &format!("arms[{i}]"))?)))
            .collect::<Result<Vec<_>>>()?;
        let ov = self.field(root, "", "object")?;
        self.known_keys(ov, "object", &schema::names(schema::OBJECT))?;
        let mass = self.positive_at(ov, "object", "mass")?;
        let half_length = self.positive_at(ov, "object", "half_length")?;
        let size = self.nums_at(ov, "object", "size", Some(2))?;
        for (i, s) in size.iter().enumerate() {
            if *s <= 0.0 {
                return Err(self.err(
                    &format!("object.size[{i}]"),
                    Some(&Value::from(*s)),
                    "must be positive",
                ));
            }
        }
        let inertia = match self.opt(ov, "inertia") {
            Some(_) => self.positive_at(ov, "object", "inertia")?,
            None => mass * (size[0] * size[0] + size[1] * size[1]) / 12.0,
        };
        let grasp_s = self.str_at(ov, "object", "grasp")?;
        let grasp = match grasp_s {
            "point" => GraspType::Point,
            "rigid" => GraspType::Rigid,
            _ => {
                return Err(self.err(
                    "object.grasp",
                    self.opt(ov, "grasp"),
                    "expected \"point\" or \"rigid\"",
                ))
            }
        };
        let contacts = self.contact_sites(ov, arms.len(), grasp)?;
        let cv = self.field(root, "", "contact")?;
        self.known_keys(cv, "contact", &schema::names(schema::CONTACT))?;
        let k_stiff = self.positive_at(cv, "contact", "K_stiff")?;
        let d_stiff = self.nonneg_at(cv, "contact", "D_stiff")?;
        let pad_mass = self.nonneg_at(cv, "contact", "pad_mass")?;
        let a2 = half_length * half_length;
        let contact = ContactParams {
            k_stiff,
            d_stiff,
            pad_mass,
            k_shear: match self.opt(cv, "K_shear") {
                Some(_) => self.positive_at(cv, "contact", "K_shear")?,
                None => k_stiff,
            },
            d_shear: self.opt_nonneg(cv, "contact", "D_shear", d_stiff)?,
            k_rot: match self.opt(cv, "K_rot") {
                Some(_) => self.positive_at(cv, "contact", "K_rot")?,
                None => k_stiff * a2,
            },
            d_rot: self.opt_nonneg(cv, "contact", "D_rot", d_stiff * a2)?,
            pad_inertia: self.opt_nonneg(cv, "contact", "pad_inertia", pad_mass * a2 / 3.0)?,
        };
        let gv = self.field(root, "", "grasp")?;
        let grasp_p = self.grasp(gv, "grasp", &arms)?;
        Ok(Model {
            name,
            file: self.file.to_string(),
            arms,
            object: Arc::new(ObjectParams {
                mass,
                inertia,
                half_length,
                size: [size[0], size[1]],
                grasp,
                contacts,
            }),
            contact: Arc::new(contact),
            grasp: grasp_p,
        })
    }

    fn rac(&self, v: &Value, path: &str) -> Result<RacGains> {
        let d = RacGains::default();
        let g = self.opt(v, "gains").cloned().unwrap_or(Value::Null);
        let gp = join(path, "gains");
        let s = self.opt(v, "switches").cloned().unwrap_or(Value::Null);
        let sp = join(path, "switches");
        self.known_keys(&g, &gp, &schema::names(schema::RAC_GAINS))?;
        self.known_keys(&s, &sp, &schema::names(schema::RAC_SWITCHES))?;
        Ok(RacGains {
            kp: self.opt_nonneg(&g, &gp, "K_p", d.kp)?,
            kd: self.opt_nonneg(&g, &gp, "K_d", d.kd)?,
            ki: self.opt_nonneg(&g, &gp, "K_i", d.ki)?,
            kfp: self.opt_nonneg(&g, &gp, "K_fp", d.kfp)?,
            kfi: self.opt_nonneg(&g, &gp, "K_fi", d.kfi)?,
            knull: self.opt_nonneg(&g, &gp, "K_null", d.knull)?,
            knull_i: self.opt_nonneg(&g, &gp, "K_null_i", d.knull_i)?,
            kappa: self.opt_nonneg(&g, &gp, "kappa", d.kappa)?,
            kdi: self.opt_nonneg(&g, &gp, "K_dI", d.kdi)?,
            tip_velocity_feedback: self.opt_bool(
                &s,
                &sp,
                "tip_velocity_feedback",
                d.tip_velocity_feedback,
            )?,
            squeeze_damping: self.opt_bool(&s, &sp, "squeeze_damping", d.squeeze_damping)?,
            weighted_force_feedback: self.opt_bool(
                &s,
                &sp,
                "weighted_force_feedback",
                d.weighted_force_feedback,
            )?,
        })
    }

    fn impedance(&self, v: &Value, path: &str) -> Result<ImpedanceGains> {
        let d = ImpedanceGains::default();
        let g = self.opt(v, "gains").cloned().unwrap_or(Value::Null);
        let gp = join(path, "gains");
        let s = self.opt(v, "switches").cloned().unwrap_or(Value::Null);
        let sp = join(path, "switches");
        self.known_keys(&g, &gp, &schema::names(schema::IMPEDANCE_GAINS))?;
        self.known_keys(&s, &sp, &schema::names(schema::IMPEDANCE_SWITCHES))?;
        let pos = |key: &str, def: f64| -> Result<f64> {
            let x = self.opt_f64(&g, &gp, key, def)?;
            self.positive(x, &g, &gp, key)
        };
        Ok(ImpedanceGains {
            m_i: pos("M_I", d.m_i)?,
            b_i: self.opt_nonneg(&g, &gp, "B_I", d.b_i)?,
            k_i: self.opt_nonneg(&g, &gp, "K_I", d.k_i)?,
            m_o: pos("M_O", d.m_o)?,
            b_o: self.opt_nonneg(&g, &gp, "B_O", d.b_o)?,
            k_o: self.opt_nonneg(&g, &gp, "K_O", d.k_o)?,
            m_null: pos("M_null", d.m_null)?,
            b_null: self.opt_nonneg(&g, &gp, "B_null", d.b_null)?,
            kappa: self.opt_nonneg(&g, &gp, "kappa", d.kappa)?,
            corrected_force_sign: self.opt_bool(
                &s,
                &sp,
                "corrected_force_sign",
                d.corrected_force_sign,
            )?,
            b_projection: self.opt_bool(&s, &sp, "b_projection", d.b_projection)?,
            push_desired: self.opt_bool(&s, &sp, "push_desired", d.push_desired)?,
            weighted_force_error: self.opt_bool(
                &s,
                &sp,
                "weighted_force_error",
                d.weighted_force_error,
            )?,
        })
    }

    fn scenario(&self, root: &Value, model: Model) -> Result<Scenario> {
        self.known_keys(root, "", &schema::names(schema::SCENARIO))?;
        let name = self.str_at(root, "", "name")?.to_string();
        let t_end = self.positive_at(root, "", "t_end")?;
        let dt = self.positive_at(root, "", "dt")?;
        if dt > t_end {
            return Err(self.err("dt", self.opt(root, "dt"), "must not exceed t_end"));
        }
        if t_end / dt > MAX_STEPS as f64 {
            return Err(self.err(
                "t_end",
                self.opt(root, "t_end"),
                format!(
                    "t_end / dt = {:.3e} periods; at most {MAX_STEPS:.0e} are allowed",
                    t_end / dt
                ),
            ));
        }
        let substeps_f = self.opt_f64(root, "", "substeps", 1.0)?;
        if substeps_f < 1.0 || substeps_f.fract() != 0.0 || substeps_f > 1000.0 {
            return Err(self.err(
                "substeps",
                self.opt(root, "substeps"),
                "must be an integer in 1..=1000",
            ));
        }
        let tv = self.field(root, "", "trajectory")?;
        self.known_keys(tv, "trajectory", &schema::names(schema::TRAJECTORY))?;
        let move_start = self.opt_nonneg(tv, "trajectory", "start", 0.0)?;
        let (goal, move_duration, waypoints) = match self.opt(tv, "waypoints") {
            None => (
                self.nums_at(tv, "trajectory", "goal", Some(3))?,
                self.positive_at(tv, "trajectory", "duration")?,
                Vec::new(),
            ),
            Some(wv) => {
                for key in ["goal", "duration"] {
                    if let Some(v) = self.opt(tv, key) {
                        return Err(self.err(
                            &join("trajectory", key),
                            Some(v),
                            "goal and duration are the shorthand of one move; with waypoints, give the last pose as a waypoint",
                        ));
                    }
                }
                let wa = self.array(wv, "trajectory.waypoints")?;
                if wa.is_empty() {
                    return Err(self.err(
                        "trajectory.waypoints",
                        Some(wv),
                        "at least one waypoint",
                    ));
                }
                let mut points = Vec::with_capacity(wa.len());
                let mut prev = move_start;
                for (k, w) in wa.iter().enumerate() {
                    let p = format!("trajectory.waypoints[{k}]");
                    self.known_keys(w, &p, &schema::names(schema::WAYPOINT))?;
                    let t = self.f64_at(w, &p, "t")?;
                    if !(t > prev) {
                        return Err(self.err(
                            &join(&p, "t"),
                            self.opt(w, "t"),
                            "times must increase, the first after trajectory.start",
                        ));
                    }
                    prev = t;
                    let pose = self.nums_at(w, &p, "pose", Some(3))?;
                    points.push((t, [pose[0], pose[1], pose[2]]));
                }
                let last = points[points.len() - 1];
                (last.1.to_vec(), last.0 - move_start, points)
            }
        };
        let fv = self.field(root, "", "force")?;
        self.known_keys(fv, "force", &schema::names(schema::FORCE))?;
        let sites = model.object.sites();
        let grasp = model.object.grasp;
        // three or more arms: the virtual linkage's components (the object's B)
        let linkage = (sites.len() > 2)
            .then(|| site_linkage(grasp, &sites, &model.file))
            .transpose()?;
        let nb = linkage
            .as_ref()
            .map_or(grasp.n_internal(Dim::Plane), |l| l.len());
        let v_id = self.nums_at(fv, "force", "V_Id", Some(nb))?;
        if let Some(l) = &linkage {
            // each contact's normal force of F = B V_Id (object frame) must push
            let mut b = nalgebra::DMatrix::zeros(l.wrench_len(), nb);
            l.basis(&nalgebra::Matrix3::identity(), &mut b);
            let f = &b * nalgebra::DVector::from_column_slice(&v_id);
            let m = grasp.per_hand(Dim::Plane);
            for (i, site) in sites.iter().enumerate() {
                let push = f[i * m] * site.normal[0] + f[i * m + 1] * site.normal[1];
                if !(push > 0.0) {
                    return Err(self.err(
                        "force.V_Id",
                        self.opt(fv, "V_Id"),
                        format!(
                            "B V_Id pulls at contact {} (normal force {push:.3} N): every \
                             contact must be pressed (a tension would open the grasp)",
                            i + 1
                        ),
                    ));
                }
            }
        } else if !(v_id[0] > 0.0) {
            return Err(self.err(
                "force.V_Id[0]",
                Some(&Value::from(v_id[0])),
                "the desired compression must be positive (a tension would open the grasp)",
            ));
        }
        let force_ramp = self.opt_nonneg(fv, "force", "ramp_time", 0.0)?;
        let cv = self.field(root, "", "controller")?;
        self.known_keys(cv, "controller", schema::CONTROLLER)?;
        let kind = self.str_at(cv, "controller", "type")?;
        let controller = match kind {
            "rac" => ControllerParams::Rac(self.rac(cv, "controller")?),
            "impedance" => ControllerParams::Impedance(self.impedance(cv, "controller")?),
            _ => {
                return Err(self.err(
                    "controller.type",
                    self.opt(cv, "type"),
                    "expected \"rac\" or \"impedance\"",
                ))
            }
        };
        let sd = SingularOptions::default();
        let sv = self.opt(root, "singular").cloned().unwrap_or(Value::Null);
        self.known_keys(&sv, "singular", &schema::names(schema::SINGULAR))?;
        let singular = SingularOptions {
            cond_threshold: self.opt_nonneg(
                &sv,
                "singular",
                "cond_threshold",
                sd.cond_threshold,
            )?,
            damping: self.opt_nonneg(&sv, "singular", "damping", sd.damping)?,
        };
        Ok(Scenario {
            name,
            file: self.file.to_string(),
            model: Arc::new(model),
            t_end,
            dt,
            substeps: substeps_f as usize,
            goal: [goal[0], goal[1], goal[2]],
            move_start,
            move_duration,
            waypoints,
            v_id,
            force_ramp,
            controller,
            singular,
            document: Arc::from(""),
        })
    }
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

fn parse_json(text: &str, file: &str) -> Result<Value> {
    // A UTF-8 byte-order mark (some editors write one) is not part of the JSON text.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let json_err = |e: serde_json::Error| crate::strict::json_error(file, &e);
    // Duplicate keys would silently keep the last value: refuse them (with their position).
    let mut de = serde_json::Deserializer::from_str(text);
    serde::de::Deserializer::deserialize_any(&mut de, NoDuplicateKeys).map_err(json_err)?;
    serde_json::from_str(text).map_err(json_err)
}

/// A visitor that walks a JSON document and fails on the first object with a repeated key.
struct NoDuplicateKeys;

impl<'de> serde::de::Visitor<'de> for NoDuplicateKeys {
    type Value = ();
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_map<A: serde::de::MapAccess<'de>>(
        self,
        mut map: A,
    ) -> std::result::Result<(), A::Error> {
        let mut seen = std::collections::HashSet::new();
        while let Some(key) = map.next_key::<String>()? {
            if !seen.insert(key.clone()) {
                return Err(serde::de::Error::custom(format!("duplicate key {key:?}")));
            }
            map.next_value_seed(NoDuplicateKeys)?;
        }
        Ok(())
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(
        self,
        mut seq: A,
    ) -> std::result::Result<(), A::Error> {
        while seq.next_element_seed(NoDuplicateKeys)?.is_some() {}
        Ok(())
    }
    fn visit_bool<E>(self, _: bool) -> std::result::Result<(), E> {
        Ok(())
    }
    fn visit_i64<E>(self, _: i64) -> std::result::Result<(), E> {
        Ok(())
    }
    fn visit_u64<E>(self, _: u64) -> std::result::Result<(), E> {
        Ok(())
    }
    fn visit_f64<E>(self, _: f64) -> std::result::Result<(), E> {
        Ok(())
    }
    fn visit_str<E>(self, _: &str) -> std::result::Result<(), E> {
        Ok(())
    }
    fn visit_unit<E>(self) -> std::result::Result<(), E> {
        Ok(())
    }
}

impl<'de> serde::de::DeserializeSeed<'de> for NoDuplicateKeys {
    type Value = ();
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> std::result::Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

/// Largest model or scenario file read, bytes (a bigger one is refused with a named error
/// instead of being read until memory runs out; a device like `/dev/zero` is not read at all).
pub const MAX_FILE_BYTES: u64 = 16 << 20;

fn read_file(path: &Path) -> Result<String> {
    use std::io::Read;
    let io = |reason: String| Error::Io {
        file: path.display().to_string(),
        reason,
    };
    // a FIFO or a device is refused before it is opened (opening a FIFO to read waits for a
    // writer forever, and no signal ends a read in Rust)
    let meta = std::fs::metadata(path).map_err(|e| io(e.to_string()))?;
    if meta.is_dir() {
        return Err(io("is a folder, not a model or scenario file".into()));
    }
    if !meta.is_file() {
        return Err(io(
            "not a regular file (a FIFO, device or socket): not a model or scenario file".into(),
        ));
    }
    let f = std::fs::File::open(path).map_err(|e| io(e.to_string()))?;
    let mut bytes = Vec::new();
    f.take(MAX_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| io(e.to_string()))?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(io(format!(
            "larger than {} MiB: not a model or scenario file",
            MAX_FILE_BYTES >> 20
        )));
    }
    String::from_utf8(bytes).map_err(|e| io(format!("not UTF-8 text ({e})")))
}

impl Model {
    /// Parse and validate a model from JSON text; `file` names the source in errors.
    pub fn from_json_str(text: &str, file: &str) -> Result<Model> {
        let root = parse_json(text, file)?;
        Reader { file }.model(&root)
    }

    /// Read, parse and validate a model file.
    pub fn load(path: impl AsRef<Path>) -> Result<Model> {
        let path = path.as_ref();
        let text = read_file(path)?;
        Model::from_json_str(&text, &path.display().to_string())
    }
}

impl Scenario {
    /// Parse a scenario from JSON text. Its `model` field names a model file, resolved relative
    /// to `base_dir`; alternatively `model` may hold the model object inline.
    pub fn from_json_str(text: &str, file: &str, base_dir: &Path) -> Result<Scenario> {
        let root = parse_json(text, file)?;
        let r = Reader { file };
        let mv = r.field(&root, "", "model")?;
        let (model, model_doc) = match mv {
            Value::String(s) => {
                let p: PathBuf = base_dir.join(s);
                let name = p.display().to_string();
                let doc = parse_json(&read_file(&p)?, &name)?;
                (Reader { file: &name }.model(&doc)?, doc)
            }
            Value::Object(_) => (
                Reader { file }.model(mv).map_err(|e| match e {
                    Error::Model {
                        file,
                        path,
                        value,
                        reason,
                    } => Error::Model {
                        file,
                        path: join("model", &path),
                        value,
                        reason,
                    },
                    other => other,
                })?,
                mv.clone(),
            ),
            _ => {
                return Err(r.err(
                    "model",
                    Some(mv),
                    "expected a model file name or an inline model object",
                ))
            }
        };
        let mut s = r.scenario(&root, model)?;
        let mut doc = root;
        doc["model"] = model_doc;
        s.document = Arc::from(doc.to_string());
        Ok(s)
    }

    /// Read, parse and validate a scenario file (and the model file it names).
    pub fn load(path: impl AsRef<Path>) -> Result<Scenario> {
        let path = path.as_ref();
        let text = read_file(path)?;
        let base = path.parent().unwrap_or_else(|| Path::new("."));
        Scenario::from_json_str(&text, &path.display().to_string(), base)
    }

    /// The same scenario with the null-motion gain `kappa` (eq. 10-11) replaced; `kappa = 0`
    /// switches the manipulability-maximising null motion off. The name gets `_no_null` (for
    /// 0) or `_kappa<value>` appended.
    pub fn with_kappa(&self, kappa: f64) -> Scenario {
        let mut s = self.clone();
        match &mut s.controller {
            ControllerParams::Rac(g) => g.kappa = kappa,
            ControllerParams::Impedance(g) => g.kappa = kappa,
        }
        s.name = if kappa == 0.0 {
            format!("{}_no_null", self.name)
        } else {
            format!("{}_kappa{kappa}", self.name)
        };
        s
    }

    /// The same scenario on another physical model `model` (a perturbed one: the harness's
    /// planted errors in the controller's model), `file` its name in messages. Refused (a
    /// model error) unless `model` has this one's grasp and link counts, the sizes the
    /// scenario's values were checked against.
    pub fn with_model(&self, model: Model, file: &str) -> Result<Scenario> {
        let same = model.object.grasp == self.model.object.grasp
            && (0..2).all(|i| model.arms[i].n() == self.model.arms[i].n());
        if !same {
            return Err(Error::Model {
                file: file.to_string(),
                path: "model".into(),
                value: model.name.clone(),
                reason: "must have the scenario's grasp and link counts".into(),
            });
        }
        let mut s = self.clone();
        s.model = Arc::new(model);
        s.file = file.to_string();
        Ok(s)
    }

    /// Number of control periods in the run, `round(t_end / dt)`.
    pub fn steps(&self) -> usize {
        (self.t_end / self.dt).round() as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) const PAPER: &str = include_str!("../../models/paper.json");

    #[test]
    fn with_value_moves_one_number_and_keeps_the_rules() {
        let m =
            Model::from_json_str(include_str!("../../models/paper.json"), "paper.json").unwrap();
        let p = Parameter::at(&[
            PathKey::Key("arms"),
            PathKey::Index(1),
            PathKey::Key("masses"),
            PathKey::Index(2),
        ])
        .unwrap();
        let w = m.with_value(p, 12.5, "<w>").unwrap();
        assert_eq!(w.arms[1].masses[2], 12.5);
        assert_eq!(w.value(p), Some(12.5));
        // only that number: the link's inertia does not follow, arm 1 still shared
        assert_eq!(w.arms[1].inertias, m.arms[1].inertias);
        assert!(Arc::ptr_eq(&w.arms[0], &m.arms[0]) && Arc::ptr_eq(&w.object, &m.object));
        assert_eq!(w.file, "<w>");
        // the loader's rules: a mass must be positive, a damping non-negative
        let e = m.with_value(p, 0.0, "<w>").unwrap_err().to_string();
        assert!(
            e.contains("arms[1].masses[2]") && e.contains("positive"),
            "{e}"
        );
        assert!(m.with_value(Parameter::DStiff, 0.0, "<w>").is_ok());
        assert!(m.with_value(Parameter::DStiff, -1.0, "<w>").is_err());
        assert!(m
            .with_value(Parameter::BaseAngle { arm: 0 }, -1.0, "<w>")
            .is_ok());
        assert!(m.with_value(Parameter::KStiff, f64::NAN, "<w>").is_err());
        let far = Parameter::LinkMass { arm: 0, link: 9 };
        assert!(m.with_value(far, 1.0, "<w>").is_err() && m.value(far).is_none());
        assert!(Parameter::at(&[PathKey::Key("object"), PathKey::Key("colour")]).is_none());
        // the box gripped at its faces keeps size[0] = 2 half_length
        let h = m.with_value(Parameter::HalfLength, 0.11, "<h>").unwrap();
        assert_eq!((h.object.half_length, h.object.size[0]), (0.11, 0.22));
        // the number the loader reads from the file with that number changed; a default
        // derived from it (K_rot = K_stiff a^2) stays what it was
        let text = include_str!("../../models/paper.json")
            .replace("\"K_stiff\": 10000.0", "\"K_stiff\": 20000.0");
        let k = m.with_value(Parameter::KStiff, 2e4, "paper.json").unwrap();
        let loaded = Model::from_json_str(&text, "paper.json").unwrap();
        assert_eq!(k.contact.k_stiff, loaded.contact.k_stiff);
        assert_eq!(k.contact.k_rot, m.contact.k_rot);
        assert_ne!(loaded.contact.k_rot, m.contact.k_rot);
    }

    #[test]
    fn paper_model_loads() {
        let m = Model::from_json_str(PAPER, "paper.json").unwrap();
        assert_eq!(m.arms[0].n(), 3);
        assert_eq!(m.arms[1].masses, vec![20.0, 10.0, 10.0]);
        approx::assert_relative_eq!(m.arms[0].inertias[0], 20.0 * 0.09 / 12.0);
        approx::assert_relative_eq!(m.object.inertia, 2.0 * (0.04 + 0.0025) / 12.0);
    }

    fn expect_model_err(text: &str, path: &str) -> String {
        match Model::from_json_str(text, "bad.json") {
            Err(Error::Model { file, path: p, .. }) => {
                assert_eq!(file, "bad.json");
                assert_eq!(p, path);
                Model::from_json_str(text, "bad.json")
                    .unwrap_err()
                    .to_string()
            }
            other => panic!("expected a model error at {path}, got {other:?}"),
        }
    }

    #[test]
    fn negative_mass_names_field_and_value() {
        let text = PAPER.replacen("[20.0, 10.0, 10.0]", "[20.0, -10.0, 10.0]", 1);
        let msg = expect_model_err(&text, "arms[0].masses[1]");
        assert!(msg.contains("-10"), "{msg}");
        assert!(msg.contains("must be positive"), "{msg}");
    }

    #[test]
    fn missing_field_is_named() {
        let text = PAPER.replacen("\"K_stiff\": 10000.0, ", "", 1);
        let msg = expect_model_err(&text, "contact.K_stiff");
        assert!(msg.contains("missing"), "{msg}");
    }

    #[test]
    fn wrong_array_length_is_named() {
        let text = PAPER.replacen("[20.0, 10.0, 10.0]", "[20.0, 10.0]", 1);
        expect_model_err(&text, "arms[0].masses");
    }

    #[test]
    fn wrong_type_is_named() {
        let text = PAPER.replacen("\"mass\": 2.0", "\"mass\": \"heavy\"", 1);
        expect_model_err(&text, "object.mass");
    }

    #[test]
    fn unknown_key_is_an_error_with_the_nearest_valid_key() {
        let text = PAPER.replacen("\"D_stiff\"", "\"D_stif\"", 1);
        let msg = expect_model_err(&text, "contact.D_stif");
        assert!(msg.contains("did you mean \"D_stiff\""), "{msg}");
        let text = PAPER.replacen("\"grasp\": {", "\"grasp\": {\"zzz\": 1, ", 1);
        let msg = expect_model_err(&text, "grasp.zzz");
        assert!(msg.contains("expected one of"), "{msg}");
    }

    #[test]
    fn misspelt_switch_in_a_scenario_is_refused() {
        let text = include_str!("../../models/paper_rac.json").replacen(
            "tip_velocity_feedback",
            "tip_velocity_feedbak",
            1,
        );
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
        match Scenario::from_json_str(&text, "s.json", &dir) {
            Err(Error::Model { path, reason, .. }) => {
                assert_eq!(path, "controller.switches.tip_velocity_feedbak");
                assert!(reason.contains("tip_velocity_feedback"), "{reason}");
            }
            other => panic!("expected a model error, got {other:?}"),
        }
    }

    #[test]
    fn duplicate_keys_are_refused_with_their_line() {
        let text = PAPER.replacen("\"mass\": 2.0", "\"mass\": 2.0, \"mass\": 3.0", 1);
        match Model::from_json_str(&text, "dup.json") {
            Err(Error::Json { reason, line, .. }) => {
                assert!(reason.contains("duplicate key \"mass\""), "{reason}");
                assert!(line > 1);
            }
            other => panic!("expected a JSON error, got {other:?}"),
        }
    }

    #[test]
    fn a_byte_order_mark_is_accepted() {
        let m = Model::from_json_str(&format!("\u{feff}{PAPER}"), "bom.json").unwrap();
        assert_eq!(m.name, "paper");
    }

    #[test]
    fn a_device_is_refused_unread_and_a_big_file_by_size() {
        match Model::load("/dev/zero") {
            Err(Error::Io { reason, .. }) => {
                assert!(reason.contains("not a regular file"), "{reason}")
            }
            other => panic!("expected an I/O error, got {other:?}"),
        }
        let big = std::env::temp_dir().join(format!("dualarm-big-{}.json", std::process::id()));
        std::fs::File::create(&big)
            .and_then(|f| f.set_len(MAX_FILE_BYTES + 1)) // sparse: just over the cap
            .unwrap();
        let res = Model::load(&big);
        std::fs::remove_file(&big).unwrap();
        match res {
            Err(Error::Io { reason, .. }) => assert!(reason.contains("larger than"), "{reason}"),
            other => panic!("expected an I/O error, got {other:?}"),
        }
    }

    #[test]
    fn malformed_json_gives_line() {
        let err =
            Model::from_json_str("{\"name\": \"x\",\n  \"arms\": [}", "bad.json").unwrap_err();
        match err {
            Error::Json { line, .. } => assert_eq!(line, 2),
            other => panic!("{other:?}"),
        }
    }
}
