//! `SpatialArm`: the core's spatial serial arm (`dualarm_core::spatial`) for Python. The
//! parameters come as plain lists (`dualarm.spatial.arms` reads them from a compiled MuJoCo model);
//! each method checks its arguments and returns new numpy arrays.

use std::sync::Mutex;

use dualarm_core::decompose::Decomposition;
use dualarm_core::geometry::{Dim, GraspType};
use dualarm_core::model::SingularOptions;
use dualarm_core::spatial::{
    BodyParams, JointKind, JointParams, SpatialArm, SpatialParams, SpatialTerms, SpatialWork,
};
use dualarm_core::Error;
use nalgebra::DMatrix;
use numpy::{PyArray1, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{core_err, mat_to_py, vec_arg, vec_to_py, IntoPy};
use crate::model::decomposition_dict;
use dualarm_core::error::check_bound;
use dualarm_core::signals::{BOUND_POSITION, BOUND_RATE};

/// A vector and a matrix, as numpy arrays.
type VecMat<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>);
/// Two matrices, as numpy arrays.
type MatMat<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

fn fixed<const N: usize>(py: Python<'_>, what: &str, v: &[f64]) -> PyResult<[f64; N]> {
    v.try_into().map_err(|_| {
        core_err(
            py,
            Error::Dimension {
                what: what.into(),
                expected: N,
                got: v.len(),
            },
        )
    })
}

fn rows<const N: usize>(
    py: Python<'_>,
    what: &str,
    v: &[Vec<f64>],
    len: usize,
) -> PyResult<Vec<[f64; N]>> {
    if v.len() != len {
        return Err(core_err(
            py,
            Error::Dimension {
                what: what.into(),
                expected: len,
                got: v.len(),
            },
        ));
    }
    v.iter()
        .enumerate()
        .map(|(i, r)| fixed::<N>(py, &format!("{what}[{i}]"), r))
        .collect()
}

fn column(py: Python<'_>, what: &str, v: &[f64], len: usize) -> PyResult<()> {
    if v.len() != len {
        return Err(core_err(
            py,
            Error::Dimension {
                what: what.into(),
                expected: len,
                got: v.len(),
            },
        ));
    }
    Ok(())
}

/// A spatial serial arm (module `dualarm_core::spatial`): forward kinematics, the hand's
/// geometric Jacobian, `J_dot q_dot`, the mass matrix, the bias with gravity, the passive
/// forces and manipulability, world frame, SI units. Built by `dualarm.load_arm`.
#[pyclass(name = "SpatialArm", module = "dualarm._core", frozen)]
pub struct PySpatialArm {
    pub(crate) arm: SpatialArm,
    work: Mutex<SpatialWork>,
}

impl PySpatialArm {
    fn with<T>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&SpatialArm, &mut SpatialWork) -> dualarm_core::Result<T>,
    ) -> PyResult<T> {
        let mut ws = self
            .work
            .lock()
            .map_err(|_| pyo3::exceptions::PyRuntimeError::new_err("SpatialArm work poisoned"))?;
        f(&self.arm, &mut ws).py_err(py)
    }

    /// A joint vector argument (`q` or `qd`): length, finiteness and plausibility checked.
    fn joints(&self, py: Python<'_>, v: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<f64>> {
        let v = vec_arg(py, v, what, self.arm.n())?;
        let bound = if what == "q" {
            BOUND_POSITION
        } else {
            BOUND_RATE
        };
        check_bound(what, &v, bound).py_err(py)?;
        Ok(v)
    }

    /// A per-joint force vector at `(q, q_dot)` computed by `f` into a new array.
    fn forces<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
        f: impl FnOnce(
            &SpatialArm,
            &mut SpatialWork,
            &[f64],
            &[f64],
            &mut [f64],
        ) -> dualarm_core::Result<()>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (q, qd) = (self.joints(py, q, "q")?, self.joints(py, qd, "qd")?);
        let mut out = vec![0.0; self.arm.n()];
        self.with(py, |a, ws| f(a, ws, &q, &qd, &mut out))?;
        Ok(vec_to_py(py, &out))
    }
}

