//! Sim(3): similarity transforms `x -> s R x + t`, and Umeyama alignment.

use crate::se3::Pose;
use crate::{GeomError, so3};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// A similarity transform `x -> s R x + t`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sim3 {
    pub s: f64,
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
}

impl Default for Sim3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Sim3 {
    pub fn identity() -> Self {
        Self { s: 1.0, r: Matrix3::identity(), t: Vector3::zeros() }
    }
    pub fn new(s: f64, r: Matrix3<f64>, t: Vector3<f64>) -> Self {
        Self { s, r, t }
    }
    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.r * p * self.s + self.t
    }
    pub fn inverse(&self) -> Self {
        let rt = self.r.transpose();
        let si = 1.0 / self.s;
        Self { s: si, r: rt, t: -(rt * self.t) * si }
    }
    /// `self * other`: first `other`, then `self`.
    pub fn compose(&self, o: &Sim3) -> Self {
        Self { s: self.s * o.s, r: self.r * o.r, t: self.r * o.t * self.s + self.t }
    }
    /// Applies the similarity to a camera-to-world pose: the camera keeps its shape, the world moves.
    pub fn transform_pose(&self, p: &Pose) -> Pose {
        Pose { r: self.r * p.r, t: self.transform_point(&p.t) }
    }
}

/// Umeyama's least-squares alignment: the transform `T` minimising `sum |dst_i - T(src_i)|^2`.
/// With `with_scale = false` the result has `s = 1` (SE(3) alignment).
pub fn umeyama(src: &[Vector3<f64>], dst: &[Vector3<f64>], with_scale: bool) -> Result<Sim3, GeomError> {
    let n = src.len();
    if n != dst.len() {
        return Err(GeomError::Degenerate(format!("umeyama: {} source vs {} target points", n, dst.len())));
    }
    if n < 3 {
        return Err(GeomError::Degenerate(format!("umeyama: needs at least 3 points, got {n}")));
    }
    let nf = n as f64;
    let mu_s = src.iter().fold(Vector3::zeros(), |a, p| a + p) / nf;
    let mu_d = dst.iter().fold(Vector3::zeros(), |a, p| a + p) / nf;
    let mut cov = Matrix3::zeros();
    let mut var_s = 0.0;
    for (s, d) in src.iter().zip(dst) {
        let (a, b) = (s - mu_s, d - mu_d);
        cov += b * a.transpose();
        var_s += a.norm_squared();
    }
    cov /= nf;
    var_s /= nf;
    if var_s < 1e-300 {
        return Err(GeomError::Degenerate("umeyama: all source points coincide".into()));
    }
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let mut d = Matrix3::identity();
    if u.determinant() * vt.determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = so3::orthonormalize(&(u * d * vt));
    let sv = svd.singular_values;
    let s = if with_scale { (sv[0] * d[(0, 0)] + sv[1] * d[(1, 1)] + sv[2] * d[(2, 2)]) / var_s } else { 1.0 };
    let t = mu_d - r * mu_s * s;
    Ok(Sim3 { s, r, t })
}
