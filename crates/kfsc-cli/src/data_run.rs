//! `kfsc run` on a recording (`[data]` or `--data`), when there is no true system.
//!
//! The mean is estimated on the training part (the first `train_fraction` of the record)
//! and removed; the model is identified on the training part; both filters run over the
//! whole record, so that their start-up transients fall in the training part; the one-step
//! output prediction error `mean (y - y^)^2` is reported on the held-out rest, per output
//! and in total, for the CE filter, the robust filter and the naive baseline that predicts
//! the training mean, beside `trace(R^)`, what an exact model would leave.
//!
//! With a measured input (`data.inputs` or `data.input_columns`, read by [`record`]) the
//! model is `x+ = A x + B u + K e`, `y = C x + D u + e`, identified by
//! [`identify_with_inputs`] on the training part; `identification.detrend = "mean"` (the
//! default) removes the training means of `y` and `u` (and adds `y`'s back to the
//! predictions), `"none"` leaves both alone; `identification.feedthrough = false` fixes
//! `D = 0`. Both filters run over the whole record with the inputs
//! (`y^_k = C^ x~_k + D^ u_k`). The options identification with inputs refuses are refused
//! here before any work, by the check the Monte Carlo run uses
//! ([`kfsc_core::experiment::inputs::check_identification`]).

mod record;

use std::fmt::Write as _;
use std::path::Path;

use faer::{Mat, MatRef};
use kfsc_core::budget;
use kfsc_core::filter::{design_ce, design_robust, Predictor};
use kfsc_core::identify::{identify_with_inputs, Detrend, InputOptions};
use kfsc_core::linalg::mat_to_rows;
use kfsc_core::{identify, Order};
use serde_json::json;

use crate::error::{CliError, CliResult};
use crate::files::{json_text, write_output};
use crate::filter::centred;
use crate::run::Loaded;
use record::InputSource;

/// Mean squared error per column over rows `from..`.
fn mse(y: MatRef<'_, f64>, y_hat: MatRef<'_, f64>, from: usize) -> Vec<f64> {
    let count = (y.nrows() - from) as f64;
    (0..y.ncols())
        .map(|j| (from..y.nrows()).map(|k| (y[(k, j)] - y_hat[(k, j)]).powi(2)).sum::<f64>() / count)
        .collect()
}

/// The mean of each column over the first `rows` rows.
fn column_means(x: MatRef<'_, f64>, rows: usize) -> Vec<f64> {
    (0..x.ncols()).map(|j| (0..rows).map(|k| x[(k, j)]).sum::<f64>() / rows as f64).collect()
}

/// The measured input of a recording, with the options it is identified with.
pub struct RecordedInput {
    /// `u` (`T x m_u`).
    pub u: Mat<f64>,
    source: InputSource,
    options: InputOptions,
}

/// A recording read and checked, with the run's options: everything `kfsc run` checks
/// before it writes anything (and all that `kfsc check` does).
pub struct DataRun {
    /// The recording.
    pub y: Mat<f64>,
    /// The measured input, if any.
    pub input: Option<RecordedInput>,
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
    let options = spec.identification.to_options(None).map_err(|e| CliError::core("[identification]", e))?;
    let input_options = spec
        .identification
        .input_options(Detrend::Mean, data.has_inputs(), "[data] without data.inputs or data.input_columns")
        .map_err(|e| CliError::core("[identification]", e))?;
    if data.has_inputs() {
        kfsc_core::experiment::inputs::check_identification(&options)
            .map_err(|e| CliError::core("[identification]", e))?;
    }
    spec.robust.to_options().map_err(|e| CliError::core("[robust]", e))?;
    let record::Recording { y, u, path } = record::read(data, &loaded.base)?;
    let input = u.map(|(u, source)| RecordedInput { u, source, options: input_options });
    let (t, m) = (y.nrows(), y.ncols());
    let mu = input.as_ref().map_or(0, |i| i.u.ncols());
    let train = ((t as f64) * data.train_fraction).floor() as usize;
    if train < 2 || train >= t {
        return Err(CliError::input(format!(
            "{}: {t} rows leave {train} for training and {} held out with train_fraction = {}; both must be non-empty",
            path.display(),
            t.saturating_sub(train),
            data.train_fraction
        )));
    }
    let origin = path.display().to_string();
    let core = |e| CliError::core(&origin, e);
    let (p, f) = (options.past, options.future);
    budget::check_identification(m, p, f, "identification.past / identification.future").map_err(core)?;
    if mu > 0 {
        // Identification stacks z = [u; y] (m + m_u rows per step) and copies the record
        // at that width.
        budget::check_identification(
            m + mu,
            p,
            f,
            "identification.past / identification.future (m + m_u stacked outputs and inputs)",
        )
        .map_err(core)?;
        budget::check_trajectory(t, m + mu, "data (outputs and inputs)").map_err(core)?;
    }
    let n = match options.order {
        Order::Fixed(n) => n,
        // The largest order auto may choose (with inputs the past holds m + m_u rows per step).
        Order::Auto if mu > 0 => ((m + mu) * p).min(m * f.saturating_sub(1)).max(1),
        Order::Auto => m * p.min(f.saturating_sub(1)).max(1),
    };
    budget::check_sls(n, m, spec.robust.horizon, "robust.horizon").map_err(core)?;
    Ok(DataRun { y, input, train, path, spec: spec.clone(), options })
}

