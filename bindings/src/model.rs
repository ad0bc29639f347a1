//! Python classes over the core model: `Model`, `Arm`, `Object` (thin: checks, converts, calls).

use std::sync::Arc;

use dualarm_core::arm::Arm;
use dualarm_core::decompose::Decomposition;
use dualarm_core::geometry::{Dim, GraspType};
use dualarm_core::grasp::initial_grasp;
use dualarm_core::model::{Model, Parameter, PathKey, SingularOptions};
use dualarm_core::object::Object;
use nalgebra::DMatrix;
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

/// Three 1-D arrays (q1, q2, phi).
pub(crate) type Arrays3<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
);

use crate::convert::{finite, mat_to_py, vec_arg, vec_to_py, IntoPy};
use dualarm_core::error::check_bound;
use dualarm_core::signals::{BOUND_POSITION, BOUND_RATE};

/// A physical model loaded from JSON: two arms, the object, the contact, the reference grasp.
#[pyclass(name = "Model", module = "dualarm._core", frozen)]
pub struct PyModel {
    pub inner: Arc<Model>,
}

#[pymethods]
impl PyModel {
    /// This model with one number of its file set to `value` (its unit): `path` the keys and
    /// indices that reach it in the file (`("arms", 0, "masses", 2)`, `("contact",
    /// "K_stiff")`), `file` the name the new model goes by in messages. Every other number
    /// is unchanged; the value meets the loader's rule for that field (`ModelError` if not:
    /// a refused call leaves this model as it is). What the suspects and the planted errors
    /// perturb (`dualarm_core::model::Parameter`).
    #[pyo3(signature = (path, value, file = "<perturbed>"))]
    fn with_value(
        &self,
        py: Python<'_>,
        path: Vec<Bound<'_, PyAny>>,
        value: f64,
        file: &str,
    ) -> PyResult<PyModel> {
        let p = parameter(&path)?;
        let inner = self.inner.with_value(p, value, file).py_err(py)?;
        Ok(PyModel {
            inner: Arc::new(inner),
        })
    }

    /// The value of the number at `path` (as [`PyModel::with_value`] takes it).
    fn value_at(&self, path: Vec<Bound<'_, PyAny>>) -> PyResult<f64> {
        let p = parameter(&path)?;
        self.inner.value(p).ok_or_else(|| {
            pyo3::exceptions::PyValueError::new_err(format!("{}: no such number", p.path()))
        })
    }

    /// Model name (the file's `name`).
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }

    /// File the model was read from.
    #[getter]
    fn file(&self) -> String {
        self.inner.file.clone()
    }

    /// The arms, `[Arm, Arm, ...]` (two to eight).
    #[getter]
    fn arms(&self) -> Vec<PyArm> {
        (0..self.inner.arms.len())
            .map(|i| PyArm {
                arm: Arm::new(self.inner.arms[i].clone()),
                index: i,
                pad_mass: self.inner.contact.pad_mass,
            })
            .collect()
    }

    /// The object.
    #[getter]
    fn object(&self) -> PyObjectModel {
        PyObjectModel {
            obj: Object::new(self.inner.object.clone()),
        }
    }

    /// Contact parameters: `{"K_stiff": N/m, "D_stiff": N s/m, "pad_mass": kg}` and, used by
    /// a rigid grasp, `K_shear` (N/m), `D_shear` (N s/m), `K_rot` (N m/rad), `D_rot` (N m s/rad)
    /// and `pad_inertia` (kg m^2), defaults filled in.
    #[getter]
    fn contact<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let c = &self.inner.contact;
        d.set_item("K_stiff", c.k_stiff)?;
        d.set_item("D_stiff", c.d_stiff)?;
        d.set_item("pad_mass", c.pad_mass)?;
        d.set_item("K_shear", c.k_shear)?;
        d.set_item("D_shear", c.d_shear)?;
        d.set_item("K_rot", c.k_rot)?;
        d.set_item("D_rot", c.d_rot)?;
        d.set_item("pad_inertia", c.pad_inertia)?;
        Ok(d)
    }

    /// Reference grasp: `{"object_pose", "delta_0", "tail_angles", "elbow"}` as in the file.
    #[getter]
    fn grasp<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let g = &self.inner.grasp;
        d.set_item("object_pose", g.object_pose.to_vec())?;
        d.set_item("delta_0", g.delta_0)?;
        d.set_item("tail_angles", g.tail_angles.clone())?;
        d.set_item("elbow", g.elbow.to_vec())?;
        Ok(d)
    }

    /// Initial grasp by analytic planar IK (tips on the contact points pushed in by `delta_0`):
    /// returns `(q1, q2, ..., phi0)`, one numpy array per arm and the object pose (rad, ...,
    /// (m, m, rad)). Raises `UnreachableError` if an arm cannot reach.
    fn initial_grasp<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let (qs, phi) = initial_grasp(&self.inner, &self.inner.grasp).py_err(py)?;
        let mut items: Vec<Bound<'py, PyArray1<f64>>> =
            qs.iter().map(|q| vec_to_py(py, q)).collect();
        items.push(vec_to_py(py, &phi));
        PyTuple::new(py, items)
    }

    fn __repr__(&self) -> String {
        let n: Vec<String> = self.inner.arms.iter().map(|a| a.n().to_string()).collect();
        format!("Model({:?}, n = [{}])", self.inner.name, n.join(", "))
    }
}

