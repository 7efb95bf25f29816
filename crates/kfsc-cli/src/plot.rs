//! The figures of a run, as SVG (plotters, no system libraries): `fig2.svg`, J against the
//! sample length with mean and percentile bands for both filters (the paper's Figure 2),
//! and `fig3.svg`, both filters' error distributions on the conditioning event (Figure 3);
//! with a `[sweep]`, `fig_sweep.svg`: median and 97.5th percentile of `J_state` against the
//! swept parameter, one line per sample length. A run of one sample length has no
//! J-against-T curve: its `fig2.svg` is the distribution of `J` over the trials, and its
//! `fig_bounds.svg` compares the achieved `J` with the bounds at that length ([`single`]).
//! Every log axis has its ticks from [`axes`]: labelled ends, no label twice.

mod axes;
mod single;

use std::path::Path;

use kfsc_core::experiment::{report, report_for, Report, RunReport, Summary, SweepReport, TrialRow};
use plotters::coord::combinators::WithKeyPoints;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use self::axes::{label, log_axis, value_axis};

use crate::args::PlotArgs;
use crate::error::{CliError, CliResult};
use crate::run::{read_rows, read_spec_json};

const CE: RGBColor = RGBColor(200, 60, 40);
const ROBUST: RGBColor = RGBColor(30, 90, 180);

use crate::error::draw_error as draw_err;

/// `kfsc plot RUN_DIR`: recomputes the statistics from `trials.jsonl` and redraws.
pub fn redraw(args: &PlotArgs) -> CliResult<()> {
    let rows = read_rows(&args.run_dir.join("trials.jsonl"))?;
    if rows.is_empty() {
        return Err(CliError::input(format!("{}: trials.jsonl has no rows", args.run_dir.display())));
    }
    let rep = if args.run_dir.join("spec.json").exists() {
        let spec = read_spec_json(&args.run_dir)?;
        report_for(&spec, &rows).map_err(|e| CliError::core(args.run_dir.join("spec.json").display(), e))?
    } else {
        // A run folder from before spec.json: the threshold is in its report.
        let condition_rho = std::fs::read_to_string(args.run_dir.join("report.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| v["condition_rho"].as_f64())
            .unwrap_or(0.97);
        RunReport::Single(report(&rows, condition_rho))
    };
    let out = args.output.as_ref().unwrap_or(&args.run_dir);
    std::fs::create_dir_all(out).map_err(|e| CliError::input(format!("{}: cannot create: {e}", out.display())))?;
    figures(out, &rows, &rep)?;
    match rep {
        RunReport::Single(_) => println!("wrote {}/fig2.svg, fig3.svg and fig_bounds.svg", out.display()),
        RunReport::Sweep(_) => println!("wrote {}/fig_sweep.svg", out.display()),
    }
    Ok(())
}

/// Draws the figures into `out`: the paper's three, or `fig_sweep.svg` for a sweep.
pub fn figures(out: &Path, rows: &[TrialRow], rep: &RunReport) -> CliResult<()> {
    match rep {
        RunReport::Single(rep) if rep.per_samples.len() == 1 => {
            single::fig2(&out.join("fig2.svg"), rows, rep)?;
            fig3(&out.join("fig3.svg"), rows, rep)?;
            single::fig_bounds(&out.join("fig_bounds.svg"), rep)
        }
        RunReport::Single(rep) => {
            fig2(&out.join("fig2.svg"), rep)?;
            fig3(&out.join("fig3.svg"), rows, rep)?;
            fig_bounds(&out.join("fig_bounds.svg"), rep)
        }
        RunReport::Sweep(rep) => fig_sweep(&out.join("fig_sweep.svg"), rep),
    }
}

/// A log axis with the ticks of [`axes`].
type LogAxis = WithKeyPoints<LogCoord<f64>>;
type SweepChart<'a, X> = ChartContext<'a, SVGBackend<'a>, Cartesian2d<X, LogAxis>>;
type DrawResult<'a> = Result<(), DrawingAreaErrorKind<<SVGBackend<'a> as DrawingBackend>::ErrorType>>;

/// One line of `fig_sweep.svg`: one sample length (and values of the other swept keys).
struct SweepLine {
    label: String,
    color: RGBColor,
    /// (parameter, median J).
    median: Vec<(f64, f64)>,
    /// (parameter, 97.5th percentile of J).
    tail: Vec<(f64, f64)>,
}

/// Draws a line: the median (solid, dots) and the 97.5th percentile (dashed, triangles).
fn sweep_line<'a, X: Ranged<ValueType = f64>>(chart: &mut SweepChart<'a, X>, line: &SweepLine) -> DrawResult<'a> {
    let (color, median, tail) = (line.color, line.median.clone(), line.tail.clone());
    chart
        .draw_series(LineSeries::new(median.clone(), color.stroke_width(2)))?
        .label(line.label.as_str())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    chart.draw_series(median.into_iter().map(|q| Circle::new(q, 3, color.filled())))?;
    chart.draw_series(DashedLineSeries::new(tail.clone(), 6, 4, color.stroke_width(2)))?;
    chart.draw_series(tail.into_iter().map(|q| TriangleMarker::new(q, 4, color.filled())))?;
    Ok(())
}

