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
        return Err(EvalError::NoPrediction(format!(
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

/// [`depth_metrics`] of a product's frames where a frame whose prediction has no valid pixel (a map filtered to
/// nothing, [`EvalError::NoPrediction`]) does not stop the evaluation: it is named in the second value, has no
/// error figures, and counts with a valid share of 0 in the mean valid share. `None` when every frame is such.
pub fn depth_metrics_of_set(
    pairs: &[(String, DepthMap, DepthMap)],
    cfg: &DepthConfig,
) -> Result<(Option<DepthMetrics>, Vec<String>)> {
    let (mut frames, mut empty) = (vec![], vec![]);
    for (n, p, g) in pairs {
        match frame_depth_metrics(n, p, g, cfg) {
            Ok(f) => frames.push(f),
            Err(EvalError::NoPrediction(_)) => empty.push(n.clone()),
            Err(e) => return Err(e),
        }
    }
    if frames.is_empty() {
        return Ok((None, empty));
    }
    let mut m = aggregate(frames)?;
    m.valid_fraction *= m.n_frames as f64 / (m.n_frames + empty.len()) as f64;
    Ok((Some(m), empty))
}

/// The grid on which a prediction and a GT depth map of different sizes are compared.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EvalGrid {
    /// The prediction's grid; the GT is reduced to it by [`reduce_depth_median`] (the default).
    #[default]
    Pred,
    /// The GT's grid; the prediction is upsampled to it by `Image::resize_nearest`.
    Gt,
}

/// How one frame was brought to a common grid (absent when the sizes agree).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Resampling {
    /// The grid of the evaluation.
    pub at: EvalGrid,
    /// Prediction size `WxH`.
    pub pred_size: String,
    /// GT size `WxH`.
    pub gt_size: String,
    /// What was done, in words.
    pub method: String,
}

/// The source pixel range `[a, b)` of target pixel `i` when `n_src` pixels map onto `n_dst`: the footprint
/// `[i, i + 1) * n_src / n_dst` with its ends rounded to pixel boundaries (non-integer ratios included); when the
/// footprint rounds to nothing (the target is finer than the source), the source pixel under the target's centre.
fn footprint(i: u32, n_dst: u32, n_src: u32) -> (u32, u32) {
    let r = n_src as f64 / n_dst as f64;
    let a = ((i as f64 * r).round() as u32).min(n_src);
    let b = (((i + 1) as f64 * r).round() as u32).min(n_src);
    if b > a {
        (a, b)
    } else {
        let c = (((i as f64 + 0.5) * r) as u32).min(n_src - 1);
        (c, c + 1)
    }
}

/// `d` reduced (or enlarged) to `width x height`: each target pixel takes the median of the valid source pixels
/// in its footprint (see [`footprint`]), the lower median for an even count so that the value is a depth of the
/// footprint: at a depth edge it is the depth of one of the two surfaces, never a blend as a mean would give.
/// A footprint without a valid pixel is invalid (0).
pub fn reduce_depth_median(d: &DepthMap, width: u32, height: u32) -> DepthMap {
    let mut out = Image::new(width, height, 1);
    let mut buf: Vec<f32> = Vec::new();
    for y in 0..height {
        let (y0, y1) = footprint(y, height, d.height);
        for x in 0..width {
            let (x0, x1) = footprint(x, width, d.width);
            buf.clear();
            for sy in y0..y1 {
                for sx in x0..x1 {
                    let v = d.get(sx, sy, 0);
                    if Image::valid_depth(v) {
                        buf.push(v);
                    }
                }
            }
            if !buf.is_empty() {
                let k = (buf.len() - 1) / 2;
                let (_, m, _) = buf.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
                out.set(x, y, 0, *m);
            }
        }
    }
    out
}

/// Brings a prediction and its GT to one grid: unchanged when the sizes agree; else on the prediction's grid with
/// the GT reduced to the median of its valid pixels per footprint ([`EvalGrid::Pred`]), or on the GT's grid with
/// the prediction upsampled nearest ([`EvalGrid::Gt`]). The two must show the same field of view: aspect ratios
/// that differ by more than 2% are an error (a crop, not a resolution change).
pub fn common_grid(
    name: &str,
    pred: &DepthMap,
    gt: &DepthMap,
    at: EvalGrid,
) -> Result<(DepthMap, DepthMap, Option<Resampling>)> {
    let size = |d: &DepthMap| format!("{}x{}x{}", d.width, d.height, d.channels);
    if pred.channels != 1 || gt.channels != 1 || pred.data.is_empty() || gt.data.is_empty() {
        return Err(EvalError::Size {
            what: format!("depth of frame '{name}' (prediction vs GT; one channel each, not empty)"),
            a: size(pred),
            b: size(gt),
        });
    }
    if pred.same_size(gt) {
        return Ok((pred.clone(), gt.clone(), None));
    }
    let ar = |d: &DepthMap| d.width as f64 / d.height as f64;
    if (ar(pred) / ar(gt) - 1.0).abs() > 0.02 {
        return Err(EvalError::Size {
            what: format!(
                "depth of frame '{name}' (prediction vs GT: the aspect ratios differ, not only the resolution)"
            ),
            a: size(pred),
            b: size(gt),
        });
    }
    let (ps, gs) = (format!("{}x{}", pred.width, pred.height), format!("{}x{}", gt.width, gt.height));
    Ok(match at {
        EvalGrid::Pred => {
            let method = format!(
                "on the prediction's grid ({ps}): GT ({gs}) reduced to the median of its valid pixels per footprint"
            );
            let g = reduce_depth_median(gt, pred.width, pred.height);
            (pred.clone(), g, Some(Resampling { at, pred_size: ps, gt_size: gs, method }))
        }
        EvalGrid::Gt => {
            let method = format!("on the GT's grid ({gs}): prediction ({ps}) upsampled nearest");
            let p = pred.resize_nearest(gt.width, gt.height);
            (p, gt.clone(), Some(Resampling { at, pred_size: ps, gt_size: gs, method }))
        }
    })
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
    fn a_frame_filtered_to_nothing_counts_with_no_valid_pixels() {
        let gt = Image::from_vec(4, 1, 1, vec![1.0, 2.0, 4.0, 0.0]).unwrap();
        let good = Image::from_vec(4, 1, 1, vec![1.1, 2.2, 4.4, 3.0]).unwrap();
        let none = Image::from_vec(4, 1, 1, vec![0.0, f32::NAN, 0.0, 3.0]).unwrap();
        let pairs = vec![("a".to_string(), good.clone(), gt.clone()), ("b".to_string(), none.clone(), gt.clone())];
        let e = depth_metrics(&pairs, &DepthConfig::default()).unwrap_err();
        assert!(matches!(e, EvalError::NoPrediction(_)) && e.to_string().contains("frame 'b'"), "{e}");
        let (m, empty) = depth_metrics_of_set(&pairs, &DepthConfig::default()).unwrap();
        let m = m.unwrap();
        assert_eq!((m.n_frames, empty), (1, vec!["b".to_string()]));
        assert!((m.valid_fraction - 0.5).abs() < 1e-12 && (m.metric.absrel - 0.1).abs() < 1e-6, "{m:?}");
        // every frame empty: no figures, every frame named; a GT without valid pixels is still an error
        let (m, empty) = depth_metrics_of_set(&pairs[1..], &DepthConfig::default()).unwrap();
        assert!(m.is_none() && empty == ["b"]);
        let no_gt = Image::from_vec(4, 1, 1, vec![0.0; 4]).unwrap();
        let bad = vec![("c".to_string(), good, no_gt)];
        assert!(matches!(depth_metrics_of_set(&bad, &DepthConfig::default()), Err(EvalError::Empty(_))));
    }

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
    fn median_reduction_at_integer_ratio() {
        // 4x2 GT -> 2x1: each footprint is 2x2; left: 1, 1, 3, invalid -> median 1; right: two surfaces (2, 2 and
        // 5, 5): the lower median 2, a depth of the footprint, never the blend 3.5
        let gt = Image::from_vec(4, 2, 1, vec![1.0, 1.0, 2.0, 5.0, 3.0, 0.0, 2.0, 5.0]).unwrap();
        let r = reduce_depth_median(&gt, 2, 1);
        assert_eq!(r.data, vec![1.0, 2.0]);
        // all invalid -> invalid
        let z = reduce_depth_median(&Image::<f32>::new(4, 4, 1), 2, 2);
        assert!(z.data.iter().all(|&v| v == 0.0));
        // a 640x480 GT against a 320x240 prediction of the same plane: exact, and reported
        let gt = Image::<f32>::filled(640, 480, 1, 2.0);
        let pred = Image::<f32>::filled(320, 240, 1, 2.2);
        let (p, g, how) = common_grid("f", &pred, &gt, EvalGrid::Pred).unwrap();
        assert!(p.same_size(&g) && g.width == 320);
        let how = how.unwrap();
        assert!(how.method.contains("median") && how.gt_size == "640x480", "{how:?}");
        let m = frame_depth_metrics("f", &p, &g, &DepthConfig::default()).unwrap();
        assert!((m.metric.absrel - 0.1).abs() < 1e-6 && m.gt_pixels == 320 * 240);
        // on the GT's grid
        let (p, g, how) = common_grid("f", &pred, &gt, EvalGrid::Gt).unwrap();
        assert!(p.same_size(&g) && g.width == 640 && how.unwrap().at == EvalGrid::Gt);
        // same size: untouched
        assert!(common_grid("f", &gt, &gt, EvalGrid::Pred).unwrap().2.is_none());
        // a crop is not a resolution change
        let e = common_grid("f", &Image::<f32>::filled(320, 180, 1, 1.0), &gt, EvalGrid::Pred).unwrap_err();
        assert!(e.to_string().contains("aspect"), "{e}");
    }

    #[test]
    fn median_reduction_at_non_integer_ratio() {
        // 10 -> 4 columns (ratio 2.5): footprints [0,3) [3,5) [5,8) [8,10) by rounding the ends (2.5 -> 3,
        // 7.5 -> 8), covering every source pixel once
        assert_eq!((0..4).map(|i| footprint(i, 4, 10)).collect::<Vec<_>>(), vec![(0, 3), (3, 5), (5, 8), (8, 10)]);
        // GT = column index + 1: medians 2, 4 (lower of 4, 5), 7, 9
        let gt = Image::from_vec(10, 1, 1, (1..=10).map(|v| v as f32).collect()).unwrap();
        assert_eq!(reduce_depth_median(&gt, 4, 1).data, vec![2.0, 4.0, 7.0, 9.0]);
        // 640x480 GT against a 256x192 prediction (ratio 2.5): a step edge stays a step, no blended depth
        let mut gt = Image::<f32>::filled(640, 480, 1, 1.0);
        for y in 0..480 {
            for x in 321..640 {
                gt.set(x, y, 0, 4.0);
            }
        }
        let r = reduce_depth_median(&gt, 256, 192);
        assert!(r.data.iter().all(|&v| v == 1.0 || v == 4.0));
        // enlarging (GT coarser than the prediction): the GT pixel under each centre
        let g = Image::from_vec(2, 1, 1, vec![1.0, 2.0]).unwrap();
        assert_eq!(reduce_depth_median(&g, 5, 1).data, vec![1.0, 1.0, 2.0, 2.0, 2.0]);
        assert_eq!(g.resize_nearest(4, 1).data, vec![1.0, 1.0, 2.0, 2.0]);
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
