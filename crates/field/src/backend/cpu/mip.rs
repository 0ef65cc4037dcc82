//! ZipNeRF's anti-aliasing geometry: scene contraction, hexagonal multisampling of a conical frustum, the
//! Gaussian scale of each multisample and the erf down-weighting of the grid levels; with the backward
//! pass from grid coordinates and level weights to ray origin and direction (for pose gradients).

use crate::real::Real;

/// Number of multisamples per interval.
pub const HEX: usize = 6;

/// `contract(x) = x` for |x| <= 1, else `(2 - 1/|x|) x / |x|`; also returns the isotropic scale
/// `cbrt(det J) = (2|x| - 1)^(2/3) / |x|^2` (1 inside the unit ball).
#[inline]
pub fn contract<R: Real>(x: [R; 3]) -> ([R; 3], R) {
    let r2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
    if r2 <= R::ONE {
        return (x, R::ONE);
    }
    let r = r2.sqrt();
    let k = (R::from_f64(2.0) * r - R::ONE) / r2;
    let iso = (R::from_f64(2.0) * r - R::ONE).powf(R::from_f64(2.0 / 3.0)) / r2;
    ([x[0] * k, x[1] * k, x[2] * k], iso)
}

/// Backward of [`contract`]: d loss / d x from d loss / d y and d loss / d iso.
#[inline]
pub fn contract_backward<R: Real>(x: [R; 3], gy: [R; 3], giso: R) -> [R; 3] {
    let r2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
    if r2 <= R::ONE {
        return gy;
    }
    let two = R::from_f64(2.0);
    let r = r2.sqrt();
    let k = (two * r - R::ONE) / r2; // 2/r - 1/r^2
    let dk = -two / r2 + two / (r2 * r); // dk/dr
    let xg = x[0] * gy[0] + x[1] * gy[1] + x[2] * gy[2];
    let a = two * r - R::ONE;
    let diso =
        R::from_f64(4.0 / 3.0) * a.powf(R::from_f64(-1.0 / 3.0)) / r2 - two * a.powf(R::from_f64(2.0 / 3.0)) / (r2 * r);
    let radial = (dk * xg + diso * giso) / r;
    [k * gy[0] + radial * x[0], k * gy[1] + radial * x[1], k * gy[2] + radial * x[2]]
}

/// The 6 multisample distances of ZipNeRF's `hexify` for an interval [t0, t1].
#[inline]
pub fn hex_distances(t0: f64, t1: f64) -> [f64; HEX] {
    let mu = 0.5 * (t0 + t1);
    let d = 0.5 * (t1 - t0);
    let mut out = [0.0; HEX];
    let den = d * d + 3.0 * mu * mu;
    if den <= 0.0 {
        return [t0; HEX];
    }
    let root = ((d * d - mu * mu).powi(2) + 4.0 * mu.powi(4)).sqrt();
    for (j, o) in out.iter_mut().enumerate() {
        let f = 3.0 / 7f64.sqrt() * (2.0 * j as f64 / 5.0 - 1.0);
        *o = (t0 + d / den * (t1 * t1 + 2.0 * mu * mu + f * root)).clamp(t0, t1);
    }
    out
}

/// The base angles `pi/3 [0, 2, 4, 3, 5, 1]` of the hexagonal pattern.
pub const HEX_ANGLES: [f64; HEX] = [
    0.0,
    2.0 * std::f64::consts::FRAC_PI_3,
    4.0 * std::f64::consts::FRAC_PI_3,
    3.0 * std::f64::consts::FRAC_PI_3,
    5.0 * std::f64::consts::FRAC_PI_3,
    std::f64::consts::FRAC_PI_3,
];

/// Two unit vectors perpendicular to `d` (ZipNeRF `construct_perp_basis`): `u = normalize(d x z)` (z = (0,0,1),
/// or (1,1,1) when d is nearly parallel to z), `v = normalize(d x u)`.
pub fn perp_basis<R: Real>(d: [R; 3]) -> ([R; 3], [R; 3]) {
    let (u, v, _) = perp_basis_full(d);
    (u, v)
}

