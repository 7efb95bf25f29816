//! Conversion between Python values and the core's types: numpy arrays to and from
//! `faer::Mat<f64>`, and the checks of plain arguments (counts, seeds, the order).
//!
//! Any array of real numbers is accepted, whatever its memory order (C, Fortran, a slice
//! with strides), and so is anything `numpy.asarray` reads (nested lists, pandas `DataFrame`
//! and `Series`). Integer and boolean arrays are converted to float; complex, object,
//! string and date arrays raise `ValueError`, and so does an array of the wrong dimension,
//! with the argument's name and the shape it must have. Shape *consistency* (`K` is `n x m`
//! for the `n` of `A`) and finiteness are the core's checks, which name the argument too.
//!
//! The cost of a call is in this file (issue 16): a float64 numpy array, the common case, is
//! read without a call into Python (a type check and a borrow of its buffer), and a
//! contiguous trajectory is handed to the core as a view of numpy's memory, without a copy
//! ([`trajectory_view`]). Only other inputs go through `numpy.asarray`, looked up once per
//! process. Results are built from one buffer in C order, moved into numpy without a copy.

use faer::{Mat, MatRef};
use numpy::ndarray::{Array1, Array2, Array3, ArrayView1, ArrayView2, Ix2};
use numpy::{
    Complex64, IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods,
    PyReadonlyArray1, PyReadonlyArray2, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBool, PyList, PyTuple, PyType};

use kfsc_core::linalg::C64;

/// `numpy.asarray` and `numpy.float64`, looked up once (an import per argument was a
/// microsecond of every call).
fn numpy_attr<'py>(
    py: Python<'py>,
    cell: &'static PyOnceLock<Py<PyAny>>,
    name: &str,
) -> PyResult<&'py Bound<'py, PyAny>> {
    Ok(cell.get_or_try_init(py, || py.import("numpy")?.getattr(name).map(Bound::unbind))?.bind(py))
}

fn asarray<'py>(py: Python<'py>) -> PyResult<&'py Bound<'py, PyAny>> {
    static ASARRAY: PyOnceLock<Py<PyAny>> = PyOnceLock::new();
    numpy_attr(py, &ASARRAY, "asarray")
}

fn float64<'py>(py: Python<'py>) -> PyResult<&'py Bound<'py, PyAny>> {
    static FLOAT64: PyOnceLock<Py<PyAny>> = PyOnceLock::new();
    numpy_attr(py, &FLOAT64, "float64")
}

/// `obj` as a numpy array of real numbers (`numpy.asarray(obj)`), or `ValueError` naming it.
fn real_array<'py>(name: &str, obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyUntypedArray>> {
    let array = match obj.cast::<PyUntypedArray>() {
        Ok(array) => array.clone(),
        Err(_) => asarray(obj.py())?
            .call1((obj,))
            .map_err(|e| PyValueError::new_err(format!("`{name}` cannot be read as an array: {e}")))?
            .cast_into::<PyUntypedArray>()
            .map_err(|e| PyValueError::new_err(e.to_string()))?,
    };
    let dtype = array.dtype();
    match dtype.kind() {
        b'f' | b'i' | b'u' | b'b' => Ok(array),
        _ => Err(PyValueError::new_err(format!(
            "`{name}` must be an array of real numbers (float, integer or bool), not of dtype {}",
            dtype.str()?
        ))),
    }
}

/// The array as float64 (itself when it already is one in native byte order).
fn as_float<'py>(array: &Bound<'py, PyUntypedArray>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    if let Ok(float) = array.cast::<PyArrayDyn<f64>>() {
        return Ok(float.clone());
    }
    let py = array.py();
    Ok(asarray(py)?.call1((array, float64(py)?))?.cast_into::<PyArrayDyn<f64>>()?)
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

/// A 2-D view copied into a column-major `Mat`, column by column (contiguous reads for a
/// Fortran-order array, and for the one column of a trajectory).
fn mat_of(view: ArrayView2<'_, f64>) -> Mat<f64> {
    Mat::from_fn(view.nrows(), view.ncols(), |i, j| view[[i, j]])
}

fn column_of(view: ArrayView1<'_, f64>) -> Mat<f64> {
    Mat::from_fn(view.len(), 1, |i, _| view[i])
}

fn to_mat(array: &Bound<'_, PyUntypedArray>) -> PyResult<Mat<f64>> {
    let float = as_float(array)?;
    let view = float.try_readonly().map_err(|e| PyValueError::new_err(e.to_string()))?;
    let view = view.as_array();
    Ok(match view.ndim() {
        1 => column_of(view.into_dimensionality().map_err(|e| PyValueError::new_err(e.to_string()))?),
        _ => mat_of(view.into_dimensionality::<Ix2>().map_err(|e| PyValueError::new_err(e.to_string()))?),
    })
}

