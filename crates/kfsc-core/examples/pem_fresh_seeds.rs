//! PEM on fresh seeds: the study behind the loop's step-length correction and its stop
//! without the confirming linearisation (docs/method-notes.md, "Step length" and "Stop").
//!
//! ```text
//! cargo run --release -p kfsc-core --example pem_fresh_seeds -- SYSTEM T TRIALS [CAP [STAT [BURN]]]
//! cargo run --release -p kfsc-core --example pem_fresh_seeds -- SYSTEM T TRIALS --fits
//! cargo run --release -p kfsc-core --example pem_fresh_seeds -- SYSTEM T TRIALS --routes
//! cargo run --release -p kfsc-core --example pem_fresh_seeds -- SYSTEM T TRIALS --kappa
//! ```
//!
//! `SYSTEM` is one of docs/accuracy.md's `paper`, `noise2x4`, `arma22`, or (for `--routes`,
//! systems the benchmark does not have) `noise2x3`, `arma11`; trial `i` is
//! simulated with seed `7_000_000 + i`, off every seed of `benches/accuracy` (whose seeds are
//! CRC-32 values of names). The first form identifies with the library defaults (covariance
//! route, `p = f = 5`), refines with [`PemOptions`] (`CAP` accepted steps, default 30;
//! `STAT` the statistical tolerance, default 0.03; `BURN` the burn-in, default `p`) and prints
//! the median, 95th percentile and
//! maximum of the CE filter's exact `J_output`, and the mean accepted steps. The second only
//! runs the fits (identification, then refinement), for an instruction count of the
//! refinement: `valgrind --tool=callgrind --toggle-collect='*refine_identified*' ...`. The
//! third is the study behind `Refine::Auto`'s threshold (docs/accuracy.md, "Where PEM starts
//! to pay"): trial by trial the covariance route alone (`refine = none`) and refined by PEM
//! (`refine = pem`, default options), with the counted output values per free parameter
//! `N m / d` (`N = T - p`, `d = 2 n m`), both routes' median / p95 / max, their ratios (PEM
//! over the route alone) and how often PEM is the better. The fourth is the study of the
//! consistency check's ratio `kappa` ([`SHIFT_RATIO`], docs/accuracy.md, "The consistency
//! check's ratio"), on its own seeds `11_000_000 + i` (a set no earlier study used): trial by
//! trial the covariance route, its PEM refinement before the check, and the check's `shift`
//! and `gain`; then, for each `kappa` tried, the median / p95 / max of the model the check
//! with that `kappa` keeps and how often it keeps the start.

use faer::Mat;
use kfsc_core::filter::design_ce;
use kfsc_core::identify::pem::{refine, PemOptions};
use kfsc_core::identify::{identify, refine_identified, IdentifyOptions, Order, Refine, SHIFT_RATIO};
use kfsc_core::simulate::{simulate_innovations, simulate_noise};
use kfsc_core::{evaluate, InnovationsModel, NoiseModel, Predictor};

