//! Ray spacing and proposal resampling: ZipNeRF's power-ladder distance curve, inverse-CDF sampling of
//! intervals from a step function with annealed weights, and the truncated-Gaussian depth-guided sampling
//! of docs/method.md section 9 (Eq. 18).

/// ZipNeRF's power-ladder curve `P(x, lambda) = |lambda-1|/lambda ((x/|lambda-1| + 1)^lambda - 1)`.
pub fn power_ladder(x: f64, lambda: f64) -> f64 {
    let l1 = (lambda - 1.0).abs();
    l1 / lambda * ((x / l1 + 1.0).powf(lambda) - 1.0)
}

/// Inverse of [`power_ladder`].
pub fn inv_power_ladder(y: f64, lambda: f64) -> f64 {
    let l1 = (lambda - 1.0).abs();
    l1 * ((lambda * y / l1 + 1.0).max(0.0).powf(1.0 / lambda) - 1.0)
}

/// The map between distances t in [near, far] and normalised s in [0, 1]: `s = (g(t) - g(n)) / (g(f) - g(n))`
/// with `g(t) = P(premult * t, lambda)` (ZipNeRF: lambda -1.5, premult 2).
#[derive(Clone, Copy, Debug)]
pub struct RayWarp {
    near: f64,
    far: f64,
    lambda: f64,
    premult: f64,
    g_near: f64,
    g_far: f64,
}

impl RayWarp {
    /// A warp for one near/far pair.
    pub fn new(near: f64, far: f64, lambda: f64, premult: f64) -> Self {
        let g = |t: f64| power_ladder(premult * t, lambda);
        Self { near, far, lambda, premult, g_near: g(near), g_far: g(far) }
    }
    /// s -> t.
    pub fn t_of_s(&self, s: f64) -> f64 {
        if s <= 0.0 {
            return self.near;
        }
        if s >= 1.0 {
            return self.far;
        }
        let y = s * (self.g_far - self.g_near) + self.g_near;
        (inv_power_ladder(y, self.lambda) / self.premult).clamp(self.near, self.far)
    }
    /// t -> s.
    pub fn s_of_t(&self, t: f64) -> f64 {
        let y = power_ladder(self.premult * t.clamp(self.near, self.far), self.lambda);
        ((y - self.g_near) / (self.g_far - self.g_near)).clamp(0.0, 1.0)
    }
}

/// Inverse-CDF interval sampling (ZipNeRF `sample_intervals`): from the step function with edges `s` (m + 1)
/// and weights `w` (m), annealed as `w^anneal` (0^0 = 1; zero-width intervals get no mass), draw `n` sample
/// centres at `u_k = (k + jitter) / n` (one jitter per ray in training, 0.5 in evaluation), invert the
/// piecewise-linear CDF, and return `n + 1` edges into `out`: midpoints between centres, ends reflected,
/// clipped to [0, 1]. `tmp` needs `2 (m + 1) + n` values.
pub fn sample_intervals(s: &[f32], w: &[f32], anneal: f32, n: usize, jitter: f32, out: &mut [f32], tmp: &mut [f32]) {
    let m = w.len();
    assert!(s.len() == m + 1 && out.len() > n && n >= 1);
    let (cdf, rest) = tmp.split_at_mut(m + 1);
    let centres = &mut rest[..n];
    let mut tot = 0.0f32;
    cdf[0] = 0.0;
    for i in 0..m {
        let width = s[i + 1] - s[i];
        let p = if width <= 0.0 {
            0.0
        } else if anneal == 0.0 {
            1.0
        } else if w[i] > 0.0 {
            w[i].powf(anneal)
        } else {
            0.0
        };
        tot += p;
        cdf[i + 1] = tot;
    }
    if tot <= 0.0 || !tot.is_finite() {
        // no mass: uniform in s
        for i in 0..=m {
            cdf[i] = s[i] - s[0];
        }
        tot = s[m] - s[0];
    }
    let inv = 1.0 / tot;
    for v in cdf.iter_mut() {
        *v *= inv;
    }
    cdf[m] = 1.0;
    let mut i = 0usize;
    for (k, c) in centres.iter_mut().enumerate() {
        let u = ((k as f32 + jitter) / n as f32).min(1.0 - 1e-7);
        while i + 1 < m && cdf[i + 1] <= u {
            i += 1;
        }
        let dc = cdf[i + 1] - cdf[i];
        let f = if dc > 0.0 { ((u - cdf[i]) / dc).clamp(0.0, 1.0) } else { 0.0 };
        *c = s[i] + f * (s[i + 1] - s[i]);
    }
    for k in 1..n {
        out[k] = 0.5 * (centres[k - 1] + centres[k]);
    }
    if n == 1 {
        out[0] = s[0];
        out[1] = s[m];
    } else {
        out[0] = (2.0 * centres[0] - out[1]).clamp(0.0, 1.0);
        out[n] = (2.0 * centres[n - 1] - out[n - 1]).clamp(0.0, 1.0);
    }
    for k in 1..=n {
        if out[k] < out[k - 1] {
            out[k] = out[k - 1];
        }
    }
}

