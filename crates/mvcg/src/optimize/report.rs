//! What [`run`](super::run) returns: the per-step log, the per-view reports and the output.

use crate::correction::DepthCorrection;
use crate::neighbours::NeighbourSource;
use nevstereo_geom::{ConfidenceMap, DepthMap, Pose};
use serde::{Deserialize, Serialize};

/// One line of the optimisation log.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepLog {
    /// Step index (0-based).
    pub step: usize,
    /// Whether the poses were free at this step (after the warm-up).
    pub poses_free: bool,
    /// Whether the photometric term was coupled in at this step.
    pub coupled: bool,
    /// Whether votes were recomputed before this step.
    pub revoted: bool,
    /// Whether the poses and corrections of the interval that ended before this step were reverted because they
    /// kept fewer pixels than the interval's start (see [`crate::MvcgConfig::revert_inconsistent_intervals`]).
    #[serde(default)]
    pub interval_reverted: bool,
    /// Kept fraction of the ended interval's start state at this step's thresholds (compared with
    /// `kept_fraction_checked`, the ended interval's own), when the check ran.
    #[serde(default)]
    pub kept_fraction_interval_start: Option<f64>,
    /// Kept fraction of the ended interval's final state at this step's thresholds, when the check ran.
    #[serde(default)]
    pub kept_fraction_checked: Option<f64>,
    /// Geometric loss (mean Huber) at the start of the step.
    pub loss_geo: f64,
    /// Vote loss (mean confidence-weighted Huber) at the start of the step.
    pub loss_vote: f64,
    /// Photometric loss (weighted mean over the coupled views of the held quadratic models), when active.
    pub loss_nerf: Option<f64>,
    /// Photometric pixels used (over all views) at a coupling step, when relinearised at this step.
    #[serde(default)]
    pub nerf_pixels: Option<usize>,
    /// At a coupling step: moved views that the field explains at least as well at their input pose as at the
    /// current one (loss ratio <= 1; see [`crate::MvcgConfig::nerf_input_pose_test`]).
    #[serde(default)]
    pub nerf_views_input_preferred: Option<usize>,
    /// At a coupling step: median over the moved views of the photometric loss ratio input pose / current pose
    /// (see [`crate::MvcgConfig::nerf_input_pose_test`]).
    #[serde(default)]
    pub nerf_input_loss_ratio: Option<f64>,
    /// Candidates of this step rejected by the geometric guard ([`crate::MvcgConfig::nerf_geo_guard`]).
    #[serde(default)]
    pub guard_rejections: usize,
    /// Total loss at the start of the step.
    pub loss: f64,
    /// Total loss of the candidate (same samples).
    pub loss_candidate: f64,
    /// Whether the step was accepted.
    pub accepted: bool,
    /// Damping after the step.
    pub lm_lambda: f64,
    /// Geometric correspondences used.
    pub num_geo: usize,
    /// Kept pixels / valid pixels after the latest vote.
    pub kept_fraction: f64,
    /// Current depth threshold.
    pub tau_depth: f64,
    /// Current reprojection threshold (pixels).
    pub tau_reproj: f64,
    /// Largest rotation update of a view at this step (degrees).
    pub max_rot_update_deg: f64,
    /// Largest camera-centre update of a view at this step (scene units).
    pub max_trans_update: f64,
    /// Mean rotation update over the free views (degrees).
    pub mean_rot_update_deg: f64,
    /// Mean camera-centre update over the free views.
    pub mean_trans_update: f64,
    /// Wall time of the step in milliseconds (voting included when revoted).
    pub ms: f64,
}

/// Per-view outcome.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ViewReport {
    /// Frame name.
    pub name: String,
    /// Valid input depth pixels.
    pub valid_pixels: usize,
    /// Input depth pixels that were NaN or infinite (treated as invalid).
    pub nonfinite_pixels: usize,
    /// Neighbour indices.
    pub neighbours: Vec<usize>,
    /// How the neighbours were chosen.
    pub neighbour_source: NeighbourSource,
    /// Whether pose and depth correction were optimised.
    pub refined: bool,
    /// Whether this view held the gauge (pose fixed).
    pub gauge: bool,
    /// Pixels kept by the final vote.
    pub kept_pixels: usize,
    /// Kept / valid.
    pub kept_fraction: f64,
    /// Problems: `no_valid_depth`, `no_neighbour`, `nonfinite_depth`.
    pub flags: Vec<String>,
    /// The final depth correction.
    pub correction: DepthCorrection,
    /// Rotation between initial and refined pose (degrees).
    pub rotation_change_deg: f64,
    /// Distance between initial and refined camera centre.
    pub translation_change: f64,
}

/// Result of [`run`](super::run).
#[derive(Clone, Debug)]
pub struct MvcgOutput {
    /// Refined camera-to-world poses T*.
    pub poses: Vec<Pose>,
    /// Filtered, corrected depth maps D^st (0 where rejected).
    pub depth: Vec<DepthMap>,
    /// Confidence maps `votes / N`.
    pub confidence: Vec<ConfidenceMap>,
    /// Per-view reports.
    pub views: Vec<ViewReport>,
    /// One entry per step.
    pub log: Vec<StepLog>,
    /// Whether the photometric term was active.
    pub photometric: bool,
    /// Why the photometric term is on or off.
    pub photometric_note: String,
    /// Kept / valid pixels over all views after the final vote.
    pub kept_fraction: f64,
    /// Total wall time (seconds).
    pub seconds: f64,
    /// Mean wall time of an optimisation step (seconds, voting included).
    pub seconds_per_step: f64,
    /// Intervals (after the warm-up) whose pose and correction updates were reverted as less consistent.
    pub reverted_intervals: usize,
    /// Whether the run returned the input poses (and identity corrections) because they kept more pixels at the
    /// end thresholds than the refined state ([`crate::MvcgConfig::revert_to_input`]).
    pub reverted_to_input: bool,
}
