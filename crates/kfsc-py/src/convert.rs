//! Conversion between Python values and the core's types: numpy arrays to and from
//! `faer::Mat<f64>`, and the checks of plain arguments (counts, seeds, the order).
//!
//! Any array of real numbers is accepted, whatever its memory order (C, Fortran, a slice
//! with strides): it is read element by element into a fresh column-major `Mat`. Integer and
//! boolean arrays are converted to float; complex, object, string and date arrays raise
//! `ValueError`, and so does an array of the wrong dimension, with the argument's name and
//! the shape it must have. Shape *consistency* (`K` is `n x m` for the `n` of `A`) and
//! finiteness are the core's checks, which name the argument too.

use faer::{Mat, MatRef};
use numpy::ndarray::{Array1, Array2, Array3, Ix2};
use numpy::{
    Complex64, IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods,
    PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyList, PyTuple};

use kfsc_core::linalg::C64;

/// `obj` as a numpy array of real numbers (`numpy.asarray(obj)`), or `ValueError` naming it.
fn real_array<'py>(name: &str, obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyUntypedArray>> {
    let py = obj.py();
    let numpy = py.import("numpy")?;
    let array = numpy
        .call_method1("asarray", (obj,))
        .map_err(|e| PyValueError::new_err(format!("`{name}` cannot be read as an array: {e}")))?;
    let array = array.cast_into::<PyUntypedArray>().map_err(|e| PyValueError::new_err(e.to_string()))?;
    let dtype = array.dtype();
    match dtype.kind() {
        b'f' | b'i' | b'u' | b'b' => Ok(array),
        _ => Err(PyValueError::new_err(format!(
            "`{name}` must be an array of real numbers (float, integer or bool), not of dtype {}",
            dtype.str()?
        ))),
    }
}

/// The array as float64 (a no-copy view when it already is), in its own memory order.
fn as_float<'py>(array: &Bound<'py, PyUntypedArray>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let numpy = array.py().import("numpy")?;
    let float = numpy.getattr("float64")?;
    let converted = numpy.call_method1("asarray", (array, float))?;
    Ok(converted.cast_into::<PyArrayDyn<f64>>()?)
}

/// A shape as Python prints it: `(10, 2, 3)`, `(3,)`, `()`.
fn shape_text(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        _ => format!("({})", shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
    }
}

fn ndim_error(name: &str, expected: &str, array: &Bound<'_, PyUntypedArray>) -> PyErr {
    PyValueError::new_err(format!(
        "`{name}` must be a 2-D array of shape {expected}; got a {}-D array of shape {}",
        array.ndim(),
        shape_text(array.shape())
    ))
}

fn to_mat(array: &Bound<'_, PyUntypedArray>) -> PyResult<Mat<f64>> {
    let float = as_float(array)?;
    let view = float.readonly();
    let view = view.as_array();
    Ok(match view.ndim() {
        1 => Mat::from_fn(view.len(), 1, |i, _| view[[i]]),
        _ => {
            let view = view.into_dimensionality::<Ix2>().map_err(|e| PyValueError::new_err(e.to_string()))?;
            Mat::from_fn(view.nrows(), view.ncols(), |i, j| view[[i, j]])
        }
    })
}

/// A 2-D real matrix argument; `expected` is its shape in words, such as `(n, m)`.
pub(crate) fn matrix(name: &str, obj: &Bound<'_, PyAny>, expected: &str) -> PyResult<Mat<f64>> {
    let array = real_array(name, obj)?;
    if array.ndim() != 2 {
        return Err(ndim_error(name, expected, &array));
    }
    to_mat(&array)
}

/// An output trajectory: a `(T, m)` array, or a 1-D array read as `(T, 1)`.
pub(crate) fn trajectory(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Mat<f64>> {
    let array = real_array(name, obj)?;
    if !matches!(array.ndim(), 1 | 2) {
        return Err(PyValueError::new_err(format!(
            "`{name}` must be a (T, m) array (or a 1-D array of T samples); got a {}-D array of shape {}",
            array.ndim(),
            shape_text(array.shape())
        )));
    }
    to_mat(&array)
}

/// One trajectory, or several: a list or tuple whose items are all numpy arrays holds
/// several trajectories of one system (named `y[0]`, `y[1]`, ...); anything else is one.
pub(crate) fn trajectories(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<Mat<f64>>> {
    let items: Option<Vec<Bound<'_, PyAny>>> = if let Ok(list) = obj.cast::<PyList>() {
        Some(list.iter().collect())
    } else if let Ok(tuple) = obj.cast::<PyTuple>() {
        Some(tuple.iter().collect())
    } else {
        None
    };
    match items {
        Some(items) if !items.is_empty() && items.iter().all(|i| i.is_instance_of::<PyUntypedArray>()) => {
            items.iter().enumerate().map(|(i, item)| trajectory(&format!("{name}[{i}]"), item)).collect()
        }
        Some(items) if items.is_empty() => {
            Err(PyValueError::new_err(format!("`{name}` is an empty list; give at least one trajectory")))
        }
        _ => Ok(vec![trajectory(name, obj)?]),
    }
}

/// A matrix as a new `(rows, cols)` float64 array.
pub(crate) fn array2<'py>(py: Python<'py>, m: MatRef<'_, f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}

/// A vector as a new 1-D float64 array.
pub(crate) fn array1<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}

