//! SE(3): rigid transforms. [`Pose`] is the one pose type of nevstereo (camera-to-world, OpenCV axes).
//!
//! Tangent vectors are ordered `xi = (rho, phi)`: translation part first, rotation part second.
//! Increments are applied on the left: `T' = exp(xi) * T` (a perturbation in the world frame),
//! unless a function says otherwise.

use crate::so3;
use nalgebra::{Matrix3, Matrix3x6, Matrix4, Matrix6, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// A rigid transform `x -> R x + t`. As a camera pose it maps camera coordinates to world coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
}

impl Default for Pose {
    fn default() -> Self {
        Self::identity()
    }
}

impl Pose {
    pub fn identity() -> Self {
        Self { r: Matrix3::identity(), t: Vector3::zeros() }
    }
    pub fn new(r: Matrix3<f64>, t: Vector3<f64>) -> Self {
        Self { r, t }
    }
    /// From the top 3x4 block of a homogeneous matrix (the rotation is taken as is; see [`so3::orthonormalize`]).
    pub fn from_matrix(m: &Matrix4<f64>) -> Self {
        Self { r: m.fixed_view::<3, 3>(0, 0).into_owned(), t: m.fixed_view::<3, 1>(0, 3).into_owned() }
    }
    pub fn to_matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.r);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.t);
        m
    }
    /// From a unit quaternion (w, x, y, z) and a translation.
    pub fn from_quaternion(q: [f64; 4], t: Vector3<f64>) -> Self {
        Self { r: so3::from_quaternion(q[0], q[1], q[2], q[3]), t }
    }
    /// The quaternion (w, x, y, z), w >= 0, of the rotation.
    pub fn quaternion(&self) -> [f64; 4] {
        so3::to_quaternion(&self.r)
    }
    pub fn inverse(&self) -> Self {
        let rt = self.r.transpose();
        Self { r: rt, t: -(rt * self.t) }
    }
    /// `self * other`: first `other`, then `self`.
    pub fn compose(&self, other: &Pose) -> Self {
        Self { r: self.r * other.r, t: self.r * other.t + self.t }
    }
    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.r * p + self.t
    }
    pub fn transform_vector(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.r * v
    }
    /// Camera centre in world coordinates (for a camera-to-world pose).
    pub fn center(&self) -> Vector3<f64> {
        self.t
    }
    /// Viewing direction (camera +z) in world coordinates.
    pub fn forward(&self) -> Vector3<f64> {
        self.r.column(2).into_owned()
    }
    /// Exponential map `exp(xi)`, `xi = (rho, phi)`.
    pub fn exp(xi: &Vector6<f64>) -> Self {
        let rho = xi.fixed_rows::<3>(0).into_owned();
        let phi = xi.fixed_rows::<3>(3).into_owned();
        Self { r: so3::exp(&phi), t: so3::left_jacobian(&phi) * rho }
    }
    /// Logarithm map, inverse of [`Pose::exp`].
    pub fn log(&self) -> Vector6<f64> {
        let phi = so3::log(&self.r);
        let rho = so3::left_jacobian_inv(&phi) * self.t;
        let mut v = Vector6::zeros();
        v.fixed_rows_mut::<3>(0).copy_from(&rho);
        v.fixed_rows_mut::<3>(3).copy_from(&phi);
        v
    }
    /// Adjoint `Ad_T` with `T exp(xi) T^-1 = exp(Ad_T xi)`.
    pub fn adjoint(&self) -> Matrix6<f64> {
        let mut a = Matrix6::zeros();
        a.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.r);
        a.fixed_view_mut::<3, 3>(0, 3).copy_from(&(so3::hat(&self.t) * self.r));
        a.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.r);
        a
    }
    /// Left increment: `exp(xi) * self`.
    pub fn retract(&self, xi: &Vector6<f64>) -> Self {
        Pose::exp(xi).compose(self)
    }
    /// Jacobian of `exp(xi) * p` with respect to `xi` at `xi = 0`: `[I, -[p]x]`.
    pub fn point_jacobian(p: &Vector3<f64>) -> Matrix3x6<f64> {
        let mut j = Matrix3x6::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::identity());
        j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-so3::hat(p)));
        j
    }
    /// Rotation angle (radians) of `self^-1 * other`.
    pub fn rotation_angle_to(&self, other: &Pose) -> f64 {
        let r = self.r.transpose() * other.r;
        ((r.trace() - 1.0) * 0.5).clamp(-1.0, 1.0).acos()
    }
    pub fn is_finite(&self) -> bool {
        self.r.iter().all(|v| v.is_finite()) && self.t.iter().all(|v| v.is_finite())
    }
}

impl std::ops::Mul for Pose {
    type Output = Pose;
    fn mul(self, rhs: Pose) -> Pose {
        self.compose(&rhs)
    }
}
