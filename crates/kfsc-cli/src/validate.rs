//! `kfsc validate FILTER.json Y.csv [--lags L] [--horizon k] [--skip s] [--json] [-o DIR]`:
//! the filter on held-out data. Whiteness of the normalised innovations (autocorrelations with
//! the 99% band, the Ljung-Box / Hosking portmanteau test), NIS against its chi-square
//! expectation, fit percent of the one-step and k-step predictions
//! ([`mod@kfsc_core::validate`]). A summary goes to stdout (`--json`: the JSON instead); `-o DIR`
//! writes `validation.json`, `innovations_acf.svg` and `prediction.svg` there. Missing
//! values (empty cells, NaN) are allowed in the data.
//!
//! A filter on a model with measured inputs needs `--inputs U.csv` (a row per row of the
//! data, complete): the predictions then use them, the means recorded by
//! `kfsc identify --detrend mean` are removed from both files first, and the report adds the
//! cross-correlation of the normalised innovations with the inputs at lags `0 .. L` with its
//! 99% band (`input_cross_correlation` in the JSON).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use clap::Args;
use faer::Mat;
use kfsc_core::validate::{report::to_json, validate_with_inputs, ValidateOptions, Validation};
use kfsc_core::{InnovationsModel, Predictor};

use crate::args::KindArg;
use crate::error::{CliError, CliResult};
use crate::files::{json_text, read_csv, read_csv_allow_missing, read_filters, write_output};
use crate::plot_validate::{fig_acf, fig_prediction};

/// `kfsc validate`.
#[derive(Debug, Args)]
pub struct ValidateArgs {
    /// Filter JSON written by `kfsc design` (with several filters, the first unless --kind).
    pub filter: PathBuf,
    /// Held-out data CSV, one row per time step (an empty cell or NaN: not observed).
    pub data: PathBuf,
    /// With a file of several filters: which one.
    #[arg(long, value_enum)]
    pub kind: Option<KindArg>,
    /// Measured inputs CSV (a row per row of the data), for a filter on a model with inputs.
    #[arg(long)]
    pub inputs: Option<PathBuf>,
    /// Lags L of the autocorrelations and the portmanteau test.
    #[arg(long, default_value_t = 20)]
    pub lags: usize,
    /// Horizon k of the k-step prediction's fit.
    #[arg(long, default_value_t = 5)]
    pub horizon: usize,
    /// Leading steps left out of every statistic (the filter's start from x~_0 = 0).
    #[arg(long, default_value_t = 0)]
    pub skip: usize,
    /// Print the JSON on stdout instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// Folder for validation.json and the figures (created if needed).
    #[arg(short = 'o', long = "out")]
    pub out: Option<PathBuf>,
}

/// `(y_mean, u_mean)` recorded by identification with inputs (`None` without).
pub type Means = Option<(Vec<f64>, Vec<f64>)>;

