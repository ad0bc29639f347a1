//! The keys of the model and scenario files, one table each, used twice: the loader refuses
//! any key not in its table (naming the JSON path and the nearest valid key), and
//! [`json_schema`] turns the same tables into a JSON Schema (draft 2020-12) of each file.
//! Units are SI; defaults are those of [`crate::model`].

use serde_json::{json, Map, Value};

/// What a key holds.
#[derive(Debug, Clone, Copy)]
pub enum Kind {
    /// Any finite number.
    Number,
    /// A number > 0.
    Positive,
    /// A number >= 0.
    NonNegative,
    /// An integer in `lo..=hi`.
    Integer(i64, i64),
    /// `true` or `false`.
    Bool,
    /// Any string.
    Str,
    /// One of these strings.
    Enum(&'static [&'static str]),
    /// An array of numbers (exactly `n` when given).
    Numbers(Option<usize>),
    /// An array of numbers or nulls (null: the default).
    NullableNumbers,
    /// An array of arrays of numbers (one per arm).
    NumberArrays,
    /// An object with these keys.
    Object(&'static [Field]),
    /// An array of `lo..=hi` objects with these keys.
    Objects(usize, usize, &'static [Field]),
    /// A non-empty array of objects with these keys.
    List(&'static [Field]),
    /// A model: a file name relative to the scenario, or the model object inline.
    ModelRef,
    /// The controller: `type` selects the gains and switches tables.
    Controller,
}

/// One key of a file.
#[derive(Debug, Clone, Copy)]
pub struct Field {
    /// Key name.
    pub name: &'static str,
    /// What it holds.
    pub kind: Kind,
    /// Whether it must be present.
    pub required: bool,
    /// What it means, its unit and default.
    pub doc: &'static str,
}

const fn f(name: &'static str, kind: Kind, required: bool, doc: &'static str) -> Field {
    Field {
        name,
        kind,
        required,
        doc,
    }
}

/// One arm (`arms[i]`).
pub const ARM: &[Field] = &[
    f(
        "base",
        Kind::Numbers(Some(2)),
        true,
        "base position (world), m",
    ),
    f(
        "base_angle",
        Kind::Number,
        false,
        "base angle beta, rad (default 0)",
    ),
    f(
        "lengths",
        Kind::Numbers(None),
        true,
        "link lengths l_k (3..=16 links), m",
    ),
    f("masses", Kind::Numbers(None), true, "link masses m_k, kg"),
    f(
        "inertias",
        Kind::NullableNumbers,
        false,
        "link inertias about the COM, kg m^2 (default or null: uniform bar m l^2 / 12)",
    ),
];
/// The object.
pub const OBJECT: &[Field] = &[
    f("mass", Kind::Positive, true, "object mass m_o, kg"),
    f(
        "half_length",
        Kind::Positive,
        true,
        "half distance a between the contacts, m",
    ),
    f(
        "size",
        Kind::Numbers(Some(2)),
        true,
        "box width and height, m",
    ),
    f(
        "inertia",
        Kind::Positive,
        false,
        "inertia about the centre, kg m^2 (default: box)",
    ),
    f(
        "grasp",
        Kind::Enum(&["point", "rigid"]),
        true,
        "grasp type (eq. 4-5)",
    ),
    f(
        "contacts",
        Kind::List(CONTACT_SITE),
        false,
        "per arm, where it holds the object (object frame; default for two arms: the end \
         faces, at (-a, 0) and (+a, 0) with normals +x and -x; required for three or more)",
    ),
];
/// Where one arm holds the object (`object.contacts[i]`).
pub const CONTACT_SITE: &[Field] = &[
    f(
        "at",
        Kind::Numbers(Some(2)),
        true,
        "the contact point on the undeformed surface, object frame, m",
    ),
    f(
        "normal",
        Kind::Numbers(Some(2)),
        true,
        "inward normal there (into the object; the arm pushes along it), object frame, unit",
    ),
];
/// The contact compliance (eq. 13).
pub const CONTACT: &[Field] = &[
    f(
        "K_stiff",
        Kind::Positive,
        true,
        "normal contact stiffness, N/m",
    ),
    f(
        "D_stiff",
        Kind::NonNegative,
        true,
        "normal contact damping, N s/m",
    ),
    f(
        "pad_mass",
        Kind::NonNegative,
        true,
        "pad mass riding at each tip, kg",
    ),
    f(
        "K_shear",
        Kind::Positive,
        false,
        "rigid grasp: tangential stiffness of each hand, N/m (default K_stiff)",
    ),
    f(
        "D_shear",
        Kind::NonNegative,
        false,
        "rigid grasp: tangential damping, N s/m (default D_stiff)",
    ),
    f(
        "K_rot",
        Kind::Positive,
        false,
        "rigid grasp: rotational stiffness, N m/rad (default K_stiff half_length^2)",
    ),
    f(
        "D_rot",
        Kind::NonNegative,
        false,
        "rigid grasp: rotational damping, N m s/rad (default D_stiff half_length^2)",
    ),
    f(
        "pad_inertia",
        Kind::NonNegative,
        false,
        "rigid grasp: pad inertia about its centre at the tip, kg m^2 (default pad_mass half_length^2 / 3)",
    ),
];
/// The initial grasp.
pub const GRASP: &[Field] = &[
    f(
        "object_pose",
        Kind::Numbers(Some(3)),
        true,
        "initial object pose (x, y, theta)",
    ),
    f(
        "delta_0",
        Kind::Positive,
        true,
        "initial penetration of each contact, m",
    ),
    f(
        "tail_angles",
        Kind::NumberArrays,
        true,
        "per arm, the last n - 2 link angles, rad",
    ),
    f(
        "elbow",
        Kind::Numbers(None),
        true,
        "elbow branch per arm, +1 or -1",
    ),
];
/// A model file.
pub const MODEL: &[Field] = &[
    f("name", Kind::Str, true, "model name"),
    f("description", Kind::Str, false, "free text"),
    f(
        "arms",
        Kind::Objects(2, crate::spatial_object::MAX_HANDS, ARM),
        true,
        "the arms, 2..=8 (three or more: object.contacts says where each holds it)",
    ),
    f("object", Kind::Object(OBJECT), true, "the held object"),
    f("contact", Kind::Object(CONTACT), true, "contact compliance"),
    f("grasp", Kind::Object(GRASP), true, "initial grasp"),
];
/// RAC gains (eq. 12).
pub const RAC_GAINS: &[Field] = &[
    f(
        "K_p",
        Kind::NonNegative,
        false,
        "pose stiffness, 1/s^2 (default 140)",
    ),
    f(
        "K_d",
        Kind::NonNegative,
        false,
        "pose damping, 1/s (default 70)",
    ),
    f(
        "K_i",
        Kind::NonNegative,
        false,
        "pose integral gain, 1/s^3 (default 50)",
    ),
    f(
        "K_fp",
        Kind::NonNegative,
        false,
        "internal-force proportional gain (default 5)",
    ),
    f(
        "K_fi",
        Kind::NonNegative,
        false,
        "internal-force integral gain, 1/s (default 30)",
    ),
    f(
        "K_null",
        Kind::NonNegative,
        false,
        "null velocity gain, 1/s (default 100)",
    ),
    f(
        "K_null_i",
        Kind::NonNegative,
        false,
        "null velocity integral gain (default 10)",
    ),
    f(
        "kappa",
        Kind::NonNegative,
        false,
        "null-motion gain (eq. 10-11; default 100)",
    ),
    f(
        "K_dI",
        Kind::NonNegative,
        false,
        "squeeze damping, 1/s (default 90)",
    ),
];
/// RAC switches.
pub const RAC_SWITCHES: &[Field] = &[
    f(
        "tip_velocity_feedback",
        Kind::Bool,
        false,
        "default true (false: eq. 12 as printed)",
    ),
    f(
        "squeeze_damping",
        Kind::Bool,
        false,
        "default true (false: no K_dI)",
    ),
    f(
        "weighted_force_feedback",
        Kind::Bool,
        false,
        "default true: rigid grasp, K_fp acts on (B^T C B)^-1 B^T C F (false: on V_I)",
    ),
];
/// Impedance gains (eq. 17).
pub const IMPEDANCE_GAINS: &[Field] = &[
    f(
        "M_I",
        Kind::Positive,
        false,
        "internal-force inertia (default 1)",
    ),
    f(
        "B_I",
        Kind::NonNegative,
        false,
        "internal-force damping (default 200)",
    ),
    f(
        "K_I",
        Kind::NonNegative,
        false,
        "internal-force stiffness (default 150)",
    ),
    f(
        "M_O",
        Kind::Positive,
        false,
        "object-motion inertia (default 10)",
    ),
    f(
        "B_O",
        Kind::NonNegative,
        false,
        "object-motion damping (default 160)",
    ),
    f(
        "K_O",
        Kind::NonNegative,
        false,
        "object-motion stiffness (default 200)",
    ),
    f(
        "M_null",
        Kind::Positive,
        false,
        "null-space inertia (default 1)",
    ),
    f(
        "B_null",
        Kind::NonNegative,
        false,
        "null-space damping (default 100)",
    ),
    f(
        "kappa",
        Kind::NonNegative,
        false,
        "null-motion gain (eq. 10-11; default 100)",
    ),
];
/// Impedance switches.
pub const IMPEDANCE_SWITCHES: &[Field] = &[
    f(
        "corrected_force_sign",
        Kind::Bool,
        false,
        "default true (false: eq. 17 as printed)",
    ),
    f(
        "b_projection",
        Kind::Bool,
        false,
        "default true: B (B^T B)^-1",
    ),
    f(
        "push_desired",
        Kind::Bool,
        false,
        "default true: desired points pushed in by delta",
    ),
    f(
        "weighted_force_error",
        Kind::Bool,
        false,
        "default true: rigid grasp, force error K_stiff (B^T B)^-1 B^T C B (f_Id - f_I)",
    ),
];
/// Keys of the `controller` object (the gains and switches follow `type`).
pub const CONTROLLER: &[&str] = &["type", "gains", "switches"];
/// One waypoint of the object's path (`trajectory.waypoints[k]`).
pub const WAYPOINT: &[Field] = &[
    f("t", Kind::NonNegative, true, "time of the waypoint, s"),
    f(
        "pose",
        Kind::Numbers(Some(3)),
        true,
        "object pose there (x, y, theta), m and rad",
    ),
];
/// The object trajectory: `goal` and `duration` (one quintic), or `waypoints`.
pub const TRAJECTORY: &[Field] = &[
    f(
        "goal",
        Kind::Numbers(Some(3)),
        false,
        "goal object pose (x, y, theta); required unless waypoints",
    ),
    f(
        "start",
        Kind::NonNegative,
        false,
        "start time of the move, s (default 0)",
    ),
    f(
        "duration",
        Kind::Positive,
        false,
        "duration of the quintic move, s; required unless waypoints",
    ),
    f(
        "waypoints",
        Kind::List(WAYPOINT),
        false,
        "instead of goal and duration: poses the object passes through at rest-free times after start, smoothly (continuous acceleration), at rest at the last",
    ),
];
/// The desired internal force.
pub const FORCE: &[Field] = &[
    f(
        "V_Id",
        Kind::Numbers(None),
        true,
        "desired internal force (1 point, 3 rigid), N",
    ),
    f(
        "ramp_time",
        Kind::NonNegative,
        false,
        "ramp time of V_Id, s (default 0)",
    ),
];
/// Singular-configuration handling.
pub const SINGULAR: &[Field] = &[
    f(
        "cond_threshold",
        Kind::NonNegative,
        false,
        "fallback below this sigma ratio (0.05)",
    ),
    f(
        "damping",
        Kind::NonNegative,
        false,
        "damped least-squares factor (default 0.05)",
    ),
];
/// A scenario file.
pub const SCENARIO: &[Field] = &[
    f("name", Kind::Str, true, "scenario name"),
    f("description", Kind::Str, false, "free text"),
    f(
        "model",
        Kind::ModelRef,
        true,
        "model file (relative to the scenario) or inline",
    ),
    f("t_end", Kind::Positive, true, "duration, s"),
    f("dt", Kind::Positive, true, "control period, s"),
    f(
        "substeps",
        Kind::Integer(1, 1000),
        false,
        "RK4 steps of the Rust plant per period",
    ),
    f(
        "trajectory",
        Kind::Object(TRAJECTORY),
        true,
        "object trajectory",
    ),
    f("force", Kind::Object(FORCE), true, "desired internal force"),
    f(
        "controller",
        Kind::Controller,
        true,
        "controller type, gains, switches",
    ),
    f(
        "singular",
        Kind::Object(SINGULAR),
        false,
        "singular-configuration fallback",
    ),
];

/// The key names of a table.
pub fn names(fields: &[Field]) -> Vec<&'static str> {
    fields.iter().map(|x| x.name).collect()
}

fn object_schema(fields: &[Field]) -> Value {
    let mut props = Map::new();
    for x in fields {
        let mut s = kind_schema(x.kind);
        if let Value::Object(m) = &mut s {
            m.insert("description".into(), Value::from(x.doc));
        }
        props.insert(x.name.into(), s);
    }
    let req: Vec<&str> = fields
        .iter()
        .filter(|x| x.required)
        .map(|x| x.name)
        .collect();
    json!({"type": "object", "properties": props, "required": req, "additionalProperties": false})
}

fn controller_schema(kind: &str, gains: &[Field], switches: &[Field]) -> Value {
    json!({
        "type": "object",
        "properties": {
            "type": {"const": kind},
            "gains": object_schema(gains),
            "switches": object_schema(switches),
        },
        "required": ["type"],
        "additionalProperties": false,
    })
}

fn kind_schema(k: Kind) -> Value {
    match k {
        Kind::Number => json!({"type": "number"}),
        Kind::Positive => json!({"type": "number", "exclusiveMinimum": 0}),
        Kind::NonNegative => json!({"type": "number", "minimum": 0}),
        Kind::Integer(lo, hi) => json!({"type": "integer", "minimum": lo, "maximum": hi}),
        Kind::Bool => json!({"type": "boolean"}),
        Kind::Str => json!({"type": "string"}),
        Kind::Enum(v) => json!({"enum": v}),
        Kind::Numbers(Some(n)) => {
            json!({"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n})
        }
        Kind::Numbers(None) => json!({"type": "array", "items": {"type": "number"}}),
        Kind::NullableNumbers => json!({"type": "array", "items": {"type": ["number", "null"]}}),
        Kind::NumberArrays => json!({
            "type": "array", "minItems": 2, "maxItems": crate::spatial_object::MAX_HANDS,
            "items": {"type": "array", "items": {"type": "number"}},
        }),
        Kind::Object(fields) => object_schema(fields),
        Kind::Objects(lo, hi, fields) => {
            json!({"type": "array", "minItems": lo, "maxItems": hi, "items": object_schema(fields)})
        }
        Kind::List(fields) => {
            json!({"type": "array", "minItems": 1, "items": object_schema(fields)})
        }
        Kind::ModelRef => json!({"oneOf": [{"type": "string"}, object_schema(MODEL)]}),
        Kind::Controller => json!({"oneOf": [
            controller_schema("rac", RAC_GAINS, RAC_SWITCHES),
            controller_schema("impedance", IMPEDANCE_GAINS, IMPEDANCE_SWITCHES),
        ]}),
    }
}

/// JSON Schema (draft 2020-12) of a model (`"model"`) or scenario (`"scenario"`) file, from
/// the tables the loader enforces; `None` for another name.
pub fn json_schema(file: &str) -> Option<Value> {
    let (fields, title) = match file {
        "model" => (MODEL, "dualarm model file"),
        "scenario" => (SCENARIO, "dualarm scenario file"),
        _ => return None,
    };
    let mut s = object_schema(fields);
    if let Value::Object(m) = &mut s {
        m.insert(
            "$schema".into(),
            Value::from("https://json-schema.org/draft/2020-12/schema"),
        );
        m.insert("title".into(), Value::from(title));
    }
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_forbid_unknown_keys_at_every_level() {
        let s = json_schema("scenario").unwrap();
        assert_eq!(s["additionalProperties"], Value::Bool(false));
        let traj = &s["properties"]["trajectory"];
        assert_eq!(traj["additionalProperties"], Value::Bool(false));
        let rac = &s["properties"]["controller"]["oneOf"][0]["properties"]["switches"];
        assert!(rac["properties"]["tip_velocity_feedback"].is_object());
        assert_eq!(rac["additionalProperties"], Value::Bool(false));
        assert!(json_schema("other").is_none());
    }
}
