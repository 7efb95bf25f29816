//! Tick marks of the figures' log axes: the ticks are chosen here rather than by plotters,
//! so that both ends of every axis carry a label and no label is drawn twice.
//!
//! A value axis (`J`) runs between two "round" numbers (1, 2 or 5 times a power of ten) that
//! enclose the data, with a tick at every round number in between (only the powers of ten,
//! and the two ends, when that would be more than [`MAX_TICKS`]). A sample-length or swept
//! parameter axis has a tick at each value the run used, so its ends are the first and last
//! of them.

use std::ops::Range;

/// Most ticks on a value axis before it keeps only the powers of ten and its ends.
const MAX_TICKS: usize = 12;

/// `(mantissa, exponent)` of the round numbers `m 10^k`, `m` in {1, 2, 5}.
fn round_at(k: i32, m: u8) -> f64 {
    f64::from(m) * 10f64.powi(k)
}

/// The largest round number `<= v` (`v > 0`).
fn round_down(v: f64) -> (i32, u8) {
    let k = v.log10().floor() as i32;
    // The floating-point log can be off by one ulp at exact powers of ten.
    let k = if round_at(k + 1, 1) <= v * (1.0 + 1e-12) { k + 1 } else { k };
    let m = [5u8, 2, 1].into_iter().find(|&m| round_at(k, m) <= v * (1.0 + 1e-12)).unwrap_or(1);
    (k, m)
}

/// The next round number after `(k, m)`.
fn next(k: i32, m: u8) -> (i32, u8) {
    match m {
        1 => (k, 2),
        2 => (k, 5),
        _ => (k + 1, 1),
    }
}

/// A log axis covering the finite positive range `data`: the range widened to round numbers,
/// and its ticks (both ends among them).
pub fn log_axis(data: Range<f64>) -> (Range<f64>, Vec<f64>) {
    let (lo, hi) = (data.start.max(f64::MIN_POSITIVE), data.end.max(data.start));
    let start = round_down(lo);
    let mut ticks = vec![start];
    while round_at(ticks[ticks.len() - 1].0, ticks[ticks.len() - 1].1) < hi * (1.0 - 1e-12) && ticks.len() < 2000 {
        let (k, m) = ticks[ticks.len() - 1];
        ticks.push(next(k, m));
    }
    if ticks.len() == 1 {
        let (k, m) = start;
        ticks.push(next(k, m));
    }
    let last = ticks.len() - 1;
    let kept: Vec<f64> = if ticks.len() > MAX_TICKS {
        ticks
            .iter()
            .enumerate()
            .filter(|&(i, &(_, m))| i == 0 || i == last || m == 1)
            .map(|(_, &(k, m))| round_at(k, m))
            .collect()
    } else {
        ticks.iter().map(|&(k, m)| round_at(k, m)).collect()
    };
    (kept[0]..kept[kept.len() - 1], kept)
}

/// A tick label: a round number printed exactly (`0.002`, `50`, `2e7`), any other value with
/// its shortest decimal form.
pub fn label(v: f64) -> String {
    if !(v.is_finite() && v > 0.0) {
        return format!("{v}");
    }
    let (k, m) = round_down(v);
    if (round_at(k, m) - v).abs() > 1e-9 * v {
        return format!("{v}");
    }
    if !(-4..6).contains(&k) {
        format!("{m}e{k}")
    } else if k >= 0 {
        format!("{}", u64::from(m) * 10u64.pow(k as u32))
    } else {
        format!("{:.*}", (-k) as usize, round_at(k, m))
    }
}

/// A log axis whose ticks are exactly `values` (sample lengths, swept values): the range
/// pads them by `pad` on either side (a factor), or spans a factor of 4 around one value.
pub fn value_axis(values: &[f64], pad: f64) -> (Range<f64>, Vec<f64>) {
    let mut ticks: Vec<f64> = values.iter().copied().filter(|v| v.is_finite() && *v > 0.0).collect();
    ticks.sort_by(f64::total_cmp);
    ticks.dedup();
    match (ticks.first(), ticks.last()) {
        (Some(&lo), Some(&hi)) if lo < hi => (lo / pad..hi * pad, ticks),
        (Some(&v), _) => (v / 2.0..v * 2.0, ticks),
        _ => (1.0..10.0, vec![1.0, 10.0]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_axes_end_on_labelled_round_numbers() {
        let (range, ticks) = log_axis(0.013..0.31);
        assert_eq!(ticks, vec![0.01, 0.02, 0.05, 0.1, 0.2, 0.5]);
        assert_eq!((range.start, range.end), (0.01, 0.5));
        let (_, ticks) = log_axis(3.0..3.0);
        assert_eq!(ticks, vec![2.0, 5.0]);
        // Many decades: powers of ten only, and the ends.
        let (range, ticks) = log_axis(0.003..4.0e4);
        assert_eq!(ticks.first(), Some(&0.002));
        assert_eq!(ticks.last(), Some(&5e4));
        assert!(ticks.len() <= MAX_TICKS, "{ticks:?}");
        assert_eq!((range.start, range.end), (0.002, 5e4));
        let (_, exact) = log_axis(1.0..100.0);
        assert_eq!(exact, vec![1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0]);
    }

    #[test]
    fn labels_are_distinct_and_exact() {
        let (_, ticks) = log_axis(1e-5..1e8);
        let labels: Vec<String> = ticks.iter().map(|&v| label(v)).collect();
        let mut unique = labels.clone();
        unique.dedup();
        assert_eq!(labels, unique);
        assert_eq!(label(0.002), "0.002");
        assert_eq!(label(50.0), "50");
        assert_eq!(label(2e7), "2e7");
        assert_eq!(label(1e-5), "1e-5");
        assert_eq!(label(4000.0), "4000");
        assert_eq!(label(23.4), "23.4");
    }

    #[test]
    fn sample_length_axes_tick_every_length() {
        let (range, ticks) = value_axis(&[4000.0, 1000.0, 1000.0], 1.2);
        assert_eq!(ticks, vec![1000.0, 4000.0]);
        assert!(range.start < 1000.0 && range.end > 4000.0);
        let (range, ticks) = value_axis(&[5000.0], 1.2);
        assert_eq!((ticks, range.start, range.end), (vec![5000.0], 2500.0, 10000.0));
    }
}