/// One planar arm: kinematics and dynamics in the world frame (SI units; eq. 1).
#[pyclass(name = "Arm", module = "dualarm._core", frozen)]
#[derive(Clone)]
pub struct PyArm {
    pub arm: Arm,
    pub index: usize,
    pub pad_mass: f64,
}

impl PyArm {
    fn q(&self, py: Python<'_>, q: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
        let q = vec_arg(py, q, "q", self.arm.n())?;
        check_bound("q", &q, BOUND_POSITION).py_err(py)?;
        Ok(q)
    }
    fn qd(&self, py: Python<'_>, qd: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
        let qd = vec_arg(py, qd, "qd", self.arm.n())?;
        check_bound("qd", &qd, BOUND_RATE).py_err(py)?;
        Ok(qd)
    }
}

#[pymethods]
impl PyArm {
    /// Number of joints.
    #[getter]
    fn n(&self) -> usize {
        self.arm.n()
    }
    /// Arm index (0 or 1).
    #[getter]
    fn index(&self) -> usize {
        self.index
    }
    /// Base position (world), m.
    #[getter]
    fn base(&self) -> Vec<f64> {
        self.arm.params.base.to_vec()
    }
    /// Base angle, rad.
    #[getter]
    fn base_angle(&self) -> f64 {
        self.arm.params.base_angle
    }
    /// Link lengths, m.
    #[getter]
    fn lengths(&self) -> Vec<f64> {
        self.arm.params.lengths.clone()
    }
    /// Link masses, kg.
    #[getter]
    fn masses(&self) -> Vec<f64> {
        self.arm.params.masses.clone()
    }
    /// Link inertias about the COM (z), kg m^2.
    #[getter]
    fn inertias(&self) -> Vec<f64> {
        self.arm.params.inertias.clone()
    }
    /// Pad (tip point) mass of the model's contact, kg.
    #[getter]
    fn pad_mass(&self) -> f64 {
        self.pad_mass
    }

