//! `kfsc evaluate SPEC FILTER`: exact `J_state` and `J_output` of each filter in the file
//! against the spec's true system. The filter's basis is aligned with the true one by
//! `S = O_f^+ O^_f` (28) when its model carries `O^_f`; a model marked `basis = "true"` uses
//! `S = I`; otherwise `S = O_f^+ O_f(A^, C^)` from the model's own matrices, and the output
//! says so in `basis`.

use kfsc_core::evaluate::{alignment, evaluate, Basis};
use kfsc_core::{Evaluation, InnovationsModel};
use serde_json::{json, Value};

use crate::args::EvaluateArgs;
use crate::error::{CliError, CliResult};
use crate::files::{json_text, number, read_filters, read_system, write_output, FilterDoc};

pub fn run(args: &EvaluateArgs) -> CliResult<()> {
    let (_, _, truth) = read_system(&args.spec)?;
    let origin = args.filter.display().to_string();
    let file = read_filters(&args.filter)?;
    let results =
        file.filters().into_iter().map(|f| evaluate_one(&truth, f, &origin)).collect::<CliResult<Vec<_>>>()?;
    let out = if results.len() == 1 {
        results.into_iter().next().unwrap_or(Value::Null)
    } else {
        json!({ "results": results })
    };
    write_output(args.output.as_ref(), &json_text(&out))
}

fn evaluate_one(truth: &InnovationsModel, doc: &FilterDoc, origin: &str) -> CliResult<Value> {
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
    let Evaluation { j_state, j_output, stable, .. } = evaluate(truth, &predictor, s.as_ref()).map_err(core)?;
    Ok(json!({
        "kind": doc.kind(),
        "j_state": number(j_state),
        "j_output": number(j_output),
        "stable": stable,
        "basis": basis,
    }))
}
