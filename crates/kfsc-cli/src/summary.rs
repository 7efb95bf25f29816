//! The human summary `kfsc run` prints: one trial in detail, or a table of the statistics.

use std::path::Path;

use kfsc_core::experiment::{Report, Summary, SweepReport, TrialRow};
use kfsc_core::InnovationsModel;

fn num(x: f64) -> String {
    if x.is_infinite() {
        "inf".into()
    } else if x.is_nan() {
        "-".into()
    } else if x.abs() >= 1e6 {
        format!("{x:.3e}")
    } else {
        format!("{x:.4}")
    }
}

/// Lines of a table: every column right-aligned to its widest cell (header included), the
/// groups of columns (their sizes in `groups`) separated by ` | `, indented by two spaces.
fn table(groups: &[usize], header: &[&str], rows: &[Vec<String>]) -> Vec<String> {
    let mut widths: Vec<usize> = header.iter().map(|h| h.len()).collect();
    for row in rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(cell.len());
        }
    }
    let line = |cells: &[String]| {
        let mut text = String::from(" ");
        let (mut group, mut left) = (0, groups.first().copied().unwrap_or(usize::MAX));
        for (cell, w) in cells.iter().zip(&widths) {
            if left == 0 {
                text.push_str(" |");
                group += 1;
                left = groups.get(group).copied().unwrap_or(usize::MAX);
            }
            text.push_str(&format!(" {cell:>w$}"));
            left -= 1;
        }
        text
    };
    let header: Vec<String> = header.iter().map(|h| h.to_string()).collect();
    std::iter::once(line(&header)).chain(rows.iter().map(|r| line(r))).collect()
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
        let mut lines: Vec<(&str, String, String)> = Vec::new();
        if let Some(ce) = &row.ce {
            lines.push(("CE filter", num(ce.j_state), num(ce.j_output)));
        }
        if let Some(rb) = &row.robust {
            lines.push(("robust filter", num(rb.j_state), num(rb.j_output)));
        }
        lines.push(("optimal Kalman filter", num(0.0), num(0.0)));
        let w = lines.iter().map(|(_, a, b)| a.len().max(b.len())).max().unwrap_or(0).max(8) + 4;
        println!("  {:<28}{:>w$}{:>w$}", "", "J_state", "J_output");
        for (name, a, b) in &lines {
            println!("  {name:<28}{a:>w$}{b:>w$}");
        }
        println!(
            "  (J is the excess over the optimal filter, whose one-step output error is tr(R) = {})",
            num(trace_r)
        );
    } else {
        println!("kfsc run: {} trials in {:.1} s; J_state (excess over the optimal filter)", rows.len(), wall);
        let cols = |s: Option<Summary>| {
            s.map_or(["-".to_string(), "-".into(), "-".into(), "-".into()], |v| {
                [num(v.median), num(v.mean), num(v.p97_5), num(v.max)]
            })
        };
        let body: Vec<Vec<String>> = rep
            .per_samples
            .iter()
            .map(|s| {
                let mut cells = vec![
                    s.samples.to_string(),
                    s.trials.to_string(),
                    s.failed.to_string(),
                    s.robust_failed.to_string(),
                ];
                cells.extend(cols(s.all.ce_j_state));
                cells.extend(cols(s.all.robust_j_state));
                cells.extend([percent(s.conditioned_frequency), num(s.worst_case_reduction)]);
                cells
            })
            .collect();
        let header = [
            "T", "trials", "fail", "r.fail", "CE med", "mean", "p97.5", "max", "rob med", "mean", "p97.5", "max",
            "event", "worst x",
        ];
        for line in table(&[4, 4, 4, 2], &header, &body) {
            println!("{line}");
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
    let mut header: Vec<&str> = rep.sweep.iter().map(String::as_str).collect();
    header.extend(["T", "trials", "fail", "CE med", "p97.5", "rob med", "p97.5", "worst x"]);
    let mut body = Vec::new();
    for p in &rep.points {
        for s in &p.per_samples {
            let (c, r) = (s.all.ce_j_state, s.all.robust_j_state);
            let mut cells: Vec<String> = p.values.values().map(|v| v.to_string()).collect();
            cells.extend([s.samples.to_string(), s.trials.to_string(), s.failed.to_string()]);
            cells.extend([opt(c.map(|v| v.median)), opt(c.map(|v| v.p97_5))]);
            cells.extend([opt(r.map(|v| v.median)), opt(r.map(|v| v.p97_5)), num(s.worst_case_reduction)]);
            body.push(cells);
        }
    }
    for line in table(&[rep.sweep.len() + 3, 2, 2, 1], &header, &body) {
        println!("{line}");
    }
    println!("  event: rho(A^ - L_CE C^) > {}; worst x: worst CE J / worst robust J on it", rep.condition_rho);
    println!(
        "  wrote {}/{{report.json, summary.csv, trials.jsonl, run.json, spec.json, manifest.json, fig_sweep.svg}}",
        out.display()
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_columns_stay_aligned_when_values_grow() {
        let rows = vec![
            vec!["500".to_string(), num(0.5), num(12.25), percent(0.1)],
            vec!["20000".to_string(), num(1234.5678), num(98765.4321), percent(1.0)],
            vec!["1000000".to_string(), num(2.5e9), num(f64::INFINITY), percent(f64::NAN)],
        ];
        let lines = table(&[1, 2, 1], &["T", "CE med", "max", "event"], &rows);
        assert_eq!(lines.len(), 4);
        let bars = |l: &str| l.char_indices().filter(|(_, c)| *c == '|').map(|(i, _)| i).collect::<Vec<_>>();
        assert_eq!(bars(&lines[0]).len(), 2);
        for l in &lines {
            assert_eq!(bars(l), bars(&lines[0]), "{lines:#?}");
            assert_eq!(l.len(), lines[0].len(), "{lines:#?}");
        }
        assert!(lines[3].contains("2.500e9") && lines[2].contains("1234.5678"));
    }
}
