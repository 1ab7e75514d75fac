//! epiflow's errors as Python exceptions, with the command line's messages: a file that cannot
//! be read or written is an `OSError` (`FileNotFoundError` when it is missing), a bad file or
//! value a `ValueError`, a failed solve a `RuntimeError`. A panic in the Rust code is caught here
//! and raised as a `RuntimeError`, never carried across the boundary.

use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyPermissionError, PyRuntimeError, PyValueError};
use pyo3::PyErr;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// The Python exception of an epiflow error.
pub fn to_py(e: epiflow::Error) -> PyErr {
    let message = e.to_string();
    match e {
        epiflow::Error::Io { error, .. } => match error.kind() {
            std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(message),
            std::io::ErrorKind::PermissionDenied => PyPermissionError::new_err(message),
            _ => PyOSError::new_err(message),
        },
        epiflow::Error::Format { .. } | epiflow::Error::Invalid(_) => PyValueError::new_err(message),
        epiflow::Error::Solver(_) => PyRuntimeError::new_err(message),
    }
}

/// Runs `f` (with the GIL released by the caller, or not), turning its error into the Python
/// exception and a panic into a `RuntimeError`.
pub fn guarded<T>(f: impl FnOnce() -> epiflow::Result<T>) -> Result<T, PyErr> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r.map_err(to_py),
        Err(panic) => {
            let what = panic.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| panic.downcast_ref::<String>().cloned()).unwrap_or_default();
            Err(PyRuntimeError::new_err(format!("epiflow failed inside (a bug; please report it with the inputs): {what}")))
        }
    }
}

/// A `ValueError` with `message`.
pub fn value(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}
