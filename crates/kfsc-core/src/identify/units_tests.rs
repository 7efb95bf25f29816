//! Identification with channels in very different units: the equilibrated computation of
//! `realize` and of the input path against an independent, well-conditioned reference.

use faer::{Mat, MatRef};

use super::*;
use super::{identify_with_inputs, InputOptions};
use crate::linalg::symmetric_function;
use crate::model::SystemModel;
use crate::simulate::{simulate_innovations, simulate_with_inputs};
use crate::test_systems::{in_output_units, mimo_with_inputs, white_input};

/// Two outputs, three states, output-only.
fn two_outputs() -> InnovationsModel {
    let m = mimo_with_inputs(false);
    InnovationsModel::new(m.a().to_owned(), m.c().to_owned(), m.k().to_owned(), m.r().to_owned()).unwrap()
}

/// `y` with column `j` multiplied by `units[j]`.
fn in_units(y: MatRef<'_, f64>, units: &[f64]) -> Mat<f64> {
    Mat::from_fn(y.nrows(), y.ncols(), |k, j| y[(k, j)] * units[j])
}

/// `C A^k K`, `k < 6`, stacked.
fn markov(model: &InnovationsModel) -> Vec<Mat<f64>> {
    markov_parameters(model.a(), model.c(), model.k(), 6)
}

/// Largest difference of two sequences of Markov parameters, relative to the largest entry.
fn relative_difference(a: &[Mat<f64>], b: &[Mat<f64>]) -> f64 {
    let scale = b.iter().map(|x| x.norm_max()).fold(0.0, f64::max);
    a.iter().zip(b).map(|(x, y)| (x - y).norm_max()).fold(0.0, f64::max) / scale
}

/// Algorithm 1 (noise = algorithm1) written out from the data, independently of `realize`:
/// the stacks' covariances, the symmetric `Sigma_pp^{-1/2}` of the data as given, and the
/// outputs of the future stacks weighted by `future_units` on the left. With
/// `future_units = 1` it is (19), (25), (26) as method.md writes them; with the units of a
/// rescaling it is the estimate from the rescaled data, computed without the rescaled
/// data's conditioning (a per-output scaling `D` of the data multiplies `G^ W` by `D_f` on
/// the left, and by an orthogonal factor on the right, which no quantity depends on).
fn reference(y: MatRef<'_, f64>, n: usize, p: usize, future_units: &[f64]) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    let (t, m) = (y.nrows(), y.ncols());
    let cols = t - 2 * p + 1;
    let stack = |k: usize, from: usize| Mat::from_fn(m * p, 1, |i, _| y[(k + from + i / m, i % m)]);
    let (mut pp, mut fp) = (Mat::<f64>::zeros(m * p, m * p), Mat::<f64>::zeros(m * p, m * p));
    for k in 0..cols {
        let (past, fut) = (stack(k, 0), stack(k, p));
        pp += &past * past.transpose();
        fp += &fut * past.transpose();
    }
    let (pp, fp) = (pp / cols as f64, fp / cols as f64);
    let w_inv = symmetric_function(pp.as_ref(), "reference", |x| 1.0 / x.sqrt()).unwrap();
    let weighted = Mat::from_fn(m * p, m * p, |i, j| future_units[i % m] * (&fp * &w_inv)[(i, j)]);
    let svd = weighted.thin_svd().unwrap();
    let s: Vec<f64> = (0..n).map(|i| svd.S().column_vector()[i].sqrt()).collect();
    let o_f = Mat::from_fn(m * p, n, |i, j| svd.U()[(i, j)] * s[j]);
    // K^_p = S^{1/2} V' W^{-1}, W of the rescaled data = D_p W: W^{-1} = W^{-1} D_p^{-1}.
    let v_w = svd.V().subcols(0, n).transpose() * &w_inv;
    let k = Mat::from_fn(n, m, |i, j| s[i] * v_w[(i, m * (p - 1) + j)] / future_units[j]);
    let c = o_f.subrows(0, m).to_owned();
    let a = crate::linalg::pseudo_inverse(o_f.subrows(0, m * (p - 1))).unwrap() * o_f.subrows(m, m * (p - 1));
    (a, c, k)
}