fn mat(rows: &[&[f64]]) -> Mat<f64> {
    Mat::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

/// The true innovations model, and the noise-form model it is simulated from (if any).
fn system(name: &str) -> Option<(InnovationsModel, Option<NoiseModel>)> {
    Some(match name {
        "paper" => (
            InnovationsModel::new(
                mat(&[&[0.8, 1.0, 0.0], &[0.0, 0.9, 1.0], &[0.0, 0.0, 0.9]]),
                mat(&[&[1.0, 0.0, 0.0]]),
                mat(&[&[1.5320], &[0.9401], &[0.1923]]),
                mat(&[&[10.6414]]),
            )
            .ok()?,
            None,
        ),
        "noise2x4" => {
            let noise = NoiseModel::new(
                mat(&[&[0.9, 0.3, 0.0, 0.0], &[-0.3, 0.9, 0.0, 0.0], &[0.0, 0.0, 0.6, 0.0], &[0.0, 0.0, 0.0, -0.7]]),
                mat(&[&[1.0, 0.0, 1.0, 0.5], &[0.0, 1.0, 0.5, 1.0]]),
                mat(&[&[0.2, 0.0, 0.0, 0.0], &[0.0, 0.2, 0.0, 0.0], &[0.0, 0.0, 0.5, 0.0], &[0.0, 0.0, 0.0, 0.3]]),
                mat(&[&[0.5, 0.1], &[0.1, 0.8]]),
                None,
            )
            .ok()?;
            (noise.to_innovations().ok()?, Some(noise))
        }
        "arma22" => (
            InnovationsModel::new(
                mat(&[&[1.48, 1.0], &[-0.49, 0.0]]),
                mat(&[&[1.0, 0.0]]),
                mat(&[&[1.18], &[-0.67]]),
                mat(&[&[1.0]]),
            )
            .ok()?,
            None,
        ),
        // Two systems outside the benchmark, to check `refine = "auto"`'s threshold on systems
        // it was not read off: `examples/noise2x3.toml`'s (2 outputs, 3 states, with `S`) and
        // a scalar ARMA(1,1), `(1 - 0.95 L) y = (1 - 0.5 L) e`.
        "noise2x3" => {
            let noise = NoiseModel::new(
                mat(&[&[0.9, 0.3, 0.0], &[-0.3, 0.9, 0.0], &[0.0, 0.0, 0.6]]),
                mat(&[&[1.0, 0.0, 1.0], &[0.0, 1.0, 0.5]]),
                mat(&[&[0.2, 0.0, 0.0], &[0.0, 0.2, 0.0], &[0.0, 0.0, 0.5]]),
                mat(&[&[0.5, 0.1], &[0.1, 0.8]]),
                Some(mat(&[&[0.05, 0.0], &[0.0, 0.0], &[0.0, 0.05]])),
            )
            .ok()?;
            (noise.to_innovations().ok()?, Some(noise))
        }
        "arma11" => {
            (InnovationsModel::new(mat(&[&[0.95]]), mat(&[&[1.0]]), mat(&[&[0.45]]), mat(&[&[1.0]])).ok()?, None)
        }
        _ => return None,
    })
}

/// Linear interpolation between order statistics (numpy's default).
fn quantile(sorted: &[f64], p: f64) -> f64 {
    let x = p * (sorted.len() - 1) as f64;
    let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (x - lo as f64)
}

/// The seeds of the first three modes: trial `i` is simulated with `7_000_000 + i`.
const SEEDS: u64 = 7_000_000;

/// The seeds of `--kappa`: `11_000_000 + i`.
const KAPPA_SEEDS: u64 = 11_000_000;

/// The outputs simulated with seed `seed`.
fn simulated(
    truth: &InnovationsModel,
    noise: Option<&NoiseModel>,
    samples: usize,
    seed: u64,
) -> Result<Mat<f64>, Box<dyn std::error::Error>> {
    Ok(match noise {
        Some(model) => simulate_noise(model, samples, seed, false)?.outputs,
        None => simulate_innovations(truth, samples, seed, false)?.outputs,
    })
}

/// The CE filter's exact `J_output` of `model` against `truth`.
fn j_output(truth: &InnovationsModel, model: &InnovationsModel) -> Result<f64, Box<dyn std::error::Error>> {
    let filter = design_ce(model)?;
    let s = Mat::<f64>::identity(truth.n(), truth.n()); // J_output does not depend on S.
    Ok(evaluate(truth, &Predictor::Static(filter.predictor), s.as_ref())?.j_output)
}

/// Median, 95th percentile and maximum.
fn summary(values: &mut [f64]) -> (f64, f64, f64) {
    values.sort_by(f64::total_cmp);
    (quantile(values, 0.5), quantile(values, 0.95), values[values.len() - 1])
}

/// One cell of a study: the system, its record length and the number of trials.
struct Cell<'a> {
    name: &'a str,
    truth: &'a InnovationsModel,
    noise: Option<&'a NoiseModel>,
    samples: usize,
    trials: u64,
}

