//! Alpha compositing along one ray: weights `w_i = (1 - exp(-sigma_i delta_i)) prod_{k<i} exp(-sigma_k delta_k)`,
//! colour `sum w_i c_i + (1 - sum w_i) bg`, accumulation, expected and median distance; and the backward pass
//! to densities and colours (with extra weight gradients from the regularisers).

use crate::real::Real;

/// Per-ray outputs of [`composite_forward`].
#[derive(Clone, Copy, Debug, Default)]
pub struct Composited<R> {
    /// Composited colour (background included).
    pub rgb: [R; 3],
    /// Accumulated opacity `sum w`.
    pub acc: R,
    /// Expected distance `sum w t_mid / sum w` (NaN when `sum w` is 0).
    pub expected: R,
    /// Median distance [defined here]: the median of the ray's *normalised* weight distribution, i.e. the
    /// distance where the accumulated weight crosses half of the ray's total accumulation `acc / 2` (linear
    /// inside the interval), so a surface seen through a semi-transparent ray (total accumulation below 0.5)
    /// still gets its depth instead of running to the far bound. NaN (invalid, as `DepthMap::valid_depth`)
    /// when the accumulation is negligible (`acc <` [`MEDIAN_MIN_ACC`]).
    pub median: R,
}

/// Total accumulation below which a ray has no median distance (see [`Composited::median`]).
pub const MEDIAN_MIN_ACC: f64 = 1e-3;

/// The median distance of [`Composited::median`] as a surface depth [defined here]: invalid (NaN) when it
/// lies inside the ray's last interval and that interval reaches the far bound (`t[n] >= far (1 - 1e-6)`). Such an
/// interval stands for everything beyond the last sample up to "infinity" (the contracted background); a
/// median inside it is an interpolation across that whole span (BENCHMARKS.md, History, Radiance field), not a
/// measured surface.
pub fn surface_median<R: Real>(median: R, t: &[R], far: R) -> R {
    let n = t.len() - 1;
    if median.is_finite() && n >= 1 && t[n] >= far * R::from_f64(1.0 - 1e-6) && median > t[n - 1] {
        R::from_f64(f64::NAN)
    } else {
        median
    }
}

/// Forward. `t` has `n + 1` interval edges (distances), `sigma` n densities, `rgb` n x 3 colours (or `None` for
/// proposal levels); writes the weights into `w` (n).
pub fn composite_forward<R: Real>(t: &[R], sigma: &[R], rgb: Option<&[R]>, bg: [R; 3], w: &mut [R]) -> Composited<R> {
    let n = sigma.len();
    assert!(t.len() == n + 1 && w.len() >= n);
    let mut acc_od = R::ZERO; // optical depth before interval i
    let mut out = Composited { rgb: [R::ZERO; 3], acc: R::ZERO, expected: R::ZERO, median: R::from_f64(f64::NAN) };
    let half = R::from_f64(0.5);
    let mut tsum = R::ZERO;
    for i in 0..n {
        let delta = t[i + 1] - t[i];
        let od = sigma[i] * delta;
        let trans = (-acc_od).exp();
        let wi = trans * (R::ONE - (-od).exp());
        acc_od += od;
        w[i] = wi;
        if let Some(c) = rgb {
            for k in 0..3 {
                out.rgb[k] += wi * c[i * 3 + k];
            }
        }
        out.acc += wi;
        tsum += wi * (t[i] + t[i + 1]) * half;
    }
    if out.acc >= R::from_f64(MEDIAN_MIN_ACC) {
        // the same summation order as `acc`, so the running sum reaches `acc` exactly and the crossing exists
        let target = half * out.acc;
        let mut cum = R::ZERO;
        for i in 0..n {
            let wi = w[i];
            let prev = cum;
            cum += wi;
            if cum >= target && wi > R::ZERO {
                let f = ((target - prev) / wi).min(R::ONE).max(R::ZERO);
                out.median = t[i] + f * (t[i + 1] - t[i]);
                break;
            }
        }
    }
    for k in 0..3 {
        out.rgb[k] += (R::ONE - out.acc) * bg[k];
    }
    out.expected = if out.acc > R::ZERO { tsum / out.acc } else { R::from_f64(f64::NAN) };
    out
}

