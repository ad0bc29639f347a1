//! `SpatialPlant`: the core's 3-D reference plant (`dualarm_core::spatial_plant`) for Python:
//! two `SpatialArm`s, the object with its pads, the grasp springs; RK4 steps with the GIL
//! released.

use std::sync::Mutex;

use dualarm_core::geometry::{Dim, GraspType};
use dualarm_core::spatial_object::Pose;
use dualarm_core::spatial_plant::{Compliance, Pad, SpatialPlant, SpatialScene, SpatialState};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3, Vector6};
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{vec_to_py, IntoPy};
use crate::spatial::PySpatialArm;

fn v3(v: &[f64], what: &str) -> PyResult<Vector3<f64>> {
    if v.len() != 3 || !v.iter().all(|x| x.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{what}: expected 3 finite numbers"
        )));
    }
    Ok(Vector3::new(v[0], v[1], v[2]))
}

fn m3(v: &[Vec<f64>], what: &str) -> PyResult<Matrix3<f64>> {
    if v.len() != 3
        || v.iter()
            .any(|r| r.len() != 3 || !r.iter().all(|x| x.is_finite()))
    {
        return Err(PyValueError::new_err(format!(
            "{what}: expected a finite 3 x 3 matrix"
        )));
    }
    Ok(Matrix3::from_fn(|i, j| v[i][j]))
}

fn unit_quat(v: &[f64], what: &str) -> PyResult<UnitQuaternion<f64>> {
    if v.len() != 4 || !v.iter().all(|x| x.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{what}: expected 4 finite numbers (w, x, y, z)"
        )));
    }
    let q = Quaternion::new(v[0], v[1], v[2], v[3]);
    if (q.norm() - 1.0).abs() > 1e-6 {
        return Err(PyValueError::new_err(format!(
            "{what}: not a unit quaternion"
        )));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

/// How the hands hold the object in 3-D (`dualarm_core::geometry::GraspType`), built
/// from its name in a scene file (`"point"` or `"rigid"`): the one place the name is read.
/// Every size the harness needs comes from it: `per_hand` (rows of one hand's wrench: 3
/// point, 6 rigid), `wrench_len` (two hands), `n_internal` (columns of two hands' `B`),
/// `has_moment` (whether a hand also applies a moment, N m), `internal_names` (two hands').
/// `str()` gives the name back.
#[pyclass(name = "SpatialGrasp", module = "dualarm._core", frozen, eq)]
#[derive(Clone, Copy, PartialEq)]
pub struct PySpatialGrasp {
    pub(crate) inner: GraspType,
}

#[pymethods]
impl PySpatialGrasp {
    #[new]
    fn new(name: &str) -> PyResult<Self> {
        let inner = match name {
            "rigid" => GraspType::Rigid,
            "point" => GraspType::Point,
            other => {
                return Err(PyValueError::new_err(format!(
                    "grasp: {other:?}, expected \"rigid\" or \"point\""
                )))
            }
        };
        Ok(PySpatialGrasp { inner })
    }

    /// The name as a scene file writes it: `"point"` or `"rigid"`.
    #[getter]
    fn name(&self) -> &'static str {
        match self.inner {
            GraspType::Point => "point",
            GraspType::Rigid => "rigid",
        }
    }

    /// Rows of one hand's wrench (and task): 3 (point: force), 6 (rigid: force and moment).
    #[getter]
    fn per_hand(&self) -> usize {
        self.inner.per_hand(Dim::Space)
    }

    /// Components of two hands' stacked wrench `F`: 6 or 12 (`n` hands: `n * per_hand`).
    #[getter]
    fn wrench_len(&self) -> usize {
        2 * self.inner.per_hand(Dim::Space)
    }

    /// Internal components (columns of `B`) of two hands: 1 (point) or 6 (rigid); three or
    /// more hands have the virtual linkage's (`SpatialPlant.internal_names`).
    #[getter]
    fn n_internal(&self) -> usize {
        self.inner.n_internal(Dim::Space)
    }

    /// Whether each hand also applies a moment (the rigid grasp).
    #[getter]
    fn has_moment(&self) -> bool {
        self.inner.has_moment()
    }

    /// The internal components' names of two hands, in the order of `B`'s columns (three or
    /// more hands: `SpatialPlant.internal_names`, `Controller.internal_names`).
    #[getter]
    fn internal_names(&self) -> Vec<&'static str> {
        self.inner.internal_names(Dim::Space).to_vec()
    }

    fn __str__(&self) -> &'static str {
        self.name()
    }

    fn __repr__(&self) -> String {
        format!("SpatialGrasp({:?})", self.name())
    }

    fn __hash__(&self) -> u64 {
        u64::from(self.inner.has_moment())
    }

    fn __reduce__(slf: &Bound<'_, Self>) -> PyResult<(Py<pyo3::types::PyType>, (&'static str,))> {
        Ok((slf.get_type().unbind(), (slf.get().name(),)))
    }
}

