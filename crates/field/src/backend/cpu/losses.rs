//! Per-ray losses with their gradients: Charbonnier and squared RGB error, the Mip-NeRF 360 distortion loss
//! and ZipNeRF's spline (anti-aliased) interlevel loss. Grid-feature L2 lives in the Adam kernel.

use crate::real::Real;

/// Charbonnier `sum_k sqrt(r_k^2 + eps^2)` over the 3 channels; writes d/d pred into `g` (scaled by `scale`).
pub fn charbonnier<R: Real>(pred: [R; 3], target: [R; 3], eps: R, scale: R, g: &mut [R; 3]) -> R {
    let mut l = R::ZERO;
    for k in 0..3 {
        let r = pred[k] - target[k];
        let v = (r * r + eps * eps).sqrt();
        l += v;
        g[k] = scale * r / v;
    }
    l
}

/// Squared error `sum_k r_k^2`; writes `scale * d/d pred` into `g`.
pub fn squared<R: Real>(pred: [R; 3], target: [R; 3], scale: R, g: &mut [R; 3]) -> R {
    let mut l = R::ZERO;
    for k in 0..3 {
        let r = pred[k] - target[k];
        l += r * r;
        g[k] = scale * (r + r);
    }
    l
}

/// Distortion loss `sum_ij w_i w_j |m_i - m_j| + 1/3 sum_i w_i^2 (s_{i+1} - s_i)` on interval edges `s` (n + 1,
/// sorted) and weights `w` (n), in O(n). Adds `scale * d/d w` into `g`.
pub fn distortion<R: Real>(s: &[R], w: &[R], scale: R, g: &mut [R]) -> R {
    let n = w.len();
    let half = R::from_f64(0.5);
    let third = R::from_f64(1.0 / 3.0);
    let (mut wsum, mut wmsum) = (R::ZERO, R::ZERO);
    let (mut tot_w, mut tot_wm) = (R::ZERO, R::ZERO);
    for i in 0..n {
        tot_w += w[i];
        tot_wm += w[i] * (s[i] + s[i + 1]) * half;
    }
    let mut loss = R::ZERO;
    for i in 0..n {
        let m = (s[i] + s[i + 1]) * half;
        let d = s[i + 1] - s[i];
        // sum_j w_j |m_i - m_j| split into j < i and j > i (sorted midpoints)
        let below = m * wsum - wmsum;
        let after_w = tot_w - wsum - w[i];
        let after_wm = tot_wm - wmsum - w[i] * m;
        let above = after_wm - m * after_w;
        let inter = below + above;
        loss += w[i] * inter + third * w[i] * w[i] * d;
        g[i] += scale * (R::from_f64(2.0) * inter + R::from_f64(2.0 / 3.0) * w[i] * d);
        wsum += w[i];
        wmsum += w[i] * m;
    }
    loss
}

