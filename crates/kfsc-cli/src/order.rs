//! `kfsc order Y.csv [--past p] [--future f] [--max-order N] [--json] [-o DIR]`: the order
//! choice a user can see. Bauer's singular value criterion (the rule of `--order auto`) on
//! the canonical correlations of future and past, beside AIC and BIC on the innovations'
//! likelihood for each order ([`kfsc_core::validate::information`]). A table goes to stdout
//! (`--json`: the JSON); `-o DIR` writes `order.json` and `order.svg` (the singular values
//! and canonical correlations with the choice marked, and the criteria per order).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use clap::Args;
use kfsc_core::identify::{identify, IdentifiedModel, IdentifyOptions, Order};
use kfsc_core::validate::information::{best_order, information_criteria, OrderCriteria};
use plotters::prelude::*;
use serde_json::{json, Value};

use crate::error::{CliError, CliResult};
use crate::files::{json_text, number, read_csv, write_output};

/// `kfsc order`.
#[derive(Debug, Args)]
pub struct OrderArgs {
    /// Output trajectory (CSV, one row per time step).
    pub data: PathBuf,
    /// Past horizon p.
    #[arg(long, default_value_t = 5)]
    pub past: usize,
    /// Future horizon f.
    #[arg(long, default_value_t = 5)]
    pub future: usize,
    /// Largest order for AIC / BIC (default: the largest the horizons allow, at most 10).
    #[arg(long)]
    pub max_order: Option<usize>,
    /// Print the JSON on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Folder for order.json and order.svg (created if needed).
    #[arg(short = 'o', long = "out")]
    pub out: Option<PathBuf>,
}

pub fn run(args: &OrderArgs) -> CliResult<()> {
    let y = read_csv(&args.data)?;
    let origin = args.data.display().to_string();
    kfsc_core::budget::check_identification(y.ncols(), args.past, args.future, "--past / --future")
        .map_err(|e| CliError::core("--past / --future", e))?;
    let opts = IdentifyOptions { past: args.past, future: args.future, ..IdentifyOptions::with_order(Order::Auto) };
    let auto = identify(&[y.as_ref()], &opts).map_err(|e| CliError::core(&origin, e))?;
    let m = y.ncols();
    let horizons_allow = (m * args.past).min(m * args.future.saturating_sub(1));
    let max_order = match args.max_order {
        Some(0) => return Err(CliError::input("--max-order 0: expected a whole number >= 1")),
        Some(n) if n > horizons_allow => {
            return Err(CliError::input(format!(
                "--max-order {n}: expected at most {horizons_allow}, the largest order past = {} and future = {} \
                 allow with {m} output(s) (min(m past, m (future - 1))); use longer horizons for higher orders",
                args.past, args.future
            )))
        }
        Some(n) => n,
        None => horizons_allow.min(10),
    };
    let criteria =
        information_criteria(y.as_ref(), &opts, max_order, args.past).map_err(|e| CliError::core(&origin, e))?;
    let doc = to_json(&auto, &criteria);
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).map_err(|e| CliError::input(format!("{}: cannot create: {e}", dir.display())))?;
        write_output(Some(&dir.join("order.json")), &json_text(&doc))?;
        figure(&dir.join("order.svg"), &auto, &criteria)?;
    }
    write_output(None, &if args.json { json_text(&doc) } else { table(&auto, &criteria) })
}

fn to_json(auto: &IdentifiedModel, criteria: &[OrderCriteria]) -> Value {
    let sel = auto.order_selection.as_ref();
    json!({
        "singular_values": auto.singular_values.iter().map(|&v| number(v)).collect::<Vec<_>>(),
        "rule": {
            "name": "Bauer's singular value criterion: argmin_n c_{n+1}^2 + 2 n m log(N)/N",
            "canonical_correlations": sel.map(|s| s.canonical_correlations.iter().map(|&v| number(v)).collect::<Vec<_>>()),
            "criterion": sel.map(|s| s.criterion.iter().map(|&v| number(v)).collect::<Vec<_>>()),
            "order": sel.map(|s| s.order),
        },
        "information_criteria": criteria.iter().map(|c| json!({
            "order": c.order,
            "log_likelihood": number(c.log_likelihood),
            "parameters": c.parameters,
            "aic": number(c.aic),
            "bic": number(c.bic),
        })).collect::<Vec<_>>(),
        "aic_order": best_order(criteria, |c| c.aic),
        "bic_order": best_order(criteria, |c| c.bic),
    })
}

