//! numpy ↔ Rust conversions with clear errors for the wrong dtype, shape or memory layout.

use numpy::{PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::error::invalid_input;

/// A read-only view of a float64, C-contiguous numpy array, with its shape.
pub struct F64Array<'py> {
    array: PyReadonlyArrayDyn<'py, f64>,
    pub shape: Vec<usize>,
}

impl F64Array<'_> {
    pub fn as_slice(&self) -> &[f64] {
        // `f64_array` checked that the view is a slice (contiguous and aligned); the fallback
        // is unreachable.
        self.array.as_slice().unwrap_or(&[])
    }
}

/// Borrows `obj` as a float64 C-contiguous array (any number of dimensions).
pub fn f64_array<'py>(name: &str, obj: &Bound<'py, PyAny>) -> PyResult<F64Array<'py>> {
    let arr = obj.cast::<PyArrayDyn<f64>>().map_err(|_| {
        let what = match obj.getattr("dtype") {
            Ok(d) => format!("a numpy array of dtype {d}"),
            Err(_) => format!("{}", obj.get_type().name().map(|n| n.to_string()).unwrap_or_default()),
        };
        invalid_input(format!(
            "{name} must be a numpy array of dtype float64, got {what} (use numpy.asarray({name}, dtype=float))"
        ))
    })?;
    let ro = arr
        .try_readonly()
        .map_err(|e| invalid_input(format!("{name} cannot be borrowed: {e}")))?;
    if !ro.is_c_contiguous() {
        return Err(invalid_input(format!(
            "{name} must be C-contiguous (use numpy.ascontiguousarray({name}))"
        )));
    }
    // A contiguous array can still be unaligned (e.g. a view into a received buffer); never
    // read it as anything but its data.
    if ro.as_slice().is_err() {
        return Err(invalid_input(format!(
            "{name} must be an aligned float64 array (use numpy.require({name}, dtype=float, requirements='CA'))"
        )));
    }
    let shape = ro.shape().to_vec();
    Ok(F64Array { array: ro, shape })
}

/// Like [`f64_array`] but requires `ndim` dimensions.
pub fn f64_array_nd<'py>(name: &str, obj: &Bound<'py, PyAny>, ndim: usize) -> PyResult<F64Array<'py>> {
    let a = f64_array(name, obj)?;
    if a.shape.len() != ndim {
        return Err(invalid_input(format!(
            "{name} must be {ndim}-dimensional, got shape {:?}",
            a.shape
        )));
    }
    Ok(a)
}

/// An optional 1-d float64 vector, copied.
pub fn opt_vec(name: &str, obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<f64>>> {
    match obj {
        None => Ok(None),
        Some(o) if o.is_none() => Ok(None),
        Some(o) => Ok(Some(f64_array_nd(name, o, 1)?.as_slice().to_vec())),
    }
}

/// A 1-d float64 vector, copied.
pub fn vec1(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    Ok(f64_array_nd(name, obj, 1)?.as_slice().to_vec())
}

/// A 2-d float64 matrix with the given shape, copied row-major.
pub fn mat(name: &str, obj: &Bound<'_, PyAny>, rows: usize, cols: usize) -> PyResult<Vec<f64>> {
    let a = f64_array_nd(name, obj, 2)?;
    if a.shape != [rows, cols] {
        return Err(invalid_input(format!(
            "{name} must have shape ({rows}, {cols}), got {:?}",
            a.shape
        )));
    }
    Ok(a.as_slice().to_vec())
}