/// `SpatialTerms` as a dict: `hand_pos`, `hand_rot`, `J`, `Jdot_qd`, `M`, `h`.
fn terms_dict<'py>(py: Python<'py>, t: &SpatialTerms) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("hand_pos", vec_to_py(py, t.hand_pos.as_slice()))?;
    let r = DMatrix::from_fn(3, 3, |i, j| t.hand_rot[(i, j)]);
    out.set_item("hand_rot", mat_to_py(py, &r))?;
    out.set_item("J", mat_to_py(py, &t.jac))?;
    out.set_item("Jdot_qd", vec_to_py(py, &t.jdot_qdot))?;
    out.set_item("M", mat_to_py(py, &t.mass))?;
    out.set_item("h", vec_to_py(py, &t.bias))?;
    Ok(out)
}

/// A `(k, n)` float64 array of joint states, row-major, every entry finite and within `bound`.
fn states(
    py: Python<'_>,
    a: &PyReadonlyArray2<'_, f64>,
    what: &str,
    n: usize,
    bound: f64,
) -> PyResult<Vec<f64>> {
    let shape = a.shape();
    if shape[1] != n || shape[0] == 0 {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "{what}: expected shape (k >= 1, {n}), got {shape:?}"
        )));
    }
    let v: Vec<f64> = a.as_array().iter().copied().collect();
    dualarm_core::error::check_finite(what, &v).py_err(py)?;
    check_bound(what, &v, bound).py_err(py)?;
    Ok(v)
}