    /// Tip pose `(x, y, theta_n)`: position in m (world), last link's world angle in rad.
    fn tip<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = self.q(py, q)?;
        Ok(vec_to_py(py, &self.arm.tip(&q)))
    }

    /// World positions of the joints and the tip, `(n + 1, 2)`, m.
    fn joint_positions<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = self.q(py, q)?;
        let n = self.arm.n();
        let mut pts = vec![[0.0; 2]; n + 1];
        self.arm.joint_positions(&q, &mut pts);
        let m = DMatrix::from_fn(n + 1, 2, |i, j| pts[i][j]);
        Ok(mat_to_py(py, &m))
    }

    /// Tip Jacobian `J` (`rows x n`; rows = 2 position, 3 adds the tip angle), world frame.
    #[pyo3(signature = (q, rows = 2))]
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        rows: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        check_rows(rows)?;
        let q = self.q(py, q)?;
        let mut j = DMatrix::zeros(rows, self.arm.n());
        self.arm.jacobian_into(&q, &mut j);
        Ok(mat_to_py(py, &j))
    }

    /// `J_dot(q, q_dot)` (`rows x n`), world frame, 1/s.
    #[pyo3(signature = (q, qd, rows = 2))]
    fn jacobian_dot<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
        rows: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        check_rows(rows)?;
        let (q, qd) = (self.q(py, q)?, self.qd(py, qd)?);
        let mut j = DMatrix::zeros(rows, self.arm.n());
        self.arm.jacobian_dot_into(&q, &qd, &mut j);
        Ok(mat_to_py(py, &j))
    }

    /// `J_dot q_dot` of the tip position (2), m/s^2, world frame.
    fn jdot_qdot<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (q, qd) = (self.q(py, q)?, self.qd(py, qd)?);
        Ok(vec_to_py(py, &self.arm.jdot_qdot(&q, &qd)))
    }

    /// Joint-space inertia `M(q)` (`n x n`, kg m^2) of eq. (1). `pad_mass` (kg) adds a point
    /// mass at the tip; default 0 (the bare arm, as MuJoCo's arm bodies).
    #[pyo3(signature = (q, pad_mass = 0.0))]
    fn mass_matrix<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        pad_mass: f64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let pad_mass = finite(py, "pad_mass", pad_mass)?;
        let q = self.q(py, q)?;
        let mut m = DMatrix::zeros(self.arm.n(), self.arm.n());
        self.arm.mass_matrix_into(&q, pad_mass, &mut m);
        Ok(mat_to_py(py, &m))
    }

    /// Bias torques `h(q, q_dot)` (`n`, N m): Coriolis and centrifugal, no gravity (eq. 1).
    #[pyo3(signature = (q, qd, pad_mass = 0.0))]
    fn bias<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
        pad_mass: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let pad_mass = finite(py, "pad_mass", pad_mass)?;
        let (q, qd) = (self.q(py, q)?, self.qd(py, qd)?);
        let mut h = vec![0.0; self.arm.n()];
        self.arm.bias_into(&q, &qd, pad_mass, &mut h);
        Ok(vec_to_py(py, &h))
    }

    /// Free motion of the bare arm (no object): from `q0` at rest, RK4 with `substeps` steps
    /// per period `dt` (s), the torque row `tau[k]` (N m) held over period `k`. Returns the
    /// joint angles at the start of every period, shape `(len(tau), n)`, rad.
    #[pyo3(signature = (q0, dt, tau, pad_mass = 0.0, substeps = 1))]
    fn free_motion<'py>(
        &self,
        py: Python<'py>,
        q0: &Bound<'py, PyAny>,
        dt: f64,
        tau: numpy::PyReadonlyArray2<'py, f64>,
        pad_mass: f64,
        substeps: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let dt = finite(py, "dt", dt)?;
        let pad_mass = finite(py, "pad_mass", pad_mass)?;
        let n = self.arm.n();
        let mut q = self.q(py, q0)?;
        let tau = tau.as_array();
        if tau.ncols() != n {
            return Err(crate::convert::core_err(
                py,
                dualarm_core::Error::Dimension {
                    what: "tau columns".into(),
                    expected: n,
                    got: tau.ncols(),
                },
            ));
        }
        if dt <= 0.0 || substeps == 0 {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "dt = {dt}, substeps = {substeps}: need dt > 0 and substeps >= 1"
            )));
        }
        let tau: Vec<f64> = tau.iter().copied().collect();
        dualarm_core::error::check_finite("tau", &tau).py_err(py)?;
        let steps = tau.len() / n;
        let mut qd = vec![0.0; n];
        let mut out = DMatrix::zeros(steps, n);
        let h = dt / substeps as f64;
        for k in 0..steps {
            for i in 0..n {
                out[(k, i)] = q[i];
            }
            let t = &tau[k * n..(k + 1) * n];
            for _ in 0..substeps {
                if !self.arm.free_rk4_step(&mut q, &mut qd, t, pad_mass, h) {
                    return Err(pyo3::exceptions::PyValueError::new_err(format!(
                        "free motion: M(q) not positive definite at period {k}"
                    )));
                }
            }
        }
        Ok(mat_to_py(py, &out))
    }

    /// Joint torques `J(q)^T f` (`n`, N m) that balance the force `f` (2, N, world) the tip
    /// exerts (the static part of eq. 1).
    fn jacobian_transpose_times<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        f: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = self.q(py, q)?;
        let f = vec_arg(py, f, "f", 2)?;
        let mut out = vec![0.0; self.arm.n()];
        self.arm
            .jacobian_transpose_times(&q, [f[0], f[1]], &mut out);
        Ok(vec_to_py(py, &out))
    }

    /// Manipulability `w = sqrt(det(J J^T))` of the tip position rows, m^2.
    fn manipulability(&self, py: Python<'_>, q: &Bound<'_, PyAny>) -> PyResult<f64> {
        let q = self.q(py, q)?;
        Ok(self.arm.manipulability(&q))
    }

    /// Gradient `dw/dq` (`n`), m^2/rad (analytic).
    fn manipulability_grad<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = self.q(py, q)?;
        let mut g = vec![0.0; self.arm.n()];
        self.arm.manipulability_grad(&q, &mut g);
        Ok(vec_to_py(py, &g))
    }

    /// Hessian of `w` (`n x n`), central differences of the analytic gradient.
    fn manipulability_hessian<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = self.q(py, q)?;
        let mut h = DMatrix::zeros(self.arm.n(), self.arm.n());
        self.arm.manipulability_hessian_into(&q, &mut h);
        Ok(mat_to_py(py, &h))
    }

    /// Decomposed joint space (eqs. 7, 9) at `(q, q_dot)` for task dimension `rows`:
    /// dict with `R`, `N`, `Z`, `Z_dot`, `Jpinv` (= R (J R)^-1), `NZN_inv` (= N (Z N)^-1),
    /// `sigma`, `cond`, `fallback`; `rows = 3` as the controllers decompose it (the angle row
    /// scaled by the arm's characteristic length for `sigma`, `cond` and the fallback).
    #[pyo3(signature = (q, qd, rows = 2))]
    fn decompose<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
        rows: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let grasp = check_rows(rows)?;
        let (q, qd) = (self.q(py, q)?, self.qd(py, qd)?);
        let n = self.arm.n();
        let mut j = DMatrix::zeros(rows, n);
        let mut jd = DMatrix::zeros(rows, n);
        self.arm.jacobian_into(&q, &mut j);
        self.arm.jacobian_dot_into(&q, &qd, &mut jd);
        let mut d = Decomposition::for_arm(grasp, &self.arm);
        d.compute(&j, &jd, &SingularOptions::default());
        decomposition_dict(py, &d)
    }

    fn __repr__(&self) -> String {
        format!(
            "Arm(index = {}, n = {}, lengths = {:?})",
            self.index,
            self.arm.n(),
            self.arm.params.lengths
        )
    }
}