impl Cell<'_> {
    /// The covariance route unrefined at the true order, and the refinement `identify()`
    /// would apply (burn-in `p`).
    fn options(&self) -> (IdentifyOptions, PemOptions) {
        let options =
            IdentifyOptions { refine: Refine::None, ..IdentifyOptions::with_order(Order::Fixed(self.truth.n())) };
        let pem = PemOptions { burn_in: options.past, ..PemOptions::default() };
        (options, pem)
    }
}

/// The `--routes` mode (module docs).
fn routes(cell: &Cell<'_>) -> Result<(), Box<dyn std::error::Error>> {
    let Cell { name, truth, noise, samples, trials } = *cell;
    let (n, m) = (truth.n(), truth.m());
    let (options, pem) = cell.options();
    let (mut alone, mut refined, mut better) = (Vec::new(), Vec::new(), 0);
    for trial in 0..trials {
        let y = simulated(truth, noise, samples, SEEDS + trial)?;
        let start = identify(&[y.as_ref()], &options)?;
        let j0 = j_output(truth, &start.model)?;
        let j1 = j_output(truth, &refine_identified(&[y.as_ref()], start, &pem)?.model)?;
        better += usize::from(j1 < j0);
        alone.push(j0);
        refined.push(j1);
    }
    let per_parameter = (samples.saturating_sub(options.past) * m) as f64 / (2 * n * m) as f64;
    let (a, b) = (summary(&mut alone), summary(&mut refined));
    println!(
        "{name} T={samples} Nm/d={per_parameter:.0}: covariance {:.4} / {:.4} / {:.4}, pem {:.4} / {:.4} / {:.4}, \
         ratio {:.3} / {:.3} / {:.3}, pem better in {:.0} %",
        a.0,
        a.1,
        a.2,
        b.0,
        b.1,
        b.2,
        b.0 / a.0,
        b.1 / a.1,
        b.2 / a.2,
        100.0 * better as f64 / trials.max(1) as f64
    );
    Ok(())
}