/// Backward. `g_rgb` = d loss / d composited colour, `g_w` = extra d loss / d w_i (distortion, interlevel), or
/// `None`. Writes d loss / d sigma into `g_sigma` and, with colours, d loss / d c into `g_c` (n x 3).
#[allow(clippy::too_many_arguments)]
pub fn composite_backward<R: Real>(
    t: &[R],
    sigma: &[R],
    rgb: Option<&[R]>,
    bg: [R; 3],
    w: &[R],
    g_rgb: [R; 3],
    g_w: Option<&[R]>,
    g_sigma: &mut [R],
    g_c: Option<&mut [R]>,
) {
    let n = sigma.len();
    // total d loss / d w_i
    let gw = |i: usize| -> R {
        let mut g = g_w.map(|v| v[i]).unwrap_or(R::ZERO);
        if let Some(c) = rgb {
            for k in 0..3 {
                g += g_rgb[k] * (c[i * 3 + k] - bg[k]);
            }
        } else {
            for k in 0..3 {
                g -= g_rgb[k] * bg[k];
            }
        }
        g
    };
    if let Some(gc) = g_c {
        for i in 0..n {
            for k in 0..3 {
                gc[i * 3 + k] = g_rgb[k] * w[i];
            }
        }
    }
    // d w_i / d sigma_k = delta_k T_{k+1} (i == k), -delta_k w_i (i > k).
    // The optical depth through interval k inclusive is summed forwards, in the forward pass's order, into
    // `g_sigma` (as scratch). Taking it as the total minus the later intervals instead cancels catastrophically
    // when one interval is nearly opaque (sigma delta ~ 1e10 in f32 leaves a large negative residual, so
    // `T_{k+1}` overflowed to inf and the gradient became -inf / NaN).
    let mut od = R::ZERO;
    for k in 0..n {
        od += sigma[k] * (t[k + 1] - t[k]);
        g_sigma[k] = od;
    }
    let mut suffix = R::ZERO; // sum_{i>k} g_i w_i
    for k in (0..n).rev() {
        let delta = t[k + 1] - t[k];
        let tnext = (-g_sigma[k]).exp();
        let gk = gw(k);
        g_sigma[k] = delta * (gk * tnext - suffix);
        suffix += gk * w[k];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn fd_gradients_and_opaque_depth() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let n = 7;
        let mut t = vec![0.5f64];
        for _ in 0..n {
            let last = *t.last().unwrap();
            t.push(last + rng.random_range(0.05..0.3));
        }
        let sigma: Vec<f64> = (0..n).map(|_| rng.random_range(0.0..3.0)).collect();
        let c: Vec<f64> = (0..n * 3).map(|_| rng.random_range(0.0..1.0)).collect();
        let bg = [0.2, 0.5, 0.9];
        let grgb = [0.3, -0.7, 0.4];
        let gwv: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let f = |s: &[f64], c: &[f64]| {
            let mut w = vec![0.0; n];
            let o = composite_forward(&t, s, Some(c), bg, &mut w);
            (0..3).map(|k| o.rgb[k] * grgb[k]).sum::<f64>() + w.iter().zip(&gwv).map(|(a, b)| a * b).sum::<f64>()
        };
        let mut w = vec![0.0; n];
        composite_forward(&t, &sigma, Some(&c), bg, &mut w);
        let mut gs = vec![0.0; n];
        let mut gc = vec![0.0; n * 3];
        composite_backward(&t, &sigma, Some(&c), bg, &w, grgb, Some(&gwv), &mut gs, Some(&mut gc));
        let h = 1e-6;
        for i in 0..n {
            let mut sp = sigma.clone();
            sp[i] += h;
            let mut sm = sigma.clone();
            sm[i] -= h;
            let fd = (f(&sp, &c) - f(&sm, &c)) / (2.0 * h);
            assert!((fd - gs[i]).abs() < 1e-7, "sigma {i}: {fd} vs {}", gs[i]);
        }
        for i in 0..n * 3 {
            let mut cp = c.clone();
            cp[i] += h;
            let mut cm = c.clone();
            cm[i] -= h;
            let fd = (f(&sigma, &cp) - f(&sigma, &cm)) / (2.0 * h);
            assert!((fd - gc[i]).abs() < 1e-7);
        }
        // a wall: all density in interval 3 -> median and expected distance inside it, acc ~ 1
        let mut s = vec![0.0; n];
        s[3] = 1e4;
        let o = composite_forward(&t, &s, Some(&c), bg, &mut w);
        assert!((o.acc - 1.0).abs() < 1e-9);
        assert!(o.median >= t[3] && o.median <= t[4]);
        assert!((o.rgb[1] - c[3 * 3 + 1]).abs() < 1e-9);
    }

    #[test]
    fn median_of_a_semi_transparent_ray_is_at_its_surface() {
        // t = 0.5, 0.7, ..., 1e6 (a far bound like the field's): total accumulation 0.3, all in interval 3
        let n = 8;
        let mut t: Vec<f64> = (0..n).map(|i| 0.5 + 0.2 * i as f64).collect();
        t.push(1e6);
        let mut s = vec![0.0f64; n];
        s[3] = -(1.0f64 - 0.3).ln() / (t[4] - t[3]);
        let mut w = vec![0.0; n];
        let o = composite_forward(&t, &s, None, [0.0; 3], &mut w);
        assert!((o.acc - 0.3).abs() < 1e-12, "acc {}", o.acc);
        assert!(o.median.is_finite() && o.median >= t[3] && o.median <= t[4], "median {}", o.median);
        // the median of the normalised distribution: half of the interval's weight is reached inside it
        let lin = t[3] + 0.5 * (t[4] - t[3]); // linear interpolation inside the interval (the definition)
        assert!((o.median - lin).abs() < 1e-9, "median {} vs {lin}", o.median);
        // two bumps, weights 0.1 and 0.05 (total 0.15): half of the total (0.075) is reached 3/4 into the first
        let mut s2 = vec![0.0f64; n];
        s2[2] = -(0.9f64).ln() / (t[3] - t[2]);
        s2[5] = -(1.0 - 0.05 / 0.9f64).ln() / (t[6] - t[5]);
        let o2 = composite_forward(&t, &s2, None, [0.0; 3], &mut w);
        assert!((w[2] - 0.1).abs() < 1e-12 && (w[5] - 0.05).abs() < 1e-12, "{w:?}");
        let want = t[2] + 0.75 * (t[3] - t[2]);
        assert!((o2.median - want).abs() < 1e-9, "median {} vs {want}", o2.median);
        // negligible accumulation: no median (invalid), the expected distance still defined
        let mut s3 = vec![0.0f64; n];
        s3[3] = 1e-5;
        let o3 = composite_forward(&t, &s3, None, [0.0; 3], &mut w);
        assert!(o3.acc < MEDIAN_MIN_ACC && o3.median.is_nan(), "acc {} median {}", o3.acc, o3.median);
        // an empty ray
        let o4 = composite_forward(&t, &vec![0.0; n], None, [0.0; 3], &mut w);
        assert!(o4.median.is_nan() && o4.acc == 0.0);
        // most of the weight in the last interval, which reaches the far bound: no surface depth; a median in
        // an earlier interval, or a last interval that ends before the far bound, is kept
        let mut s5 = vec![0.0f64; n];
        s5[2] = -(0.8f64).ln() / (t[3] - t[2]); // 0.2 at the surface
        s5[n - 1] = 1e-5; // the rest (0.8 * (1 - exp(-10))) spread over [t[n-1], 1e6]
        let o5 = composite_forward(&t, &s5, None, [0.0; 3], &mut w);
        assert!(o5.median > t[n - 1] && o5.median.is_finite(), "median {}", o5.median);
        assert!(surface_median(o5.median, &t, 1e6).is_nan());
        assert_eq!(surface_median(o5.median, &t, 2e6), o5.median);
        assert_eq!(surface_median(o.median, &t, 1e6), o.median);
        assert!(surface_median(f64::NAN, &t, 1e6).is_nan());
    }

    #[test]
    fn nearly_opaque_interval_gives_finite_f32_gradients() {
        // a ray of the room-scene field at training step 1812 (f32): interval 8 has sigma delta ~ 1e10.
        // Summing the optical depth as the total minus the later intervals left a large negative residual, so
        // the gradient of the first six densities was -inf and the grid became NaN.
        let t: [f32; 17] = [
            0.115136534,
            0.13007678,
            0.13983515,
            0.14333871,
            0.14590353,
            0.14832295,
            0.15081164,
            0.15342484,
            0.15628794,
            0.15952738,
            0.16354685,
            0.16970542,
            0.20058654,
            0.23689663,
            0.2508228,
            0.27840224,
            0.32423264,
        ];
        let sigma: [f32; 16] = [
            16.69637,
            5.6621466,
            21.213322,
            93.66033,
            451.4017,
            15352.042,
            687406.75,
            2727304700.0,
            2837175300000.0,
            806735800.0,
            54956.336,
            1.4157902,
            17.019657,
            3.9631634,
            13.52652,
            353.7886,
        ];
        let gwv: Vec<f32> = (0..16).map(|i| 1e-7 * (1.0 + i as f32)).collect();
        let c: Vec<f32> = (0..48).map(|i| 0.1 + 0.8 * ((i * 7) % 11) as f32 / 10.0).collect();
        let bg = [0.5f32, 0.2, 0.9];
        let grgb = [-3.25e-4f32, -3.17e-4, -3.25e-4];
        let mut w = vec![0.0f32; 16];
        composite_forward(&t, &sigma, Some(&c), bg, &mut w);
        let mut gs = vec![0.0f32; 16];
        let mut gc = vec![0.0f32; 48];
        composite_backward(&t, &sigma, Some(&c), bg, &w, grgb, Some(&gwv), &mut gs, Some(&mut gc));
        // the same in f64
        let t64: Vec<f64> = t.iter().map(|&v| v as f64).collect();
        let s64: Vec<f64> = sigma.iter().map(|&v| v as f64).collect();
        let c64: Vec<f64> = c.iter().map(|&v| v as f64).collect();
        let g64: Vec<f64> = gwv.iter().map(|&v| v as f64).collect();
        let mut w64 = vec![0.0f64; 16];
        composite_forward(&t64, &s64, Some(&c64), bg.map(|v| v as f64), &mut w64);
        let mut gs64 = vec![0.0f64; 16];
        composite_backward(
            &t64,
            &s64,
            Some(&c64),
            bg.map(|v| v as f64),
            &w64,
            grgb.map(|v| v as f64),
            Some(&g64),
            &mut gs64,
            None,
        );
        let scale = gs64.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(scale > 0.0);
        for k in 0..16 {
            assert!(gs[k].is_finite(), "interval {k}: {}", gs[k]);
            assert!((gs[k] as f64 - gs64[k]).abs() <= 1e-4 * scale, "interval {k}: {} vs {}", gs[k], gs64[k]);
        }
    }
}