/// Integral of the piecewise-linear CDF of the step function (`s` edges, `w` weights) from `s[0]` to `x`:
/// 0 below `s[0]`, 1 per unit beyond `s[n]`. `ic` holds the precomputed integral at every edge, `c` the CDF.
fn int_cdf<R: Real>(s: &[R], c: &[R], ic: &[R], x: R) -> R {
    let n = s.len() - 1;
    if x <= s[0] {
        return R::ZERO;
    }
    if x >= s[n] {
        return ic[n] + (x - s[n]) * c[n];
    }
    // binary search for the interval containing x
    let (mut lo, mut hi) = (0usize, n);
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if s[mid] <= x {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let d = s[lo + 1] - s[lo];
    let f = if d > R::ZERO { (x - s[lo]) / d } else { R::ZERO };
    let cx = c[lo] + f * (c[lo + 1] - c[lo]);
    ic[lo] + (x - s[lo]) * (c[lo] + cx) * R::from_f64(0.5)
}

/// ZipNeRF's spline interlevel loss for one ray and one proposal level: the NeRF step function (`s_nerf`,
/// `w_nerf`, treated as constant) is blurred by a box of half-width `radius`, integrated, and read at the
/// proposal edges `s_prop` giving `w~`; loss `sum_j max(0, w~_j - w_j)^2 / (w_j + eps)` over the proposal
/// weights `w_prop`. Adds `scale * d/d w_prop` into `g`. `tmp` needs `2 (n_nerf + 1)` values.
#[allow(clippy::too_many_arguments)]
pub fn interlevel<R: Real>(
    s_nerf: &[R],
    w_nerf: &[R],
    s_prop: &[R],
    w_prop: &[R],
    radius: R,
    eps: R,
    scale: R,
    g: &mut [R],
    tmp: &mut [R],
) -> R {
    let n = w_nerf.len();
    let (c, ic) = tmp[..2 * (n + 1)].split_at_mut(n + 1);
    c[0] = R::ZERO;
    ic[0] = R::ZERO;
    let half = R::from_f64(0.5);
    for i in 0..n {
        c[i + 1] = c[i] + w_nerf[i];
        ic[i + 1] = ic[i] + (s_nerf[i + 1] - s_nerf[i]) * (c[i] + c[i + 1]) * half;
    }
    let inv = R::ONE / (radius + radius);
    let q = |x: R| (int_cdf(s_nerf, c, ic, x + radius) - int_cdf(s_nerf, c, ic, x - radius)) * inv;
    let mut loss = R::ZERO;
    let mut qprev = q(s_prop[0]);
    for j in 0..w_prop.len() {
        let qn = q(s_prop[j + 1]);
        let wt = qn - qprev;
        qprev = qn;
        let r = wt - w_prop[j];
        if r > R::ZERO {
            let den = w_prop[j] + eps;
            loss += r * r / den;
            g[j] += scale * (-(r + r) / den - r * r / (den * den));
        }
    }
    loss
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn edges(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
        let mut v: Vec<f64> = (0..n - 1).map(|_| rng.random_range(0.0..1.0)).collect();
        v.push(0.0);
        v.push(1.0);
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        v
    }

    #[test]
    fn fd_distortion_matches_quadratic_form() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let s = edges(&mut rng, 9);
        let w: Vec<f64> = (0..9).map(|_| rng.random_range(0.0..0.3)).collect();
        let direct = |w: &[f64]| {
            let mut l = 0.0;
            for i in 0..9 {
                for j in 0..9 {
                    let mi = 0.5 * (s[i] + s[i + 1]);
                    let mj = 0.5 * (s[j] + s[j + 1]);
                    l += w[i] * w[j] * (mi - mj).abs();
                }
                l += w[i] * w[i] * (s[i + 1] - s[i]) / 3.0;
            }
            l
        };
        let mut g = vec![0.0; 9];
        let l = distortion(&s, &w, 1.0, &mut g);
        assert!((l - direct(&w)).abs() < 1e-12);
        for i in 0..9 {
            let mut wp = w.clone();
            wp[i] += 1e-6;
            let mut wm = w.clone();
            wm[i] -= 1e-6;
            let fd = (direct(&wp) - direct(&wm)) / 2e-6;
            assert!((fd - g[i]).abs() < 1e-7);
        }
    }

    #[test]
    fn fd_interlevel_and_identity() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let sn = edges(&mut rng, 6);
        let wn: Vec<f64> = (0..6).map(|_| rng.random_range(0.0..0.3)).collect();
        let sp = edges(&mut rng, 8);
        let wp: Vec<f64> = (0..8).map(|_| rng.random_range(0.0..0.1)).collect();
        let mut tmp = vec![0.0; 14];
        let mut g = vec![0.0; 8];
        interlevel(&sn, &wn, &sp, &wp, 0.03, 1e-7, 1.0, &mut g, &mut tmp);
        for j in 0..8 {
            let mut a = wp.clone();
            a[j] += 1e-7;
            let mut b = wp.clone();
            b[j] -= 1e-7;
            let mut gd = vec![0.0; 8];
            let fp = interlevel(&sn, &wn, &sp, &a, 0.03, 1e-7, 1.0, &mut gd, &mut tmp);
            let fm = interlevel(&sn, &wn, &sp, &b, 0.03, 1e-7, 1.0, &mut gd, &mut tmp);
            let fd = (fp - fm) / 2e-7;
            assert!((fd - g[j]).abs() < 1e-4 * (1.0 + fd.abs()), "{j}: {fd} vs {}", g[j]);
        }
        // proposal weights that bound the NeRF weights (same edges, tiny blur) give ~zero loss
        let mut tiny = vec![0.0; 6];
        let l = interlevel(
            &sn,
            &wn,
            &sn,
            &wn.iter().map(|v| v + 1e-3).collect::<Vec<_>>(),
            1e-6,
            1e-7,
            1.0,
            &mut tiny,
            &mut tmp,
        );
        assert!(l < 1e-9, "{l}");
        // proposal weights of zero under NeRF mass are penalised
        let l0 = interlevel(&sn, &wn, &sn, &[0.0; 6], 1e-6, 1e-3, 1.0, &mut tiny, &mut tmp);
        assert!(l0 > 1.0, "{l0}");
    }
}
