//! Sim(3): similarity transforms `x -> s R x + t`, and Umeyama alignment.

use crate::se3::Pose;
use crate::{GeomError, so3};
use nalgebra::{Matrix3, Matrix3x6, Matrix4, SMatrix, SVector, Vector3};

/// A Sim(3) tangent vector `(rho, phi, sigma)`: translation part, rotation part, log-scale.
pub type Vector7 = SVector<f64, 7>;
/// A 7x7 matrix (the Sim(3) adjoint).
pub type Matrix7 = SMatrix<f64, 7, 7>;
/// The Jacobian of a point with respect to a Sim(3) tangent vector.
pub type Matrix3x7 = SMatrix<f64, 3, 7>;

/// `I_n(s) = int_0^1 u^n e^(s u) du` by its power series (entire in `s`; used for small rotation angles).
fn moment(n: i32, s: f64) -> f64 {
    let mut term = 1.0; // s^k / k!
    let mut sum = 0.0;
    for k in 0..200 {
        let add = term / (n + k + 1) as f64;
        sum += add;
        if add.abs() < 1e-18 * sum.abs() && k > 2 {
            break;
        }
        term *= s / (k + 1) as f64;
    }
    sum
}

/// The coefficients (a, b, c) of `W = a I + b [phi]x + c [phi]x^2 = int_0^1 e^(sigma u) exp(u [phi]x) du`,
/// the matrix that maps `rho` to the translation in [`Sim3::exp`].
fn w_coefficients(phi: &Vector3<f64>, sigma: f64) -> (f64, f64, f64) {
    let th2 = phi.norm_squared();
    let th = th2.sqrt();
    let a = if sigma.abs() < 1e-8 { 1.0 + sigma / 2.0 + sigma * sigma / 6.0 } else { sigma.exp_m1() / sigma };
    if th < 1e-3 {
        // series in theta (error ~ th^6): sin(th u)/th = u - th^2 u^3/6 + th^4 u^5/120,
        // (1 - cos(th u))/th^2 = u^2/2 - th^2 u^4/24 + th^4 u^6/720
        let th4 = th2 * th2;
        let b = moment(1, sigma) - th2 * moment(3, sigma) / 6.0 + th4 * moment(5, sigma) / 120.0;
        let c = moment(2, sigma) / 2.0 - th2 * moment(4, sigma) / 24.0 + th4 * moment(6, sigma) / 720.0;
        return (a, b, c);
    }
    let es = sigma.exp();
    let (sn, cs) = th.sin_cos();
    let den = sigma * sigma + th2;
    let int_sin = (es * (sigma * sn - th * cs) + th) / den;
    let int_cos = (es * (sigma * cs + th * sn) - sigma) / den;
    (a, int_sin / th, (a - int_cos) / th2)
}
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
    /// The 4x4 homogeneous matrix `[s R, t; 0, 1]`.
    pub fn to_matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&(self.r * self.s));
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.t);
        m
    }
    /// From a rigid transform (scale 1).
    pub fn from_pose(p: &Pose) -> Self {
        Self { s: 1.0, r: p.r, t: p.t }
    }
    /// Exponential map of `xi = (rho, phi, sigma)`: `s = e^sigma`, `R = exp(phi)`, `t = W(phi, sigma) rho` with
    /// `W = int_0^1 e^(sigma u) exp(u [phi]x) du` (the exponential of the 4x4 generator `[[phi]x + sigma I, rho; 0, 0]`).
    pub fn exp(xi: &Vector7) -> Self {
        let rho = Vector3::new(xi[0], xi[1], xi[2]);
        let phi = Vector3::new(xi[3], xi[4], xi[5]);
        let sigma = xi[6];
        let (a, b, c) = w_coefficients(&phi, sigma);
        let k = so3::hat(&phi);
        let w = Matrix3::identity() * a + k * b + k * k * c;
        Self { s: sigma.exp(), r: so3::exp(&phi), t: w * rho }
    }
    /// Logarithm map, inverse of [`Sim3::exp`] (rotation angle in [0, pi]). Needs `s > 0`.
    pub fn log(&self) -> Vector7 {
        let phi = so3::log(&self.r);
        let sigma = self.s.ln();
        let (a, b, c) = w_coefficients(&phi, sigma);
        let k = so3::hat(&phi);
        let w = Matrix3::identity() * a + k * b + k * k * c;
        let rho = w.lu().solve(&self.t).unwrap_or_else(|| self.t / a);
        Vector7::from_column_slice(&[rho.x, rho.y, rho.z, phi.x, phi.y, phi.z, sigma])
    }
    /// Adjoint `Ad_T` with `T exp(xi) T^-1 = exp(Ad_T xi)`: `[[s R, [t]x R, -t], [0, R, 0], [0, 0, 1]]`.
    pub fn adjoint(&self) -> Matrix7 {
        let mut a = Matrix7::zeros();
        a.fixed_view_mut::<3, 3>(0, 0).copy_from(&(self.r * self.s));
        a.fixed_view_mut::<3, 3>(0, 3).copy_from(&(so3::hat(&self.t) * self.r));
        a.fixed_view_mut::<3, 1>(0, 6).copy_from(&(-self.t));
        a.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.r);
        a[(6, 6)] = 1.0;
        a
    }
    /// Left increment: `exp(xi) * self`.
    pub fn retract(&self, xi: &Vector7) -> Self {
        Sim3::exp(xi).compose(self)
    }
    /// Jacobian of `exp(xi) * p` with respect to `xi` at `xi = 0`: `[I, -[p]x, p]`.
    pub fn point_jacobian(p: &Vector3<f64>) -> Matrix3x7 {
        let mut j = Matrix3x7::zeros();
        let se3: Matrix3x6<f64> = Pose::point_jacobian(p);
        j.fixed_view_mut::<3, 6>(0, 0).copy_from(&se3);
        j.fixed_view_mut::<3, 1>(0, 6).copy_from(p);
        j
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
    // nalgebra's sorted SVD panics on NaN: refuse non-finite input
    if let Some(i) = src.iter().chain(dst).position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(GeomError::Degenerate(format!("umeyama: point {} is not finite", i % n)));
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
