//! nevstereo-gaussians: 3D Gaussian Splatting (Kerbl et al. 2023) with gsplat's defaults where the paper is
//! silent. CPU kernels with rayon, in f64, are the reference implementation.
//!
//! The forward pass: [`project`] (EWA projection with the 0.3-pixel low-pass, 3-sigma radius, SH colour),
//! [`raster`] (16x16 tile binning, per-tile depth sort, front-to-back blending with early termination).
//! Hand-written backward passes of every step live in [`backward`] and [`sh`]; [`loss`] is L1 + D-SSIM with
//! its backward; [`train`] is the optimisation (Adam in [`adam`], densification in [`densify`]); [`ply`] reads
//! and writes the standard 3DGS PLY. [`renderer`] is the `ViewRenderer` of trained Gaussians (pixel renders and
//! the colour's pose Jacobian in [`pose`]); [`depth_loss`] is the refined backbone's depth guidance.

// index loops over small fixed-size arrays read as the formulas they implement
#![allow(clippy::needless_range_loop)]

pub mod adam;
pub mod backward;
pub mod data;
pub mod densify;
pub mod depth_loss;
pub mod init;
pub mod loss;
pub mod model;
pub mod ply;
pub mod pose;
pub mod project;
pub mod raster;
pub mod render;
pub mod renderer;
pub mod sh;
pub mod train;

pub use model::Gaussians;
pub use render::{Rendered, render};
pub use renderer::GsRenderer;

/// Errors of the Gaussian splatting crate.
#[derive(Debug, thiserror::Error)]
pub enum GsError {
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Io(#[from] nevstereo_io::IoError),
    #[error("{path}: {msg}")]
    File { path: std::path::PathBuf, msg: String },
}

/// Result of this crate.
pub type Result<T> = std::result::Result<T, GsError>;
