//! The 3DGS photometric loss `(1 - lambda) L1 + lambda (1 - SSIM)` (lambda 0.2), with its backward.
//!
//! SSIM as in the Inria code: an 11x11 Gaussian window (sigma 1.5) with zero padding, C1 = 0.01^2,
//! C2 = 0.03^2, the SSIM map averaged over every pixel and channel.

use rayon::prelude::*;

const WIN: usize = 11;
const SIGMA: f64 = 1.5;
const C1: f64 = 0.0001;
const C2: f64 = 0.0009;

fn window() -> [f64; WIN] {
    let mut g = [0.0; WIN];
    let c = (WIN / 2) as f64;
    for (i, v) in g.iter_mut().enumerate() {
        *v = (-((i as f64 - c).powi(2)) / (2.0 * SIGMA * SIGMA)).exp();
    }
    let s: f64 = g.iter().sum();
    g.map(|v| v / s)
}

/// Separable Gaussian filter of a `w` x `h` plane with zero padding (symmetric, so it is its own adjoint). Taps
/// outside the plane are skipped, not added as zeros; where a whole window lies inside, the loop has no bounds
/// tests but adds the same products in the same order (the same bits).
fn filter(x: &[f64], w: usize, h: usize, g: &[f64; WIN]) -> Vec<f64> {
    let r = WIN / 2;
    let mut tmp = vec![0.0; w * h];
    for y in 0..h {
        let row = &x[y * w..(y + 1) * w];
        for (xx, t) in tmp[y * w..(y + 1) * w].iter_mut().enumerate() {
            *t = if xx >= r && xx + r < w {
                let win = &row[xx - r..xx + r + 1];
                g.iter().zip(win).fold(0.0, |s, (gk, v)| s + gk * v)
            } else {
                let mut s = 0.0;
                for (k, gk) in g.iter().enumerate() {
                    let xi = xx as isize + k as isize - r as isize;
                    if xi >= 0 && (xi as usize) < w {
                        s += gk * row[xi as usize];
                    }
                }
                s
            };
        }
    }
    let mut out = vec![0.0; w * h];
    for y in 0..h {
        let o = &mut out[y * w..(y + 1) * w];
        if y >= r && y + r < h {
            for (k, gk) in g.iter().enumerate() {
                let src = &tmp[(y + k - r) * w..(y + k - r + 1) * w];
                for (v, s) in o.iter_mut().zip(src) {
                    *v += gk * s;
                }
            }
        } else {
            for (xx, v) in o.iter_mut().enumerate() {
                let mut s = 0.0;
                for (k, gk) in g.iter().enumerate() {
                    let yi = y as isize + k as isize - r as isize;
                    if yi >= 0 && (yi as usize) < h {
                        s += gk * tmp[yi as usize * w + xx];
                    }
                }
                *v = s;
            }
        }
    }
    out
}

/// Sum of the SSIM map of one channel and, when `grad_scale` is given, `grad_scale * dSum/dx`.
fn ssim_channel(x: &[f64], y: &[f64], w: usize, h: usize, grad_scale: Option<f64>) -> (f64, Vec<f64>) {
    let g = window();
    let n = w * h;
    let mx = filter(x, w, h, &g);
    let my = filter(y, w, h, &g);
    let prod = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(a, b)| a * b).collect::<Vec<f64>>();
    let xx = filter(&prod(x, x), w, h, &g);
    let yy = filter(&prod(y, y), w, h, &g);
    let xy = filter(&prod(x, y), w, h, &g);
    let mut sum = 0.0;
    let (mut da, mut db, mut dc) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    for q in 0..n {
        let (mxq, myq) = (mx[q], my[q]);
        let sxx = xx[q] - mxq * mxq;
        let syy = yy[q] - myq * myq;
        let sxy = xy[q] - mxq * myq;
        let a1 = 2.0 * mxq * myq + C1;
        let a2 = 2.0 * sxy + C2;
        let b1 = mxq * mxq + myq * myq + C1;
        let b2 = sxx + syy + C2;
        let s = a1 * a2 / (b1 * b2);
        sum += s;
        if let Some(k) = grad_scale {
            let dmx = k * (2.0 * myq * a2 / (b1 * b2) - s * 2.0 * mxq / b1);
            let dsxx = k * (-s / b2);
            let dsxy = k * (2.0 * a1 / (b1 * b2));
            da[q] = dmx - 2.0 * mxq * dsxx - myq * dsxy;
            db[q] = dsxx;
            dc[q] = dsxy;
        }
    }
    if grad_scale.is_none() {
        return (sum, vec![]);
    }
    let (fa, fb, fc) = (filter(&da, w, h, &g), filter(&db, w, h, &g), filter(&dc, w, h, &g));
    let grad = (0..n).map(|p| fa[p] + 2.0 * x[p] * fb[p] + y[p] * fc[p]).collect();
    (sum, grad)
}

