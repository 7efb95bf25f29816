//! The JSON document of a [`Validation`] (what `kfsc validate --json` prints and
//! `kfsc.validate` returns as a dict). Non-finite numbers are the strings `"inf"`, `"-inf"`
//! and `"nan"` (JSON has none).

use serde_json::{json, Value};

use super::Validation;

/// A number for JSON: non-finite values as strings.
pub fn number(x: f64) -> Value {
    serde_json::Number::from_f64(x).map_or_else(
        || {
            Value::String(
                if x.is_nan() {
                    "nan"
                } else if x > 0.0 {
                    "inf"
                } else {
                    "-inf"
                }
                .into(),
            )
        },
        Value::Number,
    )
}

fn numbers(v: &[f64]) -> Value {
    Value::Array(v.iter().map(|&x| number(x)).collect())
}

/// The summary (every number but the per-step series):
///
/// ```text
/// { "samples", "rows_used", "skip", "innovation_covariance",
///   "ljung_box": {"statistic", "dof", "p_value", "lags"},
///   "autocorrelation": {"lags", "band_99", "fraction_outside_band", "values": [per output, lags 0..L]},
///   "nis": {"mean", "expected", "fraction_outside_99"},
///   "fit_percent": {"one_step": [per output], "k_step": [per output], "horizon"},
///   "input_cross_correlation": {"lags", "band_99", "fraction_outside_band",
///                               "values": [per output [per input, lags 0..L]]} }
/// ```
///
/// (`input_cross_correlation` only with inputs.)
pub fn to_json(v: &Validation) -> Value {
    let s = &v.innovation_covariance;
    let mut doc = json!({
        "samples": v.samples,
        "rows_used": v.steps.len(),
        "skip": v.skip,
        "innovation_covariance": (0..s.nrows())
            .map(|i| numbers(&(0..s.ncols()).map(|j| s[(i, j)]).collect::<Vec<_>>()))
            .collect::<Vec<_>>(),
        "ljung_box": {
            "statistic": number(v.ljung_box.statistic),
            "dof": v.ljung_box.dof,
            "p_value": number(v.ljung_box.p_value),
            "lags": v.ljung_box.lags,
        },
        "autocorrelation": {
            "lags": v.ljung_box.lags,
            "band_99": number(v.band_99),
            "fraction_outside_band": number(v.fraction_outside_band),
            "values": v.autocorrelation.iter().map(|r| numbers(r)).collect::<Vec<_>>(),
        },
        "nis": {
            "mean": number(v.nis.mean),
            "expected": number(v.nis.expected),
            "fraction_outside_99": number(v.nis.fraction_outside_99),
        },
        "fit_percent": {
            "one_step": numbers(&v.fit_percent.one_step),
            "k_step": numbers(&v.fit_percent.k_step),
            "horizon": v.fit_percent.horizon,
        },
    });
    if let Some(x) = &v.input_cross_correlation {
        doc["input_cross_correlation"] = json!({
            "lags": x.lags,
            "band_99": number(x.band_99),
            "fraction_outside_band": number(x.fraction_outside_band),
            "values": x.values.iter().map(|per_input| per_input.iter().map(|r| numbers(r)).collect::<Vec<_>>()).collect::<Vec<_>>(),
        });
    }
    doc
}
