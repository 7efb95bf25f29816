//! Order statistics of samples of `J` (`+inf` allowed), and the guarantees' medians.

use serde::{Deserialize, Serialize};

use super::json_f64;
use super::trial::{FilterError, TrialGuarantees, TrialRow};

/// Order statistics of a sample of J values (`+inf` allowed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Number of values.
    pub count: usize,
    /// Mean (`inf` if any value is infinite).
    #[serde(with = "json_f64")]
    pub mean: f64,
    /// Median.
    #[serde(with = "json_f64")]
    pub median: f64,
    /// 95th percentile.
    #[serde(with = "json_f64")]
    pub p95: f64,
    /// 97.5th percentile.
    #[serde(with = "json_f64")]
    pub p97_5: f64,
    /// Maximum.
    #[serde(with = "json_f64")]
    pub max: f64,
}

/// Linear-interpolation percentile (`q` in `[0, 100]`) of sorted values; infinite when
/// the interpolation touches an infinite value.
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q / 100.0 * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let frac = pos - lo as f64;
    if sorted[hi].is_infinite() && frac > 0.0 || sorted[lo].is_infinite() {
        return f64::INFINITY;
    }
    sorted[lo] + frac * (sorted[hi] - sorted[lo])
}

impl Summary {
    /// Statistics of `values` (order does not matter); `None` for an empty sample.
    pub fn of(values: &[f64]) -> Option<Summary> {
        if values.is_empty() {
            return None;
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let mean =
            if v.iter().any(|x| x.is_infinite()) { f64::INFINITY } else { v.iter().sum::<f64>() / v.len() as f64 };
        Some(Summary {
            count: v.len(),
            mean,
            median: percentile(&v, 50.0),
            p95: percentile(&v, 95.0),
            p97_5: percentile(&v, 97.5),
            max: v[v.len() - 1],
        })
    }
}

/// Both filters' statistics on one set of trials.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairSummary {
    /// CE `J_state`.
    pub ce_j_state: Option<Summary>,
    /// Robust `J_state`.
    pub robust_j_state: Option<Summary>,
    /// CE `J_output`.
    pub ce_j_output: Option<Summary>,
    /// Robust `J_output`.
    pub robust_j_output: Option<Summary>,
}

impl PairSummary {
    /// The statistics of the CE errors `ce` and the robust errors `robust` (each over the
    /// trials where that filter exists).
    pub(crate) fn of(ce: &[FilterError], robust: &[FilterError]) -> Self {
        let col = |v: &[FilterError], f: fn(&FilterError) -> f64| Summary::of(&v.iter().map(f).collect::<Vec<_>>());
        PairSummary {
            ce_j_state: col(ce, |r| r.j_state),
            robust_j_state: col(robust, |r| r.j_state),
            ce_j_output: col(ce, |r| r.j_output),
            robust_j_output: col(robust, |r| r.j_output),
        }
    }
}

/// The theorems against the trials of one sample length.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GuaranteeStats {
    /// Trials with guarantees evaluated.
    pub evaluated: usize,
    /// Trials where Theorem 1's condition held.
    pub theorem1_held: usize,
    /// Median of Theorem 1's bound over the CE filter's achieved `J_state`, where it held.
    pub theorem1_median_ratio: Option<f64>,
    /// Median of Theorem 1's bound where it held.
    pub theorem1_median_bound: Option<f64>,
    /// Trials where Theorem 3's premises held.
    pub theorem3_held: usize,
    /// Median of bound (9) over the achieved `J_state` of problem (7) designed on the aligned
    /// model (the filter the theorem concerns), where the premises held.
    pub theorem3_median_ratio: Option<f64>,
    /// Median of bound (9) where they held.
    pub theorem3_median_bound: Option<f64>,
    /// Median of `max(eps_A, eps_C, eps_K)` over the evaluated trials.
    pub median_eps: Option<f64>,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(percentile(&v, 50.0))
}

/// The guarantees of the rows that carry them; Theorem 1 against the CE filter's `J` where
/// it exists, Theorem 3 against problem (7) designed on the aligned model.
pub(crate) fn guarantee_stats(rows: &[&TrialRow]) -> Option<GuaranteeStats> {
    let with: Vec<(&TrialRow, &TrialGuarantees)> =
        rows.iter().filter_map(|r| Some((*r, r.guarantees.as_ref()?))).collect();
    if with.is_empty() {
        return None;
    }
    let held1: Vec<_> = with.iter().filter(|(r, g)| g.theorem1_holds && r.ce.is_some()).collect();
    let held3: Vec<_> = with.iter().filter(|(r, g)| g.theorem3_holds && r.robust.is_some()).collect();
    let j = |r: &TrialRow, ce: bool| if ce { r.ce } else { r.robust }.map_or(f64::NAN, |f| f.j_state);
    Some(GuaranteeStats {
        evaluated: with.len(),
        theorem1_held: held1.len(),
        theorem1_median_ratio: median(held1.iter().map(|(r, g)| g.theorem1_bound / j(r, true)).collect()),
        theorem1_median_bound: median(held1.iter().map(|(_, g)| g.theorem1_bound).collect()),
        theorem3_held: held3.len(),
        theorem3_median_ratio: median(
            held3.iter().filter_map(|(_, g)| Some(g.theorem3_bound / g.theorem3_j_state?)).collect(),
        ),
        theorem3_median_bound: median(held3.iter().map(|(_, g)| g.theorem3_bound).collect()),
        median_eps: median(with.iter().map(|(_, g)| g.eps_a.max(g.eps_c).max(g.eps_k)).collect()),
    })
}

/// Slope of the least-squares line through `(log x, log y)`; `None` with fewer than two
/// finite points.
pub fn loglog_slope(points: &[(f64, f64)]) -> Option<f64> {
    let pts: Vec<(f64, f64)> =
        points.iter().filter(|(x, y)| *x > 0.0 && *y > 0.0 && y.is_finite()).map(|(x, y)| (x.ln(), y.ln())).collect();
    if pts.len() < 2 {
        return None;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}
