//! Output balancing (`balance.rs`): the defining identity (identifying balanced outputs is
//! identifying the data rescaled by the recorded factors, mapped back, bit for bit), the
//! invariance it buys, and its accuracy against the same record in comparable units.

use faer::{Mat, MatRef};

use super::*;
use crate::simulate::simulate_innovations;
use crate::test_systems::{in_output_units, mimo_with_inputs};

/// Two outputs, three states, output-only.
fn two_outputs() -> InnovationsModel {
    let m = mimo_with_inputs(false);
    InnovationsModel::new(m.a().to_owned(), m.c().to_owned(), m.k().to_owned(), m.r().to_owned()).unwrap()
}

/// `y` with column `j` multiplied by `units[j]`.
fn in_units(y: MatRef<'_, f64>, units: &[f64]) -> Mat<f64> {
    Mat::from_fn(y.nrows(), y.ncols(), |k, j| y[(k, j)] * units[j])
}

fn options(refine: Refine, balance_outputs: bool) -> IdentifyOptions {
    IdentifyOptions { refine, balance_outputs, ..IdentifyOptions::with_order(Order::Fixed(3)) }
}

/// The CE filter's exact `J_output` of `model` against `truth`.
fn j_output(truth: &InnovationsModel, model: &InnovationsModel) -> f64 {
    let filter = crate::filter::design_ce(model).unwrap();
    let s = Mat::<f64>::identity(truth.n(), model.n());
    crate::evaluate(truth, &crate::Predictor::Static(filter.predictor), s.as_ref()).unwrap().j_output
}

/// With outputs 1e6 apart the factors are powers of two, the largest output keeps 1, and
/// the result is the identification of `y E` as given, mapped back to `y`'s units exactly:
/// `C = E^{-1} C~`, `K = K~ E`, `R = E^{-1} R~ E^{-1}`, `O_f` by block rows, `S = S~ E^{-1}`,
/// `log det R` shifted by `2 sum log e`, with and without the refinement.
#[test]
fn balancing_is_identifying_the_rescaled_data_mapped_back() {
    let y = simulate_innovations(&two_outputs(), 2000, 5, false).unwrap().outputs;
    let y = in_units(y.as_ref(), &[1e3, 1e-3]);
    for refine in [Refine::None, Refine::Pem] {
        let id = identify(&[y.as_ref()], &options(refine, true)).unwrap();
        let e = id.output_scales.clone().expect("outputs 1e6 apart are balanced");
        assert_eq!(e[0], 1.0);
        assert_eq!(e[1], 2f64.powi(20), "1e6 = 2^19.9: {e:?}");
        let balanced = in_units(y.as_ref(), &e);
        let plain = identify(&[balanced.as_ref()], &options(refine, false)).unwrap();
        assert_eq!(plain.output_scales, None);
        let back = in_output_units(&plain.model, &[1.0 / e[0], 1.0 / e[1]]);
        assert_eq!(id.model.a(), back.a());
        assert_eq!(id.model.c(), back.c());
        assert_eq!(id.model.k(), back.k());
        assert_eq!(id.model.r(), back.r());
        assert_eq!(id.singular_values, plain.singular_values);
        let o = Mat::from_fn(plain.observability.nrows(), 3, |i, j| plain.observability[(i, j)] / e[i % 2]);
        assert_eq!(id.observability, o);
        let (ours, theirs) = (id.noise_covariances.as_ref().unwrap(), plain.noise_covariances.as_ref().unwrap());
        assert_eq!(ours.q, theirs.q);
        assert_eq!(ours.s, Mat::from_fn(3, 2, |i, j| theirs.s[(i, j)] / e[j]));
        let shift = 2.0 * (e[1].ln());
        match (&id.refinement, &plain.refinement) {
            (Some(a), Some(b)) => {
                assert_eq!(
                    (a.iterations, a.cost_before, a.cost_after, a.check),
                    (b.iterations, b.cost_before, b.cost_after, b.check)
                );
                assert!((a.log_det_after - (b.log_det_after - shift)).abs() < 1e-12 * shift);
                assert!((a.log_det_before - (b.log_det_before - shift)).abs() < 1e-12 * shift);
            }
            (None, None) => assert_eq!(refine, Refine::None),
            other => panic!("refinement reports differ: {other:?}"),
        }
    }
}