/// The model and predictor of the filter chosen from a filter file, with the means the
/// model records.
pub fn load_filter_with_means(path: &Path, kind: Option<KindArg>) -> CliResult<(InnovationsModel, Predictor, Means)> {
    let origin = path.display().to_string();
    let file = read_filters(path)?;
    let filters = file.filters();
    let doc = match kind {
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
    let means = doc.model().inputs.as_ref().map(|r| (r.y_mean.clone(), r.u_mean.clone()));
    Ok((doc.model().to_model(&origin)?, doc.predictor(&origin)?, means))
}

/// Reads data with missing values allowed and checks its width against the filter.
pub fn load_data(path: &Path, outputs: usize, filter: &Path) -> CliResult<faer::Mat<f64>> {
    let y = read_csv_allow_missing(path)?;
    if y.ncols() != outputs {
        return Err(CliError::input(format!(
            "{}: {} columns, but the filter in {} has {outputs} outputs",
            path.display(),
            y.ncols(),
            filter.display()
        )));
    }
    Ok(y)
}

/// The inputs of `--inputs` checked against the model (of the filter file `filter`) and the
/// data (`rows` rows of the file `data`); `T x 0` without.
pub fn load_inputs(
    path: Option<&Path>,
    model: &InnovationsModel,
    rows: usize,
    filter: &Path,
    data: &Path,
) -> CliResult<Mat<f64>> {
    let mu = model.inputs();
    match (path, mu) {
        (None, 0) => Ok(Mat::zeros(rows, 0)),
        (None, _) => Err(CliError::input(format!(
            "{}: the filter's model has {mu} measured inputs; pass them with --inputs u.csv",
            filter.display()
        ))),
        (Some(p), 0) => Err(CliError::input(format!(
            "--inputs {}: the filter in {} was designed on a model without inputs",
            p.display(),
            filter.display()
        ))),
        (Some(p), _) => {
            let u = read_csv(p)?;
            if u.ncols() != mu || u.nrows() != rows {
                return Err(CliError::input(format!(
                    "{}: {} x {}, expected {rows} x {mu} (a row per row of {}, m_u = {mu} columns)",
                    p.display(),
                    u.nrows(),
                    u.ncols(),
                    data.display()
                )));
            }
            Ok(u)
        }
    }
}

pub fn run(args: &ValidateArgs) -> CliResult<()> {
    let (model, predictor, means) = load_filter_with_means(&args.filter, args.kind)?;
    let y = load_data(&args.data, model.m(), &args.filter)?;
    let u = load_inputs(args.inputs.as_deref(), &model, y.nrows(), &args.filter, &args.data)?;
    let opts = ValidateOptions { lags: args.lags, horizon: args.horizon, skip: args.skip };
    // Centred as `kfsc filter` does; the innovations and fit percent do not change under a
    // common shift of y and y^, so the figures below use the centred data too.
    let (y, u) = match (&means, model.inputs()) {
        (Some((ym, um)), mu) if mu > 0 => (
            Mat::from_fn(y.nrows(), y.ncols(), |k, j| y[(k, j)] - ym[j]),
            Mat::from_fn(u.nrows(), mu, |k, j| u[(k, j)] - um[j]),
        ),
        _ => (y, u),
    };
    let v = validate_with_inputs(&model, &predictor, y.as_ref(), u.as_ref(), &opts)
        .map_err(|e| CliError::core(args.data.display(), e))?;
    let doc = json_text(&to_json(&v));
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).map_err(|e| CliError::input(format!("{}: cannot create: {e}", dir.display())))?;
        write_output(Some(&dir.join("validation.json")), &doc)?;
        fig_acf(&dir.join("innovations_acf.svg"), &v)?;
        fig_prediction(&dir.join("prediction.svg"), y.as_ref(), &v)?;
    }
    if args.json {
        write_output(None, &doc)
    } else {
        write_output(None, &summary(&v))
    }
}

fn list(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.2}")).collect::<Vec<_>>().join(", ")
}

fn summary(v: &Validation) -> String {
    let mut s = String::new();
    let lb = &v.ljung_box;
    let _ = writeln!(
        s,
        "rows used: {} of {} (skip {})\n\
         portmanteau ({}): Q = {:.3}, dof = {}, p = {:.4}{}\n\
         autocorrelation: {:.1}% of lags 1..{} outside the 99% band +-{:.4} (1% expected)\n\
         NIS: mean {:.4} (expected {}), {:.2}% outside the central 99% interval (1% expected)\n\
         fit percent, one-step: [{}]\n\
         fit percent, {}-step: [{}]{}",
        v.steps.len(),
        v.samples,
        v.skip,
        if v.innovation_covariance.nrows() == 1 { "Ljung-Box" } else { "Hosking" },
        lb.statistic,
        lb.dof,
        lb.p_value,
        if lb.p_value < 0.01 { "  (innovations not white at 1%)" } else { "" },
        100.0 * v.fraction_outside_band,
        lb.lags,
        v.band_99,
        v.nis.mean,
        v.nis.expected,
        100.0 * v.nis.fraction_outside_99,
        list(&v.fit_percent.one_step),
        v.fit_percent.horizon,
        list(&v.fit_percent.k_step),
        v.input_cross_correlation.as_ref().map_or(String::new(), |x| format!(
            "\ninput cross-correlation: {:.1}% of lags 0..{} outside the 99% band +-{:.4} (1% expected)",
            100.0 * x.fraction_outside_band,
            x.lags,
            x.band_99
        )),
    );
    s
}
