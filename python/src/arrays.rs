//! NumPy ↔ nalgebra conversion. Every array argument is checked here: a wrong shape or dtype,
//! or a NaN/infinite entry, is a `ValueError` naming the argument and the expected shape.

use nalgebra::{DMatrix, DVector};
use numpy::ndarray::{Array2, ShapeBuilder};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayDyn, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        s => format!(
            "({})",
            s.iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// The values of `obj` (a float64 array, or a nested sequence of numbers) in C order, with
/// its shape. Arrays of another dtype are rejected: `expected` names the shape wanted.
fn values(obj: &Bound<'_, PyAny>, name: &str, expected: &str) -> PyResult<(Vec<usize>, Vec<f64>)> {
    let py = obj.py();
    let array = if let Ok(a) = obj.downcast::<PyArrayDyn<f64>>() {
        a.clone()
    } else if obj.hasattr("dtype")? && obj.hasattr("shape")? {
        let dtype = obj.getattr("dtype")?.str()?.to_string();
        return Err(PyValueError::new_err(format!(
            "{name}: expected a float64 array of shape {expected}, got dtype {dtype}"
        )));
    } else {
        let np = py.import("numpy")?;
        let converted = np.call_method1("asarray", (obj, "float64")).map_err(|_| {
            PyValueError::new_err(format!(
                "{name}: expected a float64 array of shape {expected}, got {}",
                obj.get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_default()
            ))
        })?;
        converted.downcast_into::<PyArrayDyn<f64>>()?
    };
    let ro = array.readonly();
    let view = ro.as_array();
    let shape = view.shape().to_vec();
    let data: Vec<f64> = view.iter().copied().collect();
    if let Some(k) = data.iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{name}: entry {k} is {} (every entry must be finite)",
            data[k]
        )));
    }
    Ok((shape, data))
}

/// A vector of exactly `len` entries: shape `(len,)`.
pub fn vector(obj: &Bound<'_, PyAny>, name: &str, len: usize) -> PyResult<DVector<f64>> {
    let expected = shape_text(&[len]);
    let (shape, data) = values(obj, name, &expected)?;
    if shape != [len] {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape {expected}, got {}",
            shape_text(&shape)
        )));
    }
    Ok(DVector::from_vec(data))
}

/// A pose of `n` vertices in `d` dimensions: shape `(n·d,)` (stacked) or `(n, d)`.
pub fn pose(obj: &Bound<'_, PyAny>, name: &str, n: usize, d: usize) -> PyResult<DVector<f64>> {
    let expected = format!("{} or {}", shape_text(&[n * d]), shape_text(&[n, d]));
    let (shape, data) = values(obj, name, &expected)?;
    if shape != [n * d] && shape != [n, d] {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape {expected}, got {}",
            shape_text(&shape)
        )));
    }
    Ok(DVector::from_vec(data))
}

/// A matrix with `cols` columns and any number of rows (C order rows).
pub fn rows(obj: &Bound<'_, PyAny>, name: &str, cols: Option<usize>) -> PyResult<Vec<Vec<f64>>> {
    let expected = match cols {
        Some(c) => format!("(n, {c})"),
        None => "(n, k)".to_string(),
    };
    let (shape, data) = values(obj, name, &expected)?;
    match shape.as_slice() {
        [_, c] if cols.map_or(true, |want| want == *c) && *c > 0 => {
            Ok(data.chunks(*c).map(<[f64]>::to_vec).collect())
        }
        _ => Err(PyValueError::new_err(format!(
            "{name}: expected shape {expected}, got {}",
            shape_text(&shape)
        ))),
    }
}

/// A NumPy vector copy of `v`.
pub fn out1<'py>(py: Python<'py>, v: &DVector<f64>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v.as_slice())
}

/// A NumPy vector copy of a slice.
pub fn out_slice<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}

/// A NumPy matrix copy of `m` (same rows and columns).
pub fn out2<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    let a = Array2::from_shape_vec((m.nrows(), m.ncols()).f(), m.as_slice().to_vec());
    match a {
        Ok(a) => a.into_pyarray(py),
        Err(_) => PyArray2::zeros(py, [m.nrows(), m.ncols()], false),
    }
}

/// A NumPy `(n, k)` matrix from rows of equal length `k`.
pub fn out_rows<'py>(py: Python<'py>, rows: &[Vec<f64>], k: usize) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    match Array2::from_shape_vec((rows.len(), k), flat) {
        Ok(a) => a.into_pyarray(py),
        Err(_) => PyArray2::zeros(py, [rows.len(), k], false),
    }
}
