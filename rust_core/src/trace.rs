//! The trace fields of both dimensions, in one vocabulary ([`Field`], [`Width`], resolved by a
//! [`Shape`]): a quantity has one name in the plane and in space. The planar run's record,
//! [`Trace`], one row per control period, has its fields named once in the table of this file's
//! `trace_fields!` invocation, from which the struct, [`FIELDS`] (names, widths, units, docs:
//! what the bindings, the Python dict, the `.npz` and CSV files and `docs/traces.md` read),
//! [`Trace::columns`], [`Trace::values_mut`], the allocation and [`Trace::push`] all follow;
//! a 3-D run's record ([`crate::spatial_run::SpatialTrace`]) has the fields of
//! [`SPATIAL_FIELDS`], beside it here.

use crate::geometry::{Dim, GraspType};
use crate::model::Scenario;
use crate::signals::{Diagnostics, Measurement, Stop};

/// How many values a field holds per row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Width {
    /// One (a scalar column: `t`, `residual`).
    One,
    /// One per arm (and contact).
    Arms,
    /// Three: an object pose-sized vector (x, y, theta), a 3-D position.
    Three,
    /// Four: a unit quaternion (w, x, y, z).
    Four,
    /// Six: a 3-D twist or pose error `[linear; angular]`.
    Six,
    /// The joints of both arms, `n_1 + n_2`.
    Joints,
    /// The stacked contact forces `F`, `2 m` (plane: 4 point grasp, 6 rigid; space: 6 point,
    /// 12 rigid).
    Wrench,
    /// The internal-force components (plane: 1 point grasp, 3 rigid; space: 1 point, 6 rigid).
    Internal,
    /// The null-space coordinates of both arms, `r_1 + r_2`.
    Null,
}

impl Width {
    /// The width as `docs/traces.md` writes it, in the dimension `dim`.
    pub fn label(self, dim: Dim) -> &'static str {
        match (self, dim) {
            (Width::One, _) => "1",
            (Width::Arms, _) => "one per arm",
            (Width::Three, _) => "3",
            (Width::Four, _) => "4",
            (Width::Six, _) => "6",
            (Width::Joints, _) => "n_1 + n_2 + ...",
            (Width::Wrench, Dim::Plane) => "2 (point) or 3 (rigid) per arm",
            (Width::Wrench, Dim::Space) => "3 (point) or 6 (rigid) per arm",
            (Width::Internal, Dim::Plane) => "two arms: 1 point, 3 rigid; more: the linkage's",
            (Width::Internal, Dim::Space) => "two arms: 1 point, 6 rigid; more: the linkage's",
            (Width::Null, _) => "r_1 + r_2 + ...",
        }
    }
}

/// One field of a [`Trace`]: the name it has everywhere (the Python dict, the `.npz` file, the
/// CSV header), its width, its unit per component, and what it holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Field {
    /// Name in the Python dict, the `.npz` and the CSV header.
    pub name: &'static str,
    /// Values per row.
    pub width: Width,
    /// Unit of each component; the last one repeats for wider fields ("1": dimensionless).
    pub units: &'static [&'static str],
    /// Units of a rigid-grasp trace where they differ (`F` and `V_I` hold moments); empty:
    /// those of `units`.
    pub rigid_units: &'static [&'static str],
    /// What the field holds (frame, components).
    pub doc: &'static str,
}

impl Field {
    /// Whether the field is one value per row (`t`, `residual`: 1-D arrays in Python).
    pub fn scalar(&self) -> bool {
        self.width == Width::One
    }

    /// Unit of component `k` of a trace of the grasp `rigid` or not.
    pub fn unit_of(&self, k: usize, rigid: bool) -> &'static str {
        let u = if rigid && !self.rigid_units.is_empty() {
            self.rigid_units
        } else {
            self.units
        };
        u[k.min(u.len() - 1)]
    }

    /// CSV header cell of component `k` of a trace of the grasp `rigid` or not: `t [s]` for a
    /// scalar field, `q[0] [rad]` otherwise.
    pub fn column_of(&self, k: usize, rigid: bool) -> String {
        if self.scalar() {
            format!("{} [{}]", self.name, self.unit_of(k, rigid))
        } else {
            format!("{}[{k}] [{}]", self.name, self.unit_of(k, rigid))
        }
    }
}

