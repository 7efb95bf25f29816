//! Tests of the experiment: seeds, statistics, plans, sweeps, rows.

use super::*;
use crate::spec::{SamplesSpec, Spec, SweepValue};
use std::sync::atomic::AtomicBool;

#[test]
fn seeds_are_pure_and_distinct() {
    assert_eq!(trial_seed(1, 500, 3), trial_seed(1, 500, 3));
    let mut seen = std::collections::HashSet::new();
    for t in [500, 1000] {
        for i in 0..100 {
            assert!(seen.insert(trial_seed(7, t, i)));
        }
    }
    assert_ne!(trial_seed(1, 500, 3), trial_seed(2, 500, 3));
}

#[test]
fn percentiles_interpolate_like_numpy_and_propagate_inf() {
    let v = [1.0, 2.0, 3.0, 4.0];
    assert_eq!(percentile(&v, 50.0), 2.5);
    assert!((percentile(&v, 95.0) - 3.85).abs() < 1e-12);
    assert_eq!(percentile(&v, 100.0), 4.0);
    let w = [1.0, 2.0, f64::INFINITY];
    assert_eq!(percentile(&w, 50.0), 2.0);
    assert_eq!(percentile(&w, 97.5), f64::INFINITY);
    let s = Summary::of(&w).unwrap();
    assert_eq!(s.mean, f64::INFINITY);
    assert_eq!(s.max, f64::INFINITY);
}

#[test]
fn slope_of_a_power_law() {
    let pts: Vec<(f64, f64)> = [500.0, 1000.0, 4000.0].iter().map(|&t: &f64| (t, 3.0 * t.powf(-0.5))).collect();
    assert!((loglog_slope(&pts).unwrap() + 0.5).abs() < 1e-12);
    assert_eq!(loglog_slope(&pts[..1]), None);
}

fn row(samples: usize, trial: usize, ce: f64, rob: f64, rho: f64) -> TrialRow {
    TrialRow {
        point: 0,
        samples,
        trial,
        seed: 0,
        ce: Some(FilterError { j_state: ce, j_output: ce / 2.0 }),
        robust: Some(FilterError { j_state: rob, j_output: rob / 2.0 }),
        rho_a_minus_kc: Some(rho),
        bd_route: None,
        rho_ce: Some(rho),
        ce_used_riccati: Some(false),
        robust_status: Some("solved".into()),
        robust_policy: Some(if trial == 0 { "relax" } else { "none" }.into()),
        robust_bound: Some(10.0),
        c_min: Some(5.0),
        regularization_rule: Some("fixed".into()),
        guarantees: None,
        failure: None,
        ce_failure: None,
        robust_failure: None,
        timings: Timings::default(),
    }
}

#[test]
fn statistics_of_hand_made_rows() {
    let mut rows = vec![
        row(100, 0, 1.0, 2.0, 0.5),
        row(100, 1, 3.0, 1.0, 0.99),
        row(100, 2, 70.0, 5.0, 0.98),
        row(400, 0, 0.5, 0.5, 0.1),
        row(400, 1, 0.5, 0.25, 0.2),
    ];
    let mut failed = row(400, 2, 0.0, 0.0, 0.0);
    failed.ce = None;
    failed.robust = None;
    failed.failure = Some("ce design: no stabilizing Riccati solution: eigenvalue 1".into());
    rows.push(failed);
    rows.reverse(); // order of arrival must not matter
    let rep = report(&rows, 0.97);
    assert_eq!(rep.per_samples.len(), 2);
    let a = &rep.per_samples[0];
    assert_eq!((a.samples, a.trials, a.failed), (100, 3, 0));
    let ce = a.all.ce_j_state.unwrap();
    assert_eq!((ce.median, ce.max, ce.count), (3.0, 70.0, 3));
    assert!((ce.mean - 74.0 / 3.0).abs() < 1e-12);
    assert_eq!(a.conditioned_count, 2);
    assert!((a.conditioned_frequency - 2.0 / 3.0).abs() < 1e-12);
    assert_eq!(a.worst_case_reduction, 70.0 / 5.0);
    assert_eq!(a.max_robust_over_ce, 2.0);
    assert_eq!(a.relaxed, 1);
    let b = &rep.per_samples[1];
    assert_eq!((b.trials, b.failed), (3, 1));
    assert_eq!(b.failures.values().sum::<usize>(), 1);
    assert_eq!(b.conditioned_count, 0);
    assert!(b.worst_case_reduction.is_nan());
    // Medians 3 at T = 100 and 0.5 at T = 400: slope log(1/6)/log(4).
    let want = (0.5f64 / 3.0).ln() / 4f64.ln();
    assert!((rep.slope.ce_j_state.unwrap() - want).abs() < 1e-12);
}