/// The 3-D reference plant (`dualarm_core::spatial_plant`; world frame, SI units): two or more
/// arms (a list, up to 8; each with a pad and a compliance),
/// the object (`mass`, kg; `inertia` about its centre of mass, object frame, kg m^2), the
/// grasp (a [`PySpatialGrasp`]), per hand a pad (`pad_pos` m and `pad_rot` in the object
/// frame, `pad_mass` kg, `pad_inertia` about its origin, pad frame) and its compliance
/// (`[k_lin N/m, d_lin N s/m, k_rot N m/rad, d_rot N m s/rad]`), gravity (m/s^2), and the
/// initial state: joints `q`, `qd` per arm, the object frame's `pos` (m), `quat` (w, x, y, z)
/// and twist `[v; omega]` (world).
#[pyclass(name = "SpatialPlant", module = "dualarm._core")]
pub struct PySpatialPlant {
    pub(crate) plant: Mutex<SpatialPlant>,
    state: Mutex<SpatialState>,
}

#[pymethods]
impl PySpatialPlant {
    #[new]
    #[pyo3(signature = (*, arms, mass, inertia, grasp, pad_pos, pad_rot, pad_mass, pad_inertia,
                        compliance, gravity, q, qd, pos, quat, twist))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        arms: Vec<PyRef<'_, PySpatialArm>>,
        mass: f64,
        inertia: Vec<Vec<f64>>,
        grasp: PyRef<'_, PySpatialGrasp>,
        pad_pos: Vec<Vec<f64>>,
        pad_rot: Vec<Vec<Vec<f64>>>,
        pad_mass: Vec<f64>,
        pad_inertia: Vec<Vec<Vec<f64>>>,
        compliance: Vec<[f64; 4]>,
        gravity: Vec<f64>,
        q: Vec<Vec<f64>>,
        qd: Vec<Vec<f64>>,
        pos: Vec<f64>,
        quat: Vec<f64>,
        twist: Vec<f64>,
    ) -> PyResult<Self> {
        let grasp = grasp.inner;
        let n = arms.len();
        for (name, len) in [
            ("pad_pos", pad_pos.len()),
            ("pad_rot", pad_rot.len()),
            ("pad_mass", pad_mass.len()),
            ("pad_inertia", pad_inertia.len()),
            ("compliance", compliance.len()),
            ("q", q.len()),
            ("qd", qd.len()),
        ] {
            if len != n {
                return Err(PyValueError::new_err(format!(
                    "{name}: {len} entries for {n} arms (one per arm)"
                )));
            }
        }
        let mut pads = Vec::new();
        for i in 0..n {
            pads.push(Pad {
                pos: v3(&pad_pos[i], "pad_pos")?,
                rot: m3(&pad_rot[i], "pad_rot")?,
                mass: pad_mass[i],
                inertia: m3(&pad_inertia[i], "pad_inertia")?,
            });
        }
        let comp = compliance
            .iter()
            .map(|c| Compliance {
                k_lin: c[0],
                d_lin: c[1],
                k_rot: c[2],
                d_rot: c[3],
            })
            .collect();
        if twist.len() != 6 || !twist.iter().all(|x| x.is_finite()) {
            return Err(PyValueError::new_err("twist: expected 6 finite numbers"));
        }
        let scene = SpatialScene::new(
            arms.iter().map(|a| a.arm.clone()).collect(),
            mass,
            m3(&inertia, "inertia")?,
            grasp,
            &pads,
            comp,
            v3(&gravity, "gravity")?,
        )
        .py_err(py)?;
        let state = SpatialState {
            q,
            qd,
            pose: Pose {
                p: v3(&pos, "pos")?,
                q: unit_quat(&quat, "quat")?,
            },
            twist: Vector6::from_column_slice(&twist),
        };
        let plant = SpatialPlant::new(scene, &state).py_err(py)?;
        Ok(PySpatialPlant {
            plant: Mutex::new(plant),
            state: Mutex::new(state),
        })
    }

    /// `steps` RK4 steps of `dt` (s) with the torques `tau` (one list per arm, per joint: N m
    /// or N) held, the GIL released.
    fn step(&self, py: Python<'_>, tau: Vec<Vec<f64>>, dt: f64, steps: usize) -> PyResult<()> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(PyValueError::new_err("dt: must be > 0"));
        }
        let plant = &self.plant;
        py.detach(|| {
            let mut p = plant.lock().unwrap();
            let per: Vec<&[f64]> = tau.iter().map(|t| &t[..]).collect();
            for _ in 0..steps {
                p.step(&per, dt)?;
            }
            Ok(())
        })
        .py_err(py)
    }

    /// The state: dict with `q` and `qd` (one array per arm), `pos`, `quat` (w, x, y, z),
    /// `twist`, `t`.
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let p = self.plant.lock().unwrap();
        let mut s = self.state.lock().unwrap();
        p.state_into(&mut s);
        let out = PyDict::new(py);
        let per = |x: &[Vec<f64>]| -> Vec<Bound<'py, PyArray1<f64>>> {
            x.iter().map(|v| vec_to_py(py, v)).collect()
        };
        out.set_item("q", per(&s.q))?;
        out.set_item("qd", per(&s.qd))?;
        out.set_item("pos", vec_to_py(py, s.pose.p.as_slice()))?;
        let qq = s.pose.q.into_inner();
        out.set_item("quat", vec_to_py(py, &[qq.w, qq.i, qq.j, qq.k]))?;
        out.set_item("twist", vec_to_py(py, s.twist.as_slice()))?;
        out.set_item("t", p.time())?;
        Ok(out)
    }

    /// The wrench each hand applies on the object now (6 per arm, flat: `[f; n]`, N, N m,
    /// world, about the pad origin).
    fn wrenches<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let mut p = self.plant.lock().unwrap();
        let w = p.wrenches().py_err(py)?;
        let flat: Vec<f64> = w.iter().flat_map(|x| x.iter().copied()).collect();
        Ok(vec_to_py(py, &flat))
    }

    /// Joint rates per arm (one array each) that carry each hand with the object at the
    /// object frame's twist `twist` (`[v; omega]`, world): the least-norm solution of `J q_dot
    /// =` the hand's twist on the moving object, from the current joint positions.
    fn rates_with_object<'py>(
        &self,
        py: Python<'py>,
        twist: [f64; 6],
    ) -> PyResult<Vec<Bound<'py, PyArray1<f64>>>> {
        let mut p = self.plant.lock().unwrap();
        let r = p
            .rates_with_object(&Vector6::from_column_slice(&twist))
            .py_err(py)?;
        Ok(r.iter().map(|x| vec_to_py(py, x)).collect())
    }

    /// The scene's internal components, in `B`'s column order (two arms: the grasp's names;
    /// three or more: the virtual linkage's, `compression 1-2`, ...).
    #[getter]
    fn internal_names(&self) -> Vec<String> {
        self.plant.lock().unwrap().scene().body.internal_names()
    }

    /// Total mechanical energy now (J).
    fn energy(&self, py: Python<'_>) -> PyResult<f64> {
        self.plant.lock().unwrap().energy().py_err(py)
    }
}