/// The sizes a trace's widths resolve to: its dimension and grasp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape {
    /// The plane or space (the sizes of `F` and `V_I`).
    pub dim: Dim,
    /// The grasp (the units of `F` and `V_I`).
    pub grasp: GraspType,
    /// Joints of all arms.
    pub joints: usize,
    /// Arms (hands on the object).
    pub arms: usize,
    /// Internal-force components.
    pub internal: usize,
    /// Null-space coordinates of all arms, `r_1 + r_2 + ...`.
    pub nr: usize,
}

impl Shape {
    /// Values per row of a field of width `w`.
    pub fn width(&self, w: Width) -> usize {
        match w {
            Width::One => 1,
            Width::Three => 3,
            Width::Four => 4,
            Width::Six => 6,
            Width::Arms => self.arms,
            Width::Joints => self.joints,
            Width::Wrench => self.arms * self.grasp.per_hand(self.dim),
            Width::Internal => self.internal,
            Width::Null => self.nr,
        }
    }
}

/// The table: per field its struct member, name, width, units, rigid-grasp units, doc, and
/// the values one row appends, an expression of the `push` arguments named in the header.
macro_rules! trace_fields {
    (
        push($meas:ident, $tau:ident, $d:ident, $delta:ident, $residual:ident);
        $( $id:ident: $name:literal, $width:ident, [$($u:literal),*], [$($ru:literal),*],
           $doc:literal, $src:expr; )*
    ) => {
        /// A recorded run: one row per control period, each field a row-major flat array of
        /// [`Trace::width`] values per row (the module's table).
        #[derive(Debug, Clone, PartialEq)]
        pub struct Trace {
            /// Scenario name.
            pub scenario: String,
            /// Rows recorded.
            pub len: usize,
            /// The sizes the fields' widths resolve to, and the grasp.
            pub shape: Shape,
            $( #[doc = $doc] pub $id: Vec<f64>, )*
            /// Why the run stopped early, if it did ([`Trace::failure`] its text).
            pub stop: Option<Stop>,
        }

        /// Every field of a [`Trace`], in column order.
        pub const FIELDS: [Field; [$(stringify!($id)),*].len()] = [
            $( Field {
                name: $name,
                width: Width::$width,
                units: &[$($u),*],
                rigid_units: &[$($ru),*],
                doc: $doc,
            }, )*
        ];

        impl Trace {
            /// An empty trace of `shape` with room for `rows` rows.
            pub fn empty(scenario: &str, shape: Shape, rows: usize) -> Trace {
                Trace {
                    scenario: scenario.to_owned(),
                    len: 0,
                    shape,
                    $( $id: Vec::with_capacity(rows * shape.width(Width::$width)), )*
                    stop: None,
                }
            }

            /// The trace's columns in [`FIELDS`] order: each field with its row-major values
            /// and its width (values per row).
            pub fn columns(&self) -> [(&'static Field, &[f64], usize); FIELDS.len()] {
                let values: [&[f64]; FIELDS.len()] = [$(&self.$id),*];
                std::array::from_fn(|k| (&FIELDS[k], values[k], self.shape.width(FIELDS[k].width)))
            }

            /// The value vectors of every field, mutably, in [`FIELDS`] order (the order of
            /// [`Trace::columns`]): for filling a trace from columns read elsewhere.
            pub fn values_mut(&mut self) -> [&mut Vec<f64>; FIELDS.len()] {
                [$(&mut self.$id),*]
            }

            /// Append one row: the measurement the controller saw, its torques, its
            /// diagnostics, and the plant's penetrations (m) and constraint residual (m).
            pub fn push(
                &mut self,
                $meas: &Measurement,
                $tau: &[f64],
                $d: &Diagnostics,
                $delta: &[f64],
                $residual: f64,
            ) {
                $( self.$id.extend($src); )*
                self.len += 1;
            }
        }
    };
}

/// The loop's planar record ([`crate::run::closed_loop`]): the row and the plant's
/// penetrations and residual.
impl crate::signals::Record<Measurement, Diagnostics> for Trace {
    fn push(
        &mut self,
        plant: &dyn crate::signals::Plant<Measurement>,
        meas: &Measurement,
        tau: &[f64],
        diag: &Diagnostics,
    ) {
        Trace::push(self, meas, tau, diag, &plant.delta(), plant.residual());
    }
}

trace_fields! {
    push(meas, tau, d, delta, residual);
    t: "t", One, ["s"], [],
        "time of the row, t_k = k dt", [meas.t];
    q: "q", Joints, ["rad"], [],
        "joint angles, arm 1 then arm 2", meas.q.iter().copied();
    qd: "qd", Joints, ["rad/s"], [],
        "joint rates, arm 1 then arm 2", meas.qd.iter().copied();
    tau: "tau", Joints, ["N m"], [],
        "joint torques applied over [t_k, t_k+1), arm 1 then arm 2", tau.iter().copied();
    phi: "phi", Three, ["m", "m", "rad"], [],
        "object pose (x, y, theta), world frame", meas.pose.iter().copied();
    phi_dot: "phi_dot", Three, ["m/s", "m/s", "rad/s"], [],
        "object velocity (x_dot, y_dot, theta_dot), world frame", meas.twist.iter().copied();
    f: "F", Wrench, ["N"], ["N", "N", "N m", "N", "N", "N m"],
        "sensor forces on the object (f1x, f1y, f2x, f2y; rigid grasp f1x, f1y, n1, f2x, \
         f2y, n2 with the moments), world frame, measured with the torque of the previous \
         period", meas.f.iter().copied();
    v_i: "V_I", Internal, ["N"], ["N", "N", "N m"],
        "internal force (B^T B)^-1 B^T F (eq. 5; point grasp: the compression; rigid: \
         compression, shear, bending moment)", d.v_i.iter().copied();
    v_id: "V_Id", Internal, ["N"], ["N", "N", "N m"],
        "desired internal force", d.v_id.iter().copied();
    delta: "delta", Arms, ["m"], [],
        "pad penetration per contact (eq. 13), positive when squeezed",
        (0..d.w.len()).map(|i| delta.get(i).copied().unwrap_or(0.0));
    e: "e", Three, ["m", "m", "rad"], [],
        "object pose error phi_d - phi, world frame", d.pose_error.iter().copied();
    n_dot: "n_dot", Null, ["rad/s"], [],
        "null velocities Z q_dot (eq. 9), arm 1 then arm 2", d.n_dot.iter().copied();
    n_dot_d: "n_dot_d", Null, ["rad/s"], [],
        "desired null velocities kappa Z grad w", d.n_dot_d.iter().copied();
    w: "w", Arms, ["m^2"], [],
        "manipulability per arm", d.w.iter().copied();
    fallback: "fallback", Arms, ["1"], [],
        "singular fallback active per arm, 0 or 1",
        d.fallback.iter().map(|&b| if b { 1.0 } else { 0.0 });
    residual: "residual", One, ["m"], [],
        "closed-chain constraint residual (0 for a plant without one)", [residual];
}

/// The fields of a 3-D run's record ([`crate::spatial_run::SpatialTrace`]), in column order:
/// every field a table (`t` too, one column); the quantities both dimensions hold under the
/// same names as in [`FIELDS`] (`t`, `q`, `qd`, `tau`, `F`, `V_I`, `V_Id`, `e`, `n_dot`,
/// `n_dot_d`, `w`, `fallback`), the object's pose as `pos`, `quat` and `twist`.
pub const SPATIAL_FIELDS: [Field; 15] = {
    const fn f(
        name: &'static str,
        width: Width,
        units: &'static [&'static str],
        rigid_units: &'static [&'static str],
        doc: &'static str,
    ) -> Field {
        Field {
            name,
            width,
            units,
            rigid_units,
            doc,
        }
    }
    use Width::*;
    const N: &str = "N";
    const NM: &str = "N m";
    [
        f("t", One, &["s"], &[], "time at the start of the period"),
        f("q", Joints, &["rad (m: slides)"], &[], "joint positions, arm 1 then arm 2"),
        f("qd", Joints, &["rad/s (m/s: slides)"], &[], "joint rates"),
        f("tau", Joints, &["N m (N: slides)"], &[], "joint torques held over the period"),
        f("pos", Three, &["m"], &[], "object frame origin, world"),
        f("quat", Four, &["1"], &[], "object attitude (w, x, y, z), object to world"),
        f("twist", Six, &["m/s", "m/s", "m/s", "rad/s"], &[], "object twist [v; omega], v of the frame origin, world"),
        f("F", Wrench, &[N], &[N, N, N, NM, NM, NM, N, N, N, NM], "F: each hand's wrench on the object about its pad origin, world ([f_1; f_2] or [f_1; n_1; f_2; n_2])"),
        f("V_I", Internal, &[N], &[N, N, N, NM], "internal wrench (B^T B)^-1 B^T F: compression (rigid: shear u, shear v, torsion, bending u, bending v)"),
        f("V_Id", Internal, &[N], &[N, N, N, NM], "its setpoint"),
        f("e", Six, &["m", "m", "m", "rad"], &[], "object pose error [p_d - p; log(q_d q^-1)], world"),
        f("n_dot", Null, &["per s"], &[], "null velocities Z q_dot"),
        f("n_dot_d", Null, &["per s"], &[], "desired null velocities kappa Z grad w"),
        f("w", Arms, &["m^3"], &[], "manipulability sqrt(det(J_t J_t^T)) of each arm's task rows"),
        f("fallback", Arms, &["1"], &[], "the decomposition's singular fallback per arm, 0 or 1"),
    ]
};

