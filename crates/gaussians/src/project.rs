//! Projection of 3D Gaussians to screen-space splats (EWA splatting, Zwicker et al. 2002, as in 3DGS):
//! Sigma = R S S^T R^T, Sigma_cam = W Sigma W^T, Sigma_2d = J Sigma_cam J^T + 0.3 I (the low-pass filter),
//! conic = Sigma_2d^-1, radius = ceil(3 sqrt(lambda_max)). Colour from SH along the view direction.

use crate::model::Gaussians;
use crate::sh;
use nalgebra::{Matrix2, Matrix2x3, Matrix3, Vector3};
use nevstereo_geom::{Pinhole, Pose};
use rayon::prelude::*;

/// The low-pass filter added to the 2D covariance (pixels^2).
pub const EPS_2D: f64 = 0.3;
/// Gaussians nearer than this (camera z) are culled (gsplat's `near_plane`).
pub const NEAR: f64 = 0.01;
/// Gaussians farther than this are culled.
pub const FAR: f64 = 1e10;

/// A camera: pinhole intrinsics and the camera-to-world pose.
#[derive(Clone, Copy, Debug)]
pub struct View {
    pub cam: Pinhole,
    pub pose: Pose,
}

impl View {
    /// World-to-camera rotation.
    pub fn w(&self) -> Matrix3<f64> {
        self.pose.r.transpose()
    }
}

/// A projected Gaussian. `radius == 0` means culled (not rendered).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Splat {
    /// Pixel position of the mean (pixel centres at +0.5).
    pub mean: [f64; 2],
    /// Inverse 2D covariance (a, b, c) of [[a, b], [b, c]].
    pub conic: [f64; 3],
    /// Camera z of the mean.
    pub depth: f64,
    /// 3-sigma radius in pixels along the major axis (0: culled).
    pub radius: u32,
    /// Half-sides of the bounding box of the 3-sigma ellipse: 3 sqrt(Sigma_xx), 3 sqrt(Sigma_yy) (the tile
    /// binning uses it, as gsplat's per-axis radii).
    pub extent: [f64; 2],
    /// Activated opacity.
    pub opacity: f64,
    /// Colour from SH.
    pub color: [f64; 3],
}

/// Rotation matrix of the unit quaternion `q = (w, x, y, z)`.
pub fn rotation(q: [f64; 4]) -> Matrix3<f64> {
    let [w, x, y, z] = q;
    Matrix3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}

/// Normalises a raw quaternion (the identity for a zero quaternion) and returns its norm.
pub fn normalize_quat(q: [f64; 4]) -> ([f64; 4], f64) {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if n == 0.0 { ([1.0, 0.0, 0.0, 0.0], 0.0) } else { (q.map(|v| v / n), n) }
}

/// World-space 3D covariance of Gaussian `i` and its factor M = R S (Sigma = M M^T).
pub fn covariance3d(g: &Gaussians, i: usize) -> (Matrix3<f64>, Matrix3<f64>) {
    let (q, _) = normalize_quat(g.quat(i));
    let s = g.scale(i);
    let m = rotation(q) * Matrix3::from_diagonal(&Vector3::new(s[0], s[1], s[2]));
    (m * m.transpose(), m)
}

/// The clamp limits of x/z and y/z for the Jacobian (gsplat: 30% beyond the field of view).
pub fn jacobian_limits(cam: &Pinhole) -> [f64; 4] {
    let tan_x = 0.5 * cam.width as f64 / cam.fx;
    let tan_y = 0.5 * cam.height as f64 / cam.fy;
    [
        -(cam.cx / cam.fx + 0.3 * tan_x),
        (cam.width as f64 - cam.cx) / cam.fx + 0.3 * tan_x,
        -(cam.cy / cam.fy + 0.3 * tan_y),
        (cam.height as f64 - cam.cy) / cam.fy + 0.3 * tan_y,
    ]
}

/// The projection Jacobian at camera point `p` (with x/z, y/z clamped to `lim`).
pub fn jacobian(cam: &Pinhole, p: &Vector3<f64>, lim: &[f64; 4]) -> Matrix2x3<f64> {
    let rx = (p.x / p.z).clamp(lim[0], lim[1]);
    let ry = (p.y / p.z).clamp(lim[2], lim[3]);
    let iz = 1.0 / p.z;
    Matrix2x3::new(cam.fx * iz, 0.0, -cam.fx * rx * iz, 0.0, cam.fy * iz, -cam.fy * ry * iz)
}

/// The 2D covariance (with the low-pass), the camera point and the Jacobian of Gaussian `i`, or `None` when
/// it is outside the near/far range.
pub fn covariance2d(g: &Gaussians, i: usize, view: &View) -> Option<(Matrix2<f64>, Vector3<f64>, Matrix2x3<f64>)> {
    let w = view.w();
    let p = w * (g.mean(i) - view.pose.t);
    if !(p.z > NEAR && p.z < FAR) {
        return None;
    }
    let (sigma, _) = covariance3d(g, i);
    let sc = w * sigma * w.transpose();
    let j = jacobian(&view.cam, &p, &jacobian_limits(&view.cam));
    let mut c2 = j * sc * j.transpose();
    c2[(0, 0)] += EPS_2D;
    c2[(1, 1)] += EPS_2D;
    Some((c2, p, j))
}

/// Projects Gaussian `i` into `view`.
pub fn project_one(g: &Gaussians, i: usize, view: &View) -> Splat {
    let Some((c2, p, _)) = covariance2d(g, i, view) else { return Splat::default() };
    let det = c2[(0, 0)] * c2[(1, 1)] - c2[(0, 1)] * c2[(0, 1)];
    if det.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
        return Splat::default();
    }
    let conic = [c2[(1, 1)] / det, -c2[(0, 1)] / det, c2[(0, 0)] / det];
    let b = 0.5 * (c2[(0, 0)] + c2[(1, 1)]);
    let v1 = b + (b * b - det).max(0.1).sqrt();
    let radius = (3.0 * v1.sqrt()).ceil();
    let cam = &view.cam;
    let u = cam.fx * p.x / p.z + cam.cx;
    let v = cam.fy * p.y / p.z + cam.cy;
    if radius.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
        || u + radius <= 0.0
        || u - radius >= cam.width as f64
        || v + radius <= 0.0
        || v - radius >= cam.height as f64
    {
        return Splat::default();
    }
    let (dir, _) = sh::normalize((g.mean(i) - view.pose.t).into());
    let (color, _) = sh::eval(g.sh_degree, &g.sh(i), dir);
    let extent = [3.0 * c2[(0, 0)].sqrt(), 3.0 * c2[(1, 1)].sqrt()];
    Splat { mean: [u, v], conic, depth: p.z, radius: radius as u32, extent, opacity: g.opacity(i), color }
}

/// Projects every Gaussian into `view` (in parallel).
pub fn project(g: &Gaussians, view: &View) -> Vec<Splat> {
    (0..g.len()).into_par_iter().map(|i| project_one(g, i, view)).collect()
}
