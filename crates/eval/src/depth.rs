//! Depth metrics (docs/method.md section 12): AbsRel, RMSE, threshold accuracy at 1.05 and 1.25, over pixels
//! with valid GT; unaligned (metric) and per-frame median-scaled; per-frame values kept.

use crate::{EvalError, Result};
use nevstereo_geom::{DepthMap, Image};
use serde::{Deserialize, Serialize};

/// Settings of the depth evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DepthConfig {
    /// GT depths at or below this are ignored (metres).
    pub min_depth: f64,
    /// GT depths above this are ignored (metres; infinite = no cap).
    pub max_depth: f64,
}

impl Default for DepthConfig {
    fn default() -> Self {
        Self { min_depth: 0.0, max_depth: f64::INFINITY }
    }
}

/// Scores over the pixels where GT and prediction are both valid.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DepthScores {
    /// mean(|d - d_gt| / d_gt)
    pub absrel: f64,
    /// sqrt(mean((d - d_gt)^2)), metres
    pub rmse: f64,
    /// mean(max(d / d_gt, d_gt / d) < 1.05)
    pub delta_1_05: f64,
    /// mean(max(d / d_gt, d_gt / d) < 1.25)
    pub delta_1_25: f64,
}

/// Metrics of one frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameDepthMetrics {
    /// The frame (image stem).
    pub name: String,
    /// Unaligned (metric) scores.
    #[serde(flatten)]
    pub metric: DepthScores,
    /// Scores after scaling the prediction by `scale`.
    pub median_scaled: DepthScores,
    /// median(d_gt) / median(d) over the evaluated pixels.
    pub scale: f64,
    /// Share of valid-GT pixels that have a valid prediction (the others are not scored).
    pub valid_fraction: f64,
    /// Number of valid-GT pixels.
    pub gt_pixels: usize,
}

/// Metrics of a set of frames: means of the per-frame values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DepthMetrics {
    /// Mean unaligned scores.
    #[serde(flatten)]
    pub metric: DepthScores,
    /// Mean median-scaled scores.
    pub median_scaled: DepthScores,
    /// Mean valid fraction.
    pub valid_fraction: f64,
    /// Number of frames.
    pub n_frames: usize,
    /// Per-frame values.
    pub frames: Vec<FrameDepthMetrics>,
}

fn scores(pairs: &[(f64, f64)], s: f64) -> DepthScores {
    let n = pairs.len() as f64;
    let (mut ar, mut se, mut d5, mut d25) = (0.0, 0.0, 0usize, 0usize);
    for &(d, g) in pairs {
        let d = d * s;
        ar += (d - g).abs() / g;
        se += (d - g) * (d - g);
        let r = (d / g).max(g / d);
        d5 += (r < 1.05) as usize;
        d25 += (r < 1.25) as usize;
    }
    DepthScores { absrel: ar / n, rmse: (se / n).sqrt(), delta_1_05: d5 as f64 / n, delta_1_25: d25 as f64 / n }
}

/// Metrics of one predicted depth map against its GT (1 channel each, same size).
pub fn frame_depth_metrics(name: &str, pred: &DepthMap, gt: &DepthMap, cfg: &DepthConfig) -> Result<FrameDepthMetrics> {
    if !pred.same_size(gt) || pred.channels != 1 || gt.channels != 1 {
        return Err(EvalError::Size {
            what: format!("depth of frame '{name}' (prediction vs GT)"),
            a: format!("{}x{}x{}", pred.width, pred.height, pred.channels),
            b: format!("{}x{}x{}", gt.width, gt.height, gt.channels),
        });
    }
    let mut pairs = Vec::new();
    let mut n_gt = 0usize;
    for (&d, &g) in pred.data.iter().zip(&gt.data) {
        let g = g as f64;
        if !(Image::valid_depth(g as f32) && g > cfg.min_depth && g <= cfg.max_depth) {
            continue;
        }
        n_gt += 1;
        if Image::valid_depth(d) {
            pairs.push((d as f64, g));
        }
    }
    if n_gt == 0 {
        return Err(EvalError::Empty(format!("frame '{name}': the GT depth has no valid pixel")));
    }
    if pairs.is_empty() {
        return Err(EvalError::Empty(format!(
            "frame '{name}': the prediction has no valid pixel where the GT is valid"
        )));
    }
    let med_d = crate::median(&pairs.iter().map(|p| p.0).collect::<Vec<_>>());
    let med_g = crate::median(&pairs.iter().map(|p| p.1).collect::<Vec<_>>());
    let scale = med_g / med_d;
    Ok(FrameDepthMetrics {
        name: name.to_string(),
        metric: scores(&pairs, 1.0),
        median_scaled: scores(&pairs, scale),
        scale,
        valid_fraction: pairs.len() as f64 / n_gt as f64,
        gt_pixels: n_gt,
    })
}

