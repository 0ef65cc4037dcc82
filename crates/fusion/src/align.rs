//! Robust per-frame affine alignment (docs/method.md section 8, Eq. 21): `target ~ alpha * source + beta` over the
//! pixels where both depth maps are valid, by iteratively reweighted least squares with a Huber loss.
//!
//! The start is a least-median-of-squares line through random pixel pairs (high breakdown: gross errors in the
//! source depth are leverage points, which a Huber fit alone does not resist). The Huber threshold is `huber_k`
//! robust standard deviations of the residuals (1.4826 * MAD, re-estimated at every iteration); residuals beyond
//! `inlier_sigmas` deviations get weight 0 (gross outliers). After convergence the inliers are the pixels within `inlier_sigmas` robust deviations,
//! and (with `polish`) a last least-squares fit over the inliers removes the small bias that the bounded but
//! non-zero Huber influence of one-sided gross outliers leaves.

use crate::{FusionError, Result};
use nevstereo_geom::DepthMap;
use serde::{Deserialize, Serialize};

/// Configuration of the robust alignment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AlignConfig {
    /// Refuse below this many pixels where both depths are valid.
    pub min_overlap_pixels: usize,
    /// Huber threshold in robust standard deviations (1.345 = 95% efficiency for Gaussian residuals).
    pub huber_k: f64,
    /// IRLS iterations at most.
    pub max_iters: usize,
    /// Stop when alpha and beta change by less than this (relative).
    pub tol: f64,
    /// Inlier threshold in robust standard deviations.
    pub inlier_sigmas: f64,
    /// Refuse when fewer than this fraction of the overlapping pixels are inliers.
    pub min_inlier_fraction: f64,
    /// Final least-squares fit over the inliers.
    pub polish: bool,
    /// Random pixel pairs tried by the least-median-of-squares start.
    pub lmeds_trials: usize,
    /// Seed of the pair sampling.
    pub seed: u64,
}

impl Default for AlignConfig {
    fn default() -> Self {
        Self {
            min_overlap_pixels: 200,
            huber_k: 1.345,
            max_iters: 50,
            tol: 1e-10,
            inlier_sigmas: 3.0,
            min_inlier_fraction: 0.2,
            polish: true,
            lmeds_trials: 300,
            seed: 0,
        }
    }
}

/// The fitted alignment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AffineAlignment {
    /// Scale.
    pub alpha: f64,
    /// Offset (metres).
    pub beta: f64,
    /// Pixels where both depths are valid.
    pub overlap_pixels: usize,
    /// Overlapping pixels within the inlier threshold.
    pub inliers: usize,
    /// `inliers / overlap_pixels`.
    pub inlier_fraction: f64,
    /// IRLS iterations run.
    pub iterations: usize,
    /// Robust standard deviation of the final residuals (metres).
    pub robust_sigma: f64,
    /// RMS residual over the inliers (metres).
    pub inlier_rmse: f64,
}

impl AffineAlignment {
    /// Applies `alpha * d + beta` to the valid pixels of a depth map (results <= 0 become invalid = 0).
    pub fn apply(&self, d: &DepthMap) -> DepthMap {
        let mut out = d.clone();
        for v in &mut out.data {
            *v = if DepthMap::valid_depth(*v) { ((self.alpha * *v as f64 + self.beta) as f32).max(0.0) } else { 0.0 };
        }
        out
    }
}

fn median(v: &mut [f64]) -> f64 {
    let n = v.len();
    let (_, m, _) = v.select_nth_unstable_by(n / 2, |a, b| a.total_cmp(b));
    *m
}

/// Least median of squares of `t ~ a s + b` over lines through random pairs, scored on at most 4096 evenly
/// spaced pixels.
fn lmeds(s: &[f64], t: &[f64], trials: usize, seed: u64) -> (f64, f64) {
    use rand::{Rng, SeedableRng};
    let n = s.len();
    let stride = n.div_ceil(4096).max(1);
    let idx: Vec<usize> = (0..n).step_by(stride).collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut mean_ratio = 0.0;
    for &i in &idx {
        mean_ratio += t[i] / s[i];
    }
    let mut best = (mean_ratio / idx.len() as f64, 0.0);
    let mut best_score = f64::INFINITY;
    let mut res = Vec::with_capacity(idx.len());
    for _ in 0..trials.max(1) {
        let (i, j) = (rng.random_range(0..n), rng.random_range(0..n));
        let ds = s[j] - s[i];
        if ds.abs() < 1e-6 * s[i].abs().max(1e-9) {
            continue;
        }
        let a = (t[j] - t[i]) / ds;
        let b = t[i] - a * s[i];
        res.clear();
        res.extend(idx.iter().map(|&k| (t[k] - a * s[k] - b).abs()));
        let m = median(&mut res);
        if m < best_score {
            best_score = m;
            best = (a, b);
        }
    }
    best
}

