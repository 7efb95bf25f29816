//! The human summary `kfsc run` prints: one trial in detail, or a table of the statistics.

use std::path::Path;

use kfsc_core::experiment::{Report, Summary, SweepReport, TrialRow};
use kfsc_core::InnovationsModel;

fn num(x: f64) -> String {
    if x.is_infinite() {
        "inf".into()
    } else if x.is_nan() {
        "-".into()
    } else {
        format!("{x:.4}")
    }
}

fn percent(x: f64) -> String {
    if x.is_finite() {
        format!("{:.1}%", 100.0 * x)
    } else {
        "-".into()
    }
}

fn opt(x: Option<f64>) -> String {
    x.map_or("-".into(), num)
}

/// Prints the summary of a finished run to stdout.
pub fn print(rows: &[TrialRow], rep: &Report, truth: &InnovationsModel, out: &Path, wall: f64) {
    let trace_r: f64 = (0..truth.m()).map(|i| truth.r()[(i, i)]).sum();
    if let [row] = rows {
        println!("kfsc run: one trial, T = {} samples (seed {})", row.samples, row.seed);
        if let Some(f) = &row.failure {
            println!("  the trial failed: {f}");
        }
        if let Some(f) = &row.ce_failure {
            println!("  the CE filter failed: {f}");
        }
        if let Some(f) = &row.robust_failure {
            println!("  the robust filter failed: {f}");
        }
        println!("  identified model:  rho(A^ - K^ C^) = {}", opt(row.rho_a_minus_kc));
        println!(
            "  CE filter:         rho(A^ - L C^) = {}{}",
            opt(row.rho_ce),
            if row.ce_used_riccati == Some(true) { " (Riccati path)" } else { " (L = K^)" }
        );
        println!(
            "  robust filter:     C_min = {}, solved at C = {}, status {}, policy {}",
            opt(row.c_min),
            opt(row.robust_bound),
            row.robust_status.as_deref().unwrap_or("-"),
            row.robust_policy.as_deref().unwrap_or("-")
        );
        println!("  {:<28}{:>12}{:>12}", "", "J_state", "J_output");
        if let Some(ce) = &row.ce {
            println!("  {:<28}{:>12}{:>12}", "CE filter", num(ce.j_state), num(ce.j_output));
        }
        if let Some(rb) = &row.robust {
            println!("  {:<28}{:>12}{:>12}", "robust filter", num(rb.j_state), num(rb.j_output));
        }
        println!("  {:<28}{:>12}{:>12}", "optimal Kalman filter", num(0.0), num(0.0));
        println!(
            "  (J is the excess over the optimal filter, whose one-step output error is tr(R) = {})",
            num(trace_r)
        );
    } else {
        println!("kfsc run: {} trials in {:.1} s; J_state (excess over the optimal filter)", rows.len(), wall);
        println!(
            "  {:>7} {:>6} {:>5} {:>5} | {:>8} {:>8} {:>8} {:>8} | {:>8} {:>8} {:>8} {:>8} | {:>6} {:>8}",
            "T",
            "trials",
            "fail",
            "r.fail",
            "CE med",
            "mean",
            "p97.5",
            "max",
            "rob med",
            "mean",
            "p97.5",
            "max",
            "event",
            "worst x"
        );
        let cols = |s: Option<Summary>| {
            s.map_or(["-".to_string(), "-".into(), "-".into(), "-".into()], |v| {
                [num(v.median), num(v.mean), num(v.p97_5), num(v.max)]
            })
        };
        for s in &rep.per_samples {
            let c = cols(s.all.ce_j_state);
            let r = cols(s.all.robust_j_state);
            println!(
                "  {:>7} {:>6} {:>5} {:>5} | {:>8} {:>8} {:>8} {:>8} | {:>8} {:>8} {:>8} {:>8} | {:>6} {:>8}",
                s.samples,
                s.trials,
                s.failed,
                s.robust_failed,
                c[0],
                c[1],
                c[2],
                c[3],
                r[0],
                r[1],
                r[2],
                r[3],
                percent(s.conditioned_frequency),
                num(s.worst_case_reduction)
            );
        }
        println!("  fail: no filter could be designed (left out); r.fail: the robust design failed (CE kept)");
        for s in &rep.per_samples {
            for (what, reasons) in [("failed trials", &s.failures), ("robust failures", &s.robust_failures)] {
                if let Some((why, count)) = reasons.iter().max_by_key(|(_, c)| **c) {
                    println!("  T = {:>7}: {what}: most often ({count}x) {why}", s.samples);
                }
            }
        }
        println!(
            "  slope of log median J against log T: CE {}, robust {} (theory: -0.5)",
            opt(rep.slope.ce_j_state),
            opt(rep.slope.robust_j_state)
        );
        println!("  event: rho(A^ - L_CE C^) > {}; worst x: worst CE J / worst robust J on it", rep.condition_rho);
        for s in &rep.per_samples {
            if let Some(g) = s.guarantees {
                println!(
                    "  T = {:>7}: Theorem 1 held in {}/{} (median bound/J {}), Theorem 3 in {}/{} (median bound/J {}), median eps {}",
                    s.samples,
                    g.theorem1_held,
                    g.evaluated,
                    opt(g.theorem1_median_ratio),
                    g.theorem3_held,
                    g.evaluated,
                    opt(g.theorem3_median_ratio),
                    opt(g.median_eps)
                );
            }
        }
    }
    println!(
        "  wrote {}/{{report.json, summary.csv, trials.jsonl, run.json, spec.json, manifest.json, fig2.svg, fig3.svg, fig_bounds.svg}}",
        out.display()
    );
}

/// Prints the summary of a finished sweep: per point and sample length, the median and
/// 97.5th percentile of both filters' `J_state`.
pub fn print_sweep(trials: usize, rep: &SweepReport, out: &Path, wall: f64) {
    println!(
        "kfsc run: a sweep of {} over {} points, {trials} trials in {wall:.1} s; J_state (excess over the optimal filter)",
        rep.sweep.join(", "),
        rep.points.len()
    );
    let width = rep.sweep.iter().map(|k| k.len()).max().unwrap_or(0).max(8);
    let header: Vec<String> = rep.sweep.iter().map(|k| format!("{k:>width$}")).collect();
    println!(
        "  {} {:>7} {:>6} {:>5} | {:>8} {:>8} | {:>8} {:>8} | {:>8}",
        header.join(" "),
        "T",
        "trials",
        "fail",
        "CE med",
        "p97.5",
        "rob med",
        "p97.5",
        "worst x"
    );
    for p in &rep.points {
        let values: Vec<String> = p.values.values().map(|v| format!("{:>width$}", v.to_string())).collect();
        for s in &p.per_samples {
            let c = s.all.ce_j_state;
            let r = s.all.robust_j_state;
            println!(
                "  {} {:>7} {:>6} {:>5} | {:>8} {:>8} | {:>8} {:>8} | {:>8}",
                values.join(" "),
                s.samples,
                s.trials,
                s.failed,
                opt(c.map(|v| v.median)),
                opt(c.map(|v| v.p97_5)),
                opt(r.map(|v| v.median)),
                opt(r.map(|v| v.p97_5)),
                num(s.worst_case_reduction)
            );
        }
    }
    println!("  event: rho(A^ - L_CE C^) > {}; worst x: worst CE J / worst robust J on it", rep.condition_rho);
    println!(
        "  wrote {}/{{report.json, summary.csv, trials.jsonl, run.json, spec.json, manifest.json, fig_sweep.svg}}",
        out.display()
    );
}
