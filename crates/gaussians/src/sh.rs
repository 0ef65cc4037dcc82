//! Real spherical harmonics up to degree 3 (the basis and sign convention of the Inria code and gsplat):
//! colour = max(0, sum_k b_k(d) c_k + 0.5) for the unit view direction d from the camera centre to the mean.

use crate::model::SH_COEFFS;

pub const C0: f64 = 0.28209479177387814;
const C1: f64 = 0.4886025119029199;
const C2: [f64; 5] =
    [1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396];
const C3: [f64; 7] = [
    -0.5900435899266435,
    2.890611442640554,
    -0.4570457994644658,
    0.3731763325901154,
    -0.4570457994644658,
    1.445305721320277,
    -0.5900435899266435,
];

/// Number of coefficients used at degree `deg`.
pub fn num_coeffs(deg: usize) -> usize {
    (deg + 1) * (deg + 1)
}

/// The basis values `b_k(d)` and their derivatives `db_k/dd` (for k < (deg+1)^2; the rest zero).
pub fn basis(deg: usize, d: [f64; 3]) -> ([f64; SH_COEFFS], [[f64; 3]; SH_COEFFS]) {
    let [x, y, z] = d;
    let mut b = [0.0; SH_COEFFS];
    let mut g = [[0.0; 3]; SH_COEFFS];
    b[0] = C0;
    if deg >= 1 {
        b[1] = -C1 * y;
        g[1] = [0.0, -C1, 0.0];
        b[2] = C1 * z;
        g[2] = [0.0, 0.0, C1];
        b[3] = -C1 * x;
        g[3] = [-C1, 0.0, 0.0];
    }
    if deg >= 2 {
        let (xx, yy, zz) = (x * x, y * y, z * z);
        b[4] = C2[0] * x * y;
        g[4] = [C2[0] * y, C2[0] * x, 0.0];
        b[5] = C2[1] * y * z;
        g[5] = [0.0, C2[1] * z, C2[1] * y];
        b[6] = C2[2] * (2.0 * zz - xx - yy);
        g[6] = [-2.0 * C2[2] * x, -2.0 * C2[2] * y, 4.0 * C2[2] * z];
        b[7] = C2[3] * x * z;
        g[7] = [C2[3] * z, 0.0, C2[3] * x];
        b[8] = C2[4] * (xx - yy);
        g[8] = [2.0 * C2[4] * x, -2.0 * C2[4] * y, 0.0];
        if deg >= 3 {
            b[9] = C3[0] * y * (3.0 * xx - yy);
            g[9] = [6.0 * C3[0] * x * y, C3[0] * (3.0 * xx - 3.0 * yy), 0.0];
            b[10] = C3[1] * x * y * z;
            g[10] = [C3[1] * y * z, C3[1] * x * z, C3[1] * x * y];
            b[11] = C3[2] * y * (4.0 * zz - xx - yy);
            g[11] = [-2.0 * C3[2] * x * y, C3[2] * (4.0 * zz - xx - 3.0 * yy), 8.0 * C3[2] * y * z];
            b[12] = C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy);
            g[12] = [-6.0 * C3[3] * x * z, -6.0 * C3[3] * y * z, C3[3] * (6.0 * zz - 3.0 * xx - 3.0 * yy)];
            b[13] = C3[4] * x * (4.0 * zz - xx - yy);
            g[13] = [C3[4] * (4.0 * zz - 3.0 * xx - yy), -2.0 * C3[4] * x * y, 8.0 * C3[4] * x * z];
            b[14] = C3[5] * z * (xx - yy);
            g[14] = [2.0 * C3[5] * x * z, -2.0 * C3[5] * y * z, C3[5] * (xx - yy)];
            b[15] = C3[6] * x * (xx - 3.0 * yy);
            g[15] = [C3[6] * (3.0 * xx - 3.0 * yy), -6.0 * C3[6] * x * y, 0.0];
        }
    }
    (b, g)
}

/// Colour of coefficients `c` seen along the unit direction `d` at degree `deg`: per channel
/// `max(0, sum + 0.5)`, and whether each channel was clamped (zero gradient there).
pub fn eval(deg: usize, c: &[[f64; 3]; SH_COEFFS], d: [f64; 3]) -> ([f64; 3], [bool; 3]) {
    let (b, _) = basis(deg, d);
    let mut rgb = [0.5; 3];
    for k in 0..num_coeffs(deg) {
        for ch in 0..3 {
            rgb[ch] += b[k] * c[k][ch];
        }
    }
    let clamped = rgb.map(|v| v < 0.0);
    (rgb.map(|v| v.max(0.0)), clamped)
}

/// Backward of [`eval`]: adds dL/dc to `dc` and returns dL/dd for the colour gradient `g`.
pub fn eval_backward(
    deg: usize,
    c: &[[f64; 3]; SH_COEFFS],
    d: [f64; 3],
    g: [f64; 3],
    dc: &mut [[f64; 3]; SH_COEFFS],
) -> [f64; 3] {
    let (_, clamped) = eval(deg, c, d);
    let g = [0, 1, 2].map(|ch| if clamped[ch] { 0.0 } else { g[ch] });
    let (b, db) = basis(deg, d);
    let mut dd = [0.0; 3];
    for k in 0..num_coeffs(deg) {
        let mut s = 0.0;
        for ch in 0..3 {
            dc[k][ch] += b[k] * g[ch];
            s += c[k][ch] * g[ch];
        }
        for a in 0..3 {
            dd[a] += db[k][a] * s;
        }
    }
    dd
}

/// Normalises `v`, returning the unit vector and the length.
pub fn normalize(v: [f64; 3]) -> ([f64; 3], f64) {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (v.map(|x| x / n), n)
}

/// Backward of [`normalize`]: dL/dv from dL/du for u = v / |v|.
pub fn normalize_backward(u: [f64; 3], n: f64, g: [f64; 3]) -> [f64; 3] {
    let dot = u[0] * g[0] + u[1] * g[1] + u[2] * g[2];
    [0, 1, 2].map(|a| (g[a] - u[a] * dot) / n)
}
