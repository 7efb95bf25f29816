//! Figures of `kfsc validate` and `kfsc forecast` (SVG, plotters): the normalised
//! innovations' autocorrelation with the 99% band, measured against predicted output over a
//! window, and a forecast with its one and two sigma bands.

use std::path::Path;

use faer::MatRef;
use kfsc_core::validate::Validation;
use kfsc_core::Forecast;
use plotters::prelude::*;

use crate::error::CliResult;

const MEASURED: RGBColor = RGBColor(40, 40, 40);
const PREDICTED: RGBColor = RGBColor(200, 60, 40);
const K_STEP: RGBColor = RGBColor(30, 90, 180);

/// Steps shown by the prediction and forecast figures (the last ones of the data).
const WINDOW: usize = 300;

use crate::error::draw_error as draw_err;

fn range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) =
        values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    if !lo.is_finite() {
        return -1.0..1.0;
    }
    let pad = ((hi - lo) * 0.08).max(1e-9);
    lo - pad..hi + pad
}

/// `innovations_acf.svg`: one panel per output, autocorrelation at lags 1 .. L as stems,
/// the band `+- 2.576 / sqrt(T)` dashed.
pub fn fig_acf(path: &Path, v: &Validation) -> CliResult<()> {
    let e = draw_err(path);
    let m = v.autocorrelation.len();
    let root = SVGBackend::new(path, (900, 260 * m as u32 + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let lb = &v.ljung_box;
    let root = root
        .titled(
            &format!(
                "Normalised innovations: autocorrelation, 99% band; portmanteau Q = {:.2}, dof {}, p = {:.3}",
                lb.statistic, lb.dof, lb.p_value
            ),
            ("sans-serif", 17),
        )
        .map_err(&e)?;
    let lags = lb.lags as f64;
    for (i, panel) in root.split_evenly((m, 1)).iter().enumerate() {
        let r = &v.autocorrelation[i];
        let top = r.iter().skip(1).fold(v.band_99 * 1.5, |a, x| a.max(x.abs() * 1.1));
        let mut chart = ChartBuilder::on(panel)
            .margin(10)
            .x_label_area_size(32)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..lags + 0.5, -top..top)
            .map_err(&e)?;
        chart.configure_mesh().x_desc("lag").y_desc(format!("output {i}")).max_light_lines(1).draw().map_err(&e)?;
        for sign in [-1.0, 1.0] {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(0.0, sign * v.band_99), (lags + 0.5, sign * v.band_99)],
                    6,
                    4,
                    K_STEP.stroke_width(2),
                ))
                .map_err(&e)?;
        }
        for (l, &value) in r.iter().enumerate().skip(1) {
            let color = if value.abs() > v.band_99 { PREDICTED } else { MEASURED };
            chart
                .draw_series(LineSeries::new(vec![(l as f64, 0.0), (l as f64, value)], color.stroke_width(2)))
                .map_err(&e)?;
            chart.draw_series(std::iter::once(Circle::new((l as f64, value), 3, color.filled()))).map_err(&e)?;
        }
    }
    root.present().map_err(&e)
}

