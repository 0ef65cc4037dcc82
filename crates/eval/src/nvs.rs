//! Novel-view metrics: PSNR and SSIM with scikit-image's conventions
//! (`peak_signal_noise_ratio(data_range=1)`, `structural_similarity(gaussian_weights=True, sigma=1.5,
//! use_sample_covariance=False, data_range=1, channel_axis=-1)`).

use crate::{EvalError, Result};
use nevstereo_geom::Image;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// PSNR and SSIM of one view.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NvsMetrics {
    /// Peak signal-to-noise ratio in dB for values in [0, 1] (infinite for identical images).
    pub psnr: f64,
    /// Mean structural similarity over channels.
    pub ssim: f64,
}

fn check(pred: &Image<f32>, gt: &Image<f32>) -> Result<()> {
    if !pred.same_size(gt) || pred.channels != gt.channels {
        return Err(EvalError::Size {
            what: "rendered view vs GT image".into(),
            a: format!("{}x{}x{}", pred.width, pred.height, pred.channels),
            b: format!("{}x{}x{}", gt.width, gt.height, gt.channels),
        });
    }
    if pred.data.is_empty() {
        return Err(EvalError::Empty("image has no pixels".into()));
    }
    Ok(())
}

/// PSNR (dB) with data range 1.
pub fn psnr(pred: &Image<f32>, gt: &Image<f32>) -> Result<f64> {
    check(pred, gt)?;
    let mse = pred.data.iter().zip(&gt.data).map(|(&a, &b)| (a as f64 - b as f64).powi(2)).sum::<f64>()
        / pred.data.len() as f64;
    Ok(if mse == 0.0 { f64::INFINITY } else { -10.0 * mse.log10() })
}

/// The Gaussian window of SSIM: sigma 1.5, truncated at 3.5 sigma (radius 5, 11 taps), normalised.
fn gaussian_kernel() -> [f64; 11] {
    let mut k = [0.0; 11];
    for (i, v) in k.iter_mut().enumerate() {
        let x = i as f64 - 5.0;
        *v = (-0.5 * x * x / (1.5 * 1.5)).exp();
    }
    let s: f64 = k.iter().sum();
    k.map(|v| v / s)
}

/// Separable 11x11 Gaussian filter over the interior (the border of 5 pixels that scikit-image crops
/// away is not computed); returns a (w-10) x (h-10) buffer.
fn filter_valid(x: &[f64], w: usize, h: usize, k: &[f64; 11]) -> Vec<f64> {
    let (ow, oh) = (w - 10, h - 10);
    let mut tmp = vec![0.0; ow * h];
    for y in 0..h {
        for xo in 0..ow {
            let mut s = 0.0;
            for (t, kv) in k.iter().enumerate() {
                s += kv * x[y * w + xo + t];
            }
            tmp[y * ow + xo] = s;
        }
    }
    let mut out = vec![0.0; ow * oh];
    for yo in 0..oh {
        for xo in 0..ow {
            let mut s = 0.0;
            for (t, kv) in k.iter().enumerate() {
                s += kv * tmp[(yo + t) * ow + xo];
            }
            out[yo * ow + xo] = s;
        }
    }
    out
}

/// SSIM (11x11 Gaussian window, sigma 1.5), mean over the interior and over channels.
pub fn ssim(pred: &Image<f32>, gt: &Image<f32>) -> Result<f64> {
    check(pred, gt)?;
    let (w, h, c) = (pred.width as usize, pred.height as usize, pred.channels as usize);
    if w < 11 || h < 11 {
        return Err(EvalError::Invalid(format!("SSIM needs images of at least 11x11 pixels, got {w}x{h}")));
    }
    let k = gaussian_kernel();
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let per_channel: Vec<f64> = (0..c)
        .into_par_iter()
        .map(|ch| {
            let x: Vec<f64> = (0..w * h).map(|i| pred.data[i * c + ch] as f64).collect();
            let y: Vec<f64> = (0..w * h).map(|i| gt.data[i * c + ch] as f64).collect();
            let xx: Vec<f64> = x.iter().map(|v| v * v).collect();
            let yy: Vec<f64> = y.iter().map(|v| v * v).collect();
            let xy: Vec<f64> = x.iter().zip(&y).map(|(a, b)| a * b).collect();
            let (ux, uy) = (filter_valid(&x, w, h, &k), filter_valid(&y, w, h, &k));
            let (uxx, uyy, uxy) =
                (filter_valid(&xx, w, h, &k), filter_valid(&yy, w, h, &k), filter_valid(&xy, w, h, &k));
            let mut s = 0.0;
            for i in 0..ux.len() {
                let (vx, vy, vxy) = (uxx[i] - ux[i] * ux[i], uyy[i] - uy[i] * uy[i], uxy[i] - ux[i] * uy[i]);
                s += ((2.0 * ux[i] * uy[i] + c1) * (2.0 * vxy + c2))
                    / ((ux[i] * ux[i] + uy[i] * uy[i] + c1) * (vx + vy + c2));
            }
            s / ux.len() as f64
        })
        .collect();
    Ok(crate::mean(&per_channel))
}

/// PSNR and SSIM together.
pub fn nvs_metrics(pred: &Image<f32>, gt: &Image<f32>) -> Result<NvsMetrics> {
    Ok(NvsMetrics { psnr: psnr(pred, gt)?, ssim: ssim(pred, gt)? })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_cases() {
        let a = Image::<f32>::filled(16, 12, 3, 0.5);
        let b = Image::<f32>::filled(16, 12, 3, 0.6);
        // MSE = 0.01 -> 20 dB
        assert!((psnr(&a, &b).unwrap() - 20.0).abs() < 1e-4);
        assert_eq!(psnr(&a, &a).unwrap(), f64::INFINITY);
        assert!((ssim(&a, &a).unwrap() - 1.0).abs() < 1e-12);
        // constant images: SSIM = (2 mu_x mu_y + C1) / (mu_x^2 + mu_y^2 + C1)
        let c1 = 1e-4;
        let want = (2.0 * 0.5 * 0.6 + c1) / (0.25 + 0.36 + c1);
        assert!((ssim(&a, &b).unwrap() - want).abs() < 1e-5);
    }

    #[test]
    fn bad_input() {
        let a = Image::<f32>::new(16, 12, 3);
        let b = Image::<f32>::new(16, 12, 1);
        assert!(psnr(&a, &b).unwrap_err().to_string().contains("16x12x1"));
        let s = Image::<f32>::new(8, 8, 1);
        assert!(ssim(&s, &s).unwrap_err().to_string().contains("11x11"));
    }
}