fn mean_scores(v: &[&DepthScores]) -> DepthScores {
    let n = v.len() as f64;
    DepthScores {
        absrel: v.iter().map(|s| s.absrel).sum::<f64>() / n,
        rmse: v.iter().map(|s| s.rmse).sum::<f64>() / n,
        delta_1_05: v.iter().map(|s| s.delta_1_05).sum::<f64>() / n,
        delta_1_25: v.iter().map(|s| s.delta_1_25).sum::<f64>() / n,
    }
}

/// Aggregates per-frame metrics (means over frames, in the given order).
pub fn aggregate(frames: Vec<FrameDepthMetrics>) -> Result<DepthMetrics> {
    if frames.is_empty() {
        return Err(EvalError::Empty("no frames to evaluate".into()));
    }
    let metric = mean_scores(&frames.iter().map(|f| &f.metric).collect::<Vec<_>>());
    let median_scaled = mean_scores(&frames.iter().map(|f| &f.median_scaled).collect::<Vec<_>>());
    let valid_fraction = frames.iter().map(|f| f.valid_fraction).sum::<f64>() / frames.len() as f64;
    Ok(DepthMetrics { metric, median_scaled, valid_fraction, n_frames: frames.len(), frames })
}

/// Metrics of named (prediction, GT) pairs.
pub fn depth_metrics(pairs: &[(String, DepthMap, DepthMap)], cfg: &DepthConfig) -> Result<DepthMetrics> {
    let frames = pairs.iter().map(|(n, p, g)| frame_depth_metrics(n, p, g, cfg)).collect::<Result<Vec<_>>>()?;
    aggregate(frames)
}

/// Per-pixel |d - d_gt| / d_gt (NaN where GT or prediction is invalid), for heat maps.
pub fn absrel_map(pred: &DepthMap, gt: &DepthMap) -> Result<Image<f32>> {
    if !pred.same_size(gt) || pred.channels != 1 || gt.channels != 1 {
        return Err(EvalError::Size {
            what: "depth prediction vs GT".into(),
            a: format!("{}x{}x{}", pred.width, pred.height, pred.channels),
            b: format!("{}x{}x{}", gt.width, gt.height, gt.channels),
        });
    }
    let data = pred
        .data
        .iter()
        .zip(&gt.data)
        .map(|(&d, &g)| if Image::valid_depth(d) && Image::valid_depth(g) { (d - g).abs() / g } else { f32::NAN })
        .collect();
    Ok(Image { width: gt.width, height: gt.height, channels: 1, data })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_cases() {
        let gt = Image::from_vec(4, 1, 1, vec![1.0, 2.0, 4.0, 0.0]).unwrap();
        // 10% too far everywhere, one invalid prediction
        let pred = Image::from_vec(4, 1, 1, vec![1.1, 2.2, f32::NAN, 3.0]).unwrap();
        let f = frame_depth_metrics("a", &pred, &gt, &DepthConfig::default()).unwrap();
        assert_eq!(f.gt_pixels, 3);
        assert!((f.valid_fraction - 2.0 / 3.0).abs() < 1e-12);
        assert!((f.metric.absrel - 0.1).abs() < 1e-6, "{f:?}");
        assert!((f.metric.rmse - ((0.01 + 0.04) / 2.0f64).sqrt()).abs() < 1e-6);
        assert_eq!(f.metric.delta_1_05, 0.0);
        assert_eq!(f.metric.delta_1_25, 1.0);
        // median scaling removes a global scale exactly
        assert!((f.scale - 1.0 / 1.1).abs() < 1e-6);
        assert!(f.median_scaled.absrel < 1e-6 && f.median_scaled.delta_1_05 == 1.0);
        let m = depth_metrics(
            &[("a".into(), pred.clone(), gt.clone()), ("b".into(), gt.clone(), gt.clone())],
            &DepthConfig::default(),
        )
        .unwrap();
        assert!((m.metric.absrel - 0.05).abs() < 1e-6 && m.n_frames == 2);
        let j = serde_json::to_value(&m).unwrap();
        assert!(j.get("absrel").is_some() && j.get("delta_1_05").is_some() && j["frames"][0].get("absrel").is_some());
    }

    #[test]
    fn bad_input() {
        let a = Image::<f32>::filled(4, 3, 1, 1.0);
        let b = Image::<f32>::filled(3, 4, 1, 1.0);
        let e = frame_depth_metrics("img_7", &a, &b, &DepthConfig::default()).unwrap_err().to_string();
        assert!(e.contains("img_7") && e.contains("4x3x1"), "{e}");
        let z = Image::<f32>::new(4, 3, 1);
        let e = frame_depth_metrics("img_7", &z, &a, &DepthConfig::default()).unwrap_err().to_string();
        assert!(e.contains("prediction has no valid pixel"), "{e}");
        assert!(aggregate(vec![]).is_err());
    }
}
