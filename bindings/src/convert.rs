//! Input adapters (list, tuple or ndarray in; checked length and finiteness) and the mapping of
//! `dualarm_core::Error` onto the Python exception tree of `dualarm.errors`.

use dualarm_core::Error;
use nalgebra::DMatrix;
use numpy::ndarray::Array2;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::IntoPyObjectExt;

/// Build the Python exception for a core error: the class of `dualarm.errors` named by the
/// variant, with the structured fields as attributes. Falls back to `ValueError` if the Python
/// package is not importable (bare `_core` use).
pub fn core_err(py: Python<'_>, e: Error) -> PyErr {
    let msg = e.to_string();
    let (cls, attrs): (&str, Vec<(&str, Py<PyAny>)>) = match &e {
        Error::Io { file, reason } => (
            "ModelError",
            vec![
                ("file", o(py, file.clone())),
                ("reason", o(py, reason.clone())),
            ],
        ),
        Error::Json {
            file,
            line,
            column,
            reason,
        } => (
            "ModelError",
            vec![
                ("file", o(py, file.clone())),
                ("line", o(py, line)),
                ("column", o(py, column)),
                ("reason", o(py, reason.clone())),
            ],
        ),
        Error::Schema { file, reason } => (
            "ModelError",
            vec![
                ("file", o(py, file.clone())),
                ("reason", o(py, reason.clone())),
            ],
        ),
        Error::Model {
            file,
            path,
            value,
            reason,
        } => (
            "ModelError",
            vec![
                ("file", o(py, file.clone())),
                ("path", o(py, path.clone())),
                ("value", o(py, value.clone())),
                ("reason", o(py, reason.clone())),
            ],
        ),
        Error::Unreachable { arm, distance, .. } => (
            "UnreachableError",
            vec![("arm", o(py, arm)), ("distance", o(py, distance))],
        ),
        Error::PoseUnreachable {
            what,
            position_error,
            ..
        } => (
            "UnreachableError",
            vec![
                ("arm", o(py, what.clone())),
                ("distance", o(py, position_error)),
            ],
        ),
        Error::NonFinite { what, index } => (
            "NonFiniteError",
            vec![("what", o(py, what.clone())), ("index", o(py, index))],
        ),
        Error::Dimension {
            what,
            expected,
            got,
        } => (
            "DimensionError",
            vec![
                ("what", o(py, what.clone())),
                ("expected", o(py, expected)),
                ("got", o(py, got)),
            ],
        ),
        Error::Simulation { t, .. } => ("SimulationError", vec![("t", o(py, t))]),
        Error::OutOfRange {
            what,
            index,
            value,
            bound,
        } => (
            "RangeError",
            vec![
                ("what", o(py, what.clone())),
                ("index", o(py, index)),
                ("value", o(py, value)),
                ("bound", o(py, bound)),
            ],
        ),
        _ => ("DualArmError", vec![]),
    };
    let build = || -> PyResult<PyErr> {
        let module = py.import("dualarm.errors")?;
        let class = module.getattr(cls)?;
        let inst = class.call1((msg.clone(),))?;
        for (k, v) in attrs {
            inst.setattr(k, v)?;
        }
        Ok(PyErr::from_value(inst))
    };
    build().unwrap_or_else(|_| PyValueError::new_err(msg))
}

fn o<'py, T: IntoPyObject<'py>>(py: Python<'py>, x: T) -> Py<PyAny> {
    x.into_bound_py_any(py)
        .map(|b| b.unbind())
        .unwrap_or_else(|_| py.None())
}

/// Extension to map `dualarm_core::Result` into `PyResult`.
pub trait IntoPy<T> {
    /// Convert the core error into the matching Python exception.
    fn py_err(self, py: Python<'_>) -> PyResult<T>;
}

impl<T> IntoPy<T> for dualarm_core::Result<T> {
    fn py_err(self, py: Python<'_>) -> PyResult<T> {
        self.map_err(|e| core_err(py, e))
    }
}

/// The controller protocol's `x`, `v` and `F` into their buffers (sized by the caller: the
/// lengths they must have), each read and checked by [`read_vec`].
pub fn read_protocol(
    py: Python<'_>,
    x: &Bound<'_, PyAny>,
    v: &Bound<'_, PyAny>,
    f: &Bound<'_, PyAny>,
    bufs: &mut (Vec<f64>, Vec<f64>, Vec<f64>),
) -> PyResult<()> {
    read_vec(py, x, "x", &mut bufs.0)?;
    read_vec(py, v, "v", &mut bufs.1)?;
    read_vec(py, f, "F", &mut bufs.2)
}

/// Read a 1-D float argument (ndarray, list or tuple) of exactly `len` finite entries into
/// `out`. Shape or length mismatches raise `dualarm.DimensionError` (a `ValueError`) saying
/// expected vs got; NaN or inf raise `dualarm.NonFiniteError`.
pub fn read_vec(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
    name: &str,
    out: &mut [f64],
) -> PyResult<()> {
    let len = out.len();
    if let Some(src) = contiguous_f64(obj) {
        // exact float64 ndarrays: the hot path of the control loop
        if src.len() != len {
            return Err(dim_err(py, name, len, src.len()));
        }
        out.copy_from_slice(src);
    } else if let Some(kind) = refused_kind(obj) {
        return Err(core_err(
            py,
            Error::Dimension {
                what: format!("{name} (expected real numbers, got {kind})"),
                expected: len,
                got: 0,
            },
        ));
    } else if let Ok(arr) = obj.extract::<PyReadonlyArray1<'_, f64>>() {
        let a = arr.as_array();
        if a.len() != len {
            return Err(dim_err(py, name, len, a.len()));
        }
        for (o, v) in out.iter_mut().zip(a.iter()) {
            *o = *v;
        }
    } else {
        let v: Vec<f64> = match obj.extract::<Vec<f64>>() {
            Ok(v) => v,
            Err(_) => {
                let shape = obj
                    .getattr("shape")
                    .map(|s| s.to_string())
                    .unwrap_or_else(|_| obj.get_type().to_string());
                return Err(core_err(
                    py,
                    Error::Dimension {
                        what: format!("{name} (expected a 1-D array of floats, got {shape})"),
                        expected: len,
                        got: 0,
                    },
                ));
            }
        };
        if v.len() != len {
            return Err(dim_err(py, name, len, v.len()));
        }
        out.copy_from_slice(&v);
    }
    dualarm_core::error::check_finite(name, out).py_err(py)
}

