//! The two kinds of geometry the stack serves, and the grasp in either: the plane (the paper's
//! pair: planar arms, a planar object, `x, y, theta`) and space (real arms, an object in
//! SE(3)). One [`GraspType`] for both: its sizes follow from the [`Dim`] it is used in.
//!
//! Per hand, a point grasp transmits a force through the hand point (the plane: 2 components;
//! space: 3), a rigid grasp a force and a moment (3; 6). The internal force (the columns of
//! `B`, eq. 5) then has one component for a point grasp (compression) and as many as a hand's
//! wrench for a rigid one (the plane: compression, shear, bending; space: compression, two
//! shears, torsion, two bendings).

/// The space the arms and the object move in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dim {
    /// The plane: positions `(x, y)`, one angle.
    Plane,
    /// Space: positions `(x, y, z)`, three angles.
    Space,
}

impl Dim {
    /// Position coordinates of a point: 2 or 3.
    pub fn translations(self) -> usize {
        match self {
            Dim::Plane => 2,
            Dim::Space => 3,
        }
    }

    /// Angles of an attitude (rotation coordinates): 1 or 3.
    pub fn rotations(self) -> usize {
        match self {
            Dim::Plane => 1,
            Dim::Space => 3,
        }
    }
}

/// How the hands hold the object (docs/equations.md, "Notation"; docs/scenes.md), in the plane
/// or in space.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraspType {
    /// Point contact: a force through the hand point (the plane: `m = 2` per arm, `B` 4 x 1;
    /// space: `m = 3`, rank `W` = 5, `B` 6 x 1): compression only.
    Point,
    /// Rigid grasp: a force and a moment per hand (the plane: `m = 3`, `B` 6 x 3; space:
    /// `m = 6`, `B` 12 x 6).
    Rigid,
}

impl GraspType {
    /// Rows of one hand's wrench and of its task vector in `dim`: the plane 2 (point) or 3
    /// (rigid); space 3 or 6.
    pub fn per_hand(self, dim: Dim) -> usize {
        dim.translations() + self.angle_rows(dim).1
    }

    /// The grasp whose wrench per hand has `m` rows in `dim`, if any: how an API that takes a
    /// Jacobian's row count (`Arm.decompose(rows=...)`, `SpatialArm.decompose(rows=...)`)
    /// names the grasp.
    pub fn from_per_hand(dim: Dim, m: usize) -> Option<GraspType> {
        [GraspType::Point, GraspType::Rigid]
            .into_iter()
            .find(|g| g.per_hand(dim) == m)
    }

    /// Number of internal components (columns of `B`, eq. 5): 1 (point: compression), or a
    /// hand's wrench rows (rigid: 3 in the plane, 6 in space).
    pub fn n_internal(self, dim: Dim) -> usize {
        match self {
            GraspType::Point => 1,
            GraspType::Rigid => self.per_hand(dim),
        }
    }

    /// Whether each hand also applies a moment (the rigid grasp): the rows of its wrench (N m)
    /// and of its task (the hand's attitude, rad) after the position rows.
    pub fn has_moment(self) -> bool {
        match self {
            GraspType::Point => false,
            GraspType::Rigid => true,
        }
    }

    /// The rows of one hand's task vector that are angles (rad), `(first, count)`: after the
    /// position rows, none for a point grasp. A decomposition scales them by the arm's
    /// characteristic length ([`crate::decompose::Decomposition::for_hand`]).
    pub fn angle_rows(self, dim: Dim) -> (usize, usize) {
        let count = if self.has_moment() {
            dim.rotations()
        } else {
            0
        };
        (dim.translations(), count)
    }

    /// The internal components' names in `dim`, in the order of `B`'s columns.
    pub fn internal_names(self, dim: Dim) -> &'static [&'static str] {
        match (self, dim) {
            (GraspType::Point, _) => &["compression"],
            (GraspType::Rigid, Dim::Plane) => &["compression", "shear", "bending"],
            (GraspType::Rigid, Dim::Space) => &[
                "compression",
                "shear u",
                "shear v",
                "torsion",
                "bending u",
                "bending v",
            ],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_in_both_dimensions() {
        use GraspType::*;
        let rows = |g: GraspType, d| (g.per_hand(d), g.n_internal(d), g.angle_rows(d));
        assert_eq!(rows(Point, Dim::Plane), (2, 1, (2, 0)));
        assert_eq!(rows(Rigid, Dim::Plane), (3, 3, (2, 1)));
        assert_eq!(rows(Point, Dim::Space), (3, 1, (3, 0)));
        assert_eq!(rows(Rigid, Dim::Space), (6, 6, (3, 3)));
        for d in [Dim::Plane, Dim::Space] {
            for g in [Point, Rigid] {
                assert_eq!(GraspType::from_per_hand(d, g.per_hand(d)), Some(g));
                assert_eq!(g.internal_names(d).len(), g.n_internal(d));
            }
        }
        assert_eq!(GraspType::from_per_hand(Dim::Plane, 6), None);
    }
}