fn algorithm1(n: usize) -> IdentifyOptions {
    IdentifyOptions { refine: Refine::None, ..IdentifyOptions::paper(Order::Fixed(n)) }
}

/// Outputs of different binades take the non-symmetric square root `W = D Sigma~^{1/2}`:
/// the same estimate as the symmetric root's.
#[test]
fn any_square_root_of_the_past_covariance_gives_the_same_estimate() {
    let y = simulate_innovations(&two_outputs(), 2000, 41, false).unwrap().outputs;
    let y = in_units(y.as_ref(), &[3.0, 1.0 / 3.0]);
    let id = identify(&[y.as_ref()], &algorithm1(3)).unwrap();
    let (a, c, k) = reference(y.as_ref(), 3, 5, &[1.0, 1.0]);
    let ours = markov(&id.model);
    let theirs = markov_parameters(a.as_ref(), c.as_ref(), k.as_ref(), 6);
    let diff = relative_difference(&ours, &theirs);
    println!("Markov parameters: relative difference {diff:.1e}");
    assert!(diff < 1e-11, "Markov parameters differ by {diff:e}");
}

/// Outputs a factor 1e6 apart in their units: the past covariance's eigenvalues span about
/// 1e13, which the unequilibrated test took for collinear data. The estimate matches the
/// reference computed from the data in balanced units with the rescaling's future weight.
#[test]
fn outputs_in_units_a_million_apart_are_identified() {
    let truth = two_outputs();
    let y = simulate_innovations(&truth, 2000, 43, false).unwrap().outputs;
    let units = [1e3, 1e-3];
    let scaled = in_units(y.as_ref(), &units);
    let id = identify(&[scaled.as_ref()], &algorithm1(3)).unwrap();
    // The unequilibrated inverse square root of the scaled past covariance is refused.
    let cols = 2000 - 10 + 1;
    let mut pp = Mat::<f64>::zeros(10, 10);
    for k in 0..cols {
        let past = Mat::from_fn(10, 1, |i, _| scaled[(k + i / 2, i % 2)]);
        pp += &past * past.transpose();
    }
    assert!(symmetric_function((pp / cols as f64).as_ref(), "test", |x| 1.0 / x.sqrt()).is_err());

    let (a, c, k) = reference(y.as_ref(), 3, 5, &units);
    let diff = relative_difference(&markov(&id.model), &markov_parameters(a.as_ref(), c.as_ref(), k.as_ref(), 6));
    println!("Markov parameters: relative difference {diff:.1e}");
    assert!(diff < 1e-11, "Markov parameters differ by {diff:e}");

    // The default route and PEM, the CE filter and its evaluation against the truth in the
    // same units all go through.
    let truth_scaled = in_output_units(&truth, &units);
    for refine in [Refine::None, Refine::Pem] {
        let opts = IdentifyOptions { refine, ..IdentifyOptions::with_order(Order::Fixed(3)) };
        let id = identify(&[scaled.as_ref()], &opts).unwrap();
        let filter = crate::filter::design_ce(&id.model).unwrap();
        let s = Mat::<f64>::identity(3, 3);
        let j = crate::evaluate(&truth_scaled, &crate::Predictor::Static(filter.predictor), s.as_ref()).unwrap();
        assert!(j.j_output.is_finite(), "{refine:?}: {j:?}");
    }
}