/// Standard normal CDF.
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

/// Inverse standard normal CDF (Acklam's rational approximation refined by one Halley step; |err| < 1e-12).
pub fn normal_quantile(p: f64) -> f64 {
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383577518672690e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] =
        [-5.447609879822406e1, 1.615858368580409e2, -1.556989798598866e2, 6.680131188771972e1, -1.328068155288572e1];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [7.784695709041462e-3, 3.224671290700398e-1, 2.445134137142996, 3.754408661907416];
    let pl = 0.02425;
    let x = if p < pl {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - pl {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    // one Halley refinement
    let e = normal_cdf(x) - p;
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (x * x / 2.0).exp();
    x - u / (1.0 + x * u / 2.0)
}

/// Depth-guided sampling (docs/method.md section 9, Eq. 18): `n` distances of the truncated Gaussian N(d, sigma^2) on
/// [max(near, d - 3 sigma), d + 3 sigma] by stratified inverse CDF (`u_k = (k + jitter) / n`), returned as
/// `n + 1` interval edges (midpoints between the samples, ends reflected, clamped to [near, far]).
pub fn truncated_gaussian_edges(d: f64, sigma: f64, near: f64, far: f64, n: usize, jitter: f64, out: &mut [f64]) {
    let lo = (d - 3.0 * sigma).max(near);
    let hi = (d + 3.0 * sigma).min(far).max(lo + 1e-9);
    let (a, b) = ((lo - d) / sigma, (hi - d) / sigma);
    let (pa, pb) = (normal_cdf(a), normal_cdf(b));
    let mut prev = f64::NAN;
    for k in 0..n {
        let u = (k as f64 + jitter) / n as f64;
        let t = (d + sigma * normal_quantile(pa + u * (pb - pa))).clamp(lo, hi);
        if k == 0 {
            out[0] = t;
        } else {
            out[k] = 0.5 * (prev + t);
        }
        prev = t;
        out[k + 1] = t;
    }
    if n >= 2 {
        let c0 = out[0];
        out[0] = (2.0 * c0 - out[1]).clamp(near, far);
        out[n] = (2.0 * prev - out[n - 1]).clamp(near, far);
    } else {
        out[0] = lo;
        out[1] = hi;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ladder_roundtrip_and_monotone() {
        let w = RayWarp::new(0.05, 1e6, -1.5, 2.0);
        let mut last = -1.0;
        for k in 0..=100 {
            let s = k as f64 / 100.0;
            let t = w.t_of_s(s);
            assert!(t >= last);
            last = t;
            if s > 0.0 && s < 0.999 {
                assert!((w.s_of_t(t) - s).abs() < 1e-9, "{s}");
            }
        }
        assert!((w.t_of_s(0.0) - 0.05).abs() < 1e-12);
    }

    #[test]
    fn inverse_cdf_follows_mass() {
        // all mass in [0.4, 0.5]: every sample centre lands there
        let s = [0.0f32, 0.4, 0.5, 1.0];
        let w = [0.0f32, 1.0, 0.0];
        let mut out = [0.0f32; 9];
        let mut tmp = [0.0f32; 16];
        sample_intervals(&s, &w, 1.0, 8, 0.5, &mut out, &mut tmp);
        for k in 1..8 {
            assert!(out[k] >= 0.4 && out[k] <= 0.5, "{:?}", out);
        }
        for k in 0..8 {
            assert!(out[k + 1] >= out[k]);
        }
        // anneal 0 -> uniform over the non-zero-width intervals
        sample_intervals(&s, &w, 0.0, 8, 0.5, &mut out, &mut tmp);
        assert!((out[4] - 0.5).abs() < 0.07, "{:?}", out);
    }

    #[test]
    fn normal_quantile_inverts_cdf() {
        for p in [1e-6, 0.01, 0.3, 0.5, 0.77, 0.999] {
            assert!((normal_cdf(normal_quantile(p)) - p).abs() < 1e-12 * (1.0 + 1.0 / p));
        }
        let mut e = [0.0; 17];
        truncated_gaussian_edges(2.0, 0.1, 0.0, 10.0, 16, 0.5, &mut e);
        assert!(e[0] >= 1.7 - 1e-9 && e[16] <= 2.3 + 1e-9);
        assert!((e[8] - 2.0).abs() < 1e-6, "{:?}", e);
    }
}
