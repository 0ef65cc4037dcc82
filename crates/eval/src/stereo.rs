//! Stereo disparity metrics (Middlebury conventions).

use crate::{EvalError, Result};
use nevstereo_geom::Image;
use serde::{Deserialize, Serialize};

/// Settings of [`stereo_metrics`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StereoConfig {
    /// Factor applied to the stored GT values to get disparities in pixels (e.g. 0.25 for a quarter-scale
    /// evaluation of full-resolution GT).
    pub gt_scale: f64,
}

impl Default for StereoConfig {
    fn default() -> Self {
        Self { gt_scale: 1.0 }
    }
}

/// Stereo metrics over the pixels with valid GT (finite and > 0). Percentages are in [0, 100].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StereoMetrics {
    /// % of valid-GT pixels whose error is above 0.5 px or whose prediction is invalid.
    pub bad_0_5: f64,
    /// Same at 1 px.
    pub bad_1: f64,
    /// Same at 2 px.
    pub bad_2: f64,
    /// Same at 4 px.
    pub bad_4: f64,
    /// % of valid-GT pixels whose prediction is invalid (not finite or negative); included in every bad-x.
    pub invalid: f64,
    /// Mean absolute disparity error (end-point error) over valid-GT pixels with a valid prediction.
    pub epe: f64,
    /// Number of pixels with valid GT.
    pub valid_gt_pixels: usize,
}

/// True for a usable predicted disparity.
#[inline]
pub fn valid_prediction(d: f32) -> bool {
    d.is_finite() && d >= 0.0
}

/// Compares a predicted disparity map with the GT (both 1 channel, same size).
pub fn stereo_metrics(pred: &Image<f32>, gt: &Image<f32>, cfg: &StereoConfig) -> Result<StereoMetrics> {
    if pred.channels != 1 || gt.channels != 1 {
        return Err(EvalError::Invalid(format!(
            "disparity maps must have 1 channel (prediction {}, GT {})",
            pred.channels, gt.channels
        )));
    }
    if !pred.same_size(gt) {
        return Err(EvalError::Size {
            what: "disparity prediction vs GT".into(),
            a: format!("{}x{}", pred.width, pred.height),
            b: format!("{}x{}", gt.width, gt.height),
        });
    }
    let th = [0.5, 1.0, 2.0, 4.0];
    let mut bad = [0usize; 4];
    let (mut n, mut invalid, mut n_epe) = (0usize, 0usize, 0usize);
    let mut epe = 0.0f64;
    for (&p, &g) in pred.data.iter().zip(&gt.data) {
        let g = g as f64 * cfg.gt_scale;
        if !(g.is_finite() && g > 0.0) {
            continue;
        }
        n += 1;
        if !valid_prediction(p) {
            invalid += 1;
            bad.iter_mut().for_each(|b| *b += 1);
            continue;
        }
        let e = (p as f64 - g).abs();
        epe += e;
        n_epe += 1;
        for (b, t) in bad.iter_mut().zip(th) {
            if e > t {
                *b += 1;
            }
        }
    }
    if n == 0 {
        return Err(EvalError::Empty("the GT disparity map has no valid pixel (finite and > 0)".into()));
    }
    let pct = |k: usize| 100.0 * k as f64 / n as f64;
    Ok(StereoMetrics {
        bad_0_5: pct(bad[0]),
        bad_1: pct(bad[1]),
        bad_2: pct(bad[2]),
        bad_4: pct(bad[3]),
        invalid: pct(invalid),
        epe: if n_epe > 0 { epe / n_epe as f64 } else { f64::NAN },
        valid_gt_pixels: n,
    })
}

/// Per-pixel absolute disparity error (NaN where the GT is invalid, +inf where the prediction is invalid).
pub fn disparity_error_map(pred: &Image<f32>, gt: &Image<f32>, cfg: &StereoConfig) -> Result<Image<f32>> {
    if !pred.same_size(gt) || pred.channels != 1 || gt.channels != 1 {
        return Err(EvalError::Size {
            what: "disparity prediction vs GT".into(),
            a: format!("{}x{}x{}", pred.width, pred.height, pred.channels),
            b: format!("{}x{}x{}", gt.width, gt.height, gt.channels),
        });
    }
    let data = pred
        .data
        .iter()
        .zip(&gt.data)
        .map(|(&p, &g)| {
            let g = g as f64 * cfg.gt_scale;
            if !(g.is_finite() && g > 0.0) {
                f32::NAN
            } else if !valid_prediction(p) {
                f32::INFINITY
            } else {
                (p as f64 - g).abs() as f32
            }
        })
        .collect();
    Ok(Image { width: gt.width, height: gt.height, channels: 1, data })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_errors() {
        // GT: 10 px everywhere except one unknown pixel; prediction errors 0, 0.7, 1.5, 3, 5, invalid, NaN GT
        let gt = Image::from_vec(7, 1, 1, vec![10.0, 10.0, 10.0, 10.0, 10.0, 10.0, f32::INFINITY]).unwrap();
        let pred = Image::from_vec(7, 1, 1, vec![10.0, 10.7, 8.5, 13.0, 15.0, f32::INFINITY, 3.0]).unwrap();
        let m = stereo_metrics(&pred, &gt, &StereoConfig::default()).unwrap();
        assert_eq!(m.valid_gt_pixels, 6);
        let p = |k: f64| 100.0 * k / 6.0;
        assert!((m.bad_0_5 - p(5.0)).abs() < 1e-9, "{m:?}");
        assert!((m.bad_1 - p(4.0)).abs() < 1e-9);
        assert!((m.bad_2 - p(3.0)).abs() < 1e-9);
        assert!((m.bad_4 - p(2.0)).abs() < 1e-9);
        assert!((m.invalid - p(1.0)).abs() < 1e-9);
        assert!((m.epe - (0.0 + 0.7 + 1.5 + 3.0 + 5.0) / 5.0).abs() < 1e-6);
        // GT scale: stored GT 20 with scale 0.5 is the same
        let gt2 = Image::from_vec(7, 1, 1, gt.data.iter().map(|v| v * 2.0).collect()).unwrap();
        let m2 = stereo_metrics(&pred, &gt2, &StereoConfig { gt_scale: 0.5 }).unwrap();
        assert!((m2.bad_2 - m.bad_2).abs() < 1e-12 && (m2.epe - m.epe).abs() < 1e-6);
        let e = disparity_error_map(&pred, &gt, &StereoConfig::default()).unwrap();
        assert!(e.data[5].is_infinite() && e.data[6].is_nan() && (e.data[3] - 3.0).abs() < 1e-6);
    }

    #[test]
    fn bad_input() {
        let a = Image::<f32>::new(4, 3, 1);
        let b = Image::<f32>::new(3, 4, 1);
        let e = stereo_metrics(&a, &b, &StereoConfig::default()).unwrap_err().to_string();
        assert!(e.contains("4x3") && e.contains("3x4"), "{e}");
        let e = stereo_metrics(&a, &a, &StereoConfig::default()).unwrap_err().to_string();
        assert!(e.contains("no valid pixel"), "{e}");
    }
}