#[inline]
fn cross<R: Real>(a: [R; 3], b: [R; 3]) -> [R; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
#[inline]
fn dot<R: Real>(a: [R; 3], b: [R; 3]) -> R {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
fn norm<R: Real>(a: [R; 3]) -> R {
    dot(a, a).sqrt()
}

/// Internal values of the basis kept for the backward pass: the reference axis, |d x ref|, |d x u|.
struct BasisAux<R> {
    axis: [R; 3],
    na: R,
    nb: R,
}

fn perp_basis_full<R: Real>(d: [R; 3]) -> ([R; 3], [R; 3], BasisAux<R>) {
    let z = [R::ZERO, R::ZERO, R::ONE];
    let mut axis = z;
    let mut a = cross(d, z);
    if norm(a) < R::from_f64(1e-3) * norm(d) {
        axis = [R::ONE, R::ONE, R::ONE];
        a = cross(d, axis);
    }
    let na = norm(a);
    let u = [a[0] / na, a[1] / na, a[2] / na];
    let b = cross(d, u);
    let nb = norm(b);
    let v = [b[0] / nb, b[1] / nb, b[2] / nb];
    (u, v, BasisAux { axis, na, nb })
}

/// Backward of [`perp_basis`]: d loss / d d from d loss / d u and d loss / d v.
pub fn perp_basis_backward<R: Real>(d: [R; 3], gu: [R; 3], gv: [R; 3]) -> [R; 3] {
    let (u, v, aux) = perp_basis_full(d);
    // v = b / |b|, b = d x u
    let gvd = dot(v, gv);
    let gb = [(gv[0] - v[0] * gvd) / aux.nb, (gv[1] - v[1] * gvd) / aux.nb, (gv[2] - v[2] * gvd) / aux.nb];
    // b = d x u: gd += u x gb, gu += gb x d
    let mut gd = cross(u, gb);
    let gu2 = cross(gb, d);
    let gu_t = [gu[0] + gu2[0], gu[1] + gu2[1], gu[2] + gu2[2]];
    // u = a / |a|, a = d x axis
    let gud = dot(u, gu_t);
    let ga = [(gu_t[0] - u[0] * gud) / aux.na, (gu_t[1] - u[1] * gud) / aux.na, (gu_t[2] - u[2] * gud) / aux.na];
    let g3 = cross(aux.axis, ga);
    gd = [gd[0] + g3[0], gd[1] + g3[1], gd[2] + g3[2]];
    gd
}

/// ZipNeRF's erf level weight `erf(1 / sqrt(8 sigma^2 N^2))` and its derivative with respect to sigma.
#[inline]
pub fn erf_weight<R: Real>(sigma: R, res: R) -> (R, R) {
    let z = R::ONE / (R::from_f64(8f64.sqrt()) * sigma * res);
    (z.erf(), erf_weight_grad(sigma, res))
}

/// The derivative of [`erf_weight`] alone (the backward needs no erf).
#[inline]
pub fn erf_weight_grad<R: Real>(sigma: R, res: R) -> R {
    let z = R::ONE / (R::from_f64(8f64.sqrt()) * sigma * res);
    let dwdz = R::from_f64(2.0 / std::f64::consts::PI.sqrt()) * (-(z * z)).exp();
    -dwdz * z / sigma
}

/// The f32 erf level weight ([`erf_weight`]'s value through [`erf_f32`]) of one multisample at every grid level,
/// as the forward pass stores it, without a division per level: `z = 1 / (sqrt(8) sigma N)` as
/// `(1 / (sqrt(8) sigma)) * inv_res[l]` (`inv_res` = `1 / N` per level, computed once by the caller). The product
/// may differ from the quotient in the last bit of an f64, far below what reaches the f32 weight.
#[inline]
pub fn erf_weights_f32(sigma: f64, res: &[f32], inv_res: &[f64], out: &mut [f32]) {
    let k = 8f64.sqrt() * sigma;
    let ik = 1.0 / k;
    for ((o, &r), &ir) in out.iter_mut().zip(res).zip(inv_res) {
        *o = erf_f32(ik * ir, k * r as f64);
    }
}

/// Monomial coefficients (in `x` on `[-1, 1]`) of `g(z) = ln(z e^{z^2} erfc(z))` on `[1.25, 2.25)` and
/// `[2.25, 4)`, fitted by `scripts/fit-erf.py` (largest error in erf 1.0e-11 and 9.0e-12).
const ERF_TAIL: [(f64, f64, &[f64]); 2] = [
    (
        1.25,
        2.25,
        &[
            -6.95747737482571016e-01,
            5.59088365567906379e-02,
            -1.83013692442134668e-02,
            5.20715856230682776e-03,
            -1.37690175947681698e-03,
            3.50802667290531635e-04,
            -8.79912714497770086e-05,
            2.17114202118940957e-05,
            -5.44769453416169883e-06,
            1.70590450496696612e-06,
            -4.47910662633347986e-07,
        ],
    ),
    (
        2.25,
        4.0,
        &[
            -6.18246408567508232e-01,
            2.32404815551249914e-02,
            -8.61435768790562093e-03,
            2.78124503287006507e-03,
            -8.27993914082514825e-04,
            2.31414281307751009e-04,
            -6.28288139928052773e-05,
            1.97182558755325439e-05,
            -5.22586807097241905e-06,
        ],
    ),
];

/// `erf(z)` rounded to f32, for `z >= 0`: what the forward pass stores as a level weight; `inv_z` is `1 / z`
/// (callers have it without a division).
/// - `z >= 4`: exactly `1.0` (`erfc(z) < 1.6e-8` is below half the f32 spacing under 1, `2^-25`);
/// - `z < 1.25`: libm's erf (its branches there are rational functions, without an exponential);
/// - in between, where libm's erfc takes two exponentials: `1 - exp(g(z) - z^2) / z` with one exponential and the
///   fitted `g` of [`ERF_TAIL`] (by [`estrin`]).
///
/// In between, within 1.1e-11 of the true erf, far below the f32 spacing (6e-8 under 1), so the f32 result is
/// libm's except where the true value lies within 1e-11 of a rounding boundary (tested: under 0.1% of a dense
/// sweep, and then by one f32 step).
#[inline]
pub fn erf_f32(z: f64, inv_z: f64) -> f32 {
    if z >= 4.0 {
        return 1.0;
    }
    if z < 1.25 {
        return libm::erf(z) as f32;
    }
    let (a, b, c) = if z < 2.25 { ERF_TAIL[0] } else { ERF_TAIL[1] };
    let x = (2.0 * z - a - b) * (1.0 / (b - a));
    (1.0 - (estrin(c, x) - z * z).exp() * inv_z) as f32
}

/// The polynomial `sum c[i] x^i` (at most 16 coefficients) by Estrin's scheme: pairs, then pairs of pairs with
/// `x^2`, `x^4`, `x^8`, a dependency chain of four steps where Horner's rule has one per coefficient.
#[inline(always)]
fn estrin(c: &[f64], x: f64) -> f64 {
    debug_assert!(c.len() <= 16);
    let k = |i: usize| c.get(i).copied().unwrap_or(0.0);
    let p: [f64; 8] = std::array::from_fn(|i| k(2 * i) + k(2 * i + 1) * x);
    let x2 = x * x;
    let q: [f64; 4] = std::array::from_fn(|i| p[2 * i] + p[2 * i + 1] * x2);
    let x4 = x2 * x2;
    (q[0] + q[1] * x4) + (q[2] + q[3] * x4) * (x4 * x4)
}

/// The cosine and sine of the pattern's angles `±HEX_ANGLES[j] + rotation`.
fn hex_trig_of(rotation: f64, reverse: bool) -> [(f64, f64); HEX] {
    std::array::from_fn(|j| {
        let th = if reverse { -HEX_ANGLES[j] } else { HEX_ANGLES[j] } + rotation;
        (th.cos(), th.sin())
    })
}

/// The hexagonal pattern (rotation, reversed) of interval `i` of a ray in evaluation: `(0, forward)` and
/// `(pi/6, reversed)` alternating along the ray (training draws them at random).
#[inline]
pub fn eval_pattern(i: usize) -> (f64, bool) {
    if i % 2 == 1 { (std::f64::consts::FRAC_PI_6, true) } else { (0.0, false) }
}

/// The two patterns of evaluation ([`eval_pattern`]), computed once.
static EVAL_TRIG: std::sync::LazyLock<[[(f64, f64); HEX]; 2]> = std::sync::LazyLock::new(|| {
    let (a, b) = (eval_pattern(0), eval_pattern(1));
    [hex_trig_of(a.0, a.1), hex_trig_of(b.0, b.1)]
});

/// [`hex_trig_of`], from the table for evaluation's two patterns (the same bits: the same expression, computed
/// once; renders call it for every interval and the sines and cosines were a twentieth of their time).
#[inline]
fn hex_trig(rotation: f64, reverse: bool) -> [(f64, f64); HEX] {
    if rotation == 0.0 && !reverse {
        EVAL_TRIG[0]
    } else if rotation == std::f64::consts::FRAC_PI_6 && reverse {
        EVAL_TRIG[1]
    } else {
        hex_trig_of(rotation, reverse)
    }
}

/// The multisample points of one interval in world (normalised-scene) space, with their world-space
/// Gaussian scale `r t_j / sqrt(2)`.
#[allow(clippy::too_many_arguments)]
pub fn hex_points(
    o: [f64; 3],
    d: [f64; 3],
    radius: f64,
    t0: f64,
    t1: f64,
    rotation: f64,
    reverse: bool,
    pts: &mut [[f64; 3]; HEX],
    scales: &mut [f64; HEX],
) {
    let (u, v) = perp_basis(d);
    let tj = hex_distances(t0, t1);
    let trig = hex_trig(rotation, reverse);
    for j in 0..HEX {
        let s = radius * tj[j] / std::f64::consts::SQRT_2;
        let (c, sn) = trig[j];
        for a in 0..3 {
            pts[j][a] = o[a] + d[a] * tj[j] + s * (c * u[a] + sn * v[a]);
        }
        scales[j] = s;
    }
}

/// Backward of [`hex_points`] (interval and pattern fixed): accumulates d loss / d o and d loss / d d from
/// d loss / d points.
#[allow(clippy::too_many_arguments)]
pub fn hex_points_backward(
    d: [f64; 3],
    radius: f64,
    t0: f64,
    t1: f64,
    rotation: f64,
    reverse: bool,
    gpts: &[[f64; 3]; HEX],
    go: &mut [f64; 3],
    gd: &mut [f64; 3],
) {
    let tj = hex_distances(t0, t1);
    let mut gu = [0.0; 3];
    let mut gv = [0.0; 3];
    for j in 0..HEX {
        let th = if reverse { -HEX_ANGLES[j] } else { HEX_ANGLES[j] } + rotation;
        let s = radius * tj[j] / std::f64::consts::SQRT_2;
        let (c, sn) = (th.cos(), th.sin());
        for a in 0..3 {
            go[a] += gpts[j][a];
            gd[a] += gpts[j][a] * tj[j];
            gu[a] += gpts[j][a] * s * c;
            gv[a] += gpts[j][a] * s * sn;
        }
    }
    let g = perp_basis_backward(d, gu, gv);
    for a in 0..3 {
        gd[a] += g[a];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contraction_values_and_fd() {
        let (y, iso) = contract([0.3f64, -0.2, 0.1]);
        assert_eq!(y, [0.3, -0.2, 0.1]);
        assert_eq!(iso, 1.0);
        let (y, _) = contract([30.0f64, 0.0, 0.0]);
        assert!((y[0] - (2.0 - 1.0 / 30.0)).abs() < 1e-12);
        let x = [1.3f64, -0.8, 2.1];
        let gy = [0.4, -0.3, 0.9];
        let giso = 0.7;
        let f = |x: [f64; 3]| {
            let (y, i) = contract(x);
            dot(y, gy) + i * giso
        };
        let g = contract_backward(x, gy, giso);
        for a in 0..3 {
            let mut p = x;
            p[a] += 1e-6;
            let mut m = x;
            m[a] -= 1e-6;
            let fd = (f(p) - f(m)) / 2e-6;
            assert!((fd - g[a]).abs() < 1e-7, "{a}: {fd} vs {}", g[a]);
        }
        // numerical det J matches the isotropic scale cubed
        let h = 1e-6;
        let mut j = [[0.0; 3]; 3];
        for a in 0..3 {
            let mut p = x;
            p[a] += h;
            let mut m = x;
            m[a] -= h;
            let (yp, _) = contract(p);
            let (ym, _) = contract(m);
            for b in 0..3 {
                j[b][a] = (yp[b] - ym[b]) / (2.0 * h);
            }
        }
        let det = j[0][0] * (j[1][1] * j[2][2] - j[1][2] * j[2][1]) - j[0][1] * (j[1][0] * j[2][2] - j[1][2] * j[2][0])
            + j[0][2] * (j[1][0] * j[2][1] - j[1][1] * j[2][0]);
        assert!((det.cbrt() - contract(x).1).abs() < 1e-6);
    }

    #[test]
    fn the_eval_patterns_table_has_the_bits_of_the_computed_angles() {
        for (rot, rev) in [(0.0, false), (std::f64::consts::FRAC_PI_6, true), (0.3, false), (0.0, true)] {
            let (a, b) = (hex_trig(rot, rev), hex_trig_of(rot, rev));
            for j in 0..HEX {
                assert_eq!(
                    (a[j].0.to_bits(), a[j].1.to_bits()),
                    (b[j].0.to_bits(), b[j].1.to_bits()),
                    "{rot} {rev} {j}"
                );
            }
        }
    }

    /// One level's weight with the quotient `1 / (sqrt(8) sigma N)` (the reference for [`erf_weights_f32`]).
    fn erf_weight_f32(sigma: f64, res: f64) -> f32 {
        let k = 8f64.sqrt() * sigma * res;
        erf_f32(1.0 / k, k)
    }

    #[test]
    fn the_f32_erf_is_libms_to_one_f32_step_and_almost_always_its_bits() {
        let (mut saturated, mut differ, mut n) = (0, 0, 0);
        // z from 1e-3 to 30 in even log steps, then 1M even steps over the fitted tail [1.25, 4)
        let log = (0..400_000).map(|i| 1e-3 * (i as f64 * (3e4f64).ln() / 4e5).exp());
        for z in log.chain((0..1_000_000).map(|i| 1.25 + 2.75 * i as f64 / 1e6)) {
            let (sigma, res) = (1.0 / (8f64.sqrt() * z * 64.0), 64.0);
            let full = erf_weight(sigma, res).0 as f32;
            let fast = erf_weight_f32(sigma, res);
            let steps = (full.to_bits() as i64 - fast.to_bits() as i64).abs();
            assert!(steps <= 1, "z {z}: {full} vs {fast} ({steps} f32 steps)");
            differ += (steps != 0) as usize;
            saturated += (fast == 1.0) as usize;
            n += 1;
        }
        assert!(differ * 1000 < n, "{differ} of {n} differ from libm's f32 bits");
        assert!(saturated > 1000, "the shortcut is never taken ({saturated})");
        // the fitted tail against an independent erf (its series times exp(-z^2), 200 terms), at the pieces' ends
        // and between
        for z in [1.25f64, 1.6, 2.0, 2.2499, 2.25, 3.0, 3.5, 3.999] {
            let series: f64 = (0..200)
                .map(|n| {
                    let mut t = 2.0 / std::f64::consts::PI.sqrt() * z;
                    for k in 1..=n {
                        t *= 2.0 * z * z / (2 * k + 1) as f64;
                    }
                    t
                })
                .sum::<f64>()
                * (-z * z).exp();
            let e = erf_f32(z, 1.0 / z);
            assert!((e as f64 - series).abs() < 1.2e-7, "z {z}: {e} vs {series}");
        }
        // just below the cut the erf is not yet one in f32
        assert!(erf_weight_f32(1.0 / (8f64.sqrt() * 3.8 * 64.0), 64.0) < 1.0);
    }

    #[test]
    fn the_per_level_weights_are_the_single_ones() {
        // a geometric hash grid's resolutions (16 to 2048) and footprints from fine to coarse
        let res: Vec<f32> = (0..16).map(|l| (16.0 * 1.38f64.powi(l)).floor() as f32).collect();
        let inv: Vec<f64> = res.iter().map(|&r| 1.0 / r as f64).collect();
        let (mut out, mut differ, mut n) = (vec![0.0f32; res.len()], 0, 0);
        for i in 0..20_000 {
            let sigma = 1e-6 * (i as f64 * 1e-3).exp();
            erf_weights_f32(sigma, &res, &inv, &mut out);
            for (l, &w) in out.iter().enumerate() {
                let single = erf_weight_f32(sigma, res[l] as f64);
                let steps = (w.to_bits() as i64 - single.to_bits() as i64).abs();
                assert!(steps <= 1, "sigma {sigma} level {l}: {w} vs {single}");
                differ += (steps != 0) as usize;
                n += 1;
            }
        }
        assert!(differ * 1000 < n, "{differ} of {n} differ");
    }

    #[test]
    fn hex_points_fd_and_inside_frustum() {
        let o = [0.1, -0.2, 0.3];
        let d = {
            let v = [0.3f64, 0.4, 0.85];
            let n = norm(v);
            [v[0] / n, v[1] / n, v[2] / n]
        };
        let tj = hex_distances(1.0, 1.4);
        for t in tj {
            assert!((1.0..=1.4).contains(&t));
        }
        let gp =
            [[0.3, -0.1, 0.2], [0.5, 0.2, -0.4], [0.0, 0.1, 0.3], [-0.2, 0.4, 0.1], [0.3, 0.3, 0.3], [0.1, -0.5, 0.2]];
        let f = |o: [f64; 3], d: [f64; 3]| {
            let mut p = [[0.0; 3]; HEX];
            let mut s = [0.0; HEX];
            hex_points(o, d, 0.01, 1.0, 1.4, 0.7, true, &mut p, &mut s);
            (0..HEX).map(|j| dot(p[j], gp[j])).sum::<f64>()
        };
        let mut go = [0.0; 3];
        let mut gd = [0.0; 3];
        hex_points_backward(d, 0.01, 1.0, 1.4, 0.7, true, &gp, &mut go, &mut gd);
        for a in 0..3 {
            let mut p = d;
            p[a] += 1e-6;
            let mut m = d;
            m[a] -= 1e-6;
            let fd = (f(o, p) - f(o, m)) / 2e-6;
            assert!((fd - gd[a]).abs() < 1e-7, "d{a}: {fd} vs {}", gd[a]);
            let mut p = o;
            p[a] += 1e-6;
            let mut m = o;
            m[a] -= 1e-6;
            let fd = (f(p, d) - f(m, d)) / 2e-6;
            assert!((fd - go[a]).abs() < 1e-7);
        }
        // erf weight derivative
        let (w, dw) = erf_weight(0.01f64, 64.0);
        let (wp, _) = erf_weight(0.01 + 1e-8, 64.0);
        let (wm, _) = erf_weight(0.01 - 1e-8, 64.0);
        assert!(w > 0.0 && w < 1.0);
        assert!(((wp - wm) / 2e-8 - dw).abs() < 1e-4 * dw.abs());
    }
}
