//! The figures of a run with one sample length, where a curve against `T` would be a
//! single dot: `fig2.svg` shows the distribution of `J_state` over the trials for both
//! filters (every trial a dot, sorted, with the median and the 97.5th percentile marked),
//! and `fig_bounds.svg` the achieved medians next to the medians of the bounds of
//! Theorems 1 and 3, each with its value written out.

use std::path::Path;

use kfsc_core::experiment::{percentile, Report, TrialRow};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::axes::{label, log_axis};
use super::{draw_err, finite_positive, log_range, CE, ROBUST};
use crate::error::CliResult;

/// Tick labels of a categorical axis over `names` (at 0, 1, ...).
fn category_label(names: &[String]) -> impl Fn(&f64) -> String + '_ {
    move |v| {
        let i = v.round();
        if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() {
            names[i as usize].clone()
        } else {
            String::new()
        }
    }
}

/// `J_state` of every trial at the run's one sample length, per filter.
pub fn fig2(path: &Path, rows: &[TrialRow], rep: &Report) -> CliResult<()> {
    let e = draw_err(path);
    let t = rep.per_samples.first().map_or(0, |s| s.samples);
    let values = |ce: bool| -> Vec<f64> {
        let mut v: Vec<f64> = rows
            .iter()
            .filter(|r| r.samples == t)
            .filter_map(|r| if ce { r.ce } else { r.robust }.map(|f| f.j_state))
            .filter_map(finite_positive)
            .collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let filters = [("CE filter", CE, values(true)), ("robust filter", ROBUST, values(false))];
    let trials = rows.iter().filter(|r| r.samples == t).count();
    let root = SVGBackend::new(path, (1000, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (y, y_ticks) = log_axis(log_range(filters.iter().flat_map(|(_, _, v)| v.iter().copied())));
    let names: Vec<String> = filters.iter().map(|(n, _, v)| format!("{n} ({} trials)", v.len())).collect();
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("J_state of each of the {trials} trial(s) at T = {t} (one sample length)"), ("sans-serif", 20))
        .margin(14)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(-0.5f64..1.5, y.log_scale().with_key_points(y_ticks))
        .map_err(&e)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(5)
        .x_label_formatter(&category_label(&names))
        .max_light_lines(3)
        .y_label_formatter(&|v| label(*v))
        .x_desc("each dot a trial, sorted left to right; bar: median, dashes: 97.5th percentile")
        .y_desc("J_state")
        .draw()
        .map_err(&e)?;
    for (i, (_, color, v)) in filters.iter().enumerate() {
        let (n, x0) = (v.len(), i as f64);
        if n == 0 {
            continue;
        }
        let spread = |k: usize| if n == 1 { x0 } else { x0 - 0.3 + 0.6 * k as f64 / (n - 1) as f64 };
        chart
            .draw_series(v.iter().enumerate().map(|(k, &j)| Circle::new((spread(k), j), 3, color.filled())))
            .map_err(&e)?;
        let (median, tail) = (percentile(v, 50.0), percentile(v, 97.5));
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(x0 - 0.35, median), (x0 + 0.35, median)],
                BLACK.stroke_width(2),
            )))
            .map_err(&e)?;
        chart
            .draw_series(DashedLineSeries::new([(x0 - 0.35, tail), (x0 + 0.35, tail)], 6, 4, color.stroke_width(2)))
            .map_err(&e)?;
        let style = ("sans-serif", 14).into_font().color(&BLACK).pos(Pos::new(HPos::Left, VPos::Bottom));
        chart
            .draw_series([
                Text::new(format!("median {median:.4}"), (x0 - 0.35, median * 1.02), style.clone()),
                Text::new(format!("97.5th percentile {tail:.4}"), (x0 - 0.35, tail * 1.02), style),
            ])
            .map_err(&e)?;
    }
    root.present().map_err(&e)
}

/// The achieved median `J_state` of both filters and the median bounds of Theorems 1 and 3
/// (over the trials where their conditions held) at the one sample length.
pub fn fig_bounds(path: &Path, rep: &Report) -> CliResult<()> {
    let e = draw_err(path);
    let Some(s) = rep.per_samples.first() else {
        return Ok(());
    };
    let g = s.guarantees;
    let items: [(&str, RGBColor, bool, Option<f64>); 4] = [
        ("CE: achieved J", CE, false, s.all.ce_j_state.map(|v| v.median)),
        ("Theorem 1 bound", CE, true, g.and_then(|g| g.theorem1_median_bound)),
        ("robust: achieved J", ROBUST, false, s.all.robust_j_state.map(|v| v.median)),
        ("Theorem 3 bound (9)", ROBUST, true, g.and_then(|g| g.theorem3_median_bound)),
    ];
    let root = SVGBackend::new(path, (1000, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (y, y_ticks) = log_axis(log_range(items.iter().filter_map(|i| i.3)));
    let (t1, t3, n) = g.map_or((0, 0, 0), |g| (g.theorem1_held, g.theorem3_held, g.evaluated));
    let names: Vec<String> = items
        .iter()
        .map(
            |(name, _, _, v)| {
                if v.and_then(finite_positive).is_some() {
                    name.to_string()
                } else {
                    format!("{name}: none")
                }
            },
        )
        .collect();
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("T = {}: median J_state and the paper's bounds (Theorem 1 held in {t1}, Theorem 3 in {t3} of {n} trials)", s.samples),
            ("sans-serif", 18),
        )
        .margin(14)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(-0.5f64..3.5, y.log_scale().with_key_points(y_ticks))
        .map_err(&e)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(9)
        .x_label_formatter(&category_label(&names))
        .max_light_lines(3)
        .y_label_formatter(&|v| label(*v))
        .x_desc("medians over the trials (a bound: over the trials where its conditions held)")
        .y_desc("J_state")
        .draw()
        .map_err(&e)?;
    for (i, (_, color, bound, value)) in items.into_iter().enumerate() {
        let Some(v) = value.and_then(finite_positive) else {
            continue;
        };
        let x = i as f64;
        if bound {
            chart.draw_series(std::iter::once(TriangleMarker::new((x, v), 8, color.filled()))).map_err(&e)?;
        } else {
            chart.draw_series(std::iter::once(Circle::new((x, v), 7, color.filled()))).map_err(&e)?;
        }
        let style = ("sans-serif", 14).into_font().color(&BLACK).pos(Pos::new(HPos::Center, VPos::Bottom));
        chart.draw_series(std::iter::once(Text::new(format!("{v:.4}"), (x, v * 1.3), style))).map_err(&e)?;
    }
    root.present().map_err(&e)
}
