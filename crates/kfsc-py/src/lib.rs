//! `kfsc._kfsc`, the native module of the Python package `kfsc`: thin wrappers of
//! kfsc-core that convert arguments, release the GIL around the core's work and map its
//! errors. No algorithm lives here.
//!
//! Files: `convert.rs` (numpy and Python arguments to the core's types and back),
//! `errors.rs` (the exception classes and the mapping of `kfsc_core::Error`),
//! `timing.rs` (a core routine timed alone, for the binding-overhead benchmark), and one
//! wrapper file per part of the pipeline: `model.rs`, `identify.rs`,
//! `riccati.rs`, `filter.rs`, `evaluate.rs`, `validate.rs`, `forecast.rs`, `run.rs`. The
//! pure-Python package (`python/kfsc/`) re-exports the names and carries the type stubs.

use pyo3::prelude::*;

mod convert;
mod errors;
mod evaluate;
mod filter;
mod forecast;
mod identify;
mod model;
mod riccati;
mod run;
mod timing;
mod validate;

/// Learn a Kalman filter for an unknown linear system from one output trajectory (the
/// native part of the ``kfsc`` package; import ``kfsc``).
#[pymodule(name = "_kfsc")]
fn kfsc_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("AUTO_SAMPLES_PER_PARAMETER", kfsc_core::identify::AUTO_SAMPLES_PER_PARAMETER)?;
    m.add("SpecError", py.get_type::<errors::SpecError>())?;
    m.add("RiccatiError", py.get_type::<errors::RiccatiError>())?;
    m.add("SolverError", py.get_type::<errors::SolverError>())?;
    m.add_class::<model::PyInnovationsModel>()?;
    m.add_class::<model::PyNoiseModel>()?;
    m.add_class::<identify::PyIdentifiedModel>()?;
    m.add_class::<identify::PyOrderSelection>()?;
    m.add_class::<riccati::PyDareSolution>()?;
    m.add_class::<filter::PyFilter>()?;
    m.add_function(wrap_pyfunction!(identify::identify, m)?)?;
    m.add_function(wrap_pyfunction!(riccati::dare, m)?)?;
    m.add_function(wrap_pyfunction!(filter::ce_filter, m)?)?;
    m.add_function(wrap_pyfunction!(filter::robust_filter, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate, m)?)?;
    identify::register(m)?;
    m.add_function(wrap_pyfunction!(validate::validate, m)?)?;
    m.add_function(wrap_pyfunction!(forecast::forecast, m)?)?;
    // The Monte Carlo runner's building blocks; `kfsc.run` (Python) composes them.
    m.add_function(wrap_pyfunction!(run::_plan, m)?)?;
    m.add_function(wrap_pyfunction!(run::_run_unit, m)?)?;
    m.add_function(wrap_pyfunction!(run::_report, m)?)?;
    m.add_function(wrap_pyfunction!(run::_run_local, m)?)?;
    m.add_function(wrap_pyfunction!(run::_input_hash, m)?)?;
    // The core's time alone on a call's arguments, for the overhead in benches/peers.
    m.add_function(wrap_pyfunction!(timing::_core_time, m)?)?;
    Ok(())
}