/// A matrix argument as the core reads it: its values in column-major order.
pub(crate) struct MatrixArg {
    data: Vec<f64>,
    rows: usize,
    cols: usize,
}

impl MatrixArg {
    /// The `rows x cols` matrix.
    pub(crate) fn view(&self) -> MatRef<'_, f64> {
        MatRef::from_column_major_slice(&self.data, self.rows, self.cols)
    }

    fn from_view(view: ArrayView2<'_, f64>) -> Self {
        let (rows, cols) = view.dim();
        let mut data = Vec::with_capacity(rows * cols);
        for j in 0..cols {
            data.extend(view.column(j).iter());
        }
        MatrixArg { data, rows, cols }
    }
}

/// A 2-D real matrix argument; `expected` is its shape in words, such as `(n, m)`.
pub(crate) fn matrix(name: &str, obj: &Bound<'_, PyAny>, expected: &str) -> PyResult<Mat<f64>> {
    Ok(matrix_arg(name, obj, expected)?.view().to_owned())
}

/// [`matrix`] without the `Mat`: for the core's functions that take views (a copy into a
/// plain vector is the cheapest read of a small array).
pub(crate) fn matrix_arg(name: &str, obj: &Bound<'_, PyAny>, expected: &str) -> PyResult<MatrixArg> {
    // The common case without a call into Python: a contiguous 2-D float64 array, copied
    // while the GIL is held (so without numpy's borrow flags, which cost more than the
    // copy of a small matrix).
    if let Ok(array) = obj.cast::<PyArray2<f64>>() {
        let (rows, cols) = (array.shape()[0], array.shape()[1]);
        if let Ok(data) = array.to_vec() {
            if array.is_fortran_contiguous() {
                return Ok(MatrixArg { data, rows, cols });
            }
            let data = (0..rows * cols).map(|k| data[(k % rows) * cols + k / rows]).collect();
            return Ok(MatrixArg { data, rows, cols });
        }
        if let Ok(view) = array.try_readonly() {
            return Ok(MatrixArg::from_view(view.as_array()));
        }
    }
    let array = real_array(name, obj)?;
    if array.ndim() != 2 {
        return Err(ndim_error(name, expected, &array));
    }
    let float = as_float(&array)?;
    let view = float.try_readonly().map_err(|e| PyValueError::new_err(e.to_string()))?;
    let view = view.as_array().into_dimensionality::<Ix2>().map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(MatrixArg::from_view(view))
}

/// `obj` with the masked entries of a `numpy.ma.MaskedArray` as NaN (as float64); any
/// other object unchanged.
fn unmask<'py>(obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    // The class is looked up once per process, not on every call.
    static MASKED_ARRAY: PyOnceLock<Py<PyType>> = PyOnceLock::new();
    if obj.is_instance(MASKED_ARRAY.import(obj.py(), "numpy.ma", "MaskedArray")?)? {
        let float = obj.call_method1("astype", ("float64",))?;
        float.call_method1("filled", (f64::NAN,))
    } else {
        Ok(obj.clone())
    }
}

/// An output trajectory: a `(T, m)` array, or a 1-D array read as `(T, 1)`, as an owned
/// copy (for a caller that keeps it; the core's calls take [`trajectory_view`]).
pub(crate) fn trajectory(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Mat<f64>> {
    Ok(trajectory_view(name, obj)?.view().to_owned())
}

/// A trajectory as the core reads it: a view of numpy's own buffer when the argument is a
/// C- or Fortran-contiguous float64 array (1-D or 2-D), a converted copy otherwise.
///
/// The view borrows the array (numpy's borrow flags: Rust code cannot write it meanwhile);
/// Python code that writes the same array from another thread during the call races with
/// the core, as it would with any numpy function that releases the GIL.
pub(crate) enum TrajectoryView<'py> {
    /// A `(T, m)` array, borrowed.
    Matrix(PyReadonlyArray2<'py, f64>),
    /// A 1-D array of `T` samples, borrowed.
    Vector(PyReadonlyArray1<'py, f64>),
    /// Converted.
    Owned(Mat<f64>),
}

impl TrajectoryView<'_> {
    /// The `T x m` matrix.
    pub(crate) fn view(&self) -> MatRef<'_, f64> {
        match self {
            TrajectoryView::Matrix(a) => {
                let shape = a.shape();
                let (rows, cols) = (shape[0], shape[1]);
                match a.as_slice() {
                    Ok(slice) if a.is_c_contiguous() => MatRef::from_row_major_slice(slice, rows, cols),
                    Ok(slice) => MatRef::from_column_major_slice(slice, rows, cols),
                    Err(_) => unreachable!("only contiguous arrays are borrowed"),
                }
            }
            TrajectoryView::Vector(a) => match a.as_slice() {
                Ok(slice) => MatRef::from_column_major_slice(slice, slice.len(), 1),
                Err(_) => unreachable!("only contiguous arrays are borrowed"),
            },
            TrajectoryView::Owned(m) => m.as_ref(),
        }
    }

    /// Rows `T`.
    pub(crate) fn nrows(&self) -> usize {
        self.view().nrows()
    }

    /// Columns `m`.
    pub(crate) fn ncols(&self) -> usize {
        self.view().ncols()
    }
}