/// A computed decomposition as the dict both arms' `decompose` return: `R`, `N`, `Z`,
/// `Z_dot`, `Jpinv` (= R (J R)^-1), `NZN_inv` (= N (Z N)^-1), `sigma`, `cond`, `fallback`.
pub(crate) fn decomposition_dict<'py>(
    py: Python<'py>,
    d: &Decomposition,
) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("R", mat_to_py(py, &d.r_basis))?;
    out.set_item("N", mat_to_py(py, &d.n_basis))?;
    out.set_item("Z", mat_to_py(py, &d.z))?;
    out.set_item("Z_dot", mat_to_py(py, &d.zdot))?;
    out.set_item("Jpinv", mat_to_py(py, &d.jpinv))?;
    out.set_item("NZN_inv", mat_to_py(py, &d.nzn_inv))?;
    out.set_item("sigma", vec_to_py(py, &d.sigma))?;
    out.set_item("cond", d.cond)?;
    out.set_item("fallback", d.fallback)?;
    Ok(out)
}

/// The model parameter a path of keys (str) and indices (int) names, or a ValueError.
fn parameter(path: &[Bound<'_, PyAny>]) -> PyResult<Parameter> {
    /// One step, owned (a key's text outlives the borrowed `PathKey`).
    enum Step {
        Key(String),
        Index(usize),
    }
    let steps = path
        .iter()
        .map(|item| match item.extract::<usize>() {
            Ok(i) => Ok(Step::Index(i)),
            Err(_) => item.extract::<String>().map(Step::Key).map_err(|_| {
                pyo3::exceptions::PyValueError::new_err("path: keys (str) and indices (int) only")
            }),
        })
        .collect::<PyResult<Vec<Step>>>()?;
    let keys: Vec<PathKey<'_>> = steps
        .iter()
        .map(|s| match s {
            Step::Key(k) => PathKey::Key(k),
            Step::Index(i) => PathKey::Index(*i),
        })
        .collect();
    Parameter::at(&keys).ok_or_else(|| {
        pyo3::exceptions::PyValueError::new_err(format!(
            "path {keys:?}: not a number of the model file"
        ))
    })
}

/// The grasp a planar Jacobian's row count names (2 point, 3 rigid), or a ValueError.
fn check_rows(rows: usize) -> PyResult<GraspType> {
    GraspType::from_per_hand(Dim::Plane, rows).ok_or_else(|| {
        pyo3::exceptions::PyValueError::new_err(format!("rows: expected 2 or 3, got {rows}"))
    })
}

/// The held object: `W`, `W^+`, `B`, `B_perp`, `J_o`, `J_o_dot` (eqs. 3-6, 10) at a pose.
#[pyclass(name = "Object", module = "dualarm._core", frozen)]
pub struct PyObjectModel {
    pub obj: Object,
}

#[pymethods]
impl PyObjectModel {
    /// Mass `m_o`, kg.
    #[getter]
    fn mass(&self) -> f64 {
        self.obj.params.mass
    }
    /// Inertia `I_o` about the centre, kg m^2.
    #[getter]
    fn inertia(&self) -> f64 {
        self.obj.params.inertia
    }
    /// Half distance between the contacts `a`, m.
    #[getter]
    fn half_length(&self) -> f64 {
        self.obj.params.half_length
    }
    /// Where each arm holds the object, object frame: per arm `(at, normal)`, the contact
    /// point on the undeformed surface (m) and the inward unit normal (the model's
    /// `object.contacts`; by default `((-a, 0), (1, 0))` and `((a, 0), (-1, 0))`).
    #[getter]
    fn sites(&self) -> Vec<([f64; 2], [f64; 2])> {
        self.obj.sites().iter().map(|s| (s.at, s.normal)).collect()
    }
    /// Box size (along the grip, across), m.
    #[getter]
    fn size(&self) -> Vec<f64> {
        self.obj.params.size.to_vec()
    }
    /// Grasp type, `"point"` or `"rigid"` (as the file says; ask `rigid`, `task_dim` and
    /// `n_internal` rather than comparing it).
    #[getter]
    fn grasp(&self) -> &'static str {
        match self.obj.params.grasp {
            GraspType::Point => "point",
            GraspType::Rigid => "rigid",
        }
    }

    /// Whether the grasp is rigid (a moment at each contact).
    #[getter]
    fn rigid(&self) -> bool {
        self.obj.params.grasp == GraspType::Rigid
    }

    /// Rows of `F` per contact (the task size per arm): 2 (point: a force), 3 (rigid: force
    /// and moment).
    #[getter]
    fn task_dim(&self) -> usize {
        self.obj.m()
    }

    /// Internal-force components: two arms 1 (point: compression), 3 (rigid: compression,
    /// shear, bending); `n` arms `2 n - 3` (point) or `3 n - 3` (rigid), the virtual linkage's.
    #[getter]
    fn n_internal(&self) -> usize {
        self.obj.n_internal()
    }

    /// Number of contacts (one per arm).
    #[getter]
    fn hands(&self) -> usize {
        self.obj.hands()
    }

    /// The internal components' names, in `B`'s column order (two arms: `compression`,
    /// `shear`, `bending`; more: the virtual linkage's, `compression 1-2`, ...).
    #[getter]
    fn internal_names(&self) -> Vec<String> {
        self.obj.internal_names()
    }

    /// Grasp matrix `W` (`3 x 2m`) at orientation `theta` (rad), eq. (4).
    fn grasp_matrix<'py>(
        &self,
        py: Python<'py>,
        theta: f64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let theta = finite(py, "theta", theta)?;
        Ok(mat_to_py(py, &self.w(theta)))
    }
    /// `W^+ = W^T (W W^T)^-1` (`2m x 3`), eq. (3).
    fn grasp_pinv<'py>(&self, py: Python<'py>, theta: f64) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let theta = finite(py, "theta", theta)?;
        let w = self.w(theta);
        let mut p = DMatrix::zeros(w.ncols(), 3);
        self.obj.grasp_pinv_into(&w, &mut p);
        Ok(mat_to_py(py, &p))
    }
    /// Internal-force basis `B` (`2m x k`, `W B = 0`), eq. (5).
    fn internal_basis<'py>(
        &self,
        py: Python<'py>,
        theta: f64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let theta = finite(py, "theta", theta)?;
        let mut b = DMatrix::zeros(self.obj.wrench_len(), self.obj.n_internal());
        self.obj.internal_basis_into(theta, &mut b);
        Ok(mat_to_py(py, &b))
    }
    /// `B_perp`: orthonormal basis of `range(W^T)` (`2m x 3`).
    fn complement_basis<'py>(
        &self,
        py: Python<'py>,
        theta: f64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let theta = finite(py, "theta", theta)?;
        let w = self.w(theta);
        let mut b = DMatrix::zeros(w.ncols(), 3);
        self.obj.complement_basis_into(&w, &mut b);
        Ok(mat_to_py(py, &b))
    }
    /// Contact Jacobian `J_o` (`2m x 3`, = `W^T`), eq. (6).
    fn contact_jacobian<'py>(
        &self,
        py: Python<'py>,
        theta: f64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let theta = finite(py, "theta", theta)?;
        let mut j = DMatrix::zeros(self.obj.wrench_len(), 3);
        self.obj.contact_jacobian_into(theta, &mut j);
        Ok(mat_to_py(py, &j))
    }
    /// `J_o_dot` (`2m x 3`) at `theta` with rate `theta_dot`, eq. (10).
    fn contact_jacobian_dot<'py>(
        &self,
        py: Python<'py>,
        theta: f64,
        theta_dot: f64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let theta = finite(py, "theta", theta)?;
        let theta_dot = finite(py, "theta_dot", theta_dot)?;
        let mut j = DMatrix::zeros(self.obj.wrench_len(), 3);
        self.obj.contact_jacobian_dot_into(theta, theta_dot, &mut j);
        Ok(mat_to_py(py, &j))
    }
    /// Inward unit normals of the contacts (one row each, `n x 2`, world frame) at orientation
    /// `theta` (rad): the directions of the compressive forces on the object.
    fn contact_normals<'py>(
        &self,
        py: Python<'py>,
        theta: f64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let theta = finite(py, "theta", theta)?;
        let n = self.obj.hands();
        let nu = DMatrix::from_fn(n, 2, |i, j| self.obj.contact_normal(i, theta)[j]);
        Ok(mat_to_py(py, &nu))
    }
    /// World contact points (`n x 2`, m) of pose `phi`, pushed inward by `depth` (m, default
    /// 0).
    #[pyo3(signature = (phi, depth = 0.0))]
    fn contact_points<'py>(
        &self,
        py: Python<'py>,
        phi: &Bound<'py, PyAny>,
        depth: f64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let depth = finite(py, "depth", depth)?;
        let phi = vec_arg(py, phi, "phi", 3)?;
        let n = self.obj.hands();
        let p = DMatrix::from_fn(n, 2, |i, j| self.obj.contact_point(i, &phi, depth)[j]);
        Ok(mat_to_py(py, &p))
    }
}