impl Trace {
    /// An empty trace for scenario `s` with room for `rows` rows, the null width from `d`.
    pub fn with_capacity(s: &Scenario, rows: usize, d: &Diagnostics) -> Trace {
        let shape = Shape {
            dim: Dim::Plane,
            grasp: s.model.object.grasp,
            joints: s.model.arms.iter().map(|a| a.n()).sum(),
            arms: s.model.arms.len(),
            internal: crate::object::Object::new(s.model.object.clone()).n_internal(),
            nr: d.n_dot.len(),
        };
        Trace::empty(&s.name, shape, rows)
    }

    /// Values per row of a field of width `w`.
    pub fn width(&self, w: Width) -> usize {
        self.shape.width(w)
    }

    /// Width of the `q`, `qd`, `tau` rows.
    pub fn n(&self) -> usize {
        self.width(Width::Joints)
    }

    /// Record why the run stopped.
    pub fn stop(&mut self, stop: Stop) {
        self.stop = Some(stop);
    }

    /// Why the run stopped early, as text (the stop's `Display`; for a MuJoCo warning the
    /// harness words it, knowing the warning's name); None when it ran through.
    pub fn failure(&self) -> Option<String> {
        self.stop.as_ref().map(Stop::to_string)
    }

    /// Whether the run diverged or failed.
    pub fn diverged(&self) -> bool {
        self.stop.is_some()
    }

