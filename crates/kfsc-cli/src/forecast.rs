//! `kfsc forecast FILTER.json Y.csv --steps h [-o FILE.csv] [--figure FILE.svg]`: the
//! `h`-step forecast after the data, with the model's error covariance
//! ([`kfsc_core::forecast()`]). The CSV has one row per step:
//! `step, mean_j, std_j, lower1_j, upper1_j, lower2_j, upper2_j` for each output `j`
//! (mean -+ one and two standard deviations).

use std::fmt::Write as _;
use std::path::PathBuf;

use clap::Args;
use kfsc_core::forecast;

use crate::args::KindArg;
use crate::error::{CliError, CliResult};
use crate::files::write_output;
use crate::plot_validate::fig_forecast;
use crate::validate::{load_data, load_filter};

/// `kfsc forecast`.
#[derive(Debug, Args)]
pub struct ForecastArgs {
    /// Filter JSON written by `kfsc design` (with several filters, the first unless --kind).
    pub filter: PathBuf,
    /// Data CSV up to the forecast's start, one row per time step (an empty cell or NaN: not observed).
    pub data: PathBuf,
    /// Steps h to forecast.
    #[arg(long)]
    pub steps: usize,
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
    let (model, predictor) = load_filter(&args.filter, args.kind)?;
    let y = load_data(&args.data, model.m(), &args.filter)?;
    let fc = forecast(&model, &predictor, y.as_ref(), args.steps).map_err(|e| CliError::core("--steps / data", e))?;
    let m = model.m();
    let mut text = String::from("step");
    for j in 0..m {
        let _ = write!(text, ",mean_{j},std_{j},lower1_{j},upper1_{j},lower2_{j},upper2_{j}");
    }
    text.push('\n');
    for i in 0..args.steps {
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
