//! The one place where core errors become Python exceptions.
//!
//! The exception classes live in Python (`robustiol.errors`), so that they can subclass both
//! a robustiol base class and the builtin they resemble (`ValueError`, `RuntimeError`). This
//! module looks the class up by name when an error is raised.

use pyo3::exceptions::{PyMemoryError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use robustiol_core::Error;

/// Newtype around the core error (orphan rule) convertible into `PyErr` with `?`.
pub struct CoreError(pub Error);

impl From<Error> for CoreError {
    fn from(e: Error) -> Self {
        CoreError(e)
    }
}

impl From<CoreError> for PyErr {
    fn from(e: CoreError) -> PyErr {
        let (class, msg) = match &e.0 {
            Error::Program(p) => ("InvalidProgram", format!("invalid program: {p}")),
            Error::Input(m) => ("InvalidInput", m.clone()),
            Error::ThreadPool(m) => {
                return PyRuntimeError::new_err(format!(
                    "could not start the engine's worker threads ({m}): the machine refused them; pass fewer threads="
                ))
            }
            Error::OutOfMemory { what, bytes } => {
                return PyMemoryError::new_err(format!(
                    "out of memory: {what} needs {:.3} GiB; simulate fewer samples per call (montecarlo runs them in \
                     blocks) or a coarser t_eval",
                    *bytes as f64 / (1u64 << 30) as f64
                ))
            }
        };
        raise(class, msg)
    }
}

/// A `robustiol.errors.<class>` exception with message `msg` (falling back to the builtin
/// base class if `robustiol.errors` cannot be imported).
pub fn raise(class: &str, msg: String) -> PyErr {
    Python::attach(|py| {
        let found = py
            .import("robustiol.errors")
            .and_then(|m| m.getattr(class))
            .and_then(|cls| cls.call1((msg.clone(),)));
        match found {
            Ok(exc) => PyErr::from_value(exc),
            Err(_) if class == "EngineError" => PyRuntimeError::new_err(msg),
            Err(_) => PyValueError::new_err(msg),
        }
    })
}

/// `robustiol.errors.InvalidInput(msg)`.
pub fn invalid_input(msg: impl Into<String>) -> PyErr {
    raise("InvalidInput", msg.into())
}

/// `robustiol.errors.Interrupted` (a KeyboardInterrupt) carrying the partial results of a sweep
/// as `status` and `metrics`, chained to the interrupt that caused it; the interrupt itself
/// when that class cannot be made.
pub fn interrupted<'py>(py: Python<'py>, status: Bound<'py, PyAny>, metrics: Bound<'py, PyAny>, cause: PyErr) -> PyErr {
    let made = py
        .import("robustiol.errors")
        .and_then(|m| m.getattr("Interrupted"))
        .and_then(|cls| cls.call1(("the sweep was interrupted; the finished samples are kept (the others are 'cancelled')",)))
        .and_then(|exc| {
            exc.setattr("status", status)?;
            exc.setattr("metrics", metrics)?;
            Ok(exc)
        });
    match made {
        Ok(exc) => {
            let err = PyErr::from_value(exc);
            err.set_cause(py, Some(cause));
            err
        }
        Err(_) => cause,
    }
}
