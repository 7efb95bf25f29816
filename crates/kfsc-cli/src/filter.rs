//! `kfsc filter FILTER DATA`: runs a filter over data and writes the one-step output
//! predictions `y^_k` (one CSV row per time step).

use crate::args::{FilterArgs, KindArg};
use crate::error::{CliError, CliResult};
use crate::files::{read_csv, read_filters, write_csv};

pub fn run(args: &FilterArgs) -> CliResult<()> {
    let origin = args.filter.display().to_string();
    let file = read_filters(&args.filter)?;
    let filters = file.filters();
    let doc = match args.kind {
        None => filters[0],
        Some(kind) => {
            let want = match kind {
                KindArg::Ce => "ce",
                KindArg::Robust => "robust",
            };
            filters
                .iter()
                .copied()
                .find(|f| f.kind() == want)
                .ok_or_else(|| CliError::input(format!("{origin}: no filter of kind {want:?} in the file")))?
        }
    };
    let predictor = doc.predictor(&origin)?;
    let y = read_csv(&args.data)?;
    if y.ncols() != predictor.outputs() {
        return Err(CliError::input(format!(
            "{}: {} columns, but the filter in {origin} has {} outputs",
            args.data.display(),
            y.ncols(),
            predictor.outputs()
        )));
    }
    let y_hat = predictor.predict_outputs(y.as_ref()).map_err(|e| CliError::core(args.data.display(), e))?;
    write_csv(args.output.as_ref(), y_hat.as_ref())
}
