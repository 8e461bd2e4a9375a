//! numpy arrays to nalgebra and back: vectors as 1-d `float64` arrays, matrices as 2-d ones in
//! numpy's row-major order.

use nalgebra::{DMatrix, DVector};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use harness::nalgebra;

pub fn vector_to_py<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}

pub fn matrix_to_py<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}

/// A 1-d array, a sequence of numbers or (for one entry) a number, as a vector; `what` names
/// the argument in the error.
pub fn vector_from_py(value: &Bound<'_, PyAny>, what: &str) -> PyResult<DVector<f64>> {
    if let Ok(array) = value.extract::<PyReadonlyArray1<'_, f64>>() {
        return Ok(DVector::from_iterator(
            array.len(),
            array.as_array().iter().copied(),
        ));
    }
    if let Ok(number) = value.extract::<f64>() {
        return Ok(DVector::from_element(1, number));
    }
    let numpy = value.py().import("numpy")?;
    let array = numpy
        .call_method1("asarray", (value, "float64"))
        .map_err(|e| PyValueError::new_err(format!("{what}: not an array of numbers ({e})")))?;
    let shape = array.getattr("shape")?;
    let array = array.extract::<PyReadonlyArray1<'_, f64>>().map_err(|_| {
        PyValueError::new_err(format!("{what}: a 1-d array is needed, got shape {shape}"))
    })?;
    Ok(DVector::from_iterator(
        array.len(),
        array.as_array().iter().copied(),
    ))
}

/// [`vector_from_py`] of exactly `len` entries.
pub fn sized_vector(value: &Bound<'_, PyAny>, what: &str, len: usize) -> PyResult<DVector<f64>> {
    let v = vector_from_py(value, what)?;
    if v.len() != len {
        return Err(PyValueError::new_err(format!(
            "{what}: {} entries given, {len} needed",
            v.len()
        )));
    }
    Ok(v)
}