fn paper_spec(sweep: bool) -> Spec {
    use crate::spec::SystemSpec;
    let mut spec = Spec {
        system: Some(SystemSpec {
            a: vec![vec![0.8, 1.0, 0.0], vec![0.0, 0.9, 1.0], vec![0.0, 0.0, 0.9]],
            c: vec![vec![1.0, 0.0, 0.0]],
            k: Some(vec![vec![1.532], vec![0.9401], vec![0.1923]]),
            r: vec![vec![10.6414]],
            q: None,
            s: None,
            allow_unstable: false,
            b: None,
            d: None,
        }),
        ..Default::default()
    };
    spec.experiment.samples = SamplesSpec::Many(vec![600, 300]);
    spec.experiment.trials = 5;
    spec.experiment.block = 2;
    if sweep {
        spec.sweep.insert("robust.regularization".into(), vec![SweepValue::Number(5.0), SweepValue::Number(20.0)]);
        spec.sweep.insert("identification.past".into(), vec![SweepValue::Number(4.0), SweepValue::Number(6.0)]);
    }
    spec
}

#[test]
fn units_are_numbered_point_major_and_cover_every_trial_once() {
    let spec = paper_spec(true);
    let p = plan(&spec).unwrap();
    assert_eq!((p.points.len(), p.samples.clone(), p.units.len()), (4, vec![300, 600], 4 * 2 * 3));
    let u = &p.units[4];
    assert_eq!((u.index, u.point, u.samples, u.trial_start, u.trial_end), (4, 0, 600, 2, 4));
    assert_eq!(p.units[5].trial_end, 5);
    let keys: Vec<TrialKey> = p.units.iter().flat_map(|u| u.trials().collect::<Vec<_>>()).collect();
    assert_eq!(keys.len(), 4 * 2 * 5);
    assert_eq!(keys.iter().collect::<std::collections::HashSet<_>>().len(), keys.len());
    // Threads do not enter the plan or its hash; the trial count does.
    let mut other = spec.clone();
    other.experiment.threads = 3;
    assert_eq!(plan(&other).unwrap(), p);
    other.experiment.trials = 6;
    assert_ne!(spec_hash(&other), p.spec_hash);
}

#[test]
fn a_sweep_over_two_keys_reports_each_point_from_its_own_trials() {
    let spec = paper_spec(true);
    let p = plan(&spec).unwrap();
    let by_unit: Vec<TrialRow> = (0..p.units.len()).rev().flat_map(|i| run_unit(&spec, i).unwrap()).collect();
    let keys: Vec<TrialKey> = p.units.iter().flat_map(|u| u.trials().collect::<Vec<_>>()).collect();
    let parallel = run_trials(&spec, &p, &keys, 2, &AtomicBool::new(false), &|_| {}).unwrap();
    let strip = |mut rows: Vec<TrialRow>| {
        rows.iter_mut().for_each(|r| r.timings = Timings::default());
        rows.sort_by_key(TrialRow::key);
        rows
    };
    assert_eq!(strip(by_unit.clone()), strip(parallel));
    let RunReport::Sweep(rep) = report_for(&spec, &by_unit).unwrap() else { panic!("a sweep report") };
    assert_eq!(rep.sweep, vec!["identification.past".to_string(), "robust.regularization".to_string()]);
    assert_eq!(rep.points.len(), 4);
    for (i, pt) in rep.points.iter().enumerate() {
        assert_eq!(pt.values, p.points[i]);
        // Each point's statistics are those of the plain experiment at its settings.
        let at = spec.at_point(&p.points[i]).unwrap();
        let rows: Vec<TrialRow> = by_unit.iter().filter(|r| r.point == i).cloned().collect();
        let RunReport::Single(alone) = report_for(
            &at,
            &rows
                .iter()
                .cloned()
                .map(|mut r| {
                    r.point = 0;
                    r
                })
                .collect::<Vec<_>>(),
        )
        .unwrap() else {
            panic!("a single report")
        };
        // (JSON, since NaN != NaN.)
        let json = |v: &Vec<SampleStats>| serde_json::to_string(v).unwrap();
        assert_eq!(json(&pt.per_samples), json(&alone.per_samples));
        assert_eq!(pt.per_samples.iter().map(|s| s.trials).collect::<Vec<_>>(), vec![5, 5]);
    }
    // Common random numbers: a trial has the same seed at every point.
    let seeds = |i: usize| {
        by_unit
            .iter()
            .filter(|r| r.point == i)
            .map(|r| (r.key().samples, r.trial, r.seed))
            .collect::<std::collections::BTreeSet<_>>()
    };
    assert_eq!(seeds(0), seeds(3));
    // The robust bound follows the point's regularization (5 or 20, unless relaxed).
    let pt1 = by_unit.iter().find(|r| r.point == 1 && r.robust_policy.as_deref() == Some("none")).unwrap();
    assert_eq!(pt1.robust_bound, Some(20.0));
    assert_eq!(p.missing_units(&by_unit), Vec::<usize>::new());
    let partial: Vec<TrialRow> = by_unit.iter().filter(|r| !(r.point == 2 && r.trial == 4)).cloned().collect();
    assert_eq!(p.missing_units(&partial), vec![2 * 6 + 2, 2 * 6 + 5]);
}