/// See [`TrajectoryView`].
pub(crate) fn trajectory_view<'py>(name: &str, obj: &Bound<'py, PyAny>) -> PyResult<TrajectoryView<'py>> {
    // A numpy.ma.MaskedArray is an ndarray: read as one, its masked entries would be its
    // hidden values. They are NaN: a missing output where missing values are allowed, an
    // error naming the array elsewhere (inputs, for one).
    let unmasked = unmask(obj)?;
    let obj = &unmasked;
    if let Ok(array) = obj.cast::<PyArray2<f64>>() {
        if array.is_contiguous() {
            if let Ok(view) = array.try_readonly() {
                return Ok(TrajectoryView::Matrix(view));
            }
        }
    } else if let Ok(array) = obj.cast::<PyArray1<f64>>() {
        if array.is_contiguous() {
            if let Ok(view) = array.try_readonly() {
                return Ok(TrajectoryView::Vector(view));
            }
        }
    }
    let array = real_array(name, obj)?;
    if !matches!(array.ndim(), 1 | 2) {
        return Err(PyValueError::new_err(format!(
            "`{name}` must be a (T, m) array (or a 1-D array of T samples); got a {}-D array of shape {}",
            array.ndim(),
            shape_text(array.shape())
        )));
    }
    Ok(TrajectoryView::Owned(to_mat(&array)?))
}

/// Whether a list item is an array-like trajectory of its own: a numpy array, or an object
/// that numpy converts (`__array__`) of dimension at least 1, such as a pandas `Series` or
/// `DataFrame` (a numpy scalar has `__array__` too, but dimension 0).
fn is_array_item(item: &Bound<'_, PyAny>) -> bool {
    if item.is_instance_of::<PyUntypedArray>() {
        return true;
    }
    item.hasattr("__array__").unwrap_or(false)
        && item.getattr("ndim").and_then(|d| d.extract::<usize>()).is_ok_and(|d| d >= 1)
}

/// One trajectory, or several: a list or tuple whose items are all arrays (numpy arrays,
/// pandas objects) holds several trajectories of one system (named `y[0]`, `y[1]`, ...);
/// anything else is one. Owned copies; the core's calls take [`trajectory_views`].
pub(crate) fn trajectories(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<Mat<f64>>> {
    Ok(trajectory_views(name, obj)?.iter().map(|v| v.view().to_owned()).collect())
}

/// [`trajectories`] as views (see [`TrajectoryView`]).
pub(crate) fn trajectory_views<'py>(name: &str, obj: &Bound<'py, PyAny>) -> PyResult<Vec<TrajectoryView<'py>>> {
    let items: Option<Vec<Bound<'py, PyAny>>> = if let Ok(list) = obj.cast::<PyList>() {
        Some(list.iter().collect())
    } else if let Ok(tuple) = obj.cast::<PyTuple>() {
        Some(tuple.iter().collect())
    } else {
        None
    };
    match items {
        Some(items) if !items.is_empty() && items.iter().all(is_array_item) => {
            items.iter().enumerate().map(|(i, item)| trajectory_view(&format!("{name}[{i}]"), item)).collect()
        }
        Some(items) if items.is_empty() => {
            Err(PyValueError::new_err(format!("`{name}` is an empty list; give at least one trajectory")))
        }
        _ => Ok(vec![trajectory_view(name, obj)?]),
    }
}

/// A matrix as a new C-order `(rows, cols)` float64 array: one buffer filled row by row
/// (a straight copy for one column) and handed to numpy without a second copy.
pub(crate) fn array2<'py>(py: Python<'py>, m: MatRef<'_, f64>) -> Bound<'py, PyArray2<f64>> {
    let (rows, cols) = (m.nrows(), m.ncols());
    let mut data = Vec::with_capacity(rows * cols);
    match (cols == 1).then(|| m.col(0).try_as_col_major()).flatten() {
        Some(col) => data.extend_from_slice(col.as_slice()),
        None => {
            for i in 0..rows {
                data.extend((0..cols).map(|j| m[(i, j)]));
            }
        }
    }
    match Array2::from_shape_vec((rows, cols), data) {
        Ok(a) => a.into_pyarray(py),
        Err(_) => unreachable!("rows * cols values"),
    }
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
    // A plain `int` (not a bool, an `int` subclass) without a call into Python.
    if obj.is_exact_instance_of::<pyo3::types::PyInt>() {
        if let Ok(value) = obj.extract::<i128>() {
            return Ok(value);
        }
    }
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
