//! Backward of the 3D covariance Sigma = M M^T, M = R(q / |q|) diag(exp(log_scale)), and of the activations.

use crate::model::sigmoid;
use crate::project::{normalize_quat, rotation};
use nalgebra::{Matrix3, Vector3};

/// dL/dq for the unit quaternion `q` from dL/dR of R = rotation(q).
pub fn rotation_backward(q: [f64; 4], g: &Matrix3<f64>) -> [f64; 4] {
    let [w, x, y, z] = q;
    let gm = |r: usize, c: usize| g[(r, c)];
    [
        2.0 * (-z * gm(0, 1) + y * gm(0, 2) + z * gm(1, 0) - x * gm(1, 2) - y * gm(2, 0) + x * gm(2, 1)),
        2.0 * (y * gm(0, 1) + z * gm(0, 2) + y * gm(1, 0) - 2.0 * x * gm(1, 1) - w * gm(1, 2)
            + z * gm(2, 0)
            + w * gm(2, 1)
            - 2.0 * x * gm(2, 2)),
        2.0 * (-2.0 * y * gm(0, 0) + x * gm(0, 1) + w * gm(0, 2) + x * gm(1, 0) + z * gm(1, 2) - w * gm(2, 0)
            + z * gm(2, 1)
            - 2.0 * y * gm(2, 2)),
        2.0 * (-2.0 * z * gm(0, 0) - w * gm(0, 1) + x * gm(0, 2) + w * gm(1, 0) - 2.0 * z * gm(1, 1)
            + y * gm(1, 2)
            + x * gm(2, 0)
            + y * gm(2, 1)),
    ]
}

/// dL/dq_raw from dL/du for u = q_raw / |q_raw| (norm `n`).
pub fn normalize_quat_backward(u: [f64; 4], n: f64, g: [f64; 4]) -> [f64; 4] {
    if n == 0.0 {
        return [0.0; 4];
    }
    let dot: f64 = (0..4).map(|a| u[a] * g[a]).sum();
    [0, 1, 2, 3].map(|a| (g[a] - u[a] * dot) / n)
}

/// dL/d(log_scale) and dL/d(raw quaternion) from the symmetric dL/dSigma.
pub fn covariance3d_backward(log_scale: [f64; 3], quat: [f64; 4], g_sigma: &Matrix3<f64>) -> ([f64; 3], [f64; 4]) {
    let (u, n) = normalize_quat(quat);
    let r = rotation(u);
    let s = log_scale.map(f64::exp);
    let m = r * Matrix3::from_diagonal(&Vector3::new(s[0], s[1], s[2]));
    let gm = 2.0 * g_sigma * m;
    let mut gr = Matrix3::zeros();
    let mut gls = [0.0; 3];
    for j in 0..3 {
        let mut ds = 0.0;
        for i in 0..3 {
            gr[(i, j)] = gm[(i, j)] * s[j];
            ds += r[(i, j)] * gm[(i, j)];
        }
        gls[j] = ds * s[j];
    }
    let gu = rotation_backward(u, &gr);
    (gls, normalize_quat_backward(u, n, gu))
}

/// dL/d(logit) from dL/d(opacity) for opacity = sigmoid(logit).
pub fn sigmoid_backward(logit: f64, g: f64) -> f64 {
    let s = sigmoid(logit);
    g * s * (1.0 - s)
}
