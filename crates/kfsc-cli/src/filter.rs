//! `kfsc filter FILTER DATA [--inputs U]`: runs a filter over data and writes the one-step
//! output predictions `y^_k` (one CSV row per time step).
//!
//! A filter designed on a model with inputs needs `--inputs` (a row per row of DATA). When the
//! model records means (`inputs.y_mean`, `inputs.u_mean`, from `kfsc identify --detrend mean`),
//! they are applied here: the filter runs on `y - y_mean`, `u - u_mean` and `y_mean` is added
//! to its predictions, so the predictions are in the units of the data.
//!
//! Missing outputs (an empty cell or NaN in DATA) are "not observed": the filter skips the
//! measurement update for them ([`kfsc_core::filter_missing`]), and every row still gets a
//! finite prediction. Infinity is an error, and so is any missing or non-finite input.

use faer::{Mat, MatRef};
use kfsc_core::InnovationsModel;

use crate::args::FilterArgs;
use crate::error::{CliError, CliResult};
use crate::files::{read_csv, read_csv_allow_missing, write_csv};
use kfsc_core::filter_missing::{predict_outputs_missing_with_inputs, predict_states_missing};

/// The input taps `Gamma_t = Phi_w,t B + Phi_v,t D` of a FIR filter on a model with inputs
/// (empty without inputs); `phi_w` must hold one `n x n` matrix per `Phi_v,t`.
pub fn input_taps(
    model: &InnovationsModel,
    phi_w: &[Vec<Vec<f64>>],
    phi_v: &[Mat<f64>],
    origin: &str,
) -> CliResult<Vec<Mat<f64>>> {
    if model.inputs() == 0 {
        return Ok(Vec::new());
    }
    if phi_w.len() != phi_v.len() {
        return Err(CliError::input(format!(
            "{origin}: `phi_w` has {} entries and `phi_v` {}; the input taps need both",
            phi_w.len(),
            phi_v.len()
        )));
    }
    let phi_w = phi_w
        .iter()
        .map(|rows| {
            let w = kfsc_core::linalg::mat_from_rows("phi_w", rows).map_err(|e| CliError::core(origin, e))?;
            if w.nrows() != model.n() || w.ncols() != model.n() {
                return Err(CliError::input(format!("{origin}: `phi_w` entries must be n x n = {0} x {0}", model.n())));
            }
            Ok(w)
        })
        .collect::<CliResult<Vec<_>>>()?;
    Ok(kfsc_core::sls::fir_input_taps(&phi_w, phi_v, model.b(), model.d()))
}

pub fn run(args: &FilterArgs) -> CliResult<()> {
    let origin = args.filter.display().to_string();
    let (model, predictor, means) = crate::validate::load_filter_with_means(&args.filter, args.kind)?;
    let y = read_csv_allow_missing(&args.data)?;
    if y.ncols() != predictor.outputs() {
        return Err(CliError::input(format!(
            "{}: {} columns, but the filter in {origin} has {} outputs",
            args.data.display(),
            y.ncols(),
            predictor.outputs()
        )));
    }
    let data_err = |e| CliError::core(args.data.display(), e);
    let y_hat = match (&args.inputs, predictor.inputs()) {
        (None, 0) => {
            predict_states_missing(&model, &predictor, y.as_ref()).map_err(data_err)? * predictor.c().transpose()
        }
        (None, mu) => {
            return Err(CliError::input(format!(
                "{origin}: the filter's model has {mu} measured inputs; pass them with --inputs u.csv"
            )))
        }
        (Some(path), 0) => {
            return Err(CliError::input(format!(
                "--inputs {}: the filter in {origin} was designed on a model without inputs",
                path.display()
            )))
        }
        (Some(path), mu) => {
            let u = read_csv(path)?;
            if u.ncols() != mu || u.nrows() != y.nrows() {
                return Err(CliError::input(format!(
                    "{}: {} x {}, expected {} x {mu} (a row per row of {}, m_u = {mu} columns)",
                    path.display(),
                    u.nrows(),
                    u.ncols(),
                    y.nrows(),
                    args.data.display()
                )));
            }
            let (y_mean, u_mean) = means.unwrap_or_else(|| (vec![0.0; y.ncols()], vec![0.0; mu]));
            let yc = centred(y.as_ref(), &y_mean);
            let uc = centred(u.as_ref(), &u_mean);
            let pred = predict_outputs_missing_with_inputs(&model, &predictor, yc.as_ref(), uc.as_ref())
                .map_err(|e| CliError::core(format!("{}, {}", args.data.display(), path.display()), e))?;
            Mat::from_fn(pred.nrows(), pred.ncols(), |k, j| pred[(k, j)] + y_mean[j])
        }
    };
    write_csv(args.output.as_ref(), y_hat.as_ref())
}

/// `x` less its column means `mean` (a row per time step).
pub fn centred(x: MatRef<'_, f64>, mean: &[f64]) -> Mat<f64> {
    Mat::from_fn(x.nrows(), x.ncols(), |k, j| x[(k, j)] - mean[j])
}