/// Outputs rescaled relative to each other by powers of two give the same model, bit for
/// bit in the plain units, when the largest output keeps its units: the balanced data are
/// then the same. Rescaling the largest output instead rescales all the balanced data by a
/// common power of two, which gives the same subspace estimate to rounding (its Markov
/// parameters within 1e-12) but not PEM's path exactly (docs/method-notes.md). Where every
/// factor is 1 (outputs within a factor of about two) the data are used as given.
#[test]
fn outputs_rescaled_by_powers_of_two_give_the_same_model() {
    let y = simulate_innovations(&two_outputs(), 1500, 9, false).unwrap().outputs;
    let fit = |units: &[f64], refine: Refine| {
        let id = identify(&[in_units(y.as_ref(), units).as_ref()], &options(refine, true)).unwrap();
        in_output_units(&id.model, &[1.0 / units[0], 1.0 / units[1]])
    };
    let parts = |m: &InnovationsModel| (m.a().to_owned(), m.c().to_owned(), m.k().to_owned(), m.r().to_owned());
    for refine in [Refine::None, Refine::Pem] {
        let plain = fit(&[1.0, 1.0], refine);
        for k in [-30, -7, -1] {
            assert_eq!(parts(&fit(&[1.0, 2f64.powi(k)], refine)), parts(&plain), "{refine:?}, 2^{k}");
        }
    }
    let plain = fit(&[1.0, 1.0], Refine::None);
    let markov = |m: &InnovationsModel| markov_parameters(m.a(), m.c(), m.k(), 6);
    for k in [3, 25] {
        let scaled = fit(&[1.0, 2f64.powi(k)], Refine::None);
        let scale = markov(&plain).iter().map(|x| x.norm_max()).fold(0.0, f64::max);
        let diff = markov(&scaled).iter().zip(markov(&plain)).map(|(a, b)| (a - b).norm_max()).fold(0.0, f64::max);
        assert!(diff < 1e-12 * scale, "2^{k}: Markov parameters differ by {diff:e}");
    }
    let untouched = identify(&[y.as_ref()], &options(Refine::None, true)).unwrap();
    assert_eq!(untouched.output_scales, None, "outputs of comparable size are used as given");
}

/// The point of balancing: with the outputs 1e3 apart, the balanced estimate is as accurate
/// as the same records' in comparable units (here within 2 % in the mean `J_output`, judged
/// in the comparable units), where the estimate from the outputs as given is not (the SVD
/// keeps what the large output needs): 20 records, `T = 500`, subspace estimate.
#[test]
fn balanced_estimate_is_as_accurate_as_in_comparable_units() {
    let truth = two_outputs();
    let units = [1.0, 1e-3];
    let (mut plain, mut balanced, mut raw) = (0.0, 0.0, 0.0);
    for seed in 0..20 {
        let y = simulate_innovations(&truth, 500, 100 + seed, false).unwrap().outputs;
        let scaled = in_units(y.as_ref(), &units);
        let back = |id: IdentifiedModel| in_output_units(&id.model, &[1.0 / units[0], 1.0 / units[1]]);
        plain += j_output(&truth, &identify(&[y.as_ref()], &options(Refine::None, true)).unwrap().model);
        balanced += j_output(&truth, &back(identify(&[scaled.as_ref()], &options(Refine::None, true)).unwrap()));
        raw += j_output(&truth, &back(identify(&[scaled.as_ref()], &options(Refine::None, false)).unwrap()));
    }
    assert_as_accurate("output-only", [plain, balanced, raw], 1.1);
}

