//! `kfsc inspect SPEC`: the innovations-form model of a spec, with its key numbers.

use kfsc_core::linalg::mat_to_rows;
use kfsc_core::SystemModel;
use serde_json::json;

use crate::args::InspectArgs;
use crate::error::{CliError, CliResult};
use crate::files::{json_text, read_system, write_output};

pub fn run(args: &InspectArgs) -> CliResult<()> {
    let (_, model, inn) = read_system(&args.spec)?;
    let origin = args.spec.display().to_string();
    let core = |e| CliError::core(&origin, e);
    let doc = json!({
        "form": match model { SystemModel::Innovations(_) => "innovations", SystemModel::Noise(_) => "noise (converted through the Riccati equation)" },
        "n": inn.n(),
        "m": inn.m(),
        "A": mat_to_rows(inn.a()),
        "C": mat_to_rows(inn.c()),
        "K": mat_to_rows(inn.k()),
        "R": mat_to_rows(inn.r()),
        "rho_A": inn.rho_a().map_err(core)?,
        "rho_A_minus_KC": inn.rho_closed_loop().map_err(core)?,
        "observable": inn.is_observable().map_err(core)?,
    });
    write_output(args.output.as_ref(), &json_text(&doc))
}
