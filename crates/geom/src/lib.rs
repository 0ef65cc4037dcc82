//! nevstereo-geom: the geometric foundation of nevstereo.
//!
//! Conventions (docs/method.md section 2), used by every crate:
//! - camera axes are OpenCV's: x right, y down, z forward;
//! - a [`Pose`] is **camera-to-world** (`X_world = R X_cam + t`), in f64;
//! - pixel centres are at integer + 0.5: pixel (0, 0) covers [0, 1) x [0, 1) and its centre is (0.5, 0.5).
//!
//! Conversions to and from COLMAP (world-to-camera) and OpenGL-axis formats live in `nevstereo-io`, nowhere else.

pub mod camera;
pub mod image;
pub mod render;
pub mod se3;
pub mod sim3;
pub mod so3;
pub mod undistort;

pub use camera::{Camera, CameraModel, Pinhole};
pub use image::{ConfidenceMap, DepthMap, Image};
pub use nalgebra::{Matrix3, Matrix4, Matrix6, Point3, Vector2, Vector3, Vector6};
pub use render::{DepthPrior, PixelColour, PixelPoseJacobian, PoseGradient, RenderedView, ViewRenderer};
pub use se3::Pose;
pub use sim3::{Matrix3x7, Matrix7, Sim3, Vector7, umeyama};

/// Errors of the geometry layer.
#[derive(Debug, thiserror::Error)]
pub enum GeomError {
    #[error("camera model {model} needs {expected} parameters, got {got}")]
    ParamCount { model: &'static str, expected: usize, got: usize },
    #[error("unknown camera model '{0}'")]
    UnknownModel(String),
    #[error("degenerate input: {0}")]
    Degenerate(String),
    #[error("image size mismatch: {0}")]
    Size(String),
}