/// Identifies, designs both filters and scores them on the held-out part; writes
/// `report.json` and `predictions.csv` to `out`.
pub fn run(prepared: &DataRun, out: &Path) -> CliResult<()> {
    let DataRun { y, input, train, path, spec, options } = prepared;
    let (y, train) = (y, *train);
    let data = spec.data.as_ref().ok_or_else(|| CliError::input("missing [data]"))?;
    let (t, m) = (y.nrows(), y.ncols());
    let origin = path.display().to_string();
    let core = |e| CliError::core(&origin, e);
    let train_mean = column_means(y.as_ref(), train);
    let detrend = input.as_ref().map_or(Detrend::Mean, |i| i.options.detrend);
    let removed = |x: MatRef<'_, f64>| match detrend {
        Detrend::Mean => column_means(x, train),
        Detrend::None => vec![0.0; x.ncols()],
    };
    let mean = removed(y.as_ref());
    let yc = centred(y.as_ref(), &mean);
    // The inputs with their training means removed (the means, for the report).
    let uc = input.as_ref().map(|i| {
        let u_mean = removed(i.u.as_ref());
        (centred(i.u.as_ref(), &u_mean), u_mean)
    });
    let id = match (&uc, input) {
        (Some((u, _)), Some(i)) => {
            // The means are removed above (on the training part, to apply them to the
            // whole record): identification takes the data as they are.
            let opts = InputOptions { detrend: Detrend::None, ..i.options };
            identify_with_inputs(&[yc.as_ref().subrows(0, train)], &[u.as_ref().subrows(0, train)], options, &opts)
        }
        _ => identify(&[yc.as_ref().subrows(0, train)], options),
    }
    .map_err(core)?;
    let ce = design_ce(&id.model).map_err(core)?;
    let (mut robust_options, auto) = spec.robust.to_options().map_err(core)?;
    if auto {
        robust_options.regularization =
            kfsc_core::bounds::auto_regularization(&id.model, &robust_options).map_err(core)?.value;
    }
    let robust = design_robust(&id.model, &robust_options).map_err(core)?;
    let predict = |p: &Predictor| -> CliResult<Mat<f64>> {
        let centred_predictions = match &uc {
            None => p.predict_outputs(yc.as_ref()),
            Some((u, _)) => p.predict_outputs_with_inputs(yc.as_ref(), u.as_ref()),
        }
        .map_err(core)?;
        Ok(Mat::from_fn(t, m, |k, j| centred_predictions[(k, j)] + mean[j]))
    };
    let y_ce = predict(&Predictor::Static(ce.predictor.clone()))?;
    let y_rob = predict(&robust.predictor)?;
    let baseline = Mat::from_fn(t, m, |_, j| train_mean[j]);
    let err = |p: &Mat<f64>| {
        let per = mse(y.as_ref(), p.as_ref(), train);
        json!({ "per_output": per, "total": per.iter().sum::<f64>() })
    };
    let trace_r: f64 = (0..m).map(|i| id.model.r()[(i, i)]).sum();
    let mut doc = json!({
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
        // The refinement applied, and what `refine = "auto"` decided (null when explicit).
        "refine": id.applied_refinement().to_string(),
        "auto_refine": id.auto_refine.map(|a| json!({
            "samples_per_parameter": a.samples_per_parameter,
            "supported_order": a.supported_order,
            "refined": a.refined,
        })),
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
    if let Some(e) = &id.output_scales {
        // Only when the outputs were balanced, so that other reports are unchanged.
        doc["output_scales"] = json!(e);
    }
    if let (Some(i), Some((_, u_mean))) = (input, &uc) {
        // Only with an input, so that the report of an output-only recording is unchanged.
        doc["inputs"] = json!({
            "source": match &i.source {
                InputSource::File(f) => json!({ "file": f }),
                InputSource::Columns(c) => json!({ "columns": c }),
            },
            "m_u": i.u.ncols(),
            "detrend": detrend.to_string(),
            "u_mean": u_mean,
            "feedthrough": i.options.feedthrough,
            "refine": id.applied_refinement().to_string(),
            "excitation_rank": id.inputs.as_ref().map(|r| r.excitation_rank),
            "bd_route": id.inputs.as_ref().map(|r| r.bd_route.to_string()),
            "B": mat_to_rows(id.model.b()),
            "D": mat_to_rows(id.model.d()),
        });
    }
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
    if let Some(i) = input {
        let source = match &i.source {
            InputSource::File(f) => f.clone(),
            InputSource::Columns(c) => format!("columns {c:?} of {}", data.path),
        };
        println!(
            "  {} measured input(s) from {source}: detrend {detrend}, D {}",
            i.u.ncols(),
            if i.options.feedthrough { "estimated" } else { "fixed at 0 (feedthrough = false)" }
        );
    }
    println!("  held-out one-step mean squared prediction error (sum over outputs):");
    println!("    CE filter         {:.6}", total(&doc["ce"]));
    println!("    robust filter     {:.6}", total(&doc["robust"]));
    println!("    training mean     {:.6}", total(&doc["baseline_mean"]));
    println!("    trace(R^)         {trace_r:.6}  (what an exact model would leave)");
    println!("  wrote {}/{{report.json, predictions.csv, manifest.json}}", out.display());
    Ok(())
}
