//! The one place where core errors and Rust panics become Python exceptions.
//!
//! The exception classes are declared once, in `voxray/_errors.py`, under `voxray.VoxrayError`;
//! this file only looks them up and raises them.

use std::panic::{catch_unwind, AssertUnwindSafe};

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

use voxray_core::Error;

/// An instance of `voxray._errors.<class>` with `message`, or a RuntimeError if the package is
/// somehow not importable (the compiled module loaded on its own).
fn raise(py: Python<'_>, class: &str, message: String) -> PyErr {
    match py.import("voxray._errors").and_then(|m| m.getattr(class)) {
        Ok(cls) => match cls.call1((message.clone(),)) {
            Ok(obj) => PyErr::from_value(obj),
            Err(e) => e,
        },
        Err(_) => PyRuntimeError::new_err(message),
    }
}

/// A core error as its Python exception.
pub fn core_error(py: Python<'_>, e: Error) -> PyErr {
    let class = match &e {
        Error::Parameter { .. } => "ParameterError",
        Error::Volume(_) => "VolumeError",
        Error::Limit(_) => "LimitError",
    };
    raise(py, class, e.to_string())
}

/// `ParameterError` naming `name`.
pub fn parameter_error(py: Python<'_>, name: &str, message: &str) -> PyErr {
    raise(
        py,
        "ParameterError",
        format!("invalid parameter `{name}`: {message}"),
    )
}

/// A bug in voxray, reported as `VoxrayError` rather than a crash.
pub fn internal_error(py: Python<'_>, message: &str) -> PyErr {
    raise(
        py,
        "VoxrayError",
        format!("internal error in voxray-core: {message}"),
    )
}

/// Run `f` with the GIL released; a core error becomes its exception and a panic becomes
/// `VoxrayError` (never a `PanicException` that escapes `except Exception`).
pub fn detach_catching<T, F>(py: Python<'_>, f: F) -> PyResult<T>
where
    F: FnOnce() -> voxray_core::Result<T> + Send,
    T: Send,
{
    let outcome = py.detach(move || catch_unwind(AssertUnwindSafe(f)));
    match outcome {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(core_error(py, e)),
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(internal_error(py, &what))
        }
    }
}