fn planes(img: &[[f64; 3]]) -> [Vec<f64>; 3] {
    [0, 1, 2].map(|c| img.iter().map(|p| p[c]).collect())
}

/// Mean SSIM of two `w` x `h` RGB images.
pub fn ssim(pred: &[[f64; 3]], target: &[[f64; 3]], w: usize, h: usize) -> f64 {
    let (p, t) = (planes(pred), planes(target));
    let s: f64 = (0..3).into_par_iter().map(|c| ssim_channel(&p[c], &t[c], w, h, None).0).sum();
    s / (3 * w * h) as f64
}

/// The loss and its gradient with respect to `pred` (per pixel, per channel).
pub fn loss(pred: &[[f64; 3]], target: &[[f64; 3]], w: usize, h: usize, lambda: f64) -> (f64, Vec<[f64; 3]>) {
    assert_eq!(pred.len(), w * h, "prediction size");
    assert_eq!(target.len(), w * h, "target size");
    let n = (3 * w * h) as f64;
    let (p, t) = (planes(pred), planes(target));
    let per: Vec<(f64, Vec<f64>)> =
        (0..3).into_par_iter().map(|c| ssim_channel(&p[c], &t[c], w, h, Some(-lambda / n))).collect();
    let ssim_mean = per.iter().map(|(s, _)| s).sum::<f64>() / n;
    let mut l1 = 0.0;
    let mut grad = vec![[0.0; 3]; w * h];
    for (i, g) in grad.iter_mut().enumerate() {
        for c in 0..3 {
            let d = pred[i][c] - target[i][c];
            l1 += d.abs();
            g[c] = per[c].1[i] + (1.0 - lambda) * d.signum() / n;
        }
    }
    ((1.0 - lambda) * l1 / n + lambda * (1.0 - ssim_mean), grad)
}

/// PSNR (dB) of `pred` clamped to [0, 1] against `target`.
pub fn psnr(pred: &[[f64; 3]], target: &[[f64; 3]]) -> f64 {
    let mse: f64 = pred
        .iter()
        .zip(target)
        .flat_map(|(p, t)| (0..3).map(move |c| (p[c].clamp(0.0, 1.0) - t[c]).powi(2)))
        .sum::<f64>()
        / (3 * pred.len()) as f64;
    -10.0 * mse.max(1e-20).log10()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The filter written plainly: every tap tested against the plane's bounds.
    fn filter_plain(x: &[f64], w: usize, h: usize, g: &[f64; WIN]) -> Vec<f64> {
        let r = (WIN / 2) as isize;
        let conv = |src: &[f64], along_x: bool| {
            let mut out = vec![0.0; w * h];
            for y in 0..h {
                for xx in 0..w {
                    let mut s = 0.0;
                    for (k, gk) in g.iter().enumerate() {
                        let (xi, yi) = if along_x {
                            (xx as isize + k as isize - r, y as isize)
                        } else {
                            (xx as isize, y as isize + k as isize - r)
                        };
                        if xi >= 0 && (xi as usize) < w && yi >= 0 && (yi as usize) < h {
                            s += gk * src[yi as usize * w + xi as usize];
                        }
                    }
                    out[y * w + xx] = s;
                }
            }
            out
        };
        conv(&conv(x, true), false)
    }

    #[test]
    fn the_filter_has_the_bits_of_the_plain_one_at_every_size() {
        let g = window();
        let mut seed = 7u64;
        for (w, h) in [(1, 1), (5, 3), (11, 11), (12, 30), (40, 17), (64, 48)] {
            let x: Vec<f64> = (0..w * h)
                .map(|_| {
                    seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.3
                })
                .collect();
            let (a, b) = (filter(&x, w, h, &g), filter_plain(&x, w, h, &g));
            for (i, (p, q)) in a.iter().zip(&b).enumerate() {
                assert_eq!(p.to_bits(), q.to_bits(), "{w}x{h} pixel {i}: {p} vs {q}");
            }
        }
    }
}
