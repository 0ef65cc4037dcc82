//! Camera models (COLMAP's parameter order and conventions) and the pinhole camera used after undistortion.

use crate::GeomError;
use crate::se3::Pose;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Camera models with COLMAP's names, ids and parameter order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum CameraModel {
    /// f, cx, cy
    SimplePinhole,
    /// fx, fy, cx, cy
    Pinhole,
    /// f, cx, cy, k
    SimpleRadial,
    /// f, cx, cy, k1, k2
    Radial,
    /// fx, fy, cx, cy, k1, k2, p1, p2
    Opencv,
    /// fx, fy, cx, cy, k1, k2, k3, k4
    OpencvFisheye,
}

impl CameraModel {
    pub const ALL: [CameraModel; 6] = [
        CameraModel::SimplePinhole,
        CameraModel::Pinhole,
        CameraModel::SimpleRadial,
        CameraModel::Radial,
        CameraModel::Opencv,
        CameraModel::OpencvFisheye,
    ];
    /// COLMAP's model id.
    pub fn id(self) -> i32 {
        match self {
            CameraModel::SimplePinhole => 0,
            CameraModel::Pinhole => 1,
            CameraModel::SimpleRadial => 2,
            CameraModel::Radial => 3,
            CameraModel::Opencv => 4,
            CameraModel::OpencvFisheye => 5,
        }
    }
    pub fn from_id(id: i32) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.id() == id)
    }
    /// COLMAP's model name.
    pub fn name(self) -> &'static str {
        match self {
            CameraModel::SimplePinhole => "SIMPLE_PINHOLE",
            CameraModel::Pinhole => "PINHOLE",
            CameraModel::SimpleRadial => "SIMPLE_RADIAL",
            CameraModel::Radial => "RADIAL",
            CameraModel::Opencv => "OPENCV",
            CameraModel::OpencvFisheye => "OPENCV_FISHEYE",
        }
    }
    pub fn from_name(name: &str) -> Result<Self, GeomError> {
        Self::ALL.into_iter().find(|m| m.name() == name).ok_or_else(|| GeomError::UnknownModel(name.to_string()))
    }
    pub fn num_params(self) -> usize {
        match self {
            CameraModel::SimplePinhole => 3,
            CameraModel::Pinhole => 4,
            CameraModel::SimpleRadial => 4,
            CameraModel::Radial => 5,
            CameraModel::Opencv => 8,
            CameraModel::OpencvFisheye => 8,
        }
    }
}

/// A camera: model, image size and parameters in COLMAP order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    pub model: CameraModel,
    pub width: u32,
    pub height: u32,
    pub params: Vec<f64>,
}

