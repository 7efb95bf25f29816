//! `kfsc run` on a recording (`[data]` or `--data`), when there is no true system.
//!
//! The mean is estimated on the training part (the first `train_fraction` of the record)
//! and removed; the model is identified on the training part; both filters run over the
//! whole record, so that their start-up transients fall in the training part; the one-step
//! output prediction error `mean (y - y^)^2` is reported on the held-out rest, per output
//! and in total, for the CE filter, the robust filter and the naive baseline that predicts
//! the training mean, beside `trace(R^)`, what an exact model would leave.

use std::fmt::Write as _;
use std::path::Path;

use faer::{Mat, MatRef};
use kfsc_core::budget;
use kfsc_core::filter::{design_ce, design_robust, Predictor};
use kfsc_core::{identify, Order};
use serde_json::json;

use crate::error::{CliError, CliResult};
use crate::files::{json_text, read_csv, write_output};
use crate::run::Loaded;

/// Mean squared error per column over rows `from..`.
fn mse(y: MatRef<'_, f64>, y_hat: MatRef<'_, f64>, from: usize) -> Vec<f64> {
    let count = (y.nrows() - from) as f64;
    (0..y.ncols())
        .map(|j| (from..y.nrows()).map(|k| (y[(k, j)] - y_hat[(k, j)]).powi(2)).sum::<f64>() / count)
        .collect()
}

/// A recording read and checked, with the run's options: everything `kfsc run` checks
/// before it writes anything (and all that `kfsc check` does).
pub struct DataRun {
    /// The recording.
    pub y: Mat<f64>,
    /// Rows used for identification.
    pub train: usize,
    path: std::path::PathBuf,
    spec: kfsc_core::spec::Spec,
    options: kfsc_core::IdentifyOptions,
}

/// Reads the recording of a `[data]` spec and checks the split, the options and the memory
/// budget of identification and of problem (7).
pub fn prepare(loaded: &Loaded) -> CliResult<DataRun> {
    let spec = &loaded.spec;
    let data = spec.data.as_ref().ok_or_else(|| CliError::input("missing [data]"))?;
    let path = loaded.base.join(&data.path);
    let origin = path.display().to_string();
    let core = |e| CliError::core(&origin, e);
    let options = spec.identification.to_options(None).map_err(|e| CliError::core("[identification]", e))?;
    spec.robust.to_options().map_err(|e| CliError::core("[robust]", e))?;
    let y = read_csv(&path)?;
    let (t, m) = (y.nrows(), y.ncols());
    let train = ((t as f64) * data.train_fraction).floor() as usize;
    if train < 2 || train >= t {
        return Err(CliError::input(format!(
            "{}: {t} rows leave {train} for training and {} held out with train_fraction = {}; both must be non-empty",
            path.display(),
            t.saturating_sub(train),
            data.train_fraction
        )));
    }
    let (p, f) = (options.past, options.future);
    budget::check_identification(m, p, f, "identification.past / identification.future").map_err(core)?;
    let n = match options.order {
        Order::Fixed(n) => n,
        Order::Auto => m * p.min(f.saturating_sub(1)).max(1),
    };
    budget::check_sls(n, m, spec.robust.horizon, "robust.horizon").map_err(core)?;
    Ok(DataRun { y, train, path, spec: spec.clone(), options })
}

