//! Identification from records with missing entries (NaN = not observed).
//!
//! Algorithm 1 needs complete windows `w_j = [y_j; ...; y_{j+p+f-1}]`. Dropping every
//! Hankel column whose window contains a missing entry is the same as cutting the record at
//! each row with a gap into maximal complete segments and treating each segment as its own
//! trajectory of the system: a segment of `T_s >= p + f` rows gives `T_s - p - f + 1` columns,
//! shorter ones none. The segments then go to the multi-trajectory [`identify`] (method.md
//! section 2: stacks within each trajectory, Gram matrices summed).
//!
//! The prediction-error refinement ([`Refine::Pem`](super::Refine::Pem), and [`Refine::Auto`](super::Refine::Auto) by the samples of
//! those segments) runs only on the segments of at least
//! [`PEM_MIN_SEGMENT`] windows, and not at all when there are none: its predictor restarts
//! from `x~ = 0` with a burn-in of `p` steps on every segment, and on the short segments of
//! scattered gaps that costs more than it gains (on the paper's system, `T = 40000` with 10%
//! of the entries missing at random, over four seeds: relative error of the first 20 Markov
//! parameters 0.04 to 0.06 refined on all segments, 0.02 to 0.04 not refined).
//!
//! Refused with [`Error::TooFewCompleteWindows`] when the complete windows kept are fewer
//! than the `m p` that the past covariance needs.

use std::ops::Range;

use faer::MatRef;

use super::{identify, IdentifiedModel, IdentifyOptions, Unrefined};

/// Segments shorter than this many windows (`p + f` rows each) are left out of the
/// prediction-error refinement: its predictor restarts from `x~ = 0` at every gap.
pub const PEM_MIN_SEGMENT: usize = 20;
use crate::error::{Error, Result};

/// How the gaps cut the data.
#[derive(Debug, Clone, PartialEq)]
pub struct GapReport {
    /// Rows (over all trajectories) with at least one missing entry.
    pub rows_with_gaps: usize,
    /// The complete segments used, per trajectory (row ranges).
    pub segments: Vec<Vec<Range<usize>>>,
    /// Complete segments too short for one window (`< p + f` rows), dropped.
    pub segments_dropped: usize,
    /// Hankel columns kept (complete windows).
    pub columns_kept: usize,
    /// Hankel columns the data would give without gaps.
    pub columns_total: usize,
    /// Rows the prediction-error refinement ran on (0: not refined; see the module docs).
    pub refined_on_rows: usize,
}

/// The maximal runs of complete rows of `y` (no NaN in the row) with at least `min_len`
/// rows, and the number of shorter runs.
pub fn complete_segments(y: MatRef<'_, f64>, min_len: usize) -> (Vec<Range<usize>>, usize) {
    let (t, m) = y.shape();
    let mut kept = Vec::new();
    let mut dropped = 0;
    let mut start = None;
    for k in 0..=t {
        let complete = k < t && (0..m).all(|j| !y[(k, j)].is_nan());
        match (complete, start) {
            (true, None) => start = Some(k),
            (false, Some(s)) => {
                if k - s >= min_len {
                    kept.push(s..k);
                } else {
                    dropped += 1;
                }
                start = None;
            }
            _ => {}
        }
    }
    (kept, dropped)
}