#[pymethods]
impl PySpatialArm {
    /// Build the arm from its parameters (`dualarm_core::spatial::SpatialParams`): per body
    /// (parents first) its parent index (-1: the base), offset `pos` (m) and `quat` (w, x, y,
    /// z) in the parent frame, `mass` (kg), centre of mass `ipos` (m), principal axes `iquat`
    /// and moments `inertia` (kg m^2); per chain joint (base to hand) its `kind` ("hinge" or
    /// "slide"), body index, `axis` and `anchor` in the body frame, reference `q0`,
    /// `armature`, `damping`, `stiffness` and `springref`; the hand (body, `pos`, `quat`),
    /// `gravity` (m/s^2) and the base pose in the world. Invalid parameters raise
    /// `dualarm.ModelError` naming the field.
    #[new]
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (*, source, body_names, body_parent, body_pos, body_quat, body_mass,
        body_ipos, body_iquat, body_inertia, joint_names, joint_kind, joint_body, joint_axis,
        joint_anchor, joint_q0, joint_armature, joint_damping, joint_stiffness,
        joint_springref, hand_body, hand_pos, hand_quat, gravity, base_pos, base_quat))]
    fn new(
        py: Python<'_>,
        source: String,
        body_names: Vec<String>,
        body_parent: Vec<i64>,
        body_pos: Vec<Vec<f64>>,
        body_quat: Vec<Vec<f64>>,
        body_mass: Vec<f64>,
        body_ipos: Vec<Vec<f64>>,
        body_iquat: Vec<Vec<f64>>,
        body_inertia: Vec<Vec<f64>>,
        joint_names: Vec<String>,
        joint_kind: Vec<String>,
        joint_body: Vec<usize>,
        joint_axis: Vec<Vec<f64>>,
        joint_anchor: Vec<Vec<f64>>,
        joint_q0: Vec<f64>,
        joint_armature: Vec<f64>,
        joint_damping: Vec<f64>,
        joint_stiffness: Vec<f64>,
        joint_springref: Vec<f64>,
        hand_body: usize,
        hand_pos: Vec<f64>,
        hand_quat: Vec<f64>,
        gravity: Vec<f64>,
        base_pos: Vec<f64>,
        base_quat: Vec<f64>,
    ) -> PyResult<PySpatialArm> {
        let nb = body_names.len();
        let pos = rows::<3>(py, "body_pos", &body_pos, nb)?;
        let quat = rows::<4>(py, "body_quat", &body_quat, nb)?;
        let ipos = rows::<3>(py, "body_ipos", &body_ipos, nb)?;
        let iquat = rows::<4>(py, "body_iquat", &body_iquat, nb)?;
        let inertia = rows::<3>(py, "body_inertia", &body_inertia, nb)?;
        column(py, "body_mass", &body_mass, nb)?;
        if body_parent.len() != nb {
            return Err(core_err(
                py,
                Error::Dimension {
                    what: "body_parent".into(),
                    expected: nb,
                    got: body_parent.len(),
                },
            ));
        }
        let bodies = (0..nb)
            .map(|i| BodyParams {
                name: body_names[i].clone(),
                parent: usize::try_from(body_parent[i]).ok(),
                pos: pos[i],
                quat: quat[i],
                mass: body_mass[i],
                ipos: ipos[i],
                iquat: iquat[i],
                inertia: inertia[i],
            })
            .collect();
        let n = joint_names.len();
        let axis = rows::<3>(py, "joint_axis", &joint_axis, n)?;
        let anchor = rows::<3>(py, "joint_anchor", &joint_anchor, n)?;
        for (what, v) in [
            ("joint_q0", &joint_q0),
            ("joint_armature", &joint_armature),
            ("joint_damping", &joint_damping),
            ("joint_stiffness", &joint_stiffness),
            ("joint_springref", &joint_springref),
        ] {
            column(py, what, v, n)?;
        }
        if joint_kind.len() != n || joint_body.len() != n {
            return Err(core_err(
                py,
                Error::Dimension {
                    what: "joint_kind / joint_body".into(),
                    expected: n,
                    got: joint_kind.len().min(joint_body.len()),
                },
            ));
        }
        let mut joints = Vec::with_capacity(n);
        for i in 0..n {
            let kind = match joint_kind[i].as_str() {
                "hinge" => JointKind::Hinge,
                "slide" => JointKind::Slide,
                other => {
                    return Err(core_err(
                        py,
                        Error::Model {
                            file: source.clone(),
                            path: format!("joints[{i}] ({}).kind", joint_names[i]),
                            value: other.into(),
                            reason: "expected hinge or slide".into(),
                        },
                    ))
                }
            };
            joints.push(JointParams {
                name: joint_names[i].clone(),
                kind,
                body: joint_body[i],
                axis: axis[i],
                anchor: anchor[i],
                q0: joint_q0[i],
                armature: joint_armature[i],
                damping: joint_damping[i],
                stiffness: joint_stiffness[i],
                springref: joint_springref[i],
            });
        }
        let params = SpatialParams {
            source,
            bodies,
            joints,
            hand_body,
            hand_pos: fixed::<3>(py, "hand_pos", &hand_pos)?,
            hand_quat: fixed::<4>(py, "hand_quat", &hand_quat)?,
            gravity: fixed::<3>(py, "gravity", &gravity)?,
            base_pos: fixed::<3>(py, "base_pos", &base_pos)?,
            base_quat: fixed::<4>(py, "base_quat", &base_quat)?,
        };
        let arm = SpatialArm::new(params).py_err(py)?;
        let work = Mutex::new(arm.work());
        Ok(PySpatialArm { arm, work })
    }

    /// Number of joints `n`.
    #[getter]
    fn n(&self) -> usize {
        self.arm.n()
    }

    /// The chain's joint names, in the order of `q`.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.arm
            .params()
            .joints
            .iter()
            .map(|j| j.name.clone())
            .collect()
    }

    /// Hand pose at `q`: origin (3, m, world) and rotation matrix (3 x 3, hand axes in
    /// world coordinates as columns).
    fn hand<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<VecMat<'py>> {
        let q = self.joints(py, q, "q")?;
        let (p, r) = self.with(py, |a, ws| {
            a.kinematics(&q, ws)?;
            Ok(a.hand(ws))
        })?;
        let rm = DMatrix::from_fn(3, 3, |i, j| r[(i, j)]);
        Ok((vec_to_py(py, p.as_slice()), mat_to_py(py, &rm)))
    }

    /// Hand origin at `q` (3, m, world).
    fn tip<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(self.hand(py, q)?.0)
    }

    /// Every body's frame at `q`: origins `(n_bodies, 3)` m and rotations `(n_bodies, 3, 3)`
    /// flattened row-major to `(n_bodies, 9)`, world frame.
    fn body_frames<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<MatMat<'py>> {
        let q = self.joints(py, q, "q")?;
        let (p, r) = self.with(py, |a, ws| {
            a.kinematics(&q, ws)?;
            let nb = ws.pos.len();
            let p = DMatrix::from_fn(nb, 3, |i, j| ws.pos[i][j]);
            let r = DMatrix::from_fn(nb, 9, |i, k| ws.rot[i][(k / 3, k % 3)]);
            Ok((p, r))
        })?;
        Ok((mat_to_py(py, &p), mat_to_py(py, &r)))
    }

    /// Geometric Jacobian of the hand origin at `q` (6 x n: linear velocity over angular
    /// velocity, world frame; MuJoCo's `jacp` over `jacr`).
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = self.joints(py, q, "q")?;
        let mut out = DMatrix::zeros(6, self.arm.n());
        self.with(py, |a, ws| a.jacobian(&q, ws, &mut out))?;
        Ok(mat_to_py(py, &out))
    }

    /// `J_dot q_dot` of the hand at `(q, q_dot)` (6: m/s^2 over rad/s^2, world frame).
    fn jacobian_dot_times<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = self.joints(py, q, "q")?;
        let qd = self.joints(py, qd, "qd")?;
        let out = self.with(py, |a, ws| a.jdot_qdot(&q, &qd, ws))?;
        Ok(vec_to_py(py, &out))
    }

    /// Joint-space mass matrix at `q` (n x n, with the armature).
    fn mass_matrix<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = self.joints(py, q, "q")?;
        let n = self.arm.n();
        let mut out = DMatrix::zeros(n, n);
        self.with(py, |a, ws| a.mass_matrix(&q, ws, &mut out))?;
        Ok(mat_to_py(py, &out))
    }

    /// Time derivative of the hand Jacobian at `(q, q_dot)` (6 x n, rows as `jacobian`, per
    /// second; MuJoCo's `mj_jacDot`).
    fn jacobian_dot<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (q, qd) = (self.joints(py, q, "q")?, self.joints(py, qd, "qd")?);
        let mut out = DMatrix::zeros(6, self.arm.n());
        self.with(py, |a, ws| a.jacobian_dot(&q, &qd, ws, &mut out))?;
        Ok(mat_to_py(py, &out))
    }

    /// What a controller needs each period at `(q, q_dot)`, from one pass over the chain:
    /// dict with `hand_pos` (3, m), `hand_rot` (3 x 3), `J` (6 x n), `Jdot_qd` (6), `M` (n x n,
    /// with armature) and `h` (n, with gravity), world frame (`dualarm_core::spatial::
    /// SpatialArm::terms`).
    fn terms<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (q, qd) = (self.joints(py, q, "q")?, self.joints(py, qd, "qd")?);
        let mut t = self.arm.terms_buffer();
        self.with(py, |a, ws| a.terms(&q, &qd, ws, &mut t))?;
        terms_dict(py, &t)
    }

    /// `terms` over the rows of `q` and `qd` (`(k, n)` arrays), `passes` times, with the GIL
    /// released (the bench's Rust side, timed by its caller in thread CPU time); returns the
    /// last row's `terms`.
    fn terms_loop<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
        qd: PyReadonlyArray2<'py, f64>,
        passes: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let n = self.arm.n();
        let qs = states(py, &q, "q", n, BOUND_POSITION)?;
        let qds = states(py, &qd, "qd", n, BOUND_RATE)?;
        if qs.len() != qds.len() || passes == 0 {
            return Err(pyo3::exceptions::PyValueError::new_err(
                "q and qd: the same number of rows, and passes >= 1",
            ));
        }
        let mut t = self.arm.terms_buffer();
        let mut ws = self.arm.work();
        let arm = &self.arm;
        py.detach(|| -> dualarm_core::Result<()> {
            for _ in 0..passes {
                for (q, qd) in qs.chunks_exact(n).zip(qds.chunks_exact(n)) {
                    arm.terms(q, qd, &mut ws, &mut t)?;
                }
            }
            Ok(())
        })
        .py_err(py)?;
        terms_dict(py, &t)
    }

    /// Inverse kinematics (`SpatialArm::inverse_kinematics`): joint positions from `seed` that
    /// put the hand at `pos` (3, m, world) and, when given, rotation `rot` (3 x 3); raises
    /// `UnreachableError` naming `what` when damped least squares does not converge to 1e-10.
    #[pyo3(signature = (pos, seed, rot = None, what = "arm"))]
    fn inverse_kinematics<'py>(
        &self,
        py: Python<'py>,
        pos: &Bound<'py, PyAny>,
        seed: &Bound<'py, PyAny>,
        rot: Option<Vec<Vec<f64>>>,
        what: &str,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let named = |e: PyErr| crate::convert::prefixed(py, e, what);
        let p = vec_arg(py, pos, "target", 3).map_err(named)?;
        let mut q = self.joints(py, seed, "q_seed").map_err(named)?;
        let r = match rot {
            Some(r) => {
                if r.len() != 3
                    || r.iter()
                        .any(|x| x.len() != 3 || !x.iter().all(|v| v.is_finite()))
                {
                    return Err(named(pyo3::exceptions::PyValueError::new_err(
                        "the hand's target attitude: expected a finite 3 x 3 matrix",
                    )));
                }
                Some(nalgebra::Matrix3::from_fn(|i, j| r[i][j]))
            }
            None => None,
        };
        let target = nalgebra::Vector3::new(p[0], p[1], p[2]);
        self.with(py, |a, ws| {
            a.inverse_kinematics(&target, r.as_ref(), &mut q, ws, what)
        })?;
        Ok(vec_to_py(py, &q))
    }

    /// The arm's characteristic length, m (`SpatialArm::characteristic_length`): the scale of
    /// the Jacobian's angular rows in `decompose`.
    #[getter]
    fn characteristic_length(&self) -> f64 {
        self.arm.characteristic_length()
    }

    /// Decomposed joint space (eqs. 6-9) of the hand Jacobian at `(q, q_dot)`: `rows = 6`
    /// (default) the whole Jacobian (a rigid grasp; angular rows scaled by the characteristic
    /// length for `sigma`, `cond` and the fallback), `rows = 3` its translational rows (a
    /// point grasp); `r = n - rows >= 0`. Dict with `R`, `N`, `Z`, `Z_dot`, `Jpinv` (= R (J
    /// R)^-1), `NZN_inv` (= N (Z N)^-1), `sigma`, `cond`, `fallback`, as the planar `Arm`'s.
    #[pyo3(signature = (q, qd, rows = 6))]
    fn decompose<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
        rows: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let n = self.arm.n();
        let grasp = match GraspType::from_per_hand(Dim::Space, rows) {
            Some(g) if rows <= n => g,
            _ => {
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "rows: expected 3 or 6 and at most n = {n}, got {rows}"
                )))
            }
        };
        let (q, qd) = (self.joints(py, q, "q")?, self.joints(py, qd, "qd")?);
        let (mut j, mut jd) = (DMatrix::zeros(6, n), DMatrix::zeros(6, n));
        self.with(py, |a, ws| {
            a.jacobian(&q, ws, &mut j)?;
            a.jacobian_dot(&q, &qd, ws, &mut jd)
        })?;
        let (j, jd) = (
            j.rows(0, rows).clone_owned(),
            jd.rows(0, rows).clone_owned(),
        );
        let mut d = Decomposition::for_hand(grasp, Dim::Space, n, self.arm.characteristic_length());
        d.compute(&j, &jd, &SingularOptions::default());
        decomposition_dict(py, &d)
    }

    /// Bias forces `h(q, q_dot)` (n; Coriolis, centrifugal and gravity; MuJoCo's
    /// `qfrc_bias`).
    fn bias<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.forces(py, q, qd, |a, ws, q, qd, out| a.bias(q, qd, ws, out))
    }

    /// Passive joint forces `-k (q - q_spring) - b q_dot` (n; MuJoCo's `qfrc_passive`).
    fn passive<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.forces(py, q, qd, |a, _, q, qd, out| a.passive(q, qd, out))
    }

    /// Manipulability `sqrt(det(J_t J_t^T))` of the translational (`rows = 3`, default) or
    /// whole (`rows = 6`) Jacobian at `q`.
    #[pyo3(signature = (q, rows = 3))]
    fn manipulability(&self, py: Python<'_>, q: &Bound<'_, PyAny>, rows: usize) -> PyResult<f64> {
        let q = self.joints(py, q, "q")?;
        self.with(py, |a, ws| a.manipulability(&q, rows, ws, None))
    }

    /// Gradient `dw/dq` (n) of [`manipulability`] (analytic).
    #[pyo3(signature = (q, rows = 3))]
    fn manipulability_grad<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        rows: usize,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = self.joints(py, q, "q")?;
        let mut g = vec![0.0; self.arm.n()];
        self.with(py, |a, ws| a.manipulability(&q, rows, ws, Some(&mut g)))?;
        Ok(vec_to_py(py, &g))
    }
}