/// Identifies, designs both filters and scores them on the held-out part; writes
/// `report.json` and `predictions.csv` to `out`.
pub fn run(prepared: &DataRun, out: &Path) -> CliResult<()> {
    let DataRun { y, train, path, spec, options } = prepared;
    let (y, train) = (y, *train);
    let data = spec.data.as_ref().ok_or_else(|| CliError::input("missing [data]"))?;
    let (t, m) = (y.nrows(), y.ncols());
    let origin = path.display().to_string();
    let core = |e| CliError::core(&origin, e);
    let mean: Vec<f64> = (0..m).map(|j| (0..train).map(|k| y[(k, j)]).sum::<f64>() / train as f64).collect();
    let centred = Mat::from_fn(t, m, |k, j| y[(k, j)] - mean[j]);
    let id = identify(&[centred.as_ref().subrows(0, train)], options).map_err(core)?;
    let ce = design_ce(&id.model).map_err(core)?;
    let (mut robust_options, auto) = spec.robust.to_options().map_err(core)?;
    if auto {
        robust_options.regularization =
            kfsc_core::bounds::auto_regularization(&id.model, &robust_options).map_err(core)?.value;
    }
    let robust = design_robust(&id.model, &robust_options).map_err(core)?;
    let with_mean = |p: Mat<f64>| Mat::from_fn(t, m, |k, j| p[(k, j)] + mean[j]);
    let y_ce = with_mean(Predictor::Static(ce.predictor.clone()).predict_outputs(centred.as_ref()).map_err(core)?);
    let y_rob = with_mean(robust.predictor.predict_outputs(centred.as_ref()).map_err(core)?);
    let baseline = Mat::from_fn(t, m, |_, j| mean[j]);
    let err = |p: &Mat<f64>| {
        let per = mse(y.as_ref(), p.as_ref(), train);
        json!({ "per_output": per, "total": per.iter().sum::<f64>() })
    };
    let trace_r: f64 = (0..m).map(|i| id.model.r()[(i, i)]).sum();
    let doc = json!({
        "mode": "data",
        "data": data.path,
        "samples": t,
        "train": train,
        "held_out": t - train,
        "mean": mean,
        "order": id.model.n(),
        "past": id.past,
        "future": id.future,
        "weighting": id.weighting.to_string(),
        "rho_A_minus_KC": id.model.rho_closed_loop().map_err(core)?,
        "ce": { "rho_closed_loop": ce.rho_closed_loop, "used_riccati": ce.used_riccati, "mse": err(&y_ce) },
        "robust": {
            "c_min": robust.c_min,
            "regularization": robust_options.regularization,
            "policy_applied": kfsc_core::experiment::policy_name(&robust.policy_applied),
            "mse": err(&y_rob),
        },
        "baseline_mean": { "mse": err(&baseline) },
        "trace_R_hat": trace_r,
    });
    write_output(Some(&out.join("report.json")), &json_text(&doc))?;
    let mut csv = String::from("k");
    for who in ["ce", "robust"] {
        for j in 0..m {
            let _ = write!(csv, ",{who}_y{j}");
        }
    }
    csv.push('\n');
    for k in train..t {
        let _ = write!(csv, "{k}");
        for p in [&y_ce, &y_rob] {
            for j in 0..m {
                let _ = write!(csv, ",{}", p[(k, j)]);
            }
        }
        csv.push('\n');
    }
    write_output(Some(&out.join("predictions.csv")), &csv)?;
    crate::outdir::settle(out)?;
    let total = |v: &serde_json::Value| v["mse"]["total"].as_f64().unwrap_or(f64::NAN);
    println!(
        "kfsc run on {}: {t} samples, identified on the first {train}, scored on the last {}",
        data.path,
        t - train
    );
    println!(
        "  model order {}, rho(A^ - K^ C^) = {:.4}",
        id.model.n(),
        doc["rho_A_minus_KC"].as_f64().unwrap_or(f64::NAN)
    );
    println!("  held-out one-step mean squared prediction error (sum over outputs):");
    println!("    CE filter         {:.6}", total(&doc["ce"]));
    println!("    robust filter     {:.6}", total(&doc["robust"]));
    println!("    training mean     {:.6}", total(&doc["baseline_mean"]));
    println!("    trace(R^)         {trace_r:.6}  (what an exact model would leave)");
    println!("  wrote {}/{{report.json, predictions.csv, manifest.json}}", out.display());
    Ok(())
}