/// `prediction.svg`: one panel per output over the last [`WINDOW`] steps: measured,
/// one-step prediction and k-step prediction.
pub fn fig_prediction(path: &Path, y: MatRef<'_, f64>, v: &Validation) -> CliResult<()> {
    let e = draw_err(path);
    let (t, m) = y.shape();
    let from = t.saturating_sub(WINDOW);
    let root = SVGBackend::new(path, (1000, 260 * m as u32 + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let root = root
        .titled(
            &format!("Measured and predicted output, last {} steps (k = {})", t - from, v.fit_percent.horizon),
            ("sans-serif", 17),
        )
        .map_err(&e)?;
    for (j, panel) in root.split_evenly((m, 1)).iter().enumerate() {
        let series = |m: MatRef<'_, f64>| -> Vec<(f64, f64)> {
            (from..t).filter(|&k| m[(k, j)].is_finite()).map(|k| (k as f64, m[(k, j)])).collect()
        };
        let measured = series(y);
        let one = series(v.one_step.as_ref());
        let kstep = series(v.k_step.as_ref());
        let yr = range(measured.iter().chain(&one).chain(&kstep).map(|p| p.1));
        let (yr_lo, yr_hi) = (yr.start, yr.end);
        let mut chart = ChartBuilder::on(panel)
            .margin(10)
            .x_label_area_size(32)
            .y_label_area_size(60)
            .build_cartesian_2d(from as f64..t as f64, yr)
            .map_err(&e)?;
        chart.configure_mesh().x_desc("step").y_desc(format!("output {j}")).max_light_lines(1).draw().map_err(&e)?;
        if v.skip > from {
            // The statistics use the steps from `skip` on (with `--skip`, the held-out part).
            let x = v.skip as f64;
            chart
                .draw_series(DashedLineSeries::new(vec![(x, yr_lo), (x, yr_hi)], 6, 4, BLACK.stroke_width(1)))
                .map_err(&e)?
                .label("statistics from here (--skip)")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        }
        let fits = (v.fit_percent.one_step[j], v.fit_percent.k_step[j]);
        chart
            .draw_series(measured.iter().map(|&p| Circle::new(p, 2, MEASURED.filled())))
            .map_err(&e)?
            .label("measured")
            .legend(|(x, y)| Circle::new((x + 10, y), 3, MEASURED.filled()));
        chart
            .draw_series(LineSeries::new(one, PREDICTED.stroke_width(2)))
            .map_err(&e)?
            .label(format!("one-step (fit {:.1}%)", fits.0))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], PREDICTED.stroke_width(2)));
        chart
            .draw_series(LineSeries::new(kstep, K_STEP.stroke_width(1)))
            .map_err(&e)?
            .label(format!("{}-step (fit {:.1}%)", v.fit_percent.horizon, fits.1))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], K_STEP.stroke_width(1)));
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

/// The forecast figure: the last data, then the forecast mean with its one and two sigma
/// bands, one panel per output.
pub fn fig_forecast(path: &Path, y: MatRef<'_, f64>, fc: &Forecast) -> CliResult<()> {
    let e = draw_err(path);
    let (t, m) = y.shape();
    let h = fc.mean.nrows();
    let from = t.saturating_sub(WINDOW);
    let root = SVGBackend::new(path, (1000, 260 * m as u32 + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let root =
        root.titled(&format!("{h}-step forecast with one and two sigma bands"), ("sans-serif", 17)).map_err(&e)?;
    for (j, panel) in root.split_evenly((m, 1)).iter().enumerate() {
        let data: Vec<(f64, f64)> =
            (from..t).filter(|&k| y[(k, j)].is_finite()).map(|k| (k as f64, y[(k, j)])).collect();
        let at = |i: usize| (t + i) as f64;
        let band = |s: f64| -> Vec<(f64, f64)> {
            let upper = (0..h).map(|i| (at(i), fc.mean[(i, j)] + s * fc.std[(i, j)]));
            let lower = (0..h).rev().map(|i| (at(i), fc.mean[(i, j)] - s * fc.std[(i, j)]));
            upper.chain(lower).collect()
        };
        let two = band(2.0);
        let yr = range(data.iter().chain(&two).map(|p| p.1));
        let mut chart = ChartBuilder::on(panel)
            .margin(10)
            .x_label_area_size(32)
            .y_label_area_size(60)
            .build_cartesian_2d(from as f64..(t + h) as f64, yr)
            .map_err(&e)?;
        chart.configure_mesh().x_desc("step").y_desc(format!("output {j}")).max_light_lines(1).draw().map_err(&e)?;
        chart.draw_series(std::iter::once(Polygon::new(two, K_STEP.mix(0.15).filled()))).map_err(&e)?;
        chart.draw_series(std::iter::once(Polygon::new(band(1.0), K_STEP.mix(0.3).filled()))).map_err(&e)?;
        chart.draw_series(LineSeries::new(data, MEASURED.stroke_width(1))).map_err(&e)?;
        chart
            .draw_series(LineSeries::new((0..h).map(|i| (at(i), fc.mean[(i, j)])), PREDICTED.stroke_width(2)))
            .map_err(&e)?;
    }
    root.present().map_err(&e)
}
