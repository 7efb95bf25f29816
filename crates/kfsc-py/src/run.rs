//! The Monte Carlo runner (Sec. 6) for Python: thin wrappers over
//! `kfsc_core::experiment`'s plan, work units and report. The spec crosses as JSON text
//! (the Python side turns a TOML file or a dict into it), rows and reports come back as
//! JSON text, so that they are plain picklable data for any executor. The values of a
//! `kind = "file"` input cross beside it as an array (`signal`), read by the Python side.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use kfsc_core::experiment::{plan, report_for, run_trials, run_unit, TrialKey};
use kfsc_core::spec::Spec;
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

use crate::errors::{core_call, SpecError};

/// Parses and validates a spec given as JSON text, with the values of a `kind = "file"`
/// input (read by the Python side) attached; problems raise `SpecError`.
fn parse(spec_json: &str, signal: Option<&Bound<'_, PyAny>>) -> PyResult<Spec> {
    let invalid = |e: kfsc_core::Error| SpecError::new_err(format!("invalid spec: {e}"));
    let mut spec: Spec =
        serde_json::from_str(spec_json).map_err(|e| SpecError::new_err(format!("invalid spec: {e}")))?;
    spec.validate().map_err(invalid)?;
    if let (Some(signal), Some(input)) = (signal, spec.input.as_mut()) {
        input.attach_signal(crate::convert::trajectory("input signal", signal)?).map_err(invalid)?;
    }
    Ok(spec)
}

/// The hash of an input signal's values, as `[input] content_hash` records it.
#[pyfunction]
pub(crate) fn _input_hash(signal: &Bound<'_, PyAny>) -> PyResult<String> {
    let u = crate::convert::trajectory("input signal", signal)?;
    Ok(kfsc_core::spec::signal_hash(u.as_ref()))
}

fn to_json<T: serde::Serialize>(v: &T) -> PyResult<String> {
    serde_json::to_string(v).map_err(|e| PyRuntimeError::new_err(format!("cannot serialise: {e}")))
}

/// The run's work units as JSON (`kfsc_core::experiment::Plan`).
#[pyfunction]
#[pyo3(signature = (spec_json, signal=None))]
pub(crate) fn _plan(spec_json: &str, signal: Option<&Bound<'_, PyAny>>) -> PyResult<String> {
    let spec = parse(spec_json, signal)?;
    to_json(&plan(&spec).map_err(|e| SpecError::new_err(format!("invalid spec: {e}")))?)
}

/// The rows of work unit `index`, as a JSON array, computed without the GIL on the calling
/// thread: a pure function of the spec and the index.
#[pyfunction]
#[pyo3(signature = (spec_json, index, signal=None))]
pub(crate) fn _run_unit(
    py: Python<'_>,
    spec_json: &str,
    index: &Bound<'_, PyAny>,
    signal: Option<&Bound<'_, PyAny>>,
) -> PyResult<String> {
    let index = crate::convert::count("index", index, 0)?;
    let spec = parse(spec_json, signal)?;
    let rows = core_call(py, || run_unit(&spec, index))?;
    to_json(&rows)
}

/// The report of a set of rows (JSON array) under the spec, as JSON.
#[pyfunction]
pub(crate) fn _report(py: Python<'_>, spec_json: &str, rows_json: &str) -> PyResult<String> {
    let spec = parse(spec_json, None)?;
    let rows: Vec<kfsc_core::experiment::TrialRow> =
        serde_json::from_str(rows_json).map_err(|e| PyRuntimeError::new_err(format!("not trial rows: {e}")))?;
    let report = core_call(py, || report_for(&spec, &rows))?;
    to_json(&report)
}

/// Runs every trial of the spec on `threads` threads (0: all cores) and returns
/// `(report JSON, rows JSON)`. The work runs on a separate thread while this one waits
/// without the GIL and checks for signals, so `Ctrl-C` stops it (raising
/// `KeyboardInterrupt` once the trials in flight finish).
#[pyfunction]
#[pyo3(signature = (spec_json, threads, signal=None))]
pub(crate) fn _run_local(
    py: Python<'_>,
    spec_json: &str,
    threads: &Bound<'_, PyAny>,
    signal: Option<&Bound<'_, PyAny>>,
) -> PyResult<(String, String)> {
    let threads = crate::convert::count("threads", threads, 0)?;
    let spec = parse(spec_json, signal)?;
    let work = plan(&spec).map_err(|e| SpecError::new_err(format!("invalid spec: {e}")))?;
    let keys: Vec<TrialKey> = work.units.iter().flat_map(|u| u.trials().collect::<Vec<_>>()).collect();
    let cancel = Arc::new(AtomicBool::new(false));
    let handle = {
        let (spec, cancel) = (spec.clone(), Arc::clone(&cancel));
        std::thread::spawn(move || {
            let rows = run_trials(&spec, &work, &keys, threads, &cancel, &|_| {})?;
            let report = report_for(&spec, &rows)?;
            Ok::<_, kfsc_core::Error>((report, rows))
        })
    };
    while !handle.is_finished() {
        py.detach(|| std::thread::sleep(Duration::from_millis(20)));
        if let Err(interrupt) = py.check_signals() {
            cancel.store(true, Ordering::Relaxed);
            py.detach(|| {
                let _ = handle.join();
            });
            return Err(interrupt);
        }
    }
    let (report, rows) = handle
        .join()
        .map_err(|_| PyRuntimeError::new_err("internal error in kfsc-core (please report it): the run panicked"))?
        .map_err(crate::errors::to_py)?;
    Ok((to_json(&report)?, to_json(&rows)?))
}