/// The accuracy tests' verdict from the summed `J_output` of 20 records, `[comparable
/// units, balanced, as given]`: balanced within 2 % of the comparable units, and as given
/// worse than balanced by more than `separation` (so the test can tell them apart).
fn assert_as_accurate(what: &str, [plain, balanced, raw]: [f64; 3], separation: f64) {
    println!(
        "{what}: mean J_output comparable {:.4}, balanced {:.4}, as given {:.4}",
        plain / 20.0,
        balanced / 20.0,
        raw / 20.0
    );
    assert!(balanced <= 1.02 * plain, "{what}: balanced {balanced} against {plain}");
    assert!(raw > separation * balanced, "{what}: as given {raw} against balanced {balanced}: no longer separated");
}

/// A record whose output count differs from the factors' is an error from the refinement,
/// not a panic; factors that are not powers of two are refused by name.
#[test]
fn mismatched_or_inexact_factors_are_errors() {
    let y = simulate_innovations(&two_outputs(), 800, 3, false).unwrap().outputs;
    let y = in_units(y.as_ref(), &[1.0, 1e-4]);
    let id = identify(&[y.as_ref()], &options(Refine::None, true)).unwrap();
    assert!(id.output_scales.is_some());
    let one = y.as_ref().subcols(0, 1).to_owned();
    assert!(refine_identified(&[one.as_ref()], id.clone(), &PemOptions::default()).is_err());
    let inexact = IdentifiedModel { output_scales: Some(vec![1.0, 3.0]), ..id };
    let err = refine_identified(&[y.as_ref()], inexact, &PemOptions::default()).unwrap_err();
    assert!(err.to_string().contains("output_scales[1]"), "{err}");
}

/// `model` (with inputs) of `y` mapped to the outputs `diag(units) y`: also `D`.
fn with_inputs_in_units(model: &InnovationsModel, units: &[f64]) -> InnovationsModel {
    let d = Mat::from_fn(model.m(), model.inputs(), |i, j| model.d()[(i, j)] * units[i]);
    in_output_units(model, units).with_inputs(model.b().to_owned(), d).unwrap()
}

/// With measured inputs: the same identity (`D = E^{-1} D~`, the removed output means
/// `E^{-1} y~_mean`, `B` and the initial states unchanged), the refinement included, from
/// the outputs' mean squares about their means.
#[test]
fn balancing_with_inputs_is_identifying_the_rescaled_data_mapped_back() {
    use crate::identify::{identify_with_inputs, Detrend, InputOptions};
    use crate::simulate::simulate_with_inputs;
    use crate::test_systems::white_input;
    let truth = mimo_with_inputs(true);
    let u = white_input(1200, 2, 21);
    let y = simulate_with_inputs(&crate::SystemModel::Innovations(truth), u.as_ref(), 21, false).unwrap().outputs;
    // Outputs 1e6 apart, and an offset that mean removal takes off.
    let y = Mat::from_fn(1200, 2, |k, j| [1e3, 1e-3][j] * y[(k, j)] + [5.0, -0.002][j]);
    let input_opts = InputOptions { detrend: Detrend::Mean, ..InputOptions::default() };
    for refine in [Refine::None, Refine::Pem] {
        let id = identify_with_inputs(&[y.as_ref()], &[u.as_ref()], &options(refine, true), &input_opts).unwrap();
        let e = id.output_scales.clone().expect("outputs 1e6 apart are balanced");
        assert_eq!(e, vec![1.0, 2f64.powi(20)]);
        let balanced = in_units(y.as_ref(), &e);
        let plain =
            identify_with_inputs(&[balanced.as_ref()], &[u.as_ref()], &options(refine, false), &input_opts).unwrap();
        let back = with_inputs_in_units(&plain.model, &[1.0, 1.0 / e[1]]);
        assert_eq!(
            (id.model.a(), id.model.c(), id.model.k(), id.model.r(), id.model.b(), id.model.d()),
            (back.a(), back.c(), back.k(), back.r(), back.b(), back.d()),
            "{refine:?}"
        );
        let (ours, theirs) = (id.inputs.as_ref().unwrap(), plain.inputs.as_ref().unwrap());
        assert_eq!(ours.y_mean, vec![theirs.y_mean[0], theirs.y_mean[1] / e[1]]);
        assert_eq!((&ours.u_mean, &ours.initial_states), (&theirs.u_mean, &theirs.initial_states));
        assert_eq!(id.refinement.as_ref().map(|r| r.iterations), plain.refinement.as_ref().map(|r| r.iterations));
    }
}

