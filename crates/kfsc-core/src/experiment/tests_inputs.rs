//! Tests of the Monte Carlo experiment with a measured input (issue 14; docs/inputs.md).

use std::sync::atomic::AtomicBool;

use super::*;
use crate::spec::Spec;

/// The system of examples/inputs.toml (3 states, SISO, `D = 0.4`) with a white input of
/// variance 2, the identification options identification with inputs supports.
fn input_spec(samples: &[usize], trials: usize, input: &str) -> Spec {
    let json = format!(
        r#"{{"system": {{"A": [[0.8, 0.2, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.3]], "C": [[1.0, 1.0, 1.0]],
                        "K": [[0.5], [-0.3], [0.1]], "R": [[1.0]], "B": [[1.0], [1.0], [1.0]], "D": [[0.4]]}},
             "input": {input},
             "identification": {{"order": 3, "past": 8, "future": 8, "refine": "none"}},
             "experiment": {{"samples": {samples:?}, "trials": {trials}, "seed": 11, "block": 2,
                             "guarantees": false}}}}"#
    );
    serde_json::from_str(&json).unwrap()
}

const WHITE: &str = r#"{"kind": "white", "covariance": [[2.0]]}"#;

fn run_all(spec: &Spec, threads: usize) -> Vec<TrialRow> {
    let p = plan(spec).unwrap();
    let keys: Vec<TrialKey> = p.units.iter().flat_map(|u| u.trials().collect::<Vec<_>>()).collect();
    run_trials(spec, &p, &keys, threads, &AtomicBool::new(false), &|_| {}).unwrap()
}

fn without_timings(rows: &[TrialRow]) -> Vec<TrialRow> {
    rows.iter().map(|r| TrialRow { timings: Timings::default(), ..r.clone() }).collect()
}

#[test]
fn a_white_input_run_gives_finite_j_falling_with_the_sample_length() {
    let spec = input_spec(&[500, 2000, 8000], 6, WHITE);
    let rows = run_all(&spec, 2);
    assert_eq!(rows.len(), 18);
    for r in &rows {
        assert!(r.failure.is_none() && r.ce_failure.is_none() && r.robust_failure.is_none(), "{r:?}");
        for e in [r.ce.unwrap(), r.robust.unwrap()] {
            assert!(e.j_state.is_finite() && e.j_output.is_finite() && e.j_state > 0.0, "{r:?}");
        }
        assert_eq!(r.guarantees, None);
    }
    let rep = report(&rows, spec.experiment.condition_rho);
    let median = |s: &SampleStats, robust: bool| {
        let all = &s.all;
        if robust { all.robust_j_state } else { all.ce_j_state }.unwrap().median
    };
    for robust in [false, true] {
        let m: Vec<f64> = rep.per_samples.iter().map(|s| median(s, robust)).collect();
        assert!(m[0] > m[1] && m[1] > m[2], "robust = {robust}: medians {m:?} do not fall with T");
    }
    // Consistency: the error of an identified model falls like T^(-1/2) (Theorems 1, 3 for
    // the noise part; the least squares of B, D for the input part). A 16-fold range of T
    // with 6 trials gives the slope to about +-0.2.
    let slope = rep.slope.ce_j_state.unwrap();
    assert!((-0.8..-0.3).contains(&slope), "CE slope {slope}");
}

#[test]
fn an_input_run_does_not_depend_on_threads_or_units() {
    let spec = input_spec(&[400, 800], 3, WHITE);
    let one = run_all(&spec, 1);
    let two = run_all(&spec, 2);
    assert_eq!(without_timings(&one), without_timings(&two));
    let rep = |rows: &[TrialRow]| serde_json::to_string(&report_for(&spec, rows).unwrap()).unwrap();
    assert_eq!(rep(&one), rep(&two));
    // A work unit alone gives the same rows as the whole run.
    let unit = run_unit(&spec, 1).unwrap();
    let k = unit[0].key();
    let same = one.iter().find(|r| r.key() == k).unwrap();
    assert_eq!(without_timings(&unit)[0], without_timings(std::slice::from_ref(same))[0]);
}

