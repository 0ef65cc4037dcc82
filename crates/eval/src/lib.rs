//! nevstereo-eval: the paper's metrics (docs/method.md section 12) as library functions on in-memory data.
//!
//! - [`stereo`]: bad-0.5/1/2/4 (invalid predictions counted as bad and reported apart), EPE;
//! - [`mesh`]: accuracy, completeness, Chamfer, precision / recall / F1 from uniform area-weighted samples measured
//!   to the other mesh's triangles ([`bvh`]), optionally over the GT surface the cameras see;
//! - [`depth`]: AbsRel, RMSE, delta thresholds, unaligned and per-frame median-scaled;
//! - [`pose`]: ATE after Sim(3) / SE(3) Umeyama alignment, RPE, per-view rotation error, AUC@30;
//! - [`nvs`]: PSNR, SSIM (11x11 Gaussian window, sigma 1.5, as scikit-image);
//! - [`dist`]: two-sample Kolmogorov-Smirnov statistic, 1-Wasserstein distance, medians, standard deviations;
//! - [`figures`]: error maps and histograms as images.
//!
//! Every result struct serialises to lower-case snake_case keys (the `--json` output of `nevstereo eval`).

pub mod bvh;
pub mod depth;
pub mod dist;
pub mod figures;
pub mod mesh;
pub mod nvs;
pub mod pose;
pub mod stereo;

/// Errors of the evaluation functions; each names what is wrong with the input.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Two inputs that must have the same size do not.
    #[error("size mismatch: {what}: {a} vs {b}")]
    Size {
        /// What was compared.
        what: String,
        /// Size of the first input.
        a: String,
        /// Size of the second input.
        b: String,
    },
    /// An input with nothing to evaluate (empty mesh, no valid pixels, no frames).
    #[error("empty input: {0}")]
    Empty(String),
    /// A depth prediction with no valid pixel where its ground truth has some (a map filtered to nothing): the
    /// frame's valid share is 0 and it has no error figures ([`depth::depth_metrics_of_set`] counts it so).
    #[error("empty input: {0}")]
    NoPrediction(String),
    /// An input that cannot be evaluated for another reason.
    #[error("invalid input: {0}")]
    Invalid(String),
}

/// Result alias of this crate.
pub type Result<T, E = EvalError> = std::result::Result<T, E>;

/// Median of a slice (mean of the two middle values for an even count, as numpy); NaN when empty.
pub fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n % 2 == 1 { s[n / 2] } else { 0.5 * (s[n / 2 - 1] + s[n / 2]) }
}

/// Mean of a slice; NaN when empty.
pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 }
}
