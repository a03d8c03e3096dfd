//! Rust errors as Python exceptions: what a user gave that does not fit is a
//! `ValueError`, a file that cannot be read an `OSError` (`FileNotFoundError`
//! when it is missing), anything else a `RuntimeError`; every message is the
//! Rust one. A panic is caught before it reaches Python and becomes a
//! `RuntimeError` too.

use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyValueError};
use pyo3::PyErr;

/// An environment error as a Python exception.
pub fn env_error(e: icrl_env::Error) -> PyErr {
    match &e {
        icrl_env::Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        icrl_env::Error::Io { .. } => PyOSError::new_err(e.to_string()),
        icrl_env::Error::Data { path, .. } if !path.exists() => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        icrl_env::Error::Policy(_) => PyRuntimeError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// A runtime error as a Python exception.
pub fn runtime_error(e: icrl_runtime::Error) -> PyErr {
    match e {
        icrl_runtime::Error::Env(inner) => env_error(inner),
        icrl_runtime::Error::Io { ref path, .. } if !std::path::Path::new(path).exists() => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        icrl_runtime::Error::Io { .. } => PyOSError::new_err(e.to_string()),
        ref other if other.is_bad_input() => PyValueError::new_err(e.to_string()),
        _ => PyRuntimeError::new_err(e.to_string()),
    }
}

/// A `ValueError` with `message`.
pub fn value_error(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

/// Runs `f`, turning a panic into a `RuntimeError` that says it is a bug.
pub fn guarded<T>(f: impl FnOnce() -> Result<T, PyErr>) -> Result<T, PyErr> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let msg = icrl_runtime::guard::panic_message(payload.as_ref());
            Err(PyRuntimeError::new_err(format!("internal error (please report it): {msg}")))
        }
    }
}
