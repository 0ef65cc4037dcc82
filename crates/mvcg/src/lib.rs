//! nevstereo-mvcg: multi-view confidence-guided pose and depth optimisation (Mv-CG, docs/method.md section 7).
//!
//! Given per-view stereo depth maps and initial poses, Mv-CG
//! 1. selects N neighbours per view (`neighbours`),
//! 2. votes per pixel across the neighbours (depth test + forward-backward reprojection test, `vote`),
//!    giving confidence maps `votes / N` and keeping pixels with `votes >= m_vote`,
//! 3. jointly optimises per-view pose increments (one view per connected component fixed as the gauge) and
//!    per-view depth corrections (affine + coarse bilinear grid, [`correction`]) with a dense bundle adjustment
//!    on the depth maps ([`geo`]), the confidence-weighted vote term, and (optionally) the radiance field's
//!    photometric term (Gauss-Newton, through [`nevstereo_geom::ViewRenderer::photometric_pose_jacobians`],
//!    [`optimize`]).
//!
//! Thresholds anneal coarse to fine and votes are recomputed at every coupling interval.
//! The test and benchmark cases on `nevstereo_synth`'s exact-GT room are `nevstereo_bench::fixtures`.
//!
//! Stage-level API: [`run`] (the optimisation), [`write_outputs`] (the one writer of its results, a data set, with
//! the run's [`notes`]), [`confidence()`] (the multi-view confidence of depth maps with given poses at fixed
//! [`VoteThresholds`]) with [`min_votes_mask`] / [`keep_min_votes`] (its `min_votes` rule).

mod confidence;
pub mod config;
pub mod correction;
pub mod geo;
pub mod metrics;
mod neighbours;
pub mod optimize;
pub mod output;
mod vote;

pub use confidence::{confidence, keep_min_votes, min_votes_mask};
pub use config::{MvcgConfig, VoteThresholds};
pub use correction::DepthCorrection;
pub use neighbours::NeighbourSource;
pub use optimize::{MvcgOutput, StepLog, ViewReport, run};
pub use output::{notes, write_outputs};
pub use vote::VoteView;

use nevstereo_geom::{DepthMap, Image, Pinhole, Pose};

/// One input view.
#[derive(Clone, Debug)]
pub struct ViewInput {
    /// Frame name (its stem names the per-view outputs).
    pub name: String,
    /// Pinhole intrinsics at the size of the depth map.
    pub camera: Pinhole,
    /// Initial camera-to-world pose (e.g. from SfM).
    pub pose: Pose,
    /// Stereo depth in metres (invalid = not finite or <= 0).
    pub depth: DepthMap,
    /// The real image (RGB in [0, 1], same size as the depth), needed for the photometric term only.
    pub image: Option<Image<f32>>,
}

/// Errors of Mv-CG.
#[derive(Debug, thiserror::Error)]
pub enum MvcgError {
    /// A configuration value is out of range.
    #[error("invalid Mv-CG configuration: {0}")]
    Config(String),
    /// The input is unusable (names the view and the problem).
    #[error("invalid Mv-CG input: {0}")]
    Input(String),
    /// The renderer failed.
    #[error("renderer failed for view {view}: {msg}")]
    Renderer {
        /// View name.
        view: String,
        /// Renderer message.
        msg: String,
    },
}
