//! The one place where core errors and Rust panics become Python exceptions.
//!
//! The exception classes are declared once, in `voxray/_errors.py`, under `voxray.VoxrayError`;
//! this file only looks them up and raises them. [`Error`] carries either a core error or a
//! Python one, so that `?` works on both in the binding functions, which return [`Result`].

use std::panic::{catch_unwind, AssertUnwindSafe};

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

/// A binding function's error: the core's, or one raised on the Python side.
pub enum Error {
    Core(voxray_core::Error),
    Py(PyErr),
}

/// The binding functions' result type.
pub type Result<T> = std::result::Result<T, Error>;

impl From<voxray_core::Error> for Error {
    fn from(e: voxray_core::Error) -> Self {
        Error::Core(e)
    }
}

impl From<PyErr> for Error {
    fn from(e: PyErr) -> Self {
        Error::Py(e)
    }
}

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        match e {
            Error::Py(e) => e,
            Error::Core(e) => Python::attach(|py| core_error(py, e)),
        }
    }
}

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
fn core_error(py: Python<'_>, e: voxray_core::Error) -> PyErr {
    use voxray_core::Error as E;
    let class = match &e {
        E::Parameter { .. } => "ParameterError",
        E::Volume(_) => "VolumeError",
        E::Limit(_) => "LimitError",
        E::Cancelled => "CancelledError",
    };
    raise(py, class, e.to_string())
}

/// `ParameterError` naming `name`.
pub fn parameter(name: &'static str, message: &str) -> Error {
    Error::Core(voxray_core::Error::Parameter {
        name,
        message: message.to_string(),
    })
}

/// A bug in voxray, reported as `VoxrayError` rather than a crash.
pub fn internal(message: &str) -> Error {
    Error::Py(Python::attach(|py| {
        raise(
            py,
            "VoxrayError",
            format!("internal error in voxray-core: {message}"),
        )
    }))
}

/// Run `f` with the GIL released; a core error becomes its exception and a panic becomes
/// `VoxrayError` (never a `PanicException` that escapes `except Exception`). The panic's own
/// message is kept, on one line; no backtrace is printed.
pub fn detach_catching<T, F>(py: Python<'_>, f: F) -> Result<T>
where
    F: FnOnce() -> voxray_core::Result<T> + Send,
    T: Send,
{
    let outcome = py.detach(move || quiet(|| catch_unwind(AssertUnwindSafe(f))));
    match outcome {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(Error::Core(e)),
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(internal(what.lines().next().unwrap_or("")))
        }
    }
}

/// Run `f` with the default panic hook silenced on this thread: a caught panic becomes one
/// Python error line, and `RUST_BACKTRACE=1` must not print a backtrace over it.
fn quiet<R>(f: impl FnOnce() -> R) -> R {
    use std::cell::Cell;
    use std::sync::Once;
    thread_local! {
        static SILENT: Cell<bool> = const { Cell::new(false) };
    }
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !SILENT.with(Cell::get) && rayon::current_thread_index().is_none() {
                previous(info);
            }
        }));
    });
    let was = SILENT.with(|s| s.replace(true));
    let out = f();
    SILENT.with(|s| s.set(was));
    out
}