/// What an argument is when it must be refused rather than coerced: a masked array (its mask
/// would be ignored), a bool or complex array, or a list or tuple holding a bool or a complex.
fn refused_kind(obj: &Bound<'_, PyAny>) -> Option<String> {
    if obj.hasattr("mask").unwrap_or(false) {
        return Some("a masked array".into());
    }
    if let Ok(dtype) = obj.getattr("dtype") {
        let kind: String = dtype
            .getattr("kind")
            .and_then(|k| k.extract())
            .unwrap_or_default();
        return match kind.as_str() {
            "f" | "i" | "u" => None,
            "b" => Some("a bool array".into()),
            "c" => Some("a complex array".into()),
            _ => Some(format!("an array of dtype {dtype}")),
        };
    }
    if obj.is_instance_of::<pyo3::types::PyList>() || obj.is_instance_of::<pyo3::types::PyTuple>() {
        for x in obj.try_iter().ok()?.flatten() {
            if x.is_instance_of::<pyo3::types::PyBool>() {
                return Some("a bool".into());
            }
            if x.is_instance_of::<pyo3::types::PyComplex>() {
                return Some("a complex number".into());
            }
        }
    }
    None
}

/// A finite scalar argument, or `NonFiniteError` naming it.
pub fn finite(py: Python<'_>, name: &str, x: f64) -> PyResult<f64> {
    dualarm_core::error::check_finite(name, &[x]).py_err(py)?;
    Ok(x)
}

/// The data of a C-contiguous 1-D float64 ndarray, read without rust-numpy's borrow
/// registry (which costs ~0.4 us per array, most of a control step's budget); `None` for
/// anything else (lists, other dtypes, strided views), which take the checked path.
///
/// Safety of the unchecked read: the GIL is held for the whole call and no Rust code keeps
/// a mutable borrow of any Python array, so nothing can write the buffer while we copy it.
pub fn contiguous_f64<'a>(obj: &'a Bound<'_, PyAny>) -> Option<&'a [f64]> {
    let arr = obj.cast::<PyArray1<f64>>().ok()?;
    if !obj.is_exact_instance_of::<PyArray1<f64>>() {
        return None; // subclasses (masked arrays) take the checked path
    }
    if !arr.is_c_contiguous() {
        return None;
    }
    // SAFETY: see above; the slice does not outlive `obj` (lifetime 'a).
    unsafe { arr.as_slice().ok() }
}

/// Write `src` into a C-contiguous, writeable 1-D float64 ndarray (e.g. MuJoCo's `ctrl`)
/// without the borrow registry; `Ok(false)` when `obj` is not such an array.
pub fn write_contiguous_f64(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
    src: &[f64],
    name: &str,
) -> PyResult<bool> {
    let Ok(arr) = obj.cast::<PyArray1<f64>>() else {
        return Ok(false);
    };
    // SAFETY: reading the flags field of a live ndarray object.
    let writeable =
        unsafe { (*arr.as_array_ptr()).fields.flags & numpy::npyffi::NPY_ARRAY_WRITEABLE != 0 };
    if !arr.is_c_contiguous() || !writeable {
        return Ok(false);
    }
    // SAFETY: GIL held, no other borrow of this buffer exists during the copy.
    let dst = unsafe { arr.as_slice_mut() }
        .map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))?;
    if dst.len() != src.len() {
        return Err(dim_err(py, name, src.len(), dst.len()));
    }
    dst.copy_from_slice(src);
    Ok(true)
}

/// `read_vec` into a new `Vec`.
pub fn vec_arg(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
    name: &str,
    len: usize,
) -> PyResult<Vec<f64>> {
    let mut v = vec![0.0; len];
    read_vec(py, obj, name, &mut v)?;
    Ok(v)
}

fn dim_err(py: Python<'_>, name: &str, expected: usize, got: usize) -> PyErr {
    core_err(
        py,
        Error::Dimension {
            what: name.to_string(),
            expected,
            got,
        },
    )
}

/// A `DMatrix` as a new 2-D numpy array (row-major copy).
pub fn mat_to_py<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    let a = Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]);
    a.into_pyarray(py)
}

/// A slice as a new 1-D numpy array.
pub fn vec_to_py<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}

/// `e` with `what: ` before its message, same exception type (an argument check that names
/// the caller's input, e.g. a scene file's key, instead of the parameter).
pub fn prefixed(py: Python<'_>, e: PyErr, what: &str) -> PyErr {
    let msg = e.value(py).str().map(|s| s.to_string()).unwrap_or_default();
    PyErr::from_type(e.get_type(py), format!("{what}: {msg}"))
}
