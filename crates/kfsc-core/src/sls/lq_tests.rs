//! The square-root recursion's minimiser by its defining property (no feasible perturbation
//! lowers the Lagrangian), on models whose outputs are in units far apart, where the
//! difference form of the recursion failed.

use faer::Mat;

use super::{Problem, Workspace};
use crate::sls::FirResponses;

fn mat(rows: &[&[f64]]) -> Mat<f64> {
    Mat::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

/// A two-output, three-state model (`rho(A) = 0.7`) with its second output in units
/// `scale` times smaller: `C -> D C`, `K -> K D^{-1}`, `D = diag(1, scale)` (the same predictor).
fn model(scale: f64) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    let a = mat(&[&[0.7, 0.3, 0.0], &[-0.2, 0.6, 0.4], &[0.1, 0.0, -0.5]]);
    let c = mat(&[&[1.0, 0.0, 0.5], &[0.0, 1.0, -0.3]]);
    let k = mat(&[&[0.4, 0.1], &[0.0, 0.3], &[0.2, -0.1]]);
    let d = [1.0, scale];
    (a, Mat::from_fn(2, 3, |i, j| d[i] * c[(i, j)]), Mat::from_fn(3, 2, |i, j| k[(i, j)] / d[j]))
}

/// `wo ||Phi_w K + Phi_v||^2 + wn ||[Phi_w Phi_v]||^2`, the Lagrangian `backward` minimises.
fn lagrangian(r: &FirResponses, k: &Mat<f64>, wo: f64, wn: f64) -> f64 {
    wo * r.deviation_norm(k.as_ref()).powi(2) + wn * r.response_norm().powi(2)
}

fn terminal_residual(r: &FirResponses, a: &Mat<f64>, c: &Mat<f64>) -> f64 {
    let t = r.phi_w.len() - 1;
    (&r.phi_w[t] * a + &r.phi_v[t] * c).norm_l2() / (r.response_norm() * (a.norm_l2() + c.norm_l2()))
}

#[test]
fn no_feasible_perturbation_lowers_the_lagrangian_at_any_output_units() {
    let horizon = 20;
    for scale in [1.0, 1e4, 1e8, 1e10, 1e12, 1e-10] {
        let (a, c, k) = model(scale);
        let problem = Problem { a: a.as_ref(), c: c.as_ref(), k: Some(k.as_ref()), horizon };
        for (wo, wn) in [(1.0, 0.0), (0.5, 0.5), (0.01, 0.99)] {
            let mut ws = Workspace::new(3, 2, horizon);
            problem.norm2(wo, wn, &mut ws).unwrap_or_else(|e| panic!("scale {scale:e}, wo {wo}: {e}"));
            let best = problem.responses(&ws);
            let value = lagrangian(&best, &k, wo, wn);
            assert!(terminal_residual(&best, &a, &c) <= 1e-12, "scale {scale:e}: infeasible");
            // The last stages' gains meet the terminal constraint for any state they receive
            // (two here: the observability index), so perturbing the others keeps the
            // responses feasible; at a minimiser neither sign of a small perturbation can
            // lower the Lagrangian by more than its second-order term allows.
            let gains = ws.gains.clone();
            for trial in 0..20 {
                let eps = 1e-5;
                let mut lowest = f64::INFINITY;
                for sign in [1.0, -1.0] {
                    for (t, g) in gains.iter().enumerate().take(horizon - 2) {
                        ws.gains[t] = Mat::from_fn(2, 3, |i, j| {
                            let r = ((trial * 131 + t * 17 + i * 7 + j * 3) as f64 * 0.618).sin();
                            g[(i, j)] * (1.0 + sign * eps * r) + sign * eps * r * 1e-300
                        });
                    }
                    let moved = problem.responses(&ws);
                    assert!(terminal_residual(&moved, &a, &c) <= 1e-12, "scale {scale:e}: perturbation infeasible");
                    lowest = lowest.min(lagrangian(&moved, &k, wo, wn));
                }
                assert!(
                    lowest >= value * (1.0 - 1e-11),
                    "scale {scale:e}, wo {wo}, trial {trial}: a perturbation lowers the Lagrangian from {value} to {lowest}"
                );
            }
            ws.gains = gains;
        }
    }
}