/// Complex numbers as a new 1-D complex128 array.
pub(crate) fn complex_array1<'py>(py: Python<'py>, v: &[C64]) -> Bound<'py, PyArray1<Complex64>> {
    Array1::from_iter(v.iter().map(|z| Complex64::new(z.re, z.im))).into_pyarray(py)
}

/// Equal-shaped matrices `M_1 .. M_T` as a new `(T, rows, cols)` float64 array.
pub(crate) fn array3<'py>(py: Python<'py>, ms: &[Mat<f64>]) -> Bound<'py, PyArray3<f64>> {
    let (rows, cols) = ms.first().map_or((0, 0), |m| (m.nrows(), m.ncols()));
    Array3::from_shape_fn((ms.len(), rows, cols), |(t, i, j)| ms[t][(i, j)]).into_pyarray(py)
}

/// A Python integer (an `int`, a numpy integer, anything with `__index__`; not a bool, a
/// float or a string) as `i128`; `TypeError` naming the argument otherwise, `ValueError` when
/// it is beyond `i128` (so never `OverflowError`).
fn integer(name: &str, obj: &Bound<'_, PyAny>, expected: &str) -> PyResult<i128> {
    let kind = || obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into());
    if obj.is_instance_of::<PyBool>() || !obj.hasattr("__index__").unwrap_or(false) {
        return Err(PyTypeError::new_err(format!("`{name}` must be {expected}, not {}", kind())));
    }
    let index = obj.call_method0("__index__")?;
    index.extract::<i128>().map_err(|_| {
        PyValueError::new_err(format!(
            "`{name}` must be {expected}, got {}",
            index.repr().map_or("?".into(), |r| r.to_string())
        ))
    })
}

/// A whole-number argument of at least `min`: `TypeError` for another type, `ValueError`
/// for a value out of range, each naming it.
pub(crate) fn count(name: &str, obj: &Bound<'_, PyAny>, min: usize) -> PyResult<usize> {
    let expected = format!("a whole number >= {min}");
    let value = integer(name, obj, &expected)?;
    usize::try_from(value)
        .ok()
        .filter(|v| *v >= min)
        .ok_or_else(|| PyValueError::new_err(format!("`{name}` must be {expected}, got {value}")))
}

/// A seed in `[0, 2^64)`.
pub(crate) fn seed(obj: &Bound<'_, PyAny>) -> PyResult<u64> {
    let expected = "a whole number in [0, 2**64)";
    let value = integer("seed", obj, expected)?;
    u64::try_from(value).map_err(|_| PyValueError::new_err(format!("`seed` must be {expected}, got {value}")))
}

/// A real-number argument (an `int`, a `float` or a numpy scalar; not a bool or a string);
/// `TypeError` naming it otherwise. Finiteness and range are the core's checks.
pub(crate) fn real(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<f64> {
    let kind = || obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into());
    if obj.is_instance_of::<PyBool>() || obj.is_instance_of::<pyo3::types::PyString>() {
        return Err(PyTypeError::new_err(format!("`{name}` must be a number, not {}", kind())));
    }
    obj.extract::<f64>().map_err(|_| PyTypeError::new_err(format!("`{name}` must be a number, not {}", kind())))
}

/// The identification order: a whole number `n >= 1` or the string `"auto"`.
pub(crate) fn order(obj: &Bound<'_, PyAny>) -> PyResult<kfsc_core::Order> {
    if let Ok(s) = obj.extract::<String>() {
        return s.parse().map_err(crate::errors::to_py);
    }
    if obj.is_instance_of::<PyBool>() {
        return Err(PyValueError::new_err("`order` must be a whole number >= 1 or \"auto\", not a bool"));
    }
    if !obj.hasattr("__index__").unwrap_or(false) {
        return Err(PyTypeError::new_err(format!(
            "`order` must be a whole number >= 1 or \"auto\", not {}",
            obj.get_type().name()?
        )));
    }
    Ok(kfsc_core::Order::Fixed(count("order", obj, 1)?))
}
