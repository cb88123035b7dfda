//! Order statistics of timing samples: median, mean, p99, max (µs), and of iteration counts.
//!
//! Conventions (fixed so that the numbers in docs/performance.md can be recomputed from the
//! CSV files): the median of an even number of samples is the mean of the two middle ones;
//! a percentile p is the nearest-rank value, the ⌈p/100 · n⌉-th smallest sample (so p99 of
//! 100 samples is the 99th smallest and p99 of fewer than 100 samples is the maximum).

use serde::Serialize;

/// Summary of a set of durations, all in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TimeSummary {
    /// Number of samples.
    pub count: usize,
    /// Median (µs).
    pub median_us: f64,
    /// Mean (µs).
    pub mean_us: f64,
    /// 99th percentile, nearest rank (µs).
    pub p99_us: f64,
    /// Largest sample (µs).
    pub max_us: f64,
    /// Smallest sample (µs).
    pub min_us: f64,
}

impl TimeSummary {
    /// The summary of `samples_us`, or `None` when there is no finite sample (non-finite
    /// samples are left out).
    pub fn of(samples_us: &[f64]) -> Option<Self> {
        let mut s: Vec<f64> = samples_us
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .collect();
        if s.is_empty() {
            return None;
        }
        s.sort_by(f64::total_cmp);
        let n = s.len();
        Some(Self {
            count: n,
            median_us: median_sorted(&s),
            mean_us: s.iter().sum::<f64>() / n as f64,
            p99_us: percentile_sorted(&s, 99.0),
            max_us: s[n - 1],
            min_us: s[0],
        })
    }
}

/// Summary of iteration counts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IterationSummary {
    /// Median (mean of the two middle counts for an even number).
    pub median: f64,
    /// Largest count.
    pub max: usize,
}

impl IterationSummary {
    /// The summary of `counts`, or `None` when empty.
    pub fn of(counts: &[usize]) -> Option<Self> {
        let mut s: Vec<f64> = counts.iter().map(|&c| c as f64).collect();
        if s.is_empty() {
            return None;
        }
        s.sort_by(f64::total_cmp);
        Some(Self {
            median: median_sorted(&s),
            max: counts.iter().copied().max().unwrap_or(0),
        })
    }
}

/// Median of an ascending, non-empty slice (NaN when empty).
pub fn median_sorted(sorted: &[f64]) -> f64 {
    let n = sorted.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => sorted[n / 2],
        _ => 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]),
    }
}

/// Nearest-rank percentile `p` ∈ [0, 100] of an ascending slice: the ⌈p/100 · n⌉-th
/// smallest value (the smallest for p = 0; NaN when empty).
pub fn percentile_sorted(sorted: &[f64], p: f64) -> f64 {
    let n = sorted.len();
    if n == 0 {
        return f64::NAN;
    }
    let rank = (p.clamp(0.0, 100.0) / 100.0 * n as f64).ceil() as usize;
    sorted[rank.clamp(1, n) - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let s: Vec<f64> = (1..=200).map(f64::from).collect();
        assert_eq!(percentile_sorted(&s, 99.0), 198.0);
        assert_eq!(percentile_sorted(&s, 50.0), 100.0);
        assert_eq!(percentile_sorted(&s, 0.0), 1.0);
        assert_eq!(percentile_sorted(&s[..10], 99.0), 10.0);
    }
}