/// Weighted least squares of `t ~ a s + b`; `None` when degenerate.
fn wls(s: &[f64], t: &[f64], w: &[f64]) -> Option<(f64, f64)> {
    let (mut sw, mut sws, mut swt, mut swss, mut swst) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for ((&x, &y), &wi) in s.iter().zip(t).zip(w) {
        sw += wi;
        sws += wi * x;
        swt += wi * y;
        swss += wi * x * x;
        swst += wi * x * y;
    }
    if sw <= 0.0 {
        return None;
    }
    // Centred form for stability.
    let ms = sws / sw;
    let mt = swt / sw;
    let var = swss / sw - ms * ms;
    let cov = swst / sw - ms * mt;
    if var.is_nan() || var <= 1e-12 * (ms * ms).max(1e-12) {
        return None;
    }
    let a = cov / var;
    Some((a, mt - a * ms))
}

/// Aligns `source` to `target` (`target ~ alpha * source + beta`); refuses with a reason when the depths
/// overlap on too few pixels, when the source is constant, or when too few pixels are inliers.
pub fn align_affine(target: &DepthMap, source: &DepthMap, cfg: &AlignConfig) -> Result<AffineAlignment> {
    if !target.same_size(source) {
        return Err(FusionError::Size(format!(
            "target depth {}x{} vs source depth {}x{}",
            target.width, target.height, source.width, source.height
        )));
    }
    let (mut s, mut t) = (Vec::new(), Vec::new());
    for (&a, &b) in target.data.iter().zip(&source.data) {
        if DepthMap::valid_depth(a) && DepthMap::valid_depth(b) {
            t.push(a as f64);
            s.push(b as f64);
        }
    }
    let n = s.len();
    if n < cfg.min_overlap_pixels.max(2) {
        return Err(FusionError::Align(format!(
            "only {n} pixels have both depths valid, need at least {}",
            cfg.min_overlap_pixels.max(2)
        )));
    }
    // High-breakdown start (least median of squares over random pixel pairs, deterministic): Huber IRLS alone
    // breaks down when the gross errors are in the source depth (they are leverage points).
    let (mut alpha, mut beta) = lmeds(&s, &t, cfg.lmeds_trials, cfg.seed);
    let scale_ref = {
        let mut tt = t.clone();
        median(&mut tt).abs().max(1e-9)
    };
    let mut w = vec![1.0f64; n];
    let mut r = vec![0.0f64; n];
    let mut absr = vec![0.0f64; n];
    let mut iterations = 0;
    let mut sigma = 0.0;
    let robust_sigma = |r: &[f64], absr: &mut Vec<f64>| {
        absr.clear();
        absr.extend(r.iter().map(|x| x.abs()));
        (1.4826 * median(absr)).max(1e-9 * scale_ref)
    };
    for it in 0..cfg.max_iters {
        iterations = it + 1;
        for i in 0..n {
            r[i] = t[i] - alpha * s[i] - beta;
        }
        sigma = robust_sigma(&r, &mut absr);
        let delta = cfg.huber_k * sigma;
        let reject = cfg.inlier_sigmas * sigma;
        for i in 0..n {
            let a = r[i].abs();
            w[i] = if a <= delta {
                1.0
            } else if a <= reject {
                delta / a
            } else {
                0.0
            };
        }
        let Some((a, b)) = wls(&s, &t, &w) else {
            return Err(FusionError::Align("the source depth is constant over the overlap (degenerate)".into()));
        };
        let change = ((a - alpha).abs() / alpha.abs().max(1e-12)).max((b - beta).abs() / scale_ref);
        alpha = a;
        beta = b;
        if change < cfg.tol {
            break;
        }
    }
    let inlier_mask = |alpha: f64, beta: f64, sigma: f64, w: &mut [f64]| {
        let thr = cfg.inlier_sigmas * sigma;
        let mut k = 0;
        for i in 0..n {
            let inl = (t[i] - alpha * s[i] - beta).abs() <= thr;
            w[i] = if inl { 1.0 } else { 0.0 };
            k += usize::from(inl);
        }
        k
    };
    let mut inliers = inlier_mask(alpha, beta, sigma, &mut w);
    if cfg.polish {
        for _ in 0..3 {
            let Some((a, b)) = wls(&s, &t, &w) else { break };
            alpha = a;
            beta = b;
            for i in 0..n {
                r[i] = t[i] - alpha * s[i] - beta;
            }
            sigma = robust_sigma(&r, &mut absr);
            inliers = inlier_mask(alpha, beta, sigma, &mut w);
        }
    }
    let inlier_fraction = inliers as f64 / n as f64;
    if inlier_fraction < cfg.min_inlier_fraction {
        return Err(FusionError::Align(format!(
            "only {:.1}% of {n} overlapping pixels are inliers, need {:.1}%",
            100.0 * inlier_fraction,
            100.0 * cfg.min_inlier_fraction
        )));
    }
    let mut se = 0.0;
    for i in 0..n {
        if w[i] > 0.0 {
            let e = t[i] - alpha * s[i] - beta;
            se += e * e;
        }
    }
    let inlier_rmse = (se / inliers.max(1) as f64).sqrt();
    Ok(AffineAlignment {
        alpha,
        beta,
        overlap_pixels: n,
        inliers,
        inlier_fraction,
        iterations,
        robust_sigma: sigma,
        inlier_rmse,
    })
}