/// The `--kappa` mode (module docs).
fn kappa(cell: &Cell<'_>) -> Result<(), Box<dyn std::error::Error>> {
    let Cell { name, truth, noise, samples, trials } = *cell;
    let n = truth.n();
    let (options, pem) = cell.options();
    // Per trial: J of the start, J of the refined model before the check, shift / gain.
    let mut rows = Vec::new();
    for trial in 0..trials {
        let y = simulated(truth, noise, samples, KAPPA_SEEDS + trial)?;
        let start = identify(&[y.as_ref()], &options)?;
        let j_start = j_output(truth, &start.model)?;
        let checked = refine_identified(&[y.as_ref()], start.clone(), &pem)?;
        let report = checked.refinement.as_ref().ok_or("refine_identified gave no report")?;
        // The refined model before the check: the result when the check kept it, else (the
        // covariance route's predictor is stable, so refine_identified started from the model
        // itself, and these systems' outputs need no balancing: output_scales is None)
        // pem::refine from the same start, which gives it again.
        let refined = match report.check {
            Some(c) if !c.accepted => refine(&[y.as_ref()], &start.model, &pem)?.0,
            _ => checked.model.clone(),
        };
        let j_refined = j_output(truth, &refined)?;
        let ratio = match report.check {
            Some(c) if report.iterations > 0 => c.shift / c.gain.max(f64::MIN_POSITIVE),
            _ => 0.0, // no step, or no stationary start: the check does not act.
        };
        rows.push((j_start, j_refined, ratio));
    }
    let (d, m) = (2 * n * truth.m(), truth.m());
    let per_parameter = (samples.saturating_sub(options.past) * m) as f64 / d as f64;
    let mut ratios: Vec<f64> = rows.iter().map(|r| r.2).collect();
    let (r50, r95, rmax) = summary(&mut ratios);
    println!(
        "{name} T={samples} Nm/d={per_parameter:.0} ({trials} trials, library kappa {SHIFT_RATIO}): \
         shift/gain median {r50:.2} / p95 {r95:.2} / max {rmax:.2}"
    );
    // The paired view: in each band of shift / gain, how often the refinement made the
    // filter worse than its start, and the median ratio of their J_output.
    let bands = [0.0, 1.25, 1.5, 2.0, 3.0, f64::INFINITY];
    for band in bands.windows(2) {
        let mut quotients: Vec<f64> =
            rows.iter().filter(|r| r.2 > band[0] && r.2 <= band[1]).map(|&(j0, j1, _)| j1 / j0).collect();
        if quotients.is_empty() {
            continue;
        }
        let worse = quotients.iter().filter(|&&q| q > 1.0).count();
        let count = quotients.len();
        let (median, _, _) = summary(&mut quotients);
        println!(
            "  shift/gain in ({}, {}]: {count} trials, refined worse than the start in {worse} ({:.0} %), \
             median J ratio {median:.3}",
            band[0],
            band[1],
            100.0 * worse as f64 / count as f64
        );
    }
    for kappa in [1.25, 1.5, 2.0, 3.0, f64::INFINITY] {
        let mut kept: Vec<f64> = rows.iter().map(|&(j0, j1, r)| if r <= kappa { j1 } else { j0 }).collect();
        let rejected = rows.iter().filter(|r| r.2 > kappa).count();
        let (median, p95, max) = summary(&mut kept);
        println!(
            "  kappa {kappa:>4}: {median:.4} / {p95:.4} / {max:.4}, start kept in {rejected} ({:.1} %)",
            100.0 * rejected as f64 / trials.max(1) as f64
        );
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: pem_fresh_seeds SYSTEM T TRIALS [CAP [STAT [BURN]] | --fits | --routes | --kappa]";
    let [name, samples, trials, rest @ ..] = args.as_slice() else { return Err(usage.into()) };
    let (truth, noise) =
        system(name).ok_or(format!("SYSTEM: expected paper, noise2x4, arma22, noise2x3 or arma11, got {name:?}"))?;
    let samples: usize = samples.parse()?;
    let trials: u64 = trials.parse()?;
    if rest.first().is_some_and(|a| a == "--routes") {
        return routes(&Cell { name, truth: &truth, noise: noise.as_ref(), samples, trials });
    }
    if rest.first().is_some_and(|a| a == "--kappa") {
        return kappa(&Cell { name, truth: &truth, noise: noise.as_ref(), samples, trials });
    }
    let fits_only = rest.first().is_some_and(|a| a == "--fits");
    let cap = if fits_only { 30 } else { rest.first().map_or(Ok(30), |c| c.parse())? };
    let stat = if fits_only { 0.03 } else { rest.get(1).map_or(Ok(0.03), |s| s.parse())? };
    let burn: Option<usize> = if fits_only { None } else { rest.get(2).map(|b| b.parse()).transpose()? };
    let n = truth.n();
    let options = IdentifyOptions { refine: Refine::None, ..IdentifyOptions::with_order(Order::Fixed(n)) };
    // identify() refines with burn_in = p; the same here.
    let pem = PemOptions {
        max_iterations: cap,
        statistical_tolerance: stat,
        burn_in: burn.unwrap_or(options.past),
        ..PemOptions::default()
    };
    let (mut j_outputs, mut steps) = (Vec::new(), 0usize);
    for trial in 0..trials {
        let y = simulated(&truth, noise.as_ref(), samples, SEEDS + trial)?;
        let start = identify(&[y.as_ref()], &options)?;
        let refined = refine_identified(&[y.as_ref()], start, &pem)?;
        steps += refined.refinement.as_ref().map_or(0, |r| r.iterations);
        if !fits_only {
            j_outputs.push(j_output(&truth, &refined.model)?);
        }
    }
    let mean_steps = steps as f64 / trials.max(1) as f64;
    if j_outputs.is_empty() {
        println!("{name} T={samples}: {trials} fits, accepted steps {mean_steps:.2} per fit");
        return Ok(());
    }
    let (median, p95, max) = summary(&mut j_outputs);
    println!(
        "{name} T={samples} cap={cap} stat={stat}: J_output median {median:.4} / p95 {p95:.4} / max {max:.4}, accepted steps {mean_steps:.2} per fit"
    );
    Ok(())
}