/// The input path's estimate does not depend on the inputs' units (any square root of the
/// joint past, and least squares for B, D): inputs a factor 1e6 apart, which the
/// unequilibrated excitation test refused, give the same model with B, D in their units.
#[test]
fn inputs_in_units_a_million_apart_give_the_same_model() {
    let truth = mimo_with_inputs(true);
    let u = white_input(1500, 2, 7);
    let y = simulate_with_inputs(&SystemModel::Innovations(truth.clone()), u.as_ref(), 7, false).unwrap().outputs;
    let units = [1e-3, 1e3];
    let scaled_u = in_units(u.as_ref(), &units);
    let opts = IdentifyOptions { refine: Refine::None, ..IdentifyOptions::with_order(Order::Fixed(3)) };
    let plain = identify_with_inputs(&[y.as_ref()], &[u.as_ref()], &opts, &InputOptions::default()).unwrap();
    let scaled = identify_with_inputs(&[y.as_ref()], &[scaled_u.as_ref()], &opts, &InputOptions::default()).unwrap();
    let diff = relative_difference(&markov(&scaled.model), &markov(&plain.model));
    assert!(diff < 1e-11, "C A^k K differ by {diff:e}");
    // C A^k B and D, with B, D of the scaled inputs mapped back to the plain units.
    let back = |x: MatRef<'_, f64>| Mat::from_fn(x.nrows(), 2, |i, j| x[(i, j)] * units[j]);
    let (b, d) = (back(scaled.model.b()), back(scaled.model.d()));
    let ours = markov_parameters(scaled.model.a(), scaled.model.c(), b.as_ref(), 6);
    let theirs = markov_parameters(plain.model.a(), plain.model.c(), plain.model.b(), 6);
    let diff = relative_difference(&ours, &theirs).max((&d - plain.model.d()).norm_max() / plain.model.d().norm_max());
    println!("C A^k B, D: relative difference {diff:.1e}");
    assert!(diff < 1e-11, "C A^k B, D differ by {diff:e}");
}

/// PEM with inputs runs on inputs scaled per channel by powers of two, so inputs rescaled by
/// powers of two give the refined model bit for bit (with B, D in their units), and inputs a
/// factor 1e10 apart a model within the statistical stop's resolution of the plain one
/// (8e-5 in the Markov parameters; the loop in the raw units ended 3e-3 away).
#[test]
fn pem_with_inputs_does_not_depend_on_the_inputs_units() {
    let truth = mimo_with_inputs(true);
    let u = white_input(800, 2, 11);
    let y = simulate_with_inputs(&SystemModel::Innovations(truth), u.as_ref(), 11, false).unwrap().outputs;
    let opts = IdentifyOptions { refine: Refine::Pem, ..IdentifyOptions::with_order(Order::Fixed(3)) };
    let fit = |units: &[f64]| {
        let scaled = in_units(u.as_ref(), units);
        let id = identify_with_inputs(&[y.as_ref()], &[scaled.as_ref()], &opts, &InputOptions::default()).unwrap();
        assert!(id.refinement.as_ref().is_some_and(|r| r.iterations > 0), "{units:?}: {:?}", id.refinement);
        let back = |x: MatRef<'_, f64>| Mat::from_fn(x.nrows(), 2, |i, j| x[(i, j)] * units[j]);
        let m = id.model;
        (m.a().to_owned(), m.c().to_owned(), m.k().to_owned(), back(m.b()), back(m.d()))
    };
    let plain = fit(&[1.0, 1.0]);
    assert_eq!(fit(&[2f64.powi(-20), 2f64.powi(20)]), plain);
    let (a, c, k, b, d) = fit(&[1e-5, 1e5]);
    let ours = [
        markov_parameters(a.as_ref(), c.as_ref(), k.as_ref(), 6),
        markov_parameters(a.as_ref(), c.as_ref(), b.as_ref(), 6),
    ];
    let theirs = [
        markov_parameters(plain.0.as_ref(), plain.1.as_ref(), plain.2.as_ref(), 6),
        markov_parameters(plain.0.as_ref(), plain.1.as_ref(), plain.3.as_ref(), 6),
    ];
    let diff = relative_difference(&ours[0], &theirs[0])
        .max(relative_difference(&ours[1], &theirs[1]))
        .max((&d - &plain.4).norm_max() / plain.4.norm_max());
    println!("refined model, inputs 1e10 apart: relative difference {diff:.1e}");
    assert!(diff < 1e-3, "the refined models differ by {diff:e}");
}