#[test]
fn the_input_changes_the_trial_and_its_draw_is_not_the_noise() {
    // The same seeds with a 100 times larger input: the rows differ (the input is simulated
    // and identified, not dropped), and the J of both stay finite.
    let small = run_all(&input_spec(&[600], 2, WHITE), 1);
    let large = run_all(&input_spec(&[600], 2, r#"{"kind": "white", "covariance": [[200.0]]}"#), 1);
    for (s, l) in small.iter().zip(&large) {
        assert_eq!(s.seed, l.seed);
        assert_ne!(s.ce, l.ce);
        assert!(l.ce.unwrap().j_state.is_finite());
    }
    let input = trial_input(&input_spec(&[600], 1, WHITE), &spec_truth(), &[Default::default()]).unwrap().unwrap();
    let u = input.draw(200, 5).unwrap();
    let noise = crate::simulate::white_input(faer::mat![[2.0]].as_ref(), 200, 5).unwrap();
    assert_ne!(u, noise, "the input must come from its own stream, not the noise's");
}

fn spec_truth() -> crate::model::InnovationsModel {
    input_spec(&[1], 1, WHITE).system.unwrap().to_model().unwrap().to_innovations().unwrap()
}

#[test]
fn inputs_the_run_cannot_redraw_or_evaluate_exactly_are_refused_by_the_plan() {
    let cases: Vec<(Spec, &str)> = vec![
        (input_spec(&[500], 1, r#"{"kind": "file", "path": "u.csv"}"#), "cannot be redrawn per trial"),
        (input_spec(&[500], 1, r#"{"kind": "prbs", "period": 2}"#), "does not yet support measured inputs"),
        (input_spec(&[500], 1, r#"{"kind": "white", "covariance": [[1.0, 0.0], [0.0, 1.0]]}"#), "input.covariance"),
        (input_spec(&[500], 1, r#"{"kind": "white", "covariance": [[-1.0]]}"#), "covariance"),
        (input_spec(&[500], 1, "null"), "an [input] table"),
    ];
    let mut more = vec![];
    let mut s = input_spec(&[500], 1, WHITE);
    s.experiment.guarantees = true;
    more.push((s, "experiment.guarantees"));
    let mut s = input_spec(&[500], 1, WHITE);
    s.identification.noise = "algorithm1".into();
    more.push((s, "identification.noise"));
    let mut s = input_spec(&[500], 1, WHITE);
    s.system.as_mut().unwrap().b = None;
    s.system.as_mut().unwrap().d = None;
    more.push((s, "without B"));
    for (spec, needle) in cases.into_iter().chain(more) {
        // plan() is what kfsc run, kfsc check, kfsc merge and kfsc.run call first.
        let e = plan(&spec).unwrap_err();
        assert!(e.to_string().contains(needle), "{needle:?} not in {e}");
        assert!(run_unit(&spec, 0).is_err());
    }
}

#[test]
fn feedthrough_false_fixes_d_at_zero_in_every_trial() {
    // The truth has D = 0.4 and the input variance is 2: a model with D^ = 0 pays at least
    // tr(D Sigma_u D') = 0.32 in J_output^2 (the feedthrough term of evaluate_with_inputs is
    // one of its nonnegative summands), while estimating D leaves a small error.
    let mut spec = input_spec(&[4000], 4, WHITE);
    let estimated = run_all(&spec, 2);
    spec.identification.feedthrough = Some(false);
    assert!(
        !trial_input(&spec, &spec.system.as_ref().unwrap().to_model().unwrap().to_innovations().unwrap(), &[])
            .unwrap()
            .unwrap()
            .feedthrough
    );
    let fixed = run_all(&spec, 2);
    for (e, f) in estimated.iter().zip(&fixed) {
        let (je, jf) = (e.ce.unwrap().j_output, f.ce.unwrap().j_output);
        assert!(jf * jf >= 0.32 * (1.0 - 1e-9), "feedthrough = false: J_output {jf}");
        assert!(je < 0.3, "feedthrough estimated: J_output {je}");
    }
}

/// The spec default `refine = "pem"` runs with an input (the refinement over `A, C, K, B, D`),
/// and its trials are no worse than those without refinement on the same draws.
#[test]
fn a_white_input_run_with_the_default_refinement_runs() {
    let mut spec = input_spec(&[1000], 6, WHITE);
    spec.identification.refine = "pem".into();
    let pem = run_all(&spec, 1);
    let none = run_all(&input_spec(&[1000], 6, WHITE), 1);
    let ce = |rows: &[TrialRow]| -> Vec<f64> { rows.iter().map(|r| r.ce.as_ref().unwrap().j_output).collect() };
    let (a, b) = (ce(&pem), ce(&none));
    assert!(a.iter().all(|j| j.is_finite() && *j > 0.0), "{a:?}");
    let median = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        (v[2] + v[3]) / 2.0
    };
    assert!(median(&a) <= median(&b), "median CE J_output {} with PEM against {} without", median(&a), median(&b));
}
