//! Distribution statistics of two sets of per-frame values (Tables 9 and 10 of the paper).

use crate::{EvalError, Result};
use serde::{Deserialize, Serialize};

/// Statistics comparing sample `a` (e.g. a method's per-frame AbsRel) with sample `b` (a reference).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DistStats {
    /// Two-sample Kolmogorov-Smirnov statistic `max |F_a - F_b|` (as `scipy.stats.ks_2samp`).
    pub ks: f64,
    /// 1-Wasserstein distance `integral |F_a - F_b|` (as `scipy.stats.wasserstein_distance`).
    pub wasserstein: f64,
    /// `median(a) - median(b)`.
    pub median_diff: f64,
    /// Median of `a`.
    pub median_a: f64,
    /// Median of `b`.
    pub median_b: f64,
    /// Population standard deviation of `a` (numpy's default, ddof = 0).
    pub std_a: f64,
    /// Population standard deviation of `b`.
    pub std_b: f64,
    /// Mean of `a`.
    pub mean_a: f64,
    /// Mean of `b`.
    pub mean_b: f64,
    /// Sizes of the samples.
    pub n_a: usize,
    /// Size of `b`.
    pub n_b: usize,
}

fn sorted(v: &[f64], what: &str) -> Result<Vec<f64>> {
    if v.is_empty() {
        return Err(EvalError::Empty(format!("sample {what} has no values")));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(EvalError::Invalid(format!("sample {what}: value {i} is not finite ({})", v[i])));
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    Ok(s)
}

/// Number of elements of the sorted `s` that are <= x.
fn count_le(s: &[f64], x: f64) -> usize {
    s.partition_point(|&v| v <= x)
}

/// Two-sample Kolmogorov-Smirnov statistic.
pub fn ks_statistic(a: &[f64], b: &[f64]) -> Result<f64> {
    let (sa, sb) = (sorted(a, "a")?, sorted(b, "b")?);
    let (na, nb) = (sa.len() as f64, sb.len() as f64);
    Ok(sa
        .iter()
        .chain(&sb)
        .map(|&x| (count_le(&sa, x) as f64 / na - count_le(&sb, x) as f64 / nb).abs())
        .fold(0.0, f64::max))
}

/// 1-Wasserstein distance between the empirical distributions.
pub fn wasserstein(a: &[f64], b: &[f64]) -> Result<f64> {
    let (sa, sb) = (sorted(a, "a")?, sorted(b, "b")?);
    let mut all: Vec<f64> = sa.iter().chain(&sb).copied().collect();
    all.sort_by(|x, y| x.total_cmp(y));
    let (na, nb) = (sa.len() as f64, sb.len() as f64);
    let mut w = 0.0;
    for k in 0..all.len() - 1 {
        let x = all[k];
        let d = all[k + 1] - x;
        w += (count_le(&sa, x) as f64 / na - count_le(&sb, x) as f64 / nb).abs() * d;
    }
    Ok(w)
}

/// Population standard deviation.
pub fn std(v: &[f64]) -> f64 {
    let m = crate::mean(v);
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt()
}

/// All statistics of [`DistStats`].
pub fn dist_stats(a: &[f64], b: &[f64]) -> Result<DistStats> {
    let ks = ks_statistic(a, b)?;
    let wasserstein = wasserstein(a, b)?;
    let (median_a, median_b) = (crate::median(a), crate::median(b));
    Ok(DistStats {
        ks,
        wasserstein,
        median_diff: median_a - median_b,
        median_a,
        median_b,
        std_a: std(a),
        std_b: std(b),
        mean_a: crate::mean(a),
        mean_b: crate::mean(b),
        n_a: a.len(),
        n_b: b.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_cases() {
        // a shifted copy: KS = 1 when disjoint, Wasserstein = the shift
        let a: Vec<f64> = (0..10).map(|i| i as f64).collect();
        let b: Vec<f64> = a.iter().map(|x| x + 100.0).collect();
        let s = dist_stats(&a, &b).unwrap();
        assert_eq!(s.ks, 1.0);
        assert!((s.wasserstein - 100.0).abs() < 1e-9);
        assert!((s.median_diff + 100.0).abs() < 1e-12 && (s.median_a - 4.5).abs() < 1e-12);
        // identical samples
        let s = dist_stats(&a, &a).unwrap();
        assert_eq!(s.ks, 0.0);
        assert_eq!(s.wasserstein, 0.0);
        // shift by 0.5 on the integer grid: KS = 0.1 (one point), W = 0.5
        let c: Vec<f64> = a.iter().map(|x| x + 0.5).collect();
        assert!((ks_statistic(&a, &c).unwrap() - 0.1).abs() < 1e-12);
        assert!((wasserstein(&a, &c).unwrap() - 0.5).abs() < 1e-12);
        assert!((std(&[1.0, 3.0]) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn bad_input() {
        assert!(dist_stats(&[], &[1.0]).unwrap_err().to_string().contains("sample a"));
        assert!(dist_stats(&[1.0], &[f64::NAN]).unwrap_err().to_string().contains("not finite"));
    }
}
