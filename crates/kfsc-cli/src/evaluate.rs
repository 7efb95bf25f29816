//! `kfsc evaluate SPEC FILTER`: exact `J_state` and `J_output` of each filter in the file
//! against the spec's true system. The filter's basis is aligned with the true one by
//! `S = O_f^+ O^_f` (28) when its model carries `O^_f`; a model marked `basis = "true"` uses
//! `S = I`; otherwise `S = O_f^+ O_f(A^, C^)` from the model's own matrices, and the output
//! says so in `basis`.
//!
//! A system with inputs (`[system] B`) is evaluated with its `[input]` table: a white input
//! gives the exact `J` ([`kfsc_core::evaluate::evaluate_with_inputs`]), a PRBS the exact `J`
//! of the stationary (random-phase) PRBS ([`kfsc_core::evaluate::evaluate_with_prbs`]), a
//! file input the exact `J` of that fixed signal (the noise part plus the mean square
//! noise-free error over the file from rest, [`kfsc_core::evaluate::evaluate_with_input_signal`],
//! as `kfsc run` defines it); `--empirical`, an empirical `J` on one simulated run of
//! `--samples` steps (`--seed`). `input` in the output says which input and route,
//! `evaluation` is `"exact"` or `"empirical"`, `method` how the noise part was computed.

use kfsc_core::evaluate::{
    alignment, evaluate, evaluate_empirical_with_inputs, evaluate_with_input_signal, evaluate_with_inputs,
    evaluate_with_prbs, Basis, Prbs,
};
use kfsc_core::linalg::mat_from_rows;
use kfsc_core::spec::{InputSpec, Spec};
use kfsc_core::{Evaluation, InnovationsModel};
use serde_json::{json, Value};
use std::path::Path;

use crate::args::EvaluateArgs;
use crate::error::{CliError, CliResult};
use crate::files::{json_text, number, read_filters, read_system, write_output, FilterDoc};

pub fn run(args: &EvaluateArgs) -> CliResult<()> {
    let (mut spec, _, truth) = read_system(&args.spec)?;
    let spec_origin = args.spec.display().to_string();
    crate::simulate::attach_input_file(&mut spec, args.spec.parent().unwrap_or(Path::new(".")), &spec_origin)?;
    let origin = args.filter.display().to_string();
    let file = read_filters(&args.filter)?;
    let results = file
        .filters()
        .into_iter()
        .map(|f| evaluate_one(&truth, &spec, f, &origin, args))
        .collect::<CliResult<Vec<_>>>()?;
    let out = if results.len() == 1 {
        results.into_iter().next().unwrap_or(Value::Null)
    } else {
        json!({ "results": results })
    };
    write_output(args.output.as_ref(), &json_text(&out))
}

fn evaluate_one(
    truth: &InnovationsModel,
    spec: &Spec,
    doc: &FilterDoc,
    origin: &str,
    args: &EvaluateArgs,
) -> CliResult<Value> {
    let predictor = doc.predictor(origin)?;
    let model_doc = doc.model();
    let model = model_doc.to_model(origin)?;
    if model.m() != truth.m() {
        return Err(CliError::input(format!(
            "{origin}: the filter has {} outputs, the true system {}",
            model.m(),
            truth.m()
        )));
    }
    let core = |e| CliError::core(origin, e);
    let true_basis = match model_doc.basis.as_deref() {
        None => false,
        Some("true") => true,
        Some(other) => {
            return Err(CliError::input(format!("{origin}: basis = {other:?}; the only value allowed is \"true\"")))
        }
    };
    let observability = model_doc.observability(origin)?;
    let (s, basis) = alignment(truth, &model, observability.as_ref().map(|o| o.as_ref()), true_basis, model_doc.future)
        .map_err(core)?;
    let basis = match basis {
        Basis::Model => "model (no O^_f in the file)",
        other => other.name(),
    };
    let result = |e: Evaluation| {
        json!({
            "kind": doc.kind(),
            "j_state": number(e.j_state),
            "j_output": number(e.j_output),
            "stable": e.stable,
            "basis": basis,
            "method": e.method.name(),
        })
    };
    if truth.inputs() == 0 {
        return Ok(result(evaluate(truth, &predictor, s.as_ref()).map_err(core)?));
    }
    let spec_origin = args.spec.display().to_string();
    let (evaluation, input) = match &spec.input {
        Some(InputSpec::White { covariance }) if !args.empirical => {
            let cov = mat_from_rows("input.covariance", covariance).map_err(|e| CliError::core(&spec_origin, e))?;
            (evaluate_with_inputs(truth, &predictor, s.as_ref(), cov.as_ref()).map_err(core)?, "white (exact)")
        }
        Some(table @ InputSpec::Prbs { amplitude, period, .. }) if !args.empirical => {
            // The table's own checks (amplitude, period, columns), errors naming input.*.
            table.generate(1, truth.inputs(), 0).map_err(|e| CliError::core(&spec_origin, e))?;
            let prbs = Prbs { amplitude: *amplitude, period: *period };
            (evaluate_with_prbs(truth, &predictor, s.as_ref(), &prbs).map_err(core)?, "prbs (exact, stationary)")
        }
        Some(InputSpec::File { signal: Some(u), .. }) if !args.empirical => (
            evaluate_with_input_signal(truth, &predictor, s.as_ref(), (**u).as_ref()).map_err(core)?,
            "file (exact, fixed signal)",
        ),
        _ => {
            let u = crate::simulate::input_for(spec, truth.inputs(), args.samples, args.seed, &spec_origin)?;
            let burn_in = (args.samples / 100).max(1).min(args.samples.saturating_sub(1));
            let e = evaluate_empirical_with_inputs(truth, &predictor, s.as_ref(), u.as_ref(), burn_in, args.seed)
                .map_err(core)?;
            (e, "empirical (one simulated run)")
        }
    };
    let mut out = result(evaluation);
    out["input"] = json!(input);
    out["evaluation"] = json!(if input.starts_with("empirical") { "empirical" } else { "exact" });
    Ok(out)
}
