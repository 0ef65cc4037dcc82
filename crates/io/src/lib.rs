//! nevstereo-io: the [`Scene`] model, data-set readers and writers, images, depth maps and PLY.
//!
//! Conversions between nevstereo's convention (OpenCV axes, camera-to-world, see `nevstereo-geom`)
//! and COLMAP (world-to-camera) or OpenGL-axis formats (nerfstudio, Blender) live here and nowhere else.

pub mod atomic;
pub mod colmap;
pub mod detect;
pub mod formats;
pub mod image_io;
mod jpeg_check;
pub mod mesh;
pub mod open3d;
pub mod photo;
pub mod ply;
pub mod scene;
pub mod shared;
pub mod transforms;

pub use atomic::{write_atomic, write_atomic_with};
pub use detect::{SceneReport, load_depth_gt, load_rgb, read_scene, read_scene_report};
pub use mesh::{Mesh, PointCloud};
pub use scene::{CameraId, DepthRef, Frame, Scene, SparsePoint, SparsePoints, Split};

use std::path::PathBuf;

/// Errors of the I/O layer; every variant names the file it concerns.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// The OS error is part of the message and deliberately not a `#[source]`: an error chain (`{:#}`) would
    /// print it twice.
    #[error("{path}: {err}")]
    Io { path: PathBuf, err: std::io::Error },
    #[error("{path}: {msg}")]
    Format { path: PathBuf, msg: String },
    #[error("{path}: unexpected end of file while reading {what}")]
    Truncated { path: PathBuf, what: String },
    #[error("{path}: cannot decode image: {msg}")]
    Decode { path: PathBuf, msg: String },
    #[error("{path}: size {got_w}x{got_h} does not match the expected {want_w}x{want_h}")]
    Size { path: PathBuf, got_w: u32, got_h: u32, want_w: u32, want_h: u32 },
    #[error("{path}: no known data-set format detected ({msg})")]
    UnknownFormat { path: PathBuf, msg: String },
    #[error(transparent)]
    Geom(#[from] nevstereo_geom::GeomError),
}

impl IoError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        IoError::Io { path: path.into(), err: source }
    }
    pub fn format(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        IoError::Format { path: path.into(), msg: msg.into() }
    }
}

pub type Result<T, E = IoError> = std::result::Result<T, E>;