fn table(auto: &IdentifiedModel, criteria: &[OrderCriteria]) -> String {
    let mut s = String::new();
    let rule = auto.order_selection.as_ref().map_or(0, |s| s.order);
    let aic = best_order(criteria, |c| c.aic).unwrap_or(0);
    let bic = best_order(criteria, |c| c.bic).unwrap_or(0);
    let _ = writeln!(s, "order chosen: singular value rule n = {rule}, AIC n = {aic}, BIC n = {bic}");
    let _ = writeln!(
        s,
        "{:>3} {:>14} {:>14} {:>16} {:>14} {:>14}",
        "n", "sing. value", "canon. corr.", "log-likelihood", "AIC", "BIC"
    );
    let corr = auto.order_selection.as_ref().map(|s| s.canonical_correlations.clone()).unwrap_or_default();
    let rows = auto.singular_values.len().max(criteria.len());
    for i in 0..rows {
        let opt = |v: Option<&f64>, p: usize| v.map_or(String::from("-"), |x| format!("{x:.p$e}"));
        let c = criteria.get(i);
        let mark = |n: usize| if n == i + 1 { "*" } else { " " };
        let _ = writeln!(
            s,
            "{:>3} {:>14} {:>14} {:>16} {:>13}{} {:>13}{}{}",
            i + 1,
            opt(auto.singular_values.get(i), 4),
            opt(corr.get(i), 4),
            c.map_or("-".into(), |c| format!("{:.3}", c.log_likelihood)),
            c.map_or("-".into(), |c| format!("{:.3}", c.aic)),
            mark(aic),
            c.map_or("-".into(), |c| format!("{:.3}", c.bic)),
            mark(bic),
            if rule == i + 1 { "  <- singular value rule" } else { "" }
        );
    }
    s
}

fn figure(path: &Path, auto: &IdentifiedModel, criteria: &[OrderCriteria]) -> CliResult<()> {
    let e = crate::error::draw_error(path);
    let root = SVGBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(e)?;
    let (top, bottom) = root.split_vertically(360);
    let rule = auto.order_selection.as_ref().map_or(0, |s| s.order);
    let sv = &auto.singular_values;
    let corr = auto.order_selection.as_ref().map(|s| s.canonical_correlations.clone()).unwrap_or_default();
    let positive = sv.iter().chain(&corr).copied().filter(|v| *v > 0.0 && v.is_finite());
    let (lo, hi) = positive.fold((f64::INFINITY, 0.0f64), |(l, h), v| (l.min(v), h.max(v)));
    let (lo, hi) = if lo.is_finite() { (lo / 2.0, hi * 2.0) } else { (1e-3, 1.0) };
    let count = sv.len().max(corr.len()).max(1) as f64;
    let mut chart = ChartBuilder::on(&top)
        .caption(format!("Singular values and canonical correlations; the rule chose n = {rule}"), ("sans-serif", 17))
        .margin(12)
        .x_label_area_size(32)
        .y_label_area_size(70)
        .build_cartesian_2d(0.5..count + 0.5, (lo..hi).log_scale())
        .map_err(e)?;
    chart.configure_mesh().x_desc("index").max_light_lines(1).draw().map_err(e)?;
    let red = RGBColor(200, 60, 40);
    let blue = RGBColor(30, 90, 180);
    let pts = |v: &[f64]| -> Vec<(f64, f64)> {
        v.iter().enumerate().filter(|(_, x)| **x > 0.0).map(|(i, &x)| ((i + 1) as f64, x)).collect()
    };
    chart
        .draw_series(LineSeries::new(pts(sv), blue.stroke_width(2)).point_size(4))
        .map_err(e)?
        .label("singular values of G^ W")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(2)));
    chart
        .draw_series(LineSeries::new(pts(&corr), red.stroke_width(2)).point_size(4))
        .map_err(e)?
        .label("canonical correlations")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], red.stroke_width(2)));
    if rule > 0 {
        let x = rule as f64 + 0.5;
        chart
            .draw_series(DashedLineSeries::new(vec![(x, lo), (x, hi)], 6, 4, BLACK.stroke_width(1)))
            .map_err(e)?
            .label(format!("choice n = {rule} (keep the values left of the line)"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw().map_err(e)?;

    let vals = criteria.iter().flat_map(|c| [c.aic, c.bic]).filter(|v| v.is_finite());
    let (lo, hi) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    let (lo, hi) = if lo.is_finite() {
        let pad = ((hi - lo) * 0.1).max(1.0);
        (lo - pad, hi + pad)
    } else {
        (0.0, 1.0)
    };
    let mut chart = ChartBuilder::on(&bottom)
        .caption(
            format!(
                "AIC (best n = {}) and BIC (best n = {}) on the innovations' likelihood",
                best_order(criteria, |c| c.aic).unwrap_or(0),
                best_order(criteria, |c| c.bic).unwrap_or(0)
            ),
            ("sans-serif", 17),
        )
        .margin(12)
        .x_label_area_size(32)
        .y_label_area_size(90)
        .build_cartesian_2d(0.5..criteria.len() as f64 + 0.5, lo..hi)
        .map_err(e)?;
    chart.configure_mesh().x_desc("order n").max_light_lines(1).draw().map_err(e)?;
    for (name, color, key) in
        [("AIC", blue, (|c: &OrderCriteria| c.aic) as fn(&OrderCriteria) -> f64), ("BIC", red, |c| c.bic)]
    {
        let p: Vec<(f64, f64)> = criteria.iter().map(|c| (c.order as f64, key(c))).collect();
        chart
            .draw_series(LineSeries::new(p, color.stroke_width(2)).point_size(4))
            .map_err(e)?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw().map_err(e)?;
    root.present().map_err(e)
}
