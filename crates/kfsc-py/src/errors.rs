//! The exception classes of `kfsc`, the one mapping of `kfsc_core::Error` onto them, and
//! [`core_call`], through which every call into the core's pipeline goes.
//!
//! | core error | Python exception |
//! |---|---|
//! | input errors ([`kfsc_core::Error::is_input_error`]: shape, non-finite, not symmetric or definite, invalid option, too few samples, order too large, singular covariance) | `ValueError` |
//! | problems of a run specification (the future `kfsc.run`) | `kfsc.SpecError(ValueError)` |
//! | `NoStabilizingSolution`, `NotDetectable` | `kfsc.RiccatiError(RuntimeError)` |
//! | `Solver`, `Infeasible`, `HorizonTooShort` | `kfsc.SolverError(RuntimeError)` |
//! | anything else (`Verification`, `Decomposition`) | `RuntimeError` |
//!
//! `Infeasible` (problem (7) at `C < C_min` under the `error` policy) and `HorizonTooShort`
//! (no FIR response exists, `C_min` infinite) are `SolverError`s: the options are well formed,
//! and it is the design on this model that fails, as the CLI's exit code 1 says too. The
//! message carries `C_min` or the horizon.
//!
//! A panic in the core is a bug there, never the caller's fault; [`core_call`] turns it into
//! a `RuntimeError` so that no `PanicException` (a `BaseException`, which `except
//! Exception` does not catch) reaches Python.

use std::panic::{catch_unwind, AssertUnwindSafe};

use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

use kfsc_core::Error;

create_exception!(
    kfsc,
    SpecError,
    PyValueError,
    "A run specification (a TOML file or a dict of its structure) is invalid: an unknown key, a\nmissing \
     table, a value of the wrong type. The message names the key."
);

create_exception!(
    kfsc,
    RiccatiError,
    PyRuntimeError,
    "The Riccati equation (4) has no stabilizing solution: an eigenvalue of A - S R^-1 C lies on\nthe unit \
     circle (Lemma 5), or (A, C) is not detectable. The message gives the eigenvalue."
);

create_exception!(
    kfsc,
    SolverError,
    PyRuntimeError,
    "The robust design of problem (7) failed: its solver (structured or Clarabel) stopped without a\nsolution, the bound C is \
     below C_min under on_infeasible=\"error\", or the horizon is below the observability\nindex \
     (C_min infinite). The message gives the status, C_min or the horizon."
);

/// The Python exception for a core error (see the module documentation).
pub(crate) fn to_py(e: Error) -> PyErr {
    let message = e.to_string();
    match e {
        e if e.is_input_error() => PyValueError::new_err(message),
        Error::NoStabilizingSolution { .. } | Error::NotDetectable { .. } => RiccatiError::new_err(message),
        Error::Solver { .. } | Error::Infeasible { .. } | Error::HorizonTooShort { .. } => {
            SolverError::new_err(message)
        }
        _ => PyRuntimeError::new_err(message),
    }
}

/// Runs `f` (a call into the core) without the GIL, and maps its error, or its panic, to
/// the Python exception.
pub(crate) fn core_call<T: Send>(py: Python<'_>, f: impl FnOnce() -> kfsc_core::Result<T> + Send) -> PyResult<T> {
    mapped(py.detach(|| catch_unwind(AssertUnwindSafe(f))))
}

/// Estimated floating-point operations above which [`core_call_sized`] releases the GIL:
/// about 50-100 us of work on one core here.
const RELEASE_GIL_ABOVE: f64 = 2e5;

/// [`core_call`] for work of about `flops` floating-point operations: the GIL is released
/// only for long work. Releasing it for a few microseconds costs more than it gives when
/// other Python threads are busy: the call waits for a running thread to hand the GIL back,
/// up to the interpreter's switch interval (5 ms), after its own work is done.
pub(crate) fn core_call_sized<T: Send>(
    py: Python<'_>,
    flops: f64,
    f: impl FnOnce() -> kfsc_core::Result<T> + Send,
) -> PyResult<T> {
    if flops > RELEASE_GIL_ABOVE {
        core_call(py, f)
    } else {
        mapped(catch_unwind(AssertUnwindSafe(f)))
    }
}

fn mapped<T>(outcome: std::thread::Result<kfsc_core::Result<T>>) -> PyResult<T> {
    match outcome {
        Ok(result) => result.map_err(to_py),
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            Err(PyRuntimeError::new_err(format!("internal error in kfsc-core (please report it): {what}")))
        }
    }
}
