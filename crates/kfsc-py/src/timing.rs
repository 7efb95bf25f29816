//! `kfsc._kfsc._core_time`: the time of a core routine alone, measured in Rust on the
//! arguments of a Python call, so that a benchmark can subtract it from the time of the
//! call and report the binding's overhead (benches/peers/compare.py, issue 16).
//!
//! The arguments are converted once, as the public function converts them; then the same
//! core routine the public function calls runs `reps` times in a loop, with the GIL held
//! and nothing else in the loop, and the mean time per run is returned. What the public
//! function does beyond that (argument conversion, the result object, the GIL release) is
//! the overhead.

use std::hint::black_box;
use std::time::Instant;

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use kfsc_core::evaluate::alignment;
use kfsc_core::filter::{design_ce, design_robust};
use kfsc_core::sls::RobustOptions;
use kfsc_core::{IdentifyOptions, InnovationsModel};

use crate::convert::{count, matrix, trajectory_view, trajectory_views};
use crate::errors::to_py;
use crate::filter::PyFilter;
use crate::identify::PyIdentifiedModel;
use crate::model::{innovations_of, PyInnovationsModel};

/// Mean seconds per run of `f` over `reps` runs, after one checked run.
fn clock<T>(reps: usize, mut f: impl FnMut() -> kfsc_core::Result<T>) -> PyResult<f64> {
    black_box(f().map_err(to_py)?);
    let start = Instant::now();
    for _ in 0..reps {
        // An error cannot appear now that the first run passed: the inputs are the same.
        let _ = black_box(f());
    }
    Ok(start.elapsed().as_secs_f64() / reps as f64)
}

fn arg<'py>(args: &Bound<'py, PyTuple>, i: usize, routine: &str) -> PyResult<Bound<'py, PyAny>> {
    args.get_item(i).map_err(|_| PyValueError::new_err(format!("`{routine}` needs argument {i}")))
}

fn design_source(obj: &Bound<'_, PyAny>) -> PyResult<InnovationsModel> {
    if let Ok(id) = obj.cast::<PyIdentifiedModel>() {
        return Ok(id.get().inner.model.clone());
    }
    if let Ok(m) = obj.cast::<PyInnovationsModel>() {
        return Ok(m.get().inner.clone());
    }
    Err(PyTypeError::new_err("`model` must be an InnovationsModel or an IdentifiedModel"))
}

/// Seconds per run of the core routine behind `routine` on `args` (positional, as the
/// public function takes them), over `reps` runs.
///
/// `routine` is one of ``"dare"`` ``(A, C, Q, R, S)``, ``"evaluate"`` ``(true_model,
/// filter)`` (the alignment and ``J``), ``"identify"`` ``(y, order, past, future)`` (noise
/// route ``algorithm1``, no refinement, as the benches), ``"ce_filter"`` ``(model,)``,
/// ``"robust_filter"`` ``(model,)`` (default options), ``"predict"`` ``(filter, y)`` and
/// ``"simulate"`` ``(model, samples, seed)``.
#[pyfunction]
pub(crate) fn _core_time(routine: &str, args: &Bound<'_, PyTuple>, reps: usize) -> PyResult<f64> {
    let reps = reps.max(1);
    let a = |i| arg(args, i, routine);
    match routine {
        "dare" => {
            let (am, c) = (matrix("A", &a(0)?, "(n, n)")?, matrix("C", &a(1)?, "(m, n)")?);
            let (q, r) = (matrix("Q", &a(2)?, "(n, n)")?, matrix("R", &a(3)?, "(m, m)")?);
            let s = match args.get_item(4) {
                Ok(s) if !s.is_none() => Some(matrix("S", &s, "(n, m)")?),
                _ => None,
            };
            let s = s.as_ref().map(|s| s.as_ref());
            clock(reps, || kfsc_core::riccati::dare(am.as_ref(), c.as_ref(), q.as_ref(), r.as_ref(), s))
        }
        "evaluate" => {
            let truth = innovations_of("true_model", &a(0)?)?;
            let filter = a(1)?.extract::<PyRef<'_, PyFilter>>()?;
            let observability = filter.source.observability.as_ref().map(|o| o.as_ref());
            clock(reps, || {
                let (s, _) = alignment(&truth, &filter.source.model, observability, false, None)?;
                kfsc_core::evaluate(&truth, &filter.predictor, s.as_ref())
            })
        }
        "identify" => {
            let data = trajectory_views("y", &a(0)?)?;
            let views: Vec<_> = data.iter().map(|d| d.view()).collect();
            let options = IdentifyOptions {
                past: count("past", &a(2)?, 1)?,
                future: count("future", &a(3)?, 1)?,
                ..IdentifyOptions::paper(crate::convert::order(&a(1)?)?)
            };
            clock(reps, || kfsc_core::identify(&views, &options))
        }
        "ce_filter" => {
            let model = design_source(&a(0)?)?;
            clock(reps, || design_ce(&model))
        }
        "robust_filter" => {
            let model = design_source(&a(0)?)?;
            let options = RobustOptions::default();
            clock(reps, || design_robust(&model, &options))
        }
        "predict" => {
            let filter = a(0)?.extract::<PyRef<'_, PyFilter>>()?;
            let y = trajectory_view("y", &a(1)?)?;
            let y = y.view();
            clock(reps, || filter.predictor.predict_outputs(y))
        }
        "simulate" => {
            let model = a(0)?.cast::<PyInnovationsModel>()?.get().inner.clone();
            let (samples, seed) = (count("samples", &a(1)?, 0)?, crate::convert::seed(&a(2)?)?);
            clock(reps, || kfsc_core::simulate::simulate_innovations(&model, samples, seed, false))
        }
        other => Err(PyValueError::new_err(format!(
            "unknown routine {other:?}; expected dare, evaluate, identify, ce_filter, robust_filter, predict or simulate"
        ))),
    }
}
