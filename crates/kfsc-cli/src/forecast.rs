//! `kfsc forecast FILTER.json Y.csv --steps h [-o FILE.csv] [--figure FILE.svg]`: the
//! `h`-step forecast after the data, with the model's error covariance
//! ([`kfsc_core::forecast()`]). The CSV has one row per step:
//! `step, mean_j, std_j, lower1_j, upper1_j, lower2_j, upper2_j` for each output `j`
//! (mean -+ one and two standard deviations).
//!
//! A filter on a model with measured inputs needs `--inputs U.csv` (a row per row of the
//! data) and `--future-inputs F.csv` (a row per forecast step; `h` is its row count, and
//! `--steps`, if given, must agree): [`kfsc_core::forecast_with_inputs`]. The means recorded
//! by `kfsc identify --detrend mean` are removed from the data and both input files and
//! `y_mean` is added to the forecast, as `kfsc filter` does.

use std::fmt::Write as _;
use std::path::PathBuf;

use clap::Args;
use kfsc_core::{forecast, forecast_with_inputs};

use crate::args::KindArg;
use crate::error::{CliError, CliResult};
use crate::files::{read_csv, write_output};
use crate::filter::centred;
use crate::plot_validate::fig_forecast;
use crate::validate::{load_data, load_filter_with_means, load_inputs};

/// `kfsc forecast`.
#[derive(Debug, Args)]
pub struct ForecastArgs {
    /// Filter JSON written by `kfsc design` (with several filters, the first unless --kind).
    pub filter: PathBuf,
    /// Data CSV up to the forecast's start, one row per time step (an empty cell or NaN: not observed).
    pub data: PathBuf,
    /// Steps h to forecast (with --future-inputs: its row count, the default).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Measured inputs CSV (a row per row of the data), for a filter on a model with inputs.
    #[arg(long)]
    pub inputs: Option<PathBuf>,
    /// The inputs over the forecast (a row per step, complete), with --inputs.
    #[arg(long)]
    pub future_inputs: Option<PathBuf>,
    /// With a file of several filters: which one.
    #[arg(long, value_enum)]
    pub kind: Option<KindArg>,
    /// Output CSV (stdout when absent).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Also draw the last data and the forecast with its bands here (SVG).
    #[arg(long)]
    pub figure: Option<PathBuf>,
}

pub fn run(args: &ForecastArgs) -> CliResult<()> {
    let (model, predictor, means) = load_filter_with_means(&args.filter, args.kind)?;
    let y = load_data(&args.data, model.m(), &args.filter)?;
    let mu = model.inputs();
    let fc = if mu == 0 {
        if let Some(p) = args.future_inputs.as_ref().or(args.inputs.as_ref()) {
            return Err(CliError::input(format!(
                "{}: the filter in {} was designed on a model without inputs",
                p.display(),
                args.filter.display()
            )));
        }
        let steps = args.steps.ok_or_else(|| CliError::input("--steps: required (the steps h to forecast)"))?;
        forecast(&model, &predictor, y.as_ref(), steps).map_err(|e| CliError::core("--steps / data", e))?
    } else {
        let u = load_inputs(args.inputs.as_deref(), &model, y.nrows(), &args.filter, &args.data)?;
        let path = args.future_inputs.as_ref().ok_or_else(|| {
            CliError::input(format!(
                "{}: the filter's model has {mu} measured inputs; a forecast needs the inputs over it: \
                 pass them with --future-inputs F.csv (a row per step)",
                args.filter.display()
            ))
        })?;
        let future = read_csv(path)?;
        if future.ncols() != mu || args.steps.is_some_and(|h| h != future.nrows()) {
            let rows = args.steps.map_or("h".to_string(), |h| h.to_string());
            return Err(CliError::input(format!(
                "{}: {} x {}, expected {rows} x {mu} (a row per forecast step, m_u = {mu} columns)",
                path.display(),
                future.nrows(),
                future.ncols()
            )));
        }
        let (y_mean, u_mean) = means.unwrap_or_else(|| (vec![0.0; model.m()], vec![0.0; mu]));
        let (yc, uc, fc) =
            (centred(y.as_ref(), &y_mean), centred(u.as_ref(), &u_mean), centred(future.as_ref(), &u_mean));
        let mut fc = forecast_with_inputs(&model, &predictor, yc.as_ref(), uc.as_ref(), fc.as_ref())
            .map_err(|e| CliError::core(format!("{}, {}", args.data.display(), path.display()), e))?;
        fc.add_mean(&y_mean);
        fc
    };
    let m = model.m();
    let mut text = String::from("step");
    for j in 0..m {
        let _ = write!(text, ",mean_{j},std_{j},lower1_{j},upper1_{j},lower2_{j},upper2_{j}");
    }
    text.push('\n');
    for i in 0..fc.mean.nrows() {
        let _ = write!(text, "{}", i + 1);
        for j in 0..m {
            let (mu, sd) = (fc.mean[(i, j)], fc.std[(i, j)]);
            let _ = write!(text, ",{mu},{sd},{},{},{},{}", mu - sd, mu + sd, mu - 2.0 * sd, mu + 2.0 * sd);
        }
        text.push('\n');
    }
    if let Some(path) = &args.figure {
        fig_forecast(path, y.as_ref(), &fc)?;
    }
    write_output(args.output.as_ref(), &text)
}