fn legend<'a, X: Ranged<ValueType = f64>>(chart: &mut SweepChart<'a, X>) -> DrawResult<'a> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
}

/// The swept key drawn on the x axis: the numeric key with the most values (the first of
/// them on a tie), and its values at each point; `None` when no key is numeric.
fn sweep_axis(rep: &SweepReport) -> Option<(String, Vec<f64>)> {
    let key = rep
        .sweep
        .iter()
        .filter(|k| rep.points.iter().all(|p| p.values.get(*k).and_then(|v| v.as_f64()).is_some()))
        .max_by_key(|k| {
            let mut v: Vec<f64> = rep.points.iter().filter_map(|p| p.values[*k].as_f64()).collect();
            v.sort_by(f64::total_cmp);
            v.dedup();
            (v.len(), std::cmp::Reverse(rep.sweep.iter().position(|s| s == *k)))
        })?;
    Some((key.clone(), rep.points.iter().filter_map(|p| p.values[key].as_f64()).collect()))
}

/// Median (solid) and 97.5th percentile (dashed) of `J_state` against the swept parameter,
/// one line per sample length (and per value of the other swept keys), for the CE filter
/// (left) and the robust filter (right).
fn fig_sweep(path: &Path, rep: &SweepReport) -> CliResult<()> {
    let e = draw_err(path);
    let root = SVGBackend::new(path, (1200, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let Some((key, xs)) = sweep_axis(rep) else {
        root.draw_text(
            "no swept key takes numbers: see summary.csv",
            &("sans-serif", 18).into_text_style(&root),
            (400, 280),
        )
        .map_err(&e)?;
        return root.present().map_err(&e);
    };
    let root = root
        .titled(&format!("J_state against {key}: median (solid) and 97.5th percentile (dashed)"), ("sans-serif", 20))
        .map_err(&e)?;
    // A line: one sample length and one value of every other swept key.
    let mut lines: Vec<(usize, String, Vec<usize>)> = Vec::new();
    let lengths: Vec<usize> = {
        let mut t: Vec<usize> = rep.points.iter().flat_map(|p| p.per_samples.iter().map(|s| s.samples)).collect();
        t.sort_unstable();
        t.dedup();
        t
    };
    for &t in &lengths {
        for (i, p) in rep.points.iter().enumerate() {
            let others: Vec<String> =
                p.values.iter().filter(|(k, _)| **k != key).map(|(k, v)| format!("{k} = {v}")).collect();
            let label = [vec![format!("T = {t}")], others].concat().join(", ");
            match lines.iter_mut().find(|(_, l, _)| *l == label) {
                Some((_, _, pts)) => pts.push(i),
                None => lines.push((t, label, vec![i])),
            }
        }
    }
    type Pick = fn(&kfsc_core::experiment::PairSummary) -> Option<Summary>;
    let panels: [(&str, Pick); 2] =
        [("(a) certainty-equivalent filter", |p| p.ce_j_state), ("(b) robust filter (SLS)", |p| p.robust_j_state)];
    let series = |pick: Pick, stat: fn(&Summary) -> f64, t: usize, idx: &[usize]| -> Vec<(f64, f64)> {
        let mut pts: Vec<(f64, f64)> = idx
            .iter()
            .filter_map(|&i| {
                let s = rep.points[i].per_samples.iter().find(|s| s.samples == t)?;
                finite_positive(stat(&pick(&s.all)?)).map(|v| (xs[i], v))
            })
            .collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        pts
    };
    let y = log_range(lines.iter().flat_map(|&(t, _, ref idx)| {
        panels.iter().flat_map(move |(_, pick)| {
            [series(*pick, |s| s.median, t, idx), series(*pick, |s| s.p97_5, t, idx)].concat().into_iter().map(|p| p.1)
        })
    }));
    let (y, y_ticks) = log_axis(y.start..y.end * 4.0);
    let positive = xs.iter().all(|&x| x > 0.0);
    let (lo, hi) = xs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| (l.min(x), h.max(x)));
    let palette = [ROBUST, CE, RGBColor(40, 140, 60), RGBColor(130, 60, 160), RGBColor(200, 140, 20), BLACK];
    for (area, (title, pick)) in root.split_evenly((1, 2)).iter().zip(panels) {
        let mut chart = ChartBuilder::on(area);
        chart.caption(title, ("sans-serif", 18)).margin(12).x_label_area_size(40).y_label_area_size(60);
        let data: Vec<SweepLine> = lines
            .iter()
            .enumerate()
            .map(|(n, (t, label, idx))| SweepLine {
                label: label.clone(),
                color: palette[n % palette.len()],
                median: series(pick, |s| s.median, *t, idx),
                tail: series(pick, |s| s.p97_5, *t, idx),
            })
            .collect();
        // A log x axis for a positive parameter spanning a decade or more (such as C).
        if positive && hi >= 10.0 * lo {
            let (x, x_ticks) = value_axis(&xs, 1.2);
            let mut c = chart
                .build_cartesian_2d(
                    x.log_scale().with_key_points(x_ticks),
                    y.clone().log_scale().with_key_points(y_ticks.clone()),
                )
                .map_err(&e)?;
            c.configure_mesh()
                .max_light_lines(3)
                .x_label_formatter(&|v| label(*v))
                .y_label_formatter(&|v| label(*v))
                .x_desc(key.as_str())
                .y_desc("J_state")
                .draw()
                .map_err(&e)?;
            for line in &data {
                sweep_line(&mut c, line).map_err(&e)?;
            }
            legend(&mut c).map_err(&e)?;
        } else {
            let pad = if hi > lo { 0.05 * (hi - lo) } else { 0.5 };
            let x: RangedCoordf64 = (lo - pad..hi + pad).into();
            let mut c =
                chart.build_cartesian_2d(x, y.clone().log_scale().with_key_points(y_ticks.clone())).map_err(&e)?;
            c.configure_mesh()
                .x_labels(10)
                .max_light_lines(3)
                .y_label_formatter(&|v| label(*v))
                .x_desc(key.as_str())
                .y_desc("J_state")
                .draw()
                .map_err(&e)?;
            for line in &data {
                sweep_line(&mut c, line).map_err(&e)?;
            }
            legend(&mut c).map_err(&e)?;
        }
    }
    root.present().map_err(&e)
}

/// Achieved `J_state` (medians) against the medians of Theorem 1's and Theorem 3's bounds
/// over the trials where their conditions held.
fn fig_bounds(path: &Path, rep: &Report) -> CliResult<()> {
    let e = draw_err(path);
    let root = SVGBackend::new(path, (1000, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    type Pick = fn(&kfsc_core::experiment::SampleStats) -> Option<f64>;
    let series: [(String, RGBColor, bool, Pick); 4] = [
        ("CE filter, median achieved J".into(), CE, false, |s| s.all.ce_j_state.map(|v| v.median)),
        ("robust filter, median achieved J".into(), ROBUST, false, |s| s.all.robust_j_state.map(|v| v.median)),
        ("Theorem 1 bound (CE), median where its condition held".into(), CE, true, |s| {
            s.guarantees.and_then(|g| g.theorem1_median_bound)
        }),
        ("Theorem 3 bound (9) (robust), median where its premises held".into(), ROBUST, true, |s| {
            s.guarantees.and_then(|g| g.theorem3_median_bound)
        }),
    ];
    let pts = |f: Pick| -> Vec<(f64, f64)> {
        rep.per_samples.iter().filter_map(|s| f(s).and_then(finite_positive).map(|v| (s.samples as f64, v))).collect()
    };
    let ts: Vec<f64> = rep.per_samples.iter().map(|s| s.samples as f64).collect();
    let (x, x_ticks) = value_axis(&ts, 1.2);
    let y = log_range(series.iter().flat_map(|(_, _, _, f)| pts(*f).into_iter().map(|p| p.1)));
    // Room above the bounds for the legend.
    let (y, y_ticks) = log_axis(y.start..y.end * 20.0);
    let held: (usize, usize, usize) = rep
        .per_samples
        .iter()
        .filter_map(|s| s.guarantees)
        .fold((0, 0, 0), |a, g| (a.0 + g.evaluated, a.1 + g.theorem1_held, a.2 + g.theorem3_held));
    let title = format!(
        "Achieved J_state and the paper's bounds (Theorem 1 held in {} and Theorem 3 in {} of {} trials)",
        held.1, held.2, held.0
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x.log_scale().with_key_points(x_ticks), y.log_scale().with_key_points(y_ticks))
        .map_err(&e)?;
    chart
        .configure_mesh()
        .max_light_lines(3)
        .x_label_formatter(&|v| label(*v))
        .y_label_formatter(&|v| label(*v))
        .x_desc("samples T")
        .y_desc("J_state")
        .draw()
        .map_err(&e)?;
    for (i, (label, color, dashed, f)) in series.into_iter().enumerate() {
        let p = pts(f);
        if p.is_empty() {
            continue;
        }
        // The CE line is drawn wider and lighter, so that it shows under an equal robust one.
        let style = if i == 0 { color.mix(0.5).stroke_width(5) } else { color.stroke_width(2) };
        if dashed {
            chart
                .draw_series(DashedLineSeries::new(p.clone(), 8, 5, style))
                .map_err(&e)?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            chart.draw_series(p.into_iter().map(|q| TriangleMarker::new(q, 5, color.filled()))).map_err(&e)?;
        } else {
            chart
                .draw_series(LineSeries::new(p.clone(), style))
                .map_err(&e)?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            chart.draw_series(p.into_iter().map(|q| Circle::new(q, 4, color.filled()))).map_err(&e)?;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(&e)?;
    root.present().map_err(&e)
}

fn finite_positive(x: f64) -> Option<f64> {
    (x.is_finite() && x > 0.0).then_some(x)
}

/// The y range of a log axis covering `values` (finite, positive), with some margin.
fn log_range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values.filter_map(finite_positive).fold((f64::INFINITY, 0.0f64), |(l, h), v| (l.min(v), h.max(v)));
    if hi == 0.0 {
        0.01..10.0
    } else if lo == hi {
        lo / 2.0..hi * 2.0
    } else {
        lo / 1.5..hi * 1.5
    }
}

fn fig2(path: &Path, rep: &Report) -> CliResult<()> {
    let e = draw_err(path);
    let root = SVGBackend::new(path, (1200, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let root = root
        .titled(
            "Fig. 2: J_state against the sample length T (mean, median, 95% and 97.5% percentiles)",
            ("sans-serif", 20),
        )
        .map_err(&e)?;
    let ts: Vec<f64> = rep.per_samples.iter().map(|s| s.samples as f64).collect();
    let x = value_axis(&ts, 1.2);
    let y = log_range(rep.per_samples.iter().flat_map(|s| {
        [s.all.ce_j_state, s.all.robust_j_state].into_iter().flatten().flat_map(|v| [v.median, v.mean, v.p97_5])
    }));
    let y = log_axis(y);
    let panels = root.split_evenly((1, 2));
    type Panel = (&'static str, RGBColor, fn(&kfsc_core::experiment::PairSummary) -> Option<Summary>, Option<f64>);
    let pick: [Panel; 2] = [
        ("(a) certainty-equivalent filter", CE, |p| p.ce_j_state, rep.slope.ce_j_state),
        ("(b) robust filter (SLS)", ROBUST, |p| p.robust_j_state, rep.slope.robust_j_state),
    ];
    for (area, (title, color, get, slope)) in panels.iter().zip(pick) {
        let stats: Vec<(f64, Summary)> =
            rep.per_samples.iter().filter_map(|s| get(&s.all).map(|v| (s.samples as f64, v))).collect();
        panel(area, title, color, &stats, slope, x.clone(), y.clone()).map_err(&e)?;
    }
    root.present().map_err(&e)
}

fn panel<'a>(
    area: &DrawingArea<SVGBackend<'a>, Shift>,
    title: &str,
    color: RGBColor,
    stats: &[(f64, Summary)],
    slope: Option<f64>,
    (x, x_ticks): (std::ops::Range<f64>, Vec<f64>),
    (y, y_ticks): (std::ops::Range<f64>, Vec<f64>),
) -> Result<(), DrawingAreaErrorKind<<SVGBackend<'a> as DrawingBackend>::ErrorType>> {
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x.log_scale().with_key_points(x_ticks), y.log_scale().with_key_points(y_ticks))?;
    chart
        .configure_mesh()
        .max_light_lines(3)
        .x_label_formatter(&|v| label(*v))
        .y_label_formatter(&|v| label(*v))
        .x_desc("samples T")
        .y_desc("J_state")
        .draw()?;
    let band = |lo: fn(&Summary) -> f64, hi: fn(&Summary) -> f64| -> Vec<(f64, f64)> {
        let upper = stats.iter().filter_map(|(t, s)| finite_positive(hi(s)).map(|v| (*t, v)));
        let lower: Vec<(f64, f64)> =
            stats.iter().filter_map(|(t, s)| finite_positive(lo(s)).map(|v| (*t, v))).collect();
        upper.chain(lower.into_iter().rev()).collect()
    };
    chart
        .draw_series(std::iter::once(Polygon::new(band(|s| s.median, |s| s.p95), color.mix(0.25).filled())))?
        .label("median to 95th percentile")
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], color.mix(0.25).filled()));
    chart
        .draw_series(std::iter::once(Polygon::new(band(|s| s.p95, |s| s.p97_5), color.mix(0.12).filled())))?
        .label("95th to 97.5th percentile")
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], color.mix(0.12).filled()));
    let line = |f: fn(&Summary) -> f64| stats.iter().filter_map(move |(t, s)| finite_positive(f(s)).map(|v| (*t, v)));
    chart
        .draw_series(LineSeries::new(line(|s| s.mean), color.stroke_width(2)))?
        .label("mean")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    chart.draw_series(line(|s| s.mean).map(|p| Circle::new(p, 3, color.filled())))?;
    chart
        .draw_series(LineSeries::new(line(|s| s.median), BLACK.stroke_width(1)))?
        .label("median")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(1)));
    if let Some(b) = slope {
        // The least-squares fit through the medians, drawn over the sampled range.
        let pts: Vec<(f64, f64)> =
            stats.iter().filter_map(|(t, s)| finite_positive(s.median).map(|m| (t.ln(), m.ln()))).collect();
        let n = pts.len() as f64;
        let a = pts.iter().map(|p| p.1 - b * p.0).sum::<f64>() / n;
        let ends = [stats[0].0, stats[stats.len() - 1].0].map(|t| (t, (a + b * t.ln()).exp()));
        chart
            .draw_series(DashedLineSeries::new(ends, 6, 4, BLACK.stroke_width(1)))?
            .label(format!("median fit, slope {b:.3} (theory -0.5)"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.6).stroke_width(1)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

fn fig3(path: &Path, rows: &[TrialRow], rep: &Report) -> CliResult<()> {
    let e = draw_err(path);
    let root = SVGBackend::new(path, (1000, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let lengths: Vec<usize> = rep.per_samples.iter().map(|s| s.samples).collect();
    let on_event = |t: usize, ce: bool| -> Vec<f64> {
        let mut v: Vec<f64> = rows
            .iter()
            .filter(|r| r.samples == t && r.rho_ce.is_some_and(|x| x > rep.condition_rho))
            .filter_map(|r| if ce { r.ce } else { r.robust }.map(|f| f.j_state))
            .collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let all: Vec<f64> = lengths.iter().flat_map(|&t| [on_event(t, true), on_event(t, false)].concat()).collect();
    // Room above the boxes for their counts.
    let y = log_range(all.iter().copied());
    let (y, y_ticks) = log_axis(y.start..y.end * 3.0);
    let count: usize = rep.per_samples.iter().map(|s| s.conditioned_count).sum();
    let total: usize = rep.per_samples.iter().map(|s| s.trials - s.failed).sum();
    let title =
        format!("Fig. 3: J_state on the event rho(A^ - L_CE C^) > {} ({count} of {total} trials)", rep.condition_rho);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(14)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.5f64..(lengths.len() as f64 - 0.5), y.log_scale().with_key_points(y_ticks))
        .map_err(&e)?;
    let labels = lengths.clone();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(lengths.len().max(1) * 2 + 1)
        .x_label_formatter(&move |v: &f64| {
            let i = v.round();
            if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < labels.len() {
                format!("T = {}", labels[i as usize])
            } else {
                String::new()
            }
        })
        .max_light_lines(3)
        .y_label_formatter(&|v| label(*v))
        .x_desc("sample length (box: quartiles, whiskers: min to 97.5th percentile, cross: worst trial; n: trials in the box)")
        .y_desc("J_state")
        .draw()
        .map_err(&e)?;
    for (who, color, offset, ce) in [("CE filter", CE, -0.18, true), ("robust filter", ROBUST, 0.18, false)] {
        let mut first = true;
        for (i, &t) in lengths.iter().enumerate() {
            let v: Vec<f64> = on_event(t, ce).into_iter().filter_map(finite_positive).collect();
            if v.is_empty() {
                continue;
            }
            let q = |p: f64| kfsc_core::experiment::percentile(&v, p);
            let xc = i as f64 + offset;
            let (x0, x1) = (xc - 0.12, xc + 0.12);
            let series = chart
                .draw_series(std::iter::once(Rectangle::new([(x0, q(25.0)), (x1, q(75.0))], color.mix(0.35).filled())))
                .map_err(&e)?;
            if first {
                series
                    .label(who)
                    .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], color.mix(0.35).filled()));
                first = false;
            }
            chart
                .draw_series([
                    PathElement::new(vec![(x0, q(50.0)), (x1, q(50.0))], color.stroke_width(2)),
                    PathElement::new(vec![(xc, v[0]), (xc, q(25.0))], color.stroke_width(1)),
                    PathElement::new(vec![(xc, q(75.0)), (xc, q(97.5))], color.stroke_width(1)),
                ])
                .map_err(&e)?;
            chart
                .draw_series(std::iter::once(Cross::new((xc, v[v.len() - 1]), 5, color.stroke_width(2))))
                .map_err(&e)?;
            // How many trials the box holds, above its worst trial.
            let style = ("sans-serif", 13).into_font().color(&color).pos(Pos::new(HPos::Center, VPos::Bottom));
            chart
                .draw_series(std::iter::once(Text::new(format!("n = {}", v.len()), (xc, v[v.len() - 1] * 1.25), style)))
                .map_err(&e)?;
        }
    }
    if count == 0 {
        root.draw_text(
            "no trial fell in the conditioning event",
            &("sans-serif", 18).into_text_style(&root),
            (330, 280),
        )
        .map_err(&e)?;
    } else {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(&e)?;
    }
    root.present().map_err(&e)
}