    /// The CSV header cells, one per column: [`Field::column_of`] of every component.
    pub fn csv_header(&self) -> Vec<String> {
        let rigid = self.shape.grasp.has_moment();
        self.columns()
            .iter()
            .flat_map(|(f, _, w)| (0..*w).map(move |k| f.column_of(k, rigid)))
            .collect()
    }

    /// Write the trace as CSV: the [`Trace::csv_header`] line, then one line per row, each
    /// value in Rust's shortest round-trip form (`{:e}`, read back bit for bit).
    pub fn write_csv(&self, out: &mut dyn std::io::Write) -> std::io::Result<()> {
        writeln!(out, "{}", self.csv_header().join(","))?;
        let cols = self.columns();
        let mut line = String::new();
        for r in 0..self.len {
            line.clear();
            for (_, v, w) in &cols {
                for x in &v[r * w..(r + 1) * w] {
                    if !line.is_empty() {
                        line.push(',');
                    }
                    line.push_str(&format!("{x:e}"));
                }
            }
            writeln!(out, "{line}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quantity_has_one_name_and_one_width_kind_in_both_dimensions() {
        let shared = [
            "t", "q", "qd", "tau", "F", "V_I", "V_Id", "e", "n_dot", "n_dot_d", "w", "fallback",
        ];
        for table in [&FIELDS[..], &SPATIAL_FIELDS[..]] {
            let mut names: Vec<_> = table.iter().map(|f| f.name).collect();
            names.sort_unstable();
            names.dedup();
            assert_eq!(names.len(), table.len(), "a name twice in one table");
        }
        for f in &SPATIAL_FIELDS {
            match FIELDS.iter().find(|p| p.name == f.name) {
                // the pose error is 3 values in the plane, 6 in space
                Some(p) if f.name == "e" => {
                    assert_eq!((p.width, f.width), (Width::Three, Width::Six))
                }
                Some(p) => assert_eq!(p.width, f.width, "{}", f.name),
                None => assert!(!shared.contains(&f.name)),
            }
        }
        assert!(shared
            .iter()
            .all(|n| FIELDS.iter().any(|f| f.name == *n)
                && SPATIAL_FIELDS.iter().any(|f| f.name == *n)));
        // the widths a rigid 3-D grasp of a 7- and a 6-joint arm resolves to
        let shape = Shape {
            dim: Dim::Space,
            grasp: GraspType::Rigid,
            joints: 13,
            arms: 2,
            internal: 6,
            nr: 1,
        };
        let widths: Vec<_> = SPATIAL_FIELDS
            .iter()
            .map(|f| shape.width(f.width))
            .collect();
        assert_eq!(widths, [1, 13, 13, 13, 3, 4, 6, 12, 6, 6, 6, 1, 1, 2, 2]);
    }
}