/// With measured inputs the outputs' relative units cost more still (the input path's
/// least squares for `B, D` inherits the subspace): outputs 1e3 apart, 20 records,
/// `T = 500`, the subspace estimate; balanced within 2 % of the comparable units' mean
/// `J_output`, as given far worse.
#[test]
fn balanced_estimate_with_inputs_is_as_accurate_as_in_comparable_units() {
    use crate::evaluate::inputs::evaluate_with_inputs;
    use crate::identify::{identify_with_inputs, InputOptions};
    use crate::simulate::simulate_with_inputs;
    use crate::test_systems::white_input;
    let truth = mimo_with_inputs(true);
    let units = [1.0, 1e-3];
    let j = |model: &InnovationsModel| {
        let filter = crate::filter::design_ce(model).unwrap();
        let s = Mat::<f64>::identity(3, model.n());
        let cov = Mat::<f64>::identity(2, 2);
        evaluate_with_inputs(&truth, &crate::Predictor::Static(filter.predictor), s.as_ref(), cov.as_ref())
            .unwrap()
            .j_output
    };
    let (mut plain, mut balanced, mut raw) = (0.0, 0.0, 0.0);
    for seed in 0..20 {
        let u = white_input(500, 2, 300 + seed);
        let sys = crate::SystemModel::Innovations(truth.clone());
        let y = simulate_with_inputs(&sys, u.as_ref(), 300 + seed, false).unwrap().outputs;
        let scaled = in_units(y.as_ref(), &units);
        let fit = |y: MatRef<'_, f64>, balance: bool| {
            identify_with_inputs(&[y], &[u.as_ref()], &options(Refine::None, balance), &InputOptions::default())
                .unwrap()
                .model
        };
        let back = |m: InnovationsModel| with_inputs_in_units(&m, &[1.0 / units[0], 1.0 / units[1]]);
        plain += j(&fit(y.as_ref(), true));
        balanced += j(&back(fit(scaled.as_ref(), true)));
        raw += j(&back(fit(scaled.as_ref(), false)));
    }
    assert_as_accurate("with inputs", [plain, balanced, raw], 1.5);
}

/// The same identity through the other entry points: the automatic order (its canonical
/// correlations are those of the rescaled data) and a record with missing values
/// (`identify_with_gaps`, whose refinement runs on the complete segments, balanced too).
#[test]
fn balancing_holds_with_the_automatic_order_and_with_gaps() {
    use crate::identify::identify_with_gaps;
    let y = simulate_innovations(&two_outputs(), 3000, 17, false).unwrap().outputs;
    let mut y = in_units(y.as_ref(), &[1e-2, 1e2]);
    let auto = |balance| IdentifyOptions { order: Order::Auto, ..options(Refine::None, balance) };
    let id = identify(&[y.as_ref()], &auto(true)).unwrap();
    let e = id.output_scales.clone().unwrap();
    let rescaled = in_units(y.as_ref(), &e);
    let plain = identify(&[rescaled.as_ref()], &auto(false)).unwrap();
    assert_eq!(id.order_selection, plain.order_selection);
    for k in [400, 401, 402, 1700] {
        y[(k, k % 2)] = f64::NAN;
    }
    let (gapped, report) = identify_with_gaps(&[y.as_ref()], &options(Refine::Pem, true)).unwrap();
    assert!(report.rows_with_gaps == 4 && gapped.refinement.is_some(), "{report:?}");
    let e = gapped.output_scales.clone().unwrap();
    let rescaled = in_units(y.as_ref(), &e);
    let (plain, _) = identify_with_gaps(&[rescaled.as_ref()], &options(Refine::Pem, false)).unwrap();
    let back = in_output_units(&plain.model, &[1.0 / e[0], 1.0 / e[1]]);
    assert_eq!((gapped.model.a(), gapped.model.c(), gapped.model.k()), (back.a(), back.c(), back.k()));
    assert_eq!(gapped.model.r(), back.r());
}