impl Camera {
    pub fn new(model: CameraModel, width: u32, height: u32, params: Vec<f64>) -> Result<Self, GeomError> {
        if params.len() != model.num_params() {
            return Err(GeomError::ParamCount { model: model.name(), expected: model.num_params(), got: params.len() });
        }
        Ok(Self { model, width, height, params })
    }
    pub fn from_pinhole(p: &Pinhole) -> Self {
        Self { model: CameraModel::Pinhole, width: p.width, height: p.height, params: vec![p.fx, p.fy, p.cx, p.cy] }
    }
    /// The camera at another image resolution: focal lengths and principal point scale with the size (pixel
    /// centres at +0.5 stay consistent); distortion acts on normalised coordinates and is unchanged.
    pub fn scaled(&self, width: u32, height: u32) -> Self {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        let mut params = self.params.clone();
        match self.model {
            CameraModel::SimplePinhole | CameraModel::SimpleRadial | CameraModel::Radial => {
                // one focal length: use the mean scale
                params[0] *= 0.5 * (sx + sy);
                params[1] *= sx;
                params[2] *= sy;
            }
            _ => {
                params[0] *= sx;
                params[1] *= sy;
                params[2] *= sx;
                params[3] *= sy;
            }
        }
        Self { model: self.model, width, height, params }
    }
    /// (fx, fy, cx, cy) of the model.
    pub fn focal_principal(&self) -> (f64, f64, f64, f64) {
        let p = &self.params;
        match self.model {
            CameraModel::SimplePinhole | CameraModel::SimpleRadial | CameraModel::Radial => (p[0], p[0], p[1], p[2]),
            _ => (p[0], p[1], p[2], p[3]),
        }
    }
    /// The pinhole part of the model (distortion dropped).
    pub fn pinhole(&self) -> Pinhole {
        let (fx, fy, cx, cy) = self.focal_principal();
        Pinhole { fx, fy, cx, cy, width: self.width, height: self.height }
    }
    /// True when the model projects like a pinhole: no distortion terms, or all of them zero (never for the
    /// fisheye model, whose zero-coefficient form is the equidistant projection).
    pub fn is_pinhole(&self) -> bool {
        match self.model {
            CameraModel::SimplePinhole | CameraModel::Pinhole => true,
            CameraModel::SimpleRadial => self.params[3] == 0.0,
            CameraModel::Radial => self.params[3..].iter().all(|&v| v == 0.0),
            CameraModel::Opencv => self.params[4..].iter().all(|&v| v == 0.0),
            // the fisheye model with k = 0 is the equidistant projection r = atan(r_pinhole), not a pinhole
            CameraModel::OpencvFisheye => false,
        }
    }
    /// Applies the distortion to normalised coordinates (x/z, y/z).
    pub fn distort(&self, u: f64, v: f64) -> (f64, f64) {
        let p = &self.params;
        match self.model {
            CameraModel::SimplePinhole | CameraModel::Pinhole => (u, v),
            CameraModel::SimpleRadial => {
                let r2 = u * u + v * v;
                let f = 1.0 + p[3] * r2;
                (u * f, v * f)
            }
            CameraModel::Radial => {
                let r2 = u * u + v * v;
                let f = 1.0 + p[3] * r2 + p[4] * r2 * r2;
                (u * f, v * f)
            }
            CameraModel::Opencv => {
                let (k1, k2, p1, p2) = (p[4], p[5], p[6], p[7]);
                let (u2, v2, uv) = (u * u, v * v, u * v);
                let r2 = u2 + v2;
                let radial = k1 * r2 + k2 * r2 * r2;
                (
                    u + u * radial + 2.0 * p1 * uv + p2 * (r2 + 2.0 * u2),
                    v + v * radial + 2.0 * p2 * uv + p1 * (r2 + 2.0 * v2),
                )
            }
            CameraModel::OpencvFisheye => {
                let (k1, k2, k3, k4) = (p[4], p[5], p[6], p[7]);
                let r = (u * u + v * v).sqrt();
                if r < 1e-12 {
                    return (u, v);
                }
                let th = r.atan();
                let t2 = th * th;
                let thd = th * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))));
                (u * thd / r, v * thd / r)
            }
        }
    }
    /// Inverts [`Camera::distort`] by Newton's method (numerical Jacobian, as COLMAP).
    pub fn undistort(&self, ud: f64, vd: f64) -> (f64, f64) {
        if matches!(self.model, CameraModel::SimplePinhole | CameraModel::Pinhole) {
            return (ud, vd);
        }
        let (mut u, mut v) = (ud, vd);
        for _ in 0..100 {
            let (fu, fv) = self.distort(u, v);
            let (ru, rv) = (fu - ud, fv - vd);
            if ru * ru + rv * rv < 1e-28 {
                break;
            }
            let h = 1e-7 * (1.0 + u.abs().max(v.abs()));
            let (a, c) = self.distort(u + h, v);
            let (b, d) = self.distort(u, v + h);
            let (j00, j10, j01, j11) = ((a - fu) / h, (c - fv) / h, (b - fu) / h, (d - fv) / h);
            let det = j00 * j11 - j01 * j10;
            if det.abs() < 1e-300 {
                break;
            }
            u -= (j11 * ru - j01 * rv) / det;
            v -= (-j10 * ru + j00 * rv) / det;
        }
        (u, v)
    }
    /// Pixel of a point in camera coordinates; `None` behind the camera.
    pub fn project(&self, x: &Vector3<f64>) -> Option<Vector2<f64>> {
        if x.z <= 0.0 {
            return None;
        }
        let (fx, fy, cx, cy) = self.focal_principal();
        let (u, v) = self.distort(x.x / x.z, x.y / x.z);
        Some(Vector2::new(fx * u + cx, fy * v + cy))
    }
    /// The camera-frame direction (z = 1) of a pixel.
    pub fn unproject(&self, px: &Vector2<f64>) -> Vector3<f64> {
        let (fx, fy, cx, cy) = self.focal_principal();
        let (u, v) = self.undistort((px.x - cx) / fx, (px.y - cy) / fy);
        Vector3::new(u, v, 1.0)
    }
}

/// The undistorted pinhole camera that every stage after undistortion works with.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pinhole {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl Pinhole {
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64, width: u32, height: u32) -> Self {
        Self { fx, fy, cx, cy, width, height }
    }
    /// Pixel of a camera-frame point (pixel centres at +0.5); `None` behind the camera.
    pub fn project(&self, x: &Vector3<f64>) -> Option<Vector2<f64>> {
        if x.z <= 0.0 {
            return None;
        }
        Some(Vector2::new(self.fx * x.x / x.z + self.cx, self.fy * x.y / x.z + self.cy))
    }
    /// Camera-frame point at depth `z` (distance along the optical axis) of a continuous pixel position.
    pub fn unproject(&self, px: f64, py: f64, z: f64) -> Vector3<f64> {
        Vector3::new((px - self.cx) / self.fx * z, (py - self.cy) / self.fy * z, z)
    }
    /// Camera-frame point at depth `z` of the centre of integer pixel (x, y).
    pub fn unproject_pixel(&self, x: u32, y: u32, z: f64) -> Vector3<f64> {
        self.unproject(x as f64 + 0.5, y as f64 + 0.5, z)
    }
    /// World-space ray (origin, unit direction) through the continuous pixel position (px, py).
    pub fn ray(&self, pose: &Pose, px: f64, py: f64) -> (Vector3<f64>, Vector3<f64>) {
        let d = Vector3::new((px - self.cx) / self.fx, (py - self.cy) / self.fy, 1.0);
        (pose.t, (pose.r * d).normalize())
    }
    /// World-space ray through the centre of integer pixel (x, y).
    pub fn ray_pixel(&self, pose: &Pose, x: u32, y: u32) -> (Vector3<f64>, Vector3<f64>) {
        self.ray(pose, x as f64 + 0.5, y as f64 + 0.5)
    }
    pub fn in_image(&self, px: &Vector2<f64>) -> bool {
        px.x >= 0.0 && px.y >= 0.0 && px.x < self.width as f64 && px.y < self.height as f64
    }
    /// The camera scaled to a new image size (pixel centres kept consistent).
    pub fn scaled(&self, width: u32, height: u32) -> Self {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        Self { fx: self.fx * sx, fy: self.fy * sy, cx: self.cx * sx, cy: self.cy * sy, width, height }
    }
}