/// [`identify`] on records that may contain NaN (module docs); with no NaN it is
/// [`identify`] itself. Infinite entries stay an error.
pub fn identify_with_gaps(
    trajectories: &[MatRef<'_, f64>],
    opts: &IdentifyOptions,
) -> Result<(IdentifiedModel, GapReport)> {
    let window = opts.past + opts.future;
    let mut report = GapReport {
        rows_with_gaps: 0,
        segments: Vec::new(),
        segments_dropped: 0,
        columns_kept: 0,
        columns_total: 0,
        refined_on_rows: 0,
    };
    let mut pieces = Vec::new();
    for (i, y) in trajectories.iter().enumerate() {
        let name = if trajectories.len() == 1 { "y".to_string() } else { format!("y[{i}]") };
        crate::filter_missing::check_no_infinity(&name, *y)?;
        let (t, m) = y.shape();
        report.rows_with_gaps += (0..t).filter(|&k| (0..m).any(|j| y[(k, j)].is_nan())).count();
        report.columns_total += (t + 1).saturating_sub(window);
        let (kept, dropped) = complete_segments(*y, window.max(1));
        report.segments_dropped += dropped;
        for r in &kept {
            report.columns_kept += r.len() + 1 - window;
            pieces.push(y.subrows(r.start, r.len()));
        }
        report.segments.push(kept);
    }
    if report.rows_with_gaps == 0 {
        return Ok((identify(trajectories, opts)?, report));
    }
    let m = trajectories.first().map_or(0, |y| y.ncols());
    let needed = m * opts.past;
    if pieces.is_empty() || report.columns_kept < needed.max(1) {
        return Err(Error::TooFewCompleteWindows {
            kept: report.columns_kept,
            total: report.columns_total,
            needed: needed.max(1),
            rows_with_gaps: report.rows_with_gaps,
            window,
        });
    }
    let stage = Unrefined::identify(&pieces, opts)?;
    let long: Vec<MatRef<'_, f64>> = pieces.iter().copied().filter(|p| p.nrows() >= PEM_MIN_SEGMENT * window).collect();
    let (refine, auto_refine) = stage.decide(opts, super::counted_residuals(&long, opts.past))?;
    let refine = refine && !long.is_empty();
    if refine {
        report.refined_on_rows = long.iter().map(|p| p.nrows()).sum();
    }
    Ok((stage.finish(&long, refine, auto_refine, opts)?, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::identify::{markov_parameters, Order};
    use crate::simulate::simulate_innovations;
    use crate::test_systems::paper;
    use faer::Mat;
    use rand::{Rng, SeedableRng};

    #[test]
    fn segments_are_the_complete_runs() {
        let nan = f64::NAN;
        let y = Mat::from_fn(12, 1, |k, _| if [2, 3, 9].contains(&k) { nan } else { k as f64 });
        let (kept, dropped) = complete_segments(y.as_ref(), 3);
        assert_eq!(kept, vec![4..9]);
        assert_eq!(dropped, 2); // 0..2 and 10..12
        let (all, none) = complete_segments(y.as_ref(), 1);
        assert_eq!((all, none), (vec![0..2, 4..9, 10..12], 0));
    }

    fn markov_error(a: &IdentifiedModel, b: &IdentifiedModel, count: usize) -> f64 {
        let ma = markov_parameters(a.model.a(), a.model.c(), a.model.k(), count);
        let mb = markov_parameters(b.model.a(), b.model.c(), b.model.k(), count);
        ma.iter().zip(&mb).map(|(x, y)| (x - y).squared_norm_l2()).sum::<f64>().sqrt()
    }

    #[test]
    fn ten_percent_random_gaps_keep_the_markov_parameters() {
        let truth = paper();
        let y = simulate_innovations(&truth, 40_000, 17, false).unwrap().outputs;
        let mut gappy = y.clone();
        let mut rng = rand::rngs::StdRng::seed_from_u64(99);
        for k in 0..gappy.nrows() {
            if rng.random::<f64>() < 0.1 {
                gappy[(k, 0)] = f64::NAN;
            }
        }
        let opts = IdentifyOptions::with_order(Order::Fixed(3));
        let full = identify(&[y.as_ref()], &opts).unwrap();
        let (gap, report) = identify_with_gaps(&[gappy.as_ref()], &opts).unwrap();
        // About 0.9^10 of the windows are complete.
        let kept = report.columns_kept as f64 / report.columns_total as f64;
        assert!((kept - 0.9f64.powi(10)).abs() < 0.02, "kept fraction {kept}");
        assert_eq!(gap.columns, report.columns_kept);
        let truth_markov: f64 = markov_parameters(truth.a(), truth.c(), truth.k(), 20)
            .iter()
            .map(|x| x.squared_norm_l2())
            .sum::<f64>()
            .sqrt();
        // Tolerance: the first 20 Markov parameters within 6% (relative, Frobenius) of the
        // complete-data model's, which is itself about 1% from the truth here.
        let diff = markov_error(&full, &gap, 20) / truth_markov;
        assert!(diff < 0.06, "relative Markov difference {diff}");
        assert_eq!(report.refined_on_rows, 0, "no segment of 20 windows with 10% scattered gaps");
        // The CE filter of the model identified with gaps runs over the gappy record.
        let ce = crate::filter::design_ce(&gap.model).unwrap();
        let x = crate::filter_missing::predict_states_missing(
            &gap.model,
            &crate::Predictor::Static(ce.predictor),
            gappy.as_ref(),
        )
        .unwrap();
        assert!((0..x.nrows()).all(|k| (0..3).all(|i| x[(k, i)].is_finite())));
    }

    #[test]
    fn one_long_gap_splits_the_record_into_two_experiments() {
        let truth = paper();
        let y = simulate_innovations(&truth, 40_000, 23, false).unwrap().outputs;
        let mut gappy = y.clone();
        for k in 10_000..12_000 {
            gappy[(k, 0)] = f64::NAN;
        }
        let opts = IdentifyOptions::with_order(Order::Fixed(3));
        let full = identify(&[y.as_ref()], &opts).unwrap();
        let (gap, report) = identify_with_gaps(&[gappy.as_ref()], &opts).unwrap();
        assert_eq!(report.segments, vec![vec![0..10_000, 12_000..40_000]]);
        assert_eq!(report.columns_kept, 40_000 - 2000 - 2 * 9);
        assert_eq!(report.refined_on_rows, 38_000);
        let truth_markov: f64 = markov_parameters(truth.a(), truth.c(), truth.k(), 20)
            .iter()
            .map(|x| x.squared_norm_l2())
            .sum::<f64>()
            .sqrt();
        let diff = markov_error(&full, &gap, 20) / truth_markov;
        assert!(diff < 0.02, "relative Markov difference {diff}");
    }

    #[test]
    fn a_record_of_mostly_gaps_is_a_clear_error() {
        let truth = paper();
        let mut y = simulate_innovations(&truth, 2000, 3, false).unwrap().outputs;
        for k in 0..2000 {
            if k % 4 != 0 {
                y[(k, 0)] = f64::NAN;
            }
        }
        let err = identify_with_gaps(&[y.as_ref()], &IdentifyOptions::with_order(Order::Fixed(3))).unwrap_err();
        assert!(matches!(err, Error::TooFewCompleteWindows { kept: 0, .. }), "{err}");
        assert!(err.is_input_error());
        assert!(err.to_string().contains("complete"), "{err}");
    }
}