impl PyObjectModel {
    fn w(&self, theta: f64) -> DMatrix<f64> {
        let mut w = DMatrix::zeros(3, self.obj.wrench_len());
        self.obj.grasp_matrix_into(theta, &mut w);
        w
    }
}

/// Load and validate a model file. Raises `ModelError` naming file, JSON path and value.
#[pyfunction]
pub fn load_model(py: Python<'_>, path: std::path::PathBuf) -> PyResult<PyModel> {
    let m = Model::load(&path).py_err(py)?;
    Ok(PyModel { inner: Arc::new(m) })
}

/// Parse and validate a model from JSON text; `file` names the source in errors.
#[pyfunction]
#[pyo3(signature = (text, file = "<string>"))]
pub fn model_from_json(py: Python<'_>, text: &str, file: &str) -> PyResult<PyModel> {
    let m = Model::from_json_str(text, file).py_err(py)?;
    Ok(PyModel { inner: Arc::new(m) })
}

/// JSON Schema (draft 2020-12, as JSON text) of a `"model"` or `"scenario"` file: the tables
/// of keys the loader enforces (`dualarm_core::schema`).
#[pyfunction]
pub fn json_schema(file: &str) -> PyResult<String> {
    match dualarm_core::schema::json_schema(file) {
        Some(v) => Ok(serde_json::to_string_pretty(&v).expect("a JSON value serializes")),
        None => Err(pyo3::exceptions::PyValueError::new_err(format!(
            "json_schema({file:?}): expected \"model\" or \"scenario\""
        ))),
    }
}
