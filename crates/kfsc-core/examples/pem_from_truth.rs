//! PEM from the subspace start and from the truth on random high-order systems: is PEM's
//! loss there its estimator's or its optimiser's? (docs/accuracy.md, "Outside the benchmark:
//! random systems")
//!
//! ```text
//! cargo run --release -p kfsc-core --example pem_from_truth -- N M P T SYSTEMS
//! ```
//!
//! System `s` is drawn with `StdRng::seed_from_u64(100 + s)` (`A` Gaussian scaled to spectral
//! radius 0.9, `C` Gaussian, `Q = 0.2 G G' / n + 0.05 I`, `R = I`) and simulated with seed
//! `s`. Per system: `J_output` of the covariance route (`past = future = P`, the true order),
//! of PEM from it with the library's options, and of PEM iterated to numerical convergence
//! (no statistical stop, 200 steps, no work cap) from that start and from the truth.

use faer::Mat;
use kfsc_core::filter::design_ce;
use kfsc_core::identify::pem::{refine, PemOptions};
use kfsc_core::identify::{identify, IdentifyOptions, Order, Refine};
use kfsc_core::linalg::spectral_radius;
use kfsc_core::simulate::simulate_innovations;
use kfsc_core::{evaluate, InnovationsModel, NoiseModel, Predictor};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

type Failure = Box<dyn std::error::Error>;

/// The CE filter's exact `J_output` of `model` against `truth`.
fn j_output(truth: &InnovationsModel, model: &InnovationsModel) -> Result<f64, Failure> {
    let filter = design_ce(model)?;
    let s = Mat::<f64>::identity(truth.n(), truth.n()); // J_output does not depend on S.
    Ok(evaluate(truth, &Predictor::Static(filter.predictor), s.as_ref())?.j_output)
}

/// Random system `s` with `n` states and `m` outputs (module docs).
fn system(n: usize, m: usize, s: u64) -> Result<InnovationsModel, Failure> {
    let mut rng = StdRng::seed_from_u64(100 + s);
    let mut gaussian =
        |rows: usize, cols: usize| Mat::from_fn(rows, cols, |_, _| -> f64 { StandardNormal.sample(&mut rng) });
    let a = gaussian(n, n);
    let a = &a * faer::Scale(0.9 / spectral_radius(a.as_ref())?);
    let c = gaussian(m, n);
    let g = gaussian(n, n);
    let q = Mat::from_fn(n, n, |i, j| 0.2 * (&g * g.transpose())[(i, j)] / n as f64 + if i == j { 0.05 } else { 0.0 });
    Ok(NoiseModel::new(a, c, q, Mat::identity(m, m), None)?.to_innovations()?)
}

fn main() -> Result<(), Failure> {
    let args: Vec<usize> = std::env::args().skip(1).map(|x| x.parse()).collect::<Result<_, _>>()?;
    let [n, m, p, samples, systems] = args[..] else { return Err("usage: pem_from_truth N M P T SYSTEMS".into()) };
    for s in 0..systems as u64 {
        let truth = system(n, m, s)?;
        let y = simulate_innovations(&truth, samples, s, false)?.outputs;
        let options = IdentifyOptions {
            past: p,
            future: p,
            refine: Refine::None,
            ..IdentifyOptions::with_order(Order::Fixed(n))
        };
        let start = identify(&[y.as_ref()], &options)?.model;
        let library = PemOptions { burn_in: p, ..PemOptions::default() };
        let converged =
            PemOptions { statistical_tolerance: 0.0, max_iterations: 200, max_work: f64::INFINITY, ..library };
        let (pem, _) = refine(&[y.as_ref()], &start, &library)?;
        let (from_start, a) = refine(&[y.as_ref()], &start, &converged)?;
        let (from_truth, b) = refine(&[y.as_ref()], &truth, &converged)?;
        println!(
            "system {s}: J_output covariance route {:.4}, PEM {:.4}; converged from it {:.4} ({} steps), from the truth {:.4} ({} steps)",
            j_output(&truth, &start)?,
            j_output(&truth, &pem)?,
            j_output(&truth, &from_start)?,
            a.iterations,
            j_output(&truth, &from_truth)?,
            b.iterations
        );
    }
    Ok(())
}