#[test]
fn infinite_errors_round_trip_through_json() {
    let mut r = row(100, 0, 1.0, 2.0, 0.5);
    r.ce = Some(FilterError { j_state: f64::INFINITY, j_output: 0.25 });
    let text = serde_json::to_string(&r).unwrap();
    assert!(text.contains("\"j_state\":\"inf\""), "{text}");
    let back: TrialRow = serde_json::from_str(&text).unwrap();
    assert_eq!(back, r);
}

#[test]
fn a_robust_failure_keeps_the_ce_row() {
    // C = 1e-3 is far below C_min on every identified model, and the `error` policy refuses
    // to relax: every robust design fails, every CE design stands.
    let mut spec = paper_spec(false);
    spec.robust.regularization = crate::spec::RegularizationSpec::Value(1e-3);
    spec.robust.on_infeasible = "error".into();
    spec.experiment.guarantees = false;
    let p = plan(&spec).unwrap();
    let keys: Vec<TrialKey> = p.units.iter().flat_map(|u| u.trials().collect::<Vec<_>>()).collect();
    let rows = run_trials(&spec, &p, &keys, 1, &AtomicBool::new(false), &|_| {}).unwrap();
    assert_eq!(rows.len(), 10);
    for r in &rows {
        assert!(r.failure.is_none(), "{:?}", r.failure);
        assert!(r.ce.is_some() && r.robust.is_none());
        let why = r.robust_failure.as_deref().unwrap_or_default();
        assert!(why.starts_with("robust design: problem (7) is infeasible"), "{why}");
        assert!(r.guarantees.is_none());
    }
    let RunReport::Single(rep) = report_for(&spec, &rows).unwrap() else { panic!("a single report") };
    for s in &rep.per_samples {
        assert_eq!((s.trials, s.failed, s.robust_failed, s.ce_failed), (5, 0, 5, 0));
        assert_eq!(s.robust_failures.values().sum::<usize>(), 5);
        assert_eq!(s.all.ce_j_state.map(|c| c.count), Some(5));
        assert!(s.all.robust_j_state.is_none());
        assert!(s.max_robust_over_ce.is_nan());
    }
    // The CE rows are those of a run whose robust designs succeed: the same J.
    let ok = run_trials(&paper_spec(false), &p, &keys, 1, &AtomicBool::new(false), &|_| {}).unwrap();
    for (a, b) in rows.iter().zip(&ok) {
        assert_eq!(a.ce, b.ce);
    }
}

#[test]
fn a_run_over_budget_is_refused_by_the_plan() {
    let mut spec = paper_spec(false);
    spec.experiment.trials = usize::MAX / 2;
    let e = plan(&spec).unwrap_err();
    assert!(matches!(e, crate::Error::OverBudget { .. }) && e.to_string().contains("--trials"), "{e}");
    let mut spec = paper_spec(false);
    spec.experiment.samples = SamplesSpec::One(1 << 50);
    let e = plan(&spec).unwrap_err();
    assert!(e.to_string().contains("--samples"), "{e}");
}
