//! nevstereo-fusion: depth fusion (docs/method.md sections 8 and 10).
//!
//! - [`tsdf`]: a sparse, voxel-hashed TSDF volume made of 8^3 blocks (Eq. 19), integration of depth maps;
//! - [`raycast`]: depth, normals and validity of the zero crossing seen from any camera (Eq. 20);
//! - [`mesh`]: marching cubes over the sparse volume (no cracks, no duplicate vertices), fused point clouds;
//! - [`dense_mc`]: marching cubes on a dense grid (the scikit-image comparison);
//! - [`align`]: robust per-frame affine alignment of a dense depth map to the ray-cast depth (Eq. 21);
//! - [`complete`]: supervisory depth and standard deviation (Eqs. 22-23).

pub mod align;
pub mod complete;
pub mod dense_mc;
pub mod empty;
mod hash;
pub mod mc_table;
pub mod mesh;
pub mod points;
pub mod raycast;
pub mod tsdf;

pub use align::{AffineAlignment, AlignConfig, align_affine};
pub use complete::{Completion, CompletionConfig, CompletionView, DepthSource, complete_depth, complete_views};
pub use dense_mc::{DenseGrid, marching_cubes_dense};
pub use empty::empty_mesh_reason;
pub use mesh::{MeshConfig, extract_mesh, extract_points};
pub use points::{DepthPointsStats, depth_points};
pub use raycast::{RaycastConfig, RaycastResult};
pub use tsdf::{DepthFrame, IntegrateStats, MemoryEstimate, TsdfConfig, TsdfVolume};

/// Errors of the fusion stage.
#[derive(Debug, thiserror::Error)]
pub enum FusionError {
    /// A depth map whose size differs from its camera's.
    #[error("depth map is {got_w}x{got_h} but the camera is {want_w}x{want_h}")]
    DepthSize { got_w: u32, got_h: u32, want_w: u32, want_h: u32 },
    /// A colour image whose size or channel count does not fit the depth map.
    #[error("colour image is {got_w}x{got_h}x{got_c} but the depth map needs {want_w}x{want_h}x3")]
    ColorSize { got_w: u32, got_h: u32, got_c: u32, want_w: u32, want_h: u32 },
    /// A configuration value out of range.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// The volume would exceed its memory limit; nothing was allocated for the refused frame.
    #[error(
        "the TSDF volume would need at least {blocks} blocks = {:.2} GiB at voxel size {voxel_size} m, over the limit of {:.2} GiB; use a larger voxel size or raise memory_limit_bytes",
        *needed_bytes as f64 / (1u64 << 30) as f64, *limit_bytes as f64 / (1u64 << 30) as f64
    )]
    Memory { blocks: u64, needed_bytes: u64, limit_bytes: u64, voxel_size: f64 },
    /// Robust alignment refused (too few overlapping pixels, degenerate depth, too few inliers).
    #[error("affine alignment refused: {0}")]
    Align(String),
    /// Two inputs that must have the same size do not.
    #[error("size mismatch: {0}")]
    Size(String),
}

/// Result type of this crate.
pub type Result<T, E = FusionError> = std::result::Result<T, E>;
