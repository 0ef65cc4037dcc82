//! The Mv-CG configuration: every weight, schedule and size, with the paper's values as defaults (Table 7).

use crate::MvcgError;
use serde::{Deserialize, Serialize};

/// Configuration of Mv-CG (docs/method.md section 7). Defaults are the paper's values where it gives one
/// (Table 7), otherwise the choices marked "[defined here]" in docs/method.md or in the field docs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MvcgConfig {
    /// Neighbourhood size N (paper: 10). Also the denominator of the confidence `votes / N`.
    pub num_neighbors: usize,
    /// Geometric neighbour selection: only views whose optical axes differ by less than this (degrees).
    pub max_axis_angle_deg: f64,
    /// Sparse-point neighbour selection: a view counts as a neighbour only with at least this many shared points.
    pub min_shared_points: usize,
    /// Keep a pixel with at least this many votes (paper: m_vote = 2, i.e. confidence > 0.2 at N = 10).
    pub m_vote: usize,
    /// Depth-consistency threshold `|d_j - z| / z` at the first step (paper: 5%) [defined here: 0.15]: the
    /// input poses of the robustness matrix (1 degree / 1% of the scene extent, e.g. 6 cm at 0.6 m from a
    /// tabletop) put most pixels outside the paper's 5% / 2 px, and a BA sampled among the few that agree is held
    /// near the input poses; the wider start with [`MvcgConfig::pose_only_intervals`] was the best of the schedules
    /// tried on the quick matrix (BENCHMARKS.md, History, Mv-CG).
    pub tau_depth_start: f64,
    /// Depth-consistency threshold at the end (paper: 1%).
    pub tau_depth_end: f64,
    /// Forward-backward reprojection threshold in pixels at the first step (paper: 2.0 px) [defined here: 8, see
    /// [`MvcgConfig::tau_depth_start`]].
    pub tau_reproj_start: f64,
    /// Forward-backward reprojection threshold at the end (paper: 1.0 px).
    pub tau_reproj_end: f64,
    /// The dense BA (L_geo) samples pixels kept at `max(tau_depth, ba_tau_depth)` (and the reprojection analogue)
    /// [defined here: 0.05, the coarse threshold]. Sampling the BA only among pixels that agree at the fine,
    /// annealed thresholds under the *current* poses biases the BA towards the current poses (the noise of the kept
    /// pixels compensates the pose error); the annealed thresholds still drive the filter and the vote term.
    pub ba_tau_depth: f64,
    /// Reprojection threshold (pixels) of the BA's sample mask, see [`MvcgConfig::ba_tau_depth`] [defined here: 2.0].
    pub ba_tau_reproj: f64,
    /// Weight of the confidence-weighted vote term (paper: 0.1).
    pub lambda_vote: f64,
    /// Weight of the field's photometric term (paper: 0.01). Units [defined here]: `L_nerf` is the mean over the
    /// coupled views of each view's mean per-pixel Huber loss (threshold [`MvcgConfig::nerf_huber`], i.e.
    /// `0.5 |rgb - target|^2` below it) of the RGB residual in [0, 1], so a colour error of 0.1 at every pixel
    /// contributes `lambda_nerf * 0.005`; `L_geo` is the mean per-correspondence Huber loss of the point-to-plane
    /// distance relative to depth (a 1% residual contributes `5e-5`). Both are means per residual, so their ratio
    /// does not depend on the number of views, pixels or correspondences.
    pub lambda_nerf: f64,
    /// Steps with poses fixed before pose refinement starts (paper: 500).
    pub warmup_steps: usize,
    /// The photometric term is added every this many steps after the warm-up, and votes are recomputed
    /// at this interval (paper: 100).
    pub coupling_interval: usize,
    /// Total number of optimisation steps (each one damped Gauss-Newton step) [defined here: 1000].
    pub total_steps: usize,
    /// Pixels sampled per view for the geometric and for the vote term, redrawn at every coupling interval
    /// [defined here: 1024; fewer samples leave a sampling noise of the solution comparable to the input pose
    /// error along the directions depth determines weakly].
    pub samples_per_view: usize,
    /// Huber threshold of the geometric residual (point-to-plane distance relative to depth) [defined here: 0.01].
    pub huber_geo: f64,
    /// Huber threshold of the vote residual (relative depth change) [defined here: 0.001, nearly L1: views whose
    /// depth needs no correction stay at the identity while a warped view's correction of a few percent is pulled
    /// back by a small constant force only; with 0.01 the vote term holds warped views' corrections near the
    /// identity and the BA moves their poses instead; the `test` and `cpu` presets use 0.01: on the pipeline's
    /// coarse stereo depth the nearly free corrections move the kept depth away from the truth].
    pub huber_vote: f64,
    /// A geometric correspondence is used only when its relative depth disagreement is below
    /// `gate_factor * tau_depth` (current annealed value) [defined here].
    pub gate_factor: f64,
    /// A geometric correspondence needs the four depth taps around its projection to agree within this relative
    /// tolerance (bilinear interpolation, never across depth edges) [defined here].
    pub geo_interp_tol: f64,
    /// A geometric correspondence needs its target pixel to be kept by the vote too (else any valid depth,
    /// gated and robust) [defined here].
    pub geo_target_kept: bool,
    /// The visibility test of the dense BA, per neighbouring pair [defined here]: a correspondence is used only when
    /// its relative depth disagreement `e = (z_proj - D'_j(q)) / D'_j(q)` lies within `geo_visibility_k` robust
    /// standard deviations (`1.4826 MAD` of the pair's `e`) of the pair's median or within a scheduled tolerance,
    /// whichever is wider, and never beyond [`MvcgConfig::gate_factor`]'s gate; 0 disables it. The scheduled
    /// tolerance is the gate until the poses are released, then narrows geometrically to
    /// [`MvcgConfig::geo_visibility_floor`] at the start of the last interval (a narrow test from the start keeps the
    /// poses where they are: the correspondences that would move them are the ones it rejects). [Default 0, off:
    /// with 3 and the 0.2% floor, exact depth started at the true poses drifts 8x less (ATE 0.0004 instead of 0.0030
    /// on the room, 24 views 96x72, schedule / 10), but from poses perturbed by 1 degree / 1% the same run ends at
    /// ATE 0.31x instead of 0.030x, and on stereo-like depth at 0.54x instead of 0.36x (BENCHMARKS.md, Mv-CG).] A point occluded in the neighbour, or projected across a
    /// depth edge, meets another surface there: with exact depth at the true poses such correspondences are the
    /// only residuals left and they bias the minimum (the fixed gate is 15% wide). The tolerance follows the pair's
    /// own disagreement, so it is wide while the poses are off and narrows as they converge.
    pub geo_visibility_k: f64,
    /// The visibility test's scheduled tolerance at the end (relative depth) [defined here: 0.002, above the f32 and
    /// interpolation error of exact depth].
    pub geo_visibility_floor: f64,
    /// The neighbour's depth at a correspondence is interpolated bilinearly in inverse depth: the inverse depth of a
    /// plane is affine in the pixel coordinates, so planes are interpolated exactly (depth itself is convex along a
    /// slanted plane, and its bilinear interpolation lies behind the surface) [defined here: false; measured on the
    /// room, 24 views 96x72, schedule / 10: exact depth ATE 0.041x with it, 0.030x without; stereo-like depth
    /// 0.332x with it, 0.361x without: no clear gain at this size, BENCHMARKS.md, Mv-CG].
    pub geo_interp_inverse: bool,
    /// Weight of a prior of the poses towards the initial poses, `pose_prior / V * sum_i (|c_i - c0_i|^2 / s^2 +
    /// |log(R_i R0_i^T)|^2)` with the camera centres c, the median depth s and rotations in radians
    /// [defined here: 0, off: it pulls towards the noisy
    /// input; the scale gauge and the gauge view fix the gauge. The `test` and `cpu` presets use 1.0: on the
    /// pipeline's coarse stereo depth, depth-only BA is nearly flat in the poses and lets them wander by degrees].
    pub pose_prior: f64,
    /// The pose prior's centre term is weighted by this factor over its rotation term [defined here: 1.0]. With
    /// SfM-like noise the centre offset relative to the depth is known better than the rotation (a 0.3-degree,
    /// 0.3% perturbation at a depth of 0.5: 0.0052 rad against about 0.0017), and the photometric term barely
    /// separates a small turn from a small sideways move (the image shift is nearly the same; only the parallax
    /// differs), so a prior that holds the centres harder puts the photometric correction into the rotations.
    pub pose_prior_centre_factor: f64,
    /// Weight of the scale gauge: the mean affine depth scale of the refinable views is held at 1 (depth-only BA
    /// cannot see a common scale of all depths and baselines; without it the scale drifts) [defined here].
    pub scale_gauge: f64,
    /// Reset the depth corrections to the identity when the poses are released after the warm-up: corrections
    /// fitted to the unrefined poses absorb the pose errors (on depth alone a small rotation is nearly a tilt of
    /// the depth, i.e. a grid ramp) and hold the poses there [defined here: true].
    pub reset_corrections_after_warmup: bool,
    /// The depth corrections are held (at identity after the reset of the warm-up's) for this many coupling
    /// intervals after the warm-up, and the poses alone are refined, before they are refined jointly
    /// [defined here: 2]. On depth alone a pose error and a per-view depth correction are nearly degenerate (a
    /// view's affine depth and grid trade against its distance and tilt to the surfaces it sees, and the vote
    /// term, nearly L1, holds a correction only weakly); refined jointly from the input poses the corrections
    /// absorb part of the pose error and the poses wander along that valley: on the matrix's tabletop with exact
    /// depth they ended at 2.6x the input's rotation error, one view's correction at scale 1.31 and offset
    /// -0.80 m. With the poses first they converge (ATE 0.017x).
    pub pose_only_intervals: usize,
    /// The thresholds are held at their start values during the warm-up and annealed over the free steps only
    /// (from the end of the warm-up to the last interval), so that the poses are released into the wide first
    /// vote [defined here: true]. Annealed over the whole run, the warm-up (poses fixed) narrows the vote before a
    /// pose has moved: at the matrix's schedule / 10 the poses were released at 7.2% / 4.1 px, and with input poses
    /// 3 degrees / 3% off the BA was sampled among the few pixels that agree by chance (room, 24 views 96x72, exact
    /// depth: ATE 0.659x, released at the start thresholds 0.012x; BENCHMARKS.md, History, Mv-CG). The `cpu` and
    /// `test` presets keep the old schedule (their figures were taken with it).
    pub anneal_after_warmup: bool,
    /// At the end of the warm-up the corrections are reset (see [`MvcgConfig::reset_corrections_after_warmup`])
    /// before that step's vote, so that the first free interval's masks and normals are those of the depth it
    /// optimises [defined here: true; `false`, the old order, voted with the warm-up's corrections and reset them
    /// after, and is what the `cpu` and `test` presets keep].
    pub revote_after_reset: bool,
    /// At every vote after the warm-up, the poses and corrections of the ending interval are kept only when they
    /// keep at least as many pixels (multi-view consistency at the current thresholds) as the state at the start
    /// of the interval; else the interval is reverted (logged as `interval_reverted`). Depth-only BA on poor depth
    /// (e.g. the coarse stereo depth of the 64x48 CI case) is nearly flat in the poses and would otherwise let them wander by
    /// degrees; the vote is the method's own, ground-truth-free measure of consistency [defined here: true].
    pub revert_inconsistent_intervals: bool,
    /// At the end of the run the refined state is compared with the input (input poses, identity corrections) by the
    /// same measure as the interval check, at the end thresholds: when the input keeps more than
    /// [`MvcgConfig::revert_margin`] more of the valid pixels, the input poses are returned (logged, and
    /// [`crate::MvcgOutput::reverted_to_input`]) [defined here: true]. The interval checks compare each interval
    /// with its own start, so a run of intervals each within the margin could still end below the input. The
    /// measure is the method's ground-truth-free consistency, not the pose error: a run can end more consistent
    /// and still farther from the true poses. The `cpu` and `test` presets keep it off (their figures were taken
    /// without it).
    pub revert_to_input: bool,
    /// An interval is reverted only when its start state keeps more than this fraction of the valid pixels above
    /// the current state (converged poses fluctuate by a few tenths of a percent) [defined here: 0.005].
    pub revert_margin: f64,
    /// Columns of the bilinear depth-correction control grid (0 disables the grid; else >= 2) [defined here: 4].
    pub grid_w: usize,
    /// Rows of the bilinear depth-correction control grid (0 disables the grid; else >= 2) [defined here: 3].
    pub grid_h: usize,
    /// Weight of the ridge prior on the grid values (keeps the grid and the affine scale apart) [defined here].
    pub grid_reg: f64,
    /// Half window (pixels) of the box smoothing of depth before the normals are computed [defined here].
    pub normal_radius: usize,
    /// A normal needs at least this fraction of kept pixels in its smoothing window [defined here].
    pub normal_min_fraction: f64,
    /// Trust region: largest rotation update of a view per step (degrees) [defined here: 2, above the input noise,
    /// so that a Gauss-Newton step is not truncated].
    pub max_step_rot_deg: f64,
    /// Trust region: largest camera-centre update per step, relative to the median depth [defined here].
    pub max_step_trans_rel: f64,
    /// Initial Levenberg-Marquardt damping (relative to the diagonal) [defined here: 1e-3].
    pub lm_lambda_init: f64,
    /// Smallest Levenberg-Marquardt damping [defined here: 0, plain Gauss-Newton once steps are accepted; a floor
    /// such as 0.05 turns the weakly determined directions into a slow first-order descent].
    pub lm_lambda_min: f64,
    /// The damping is reset to [`MvcgConfig::lm_lambda_init`] when the poses are released and when the corrections
    /// are released after [`MvcgConfig::pose_only_intervals`] [defined here: false, the damping carried over].
    pub lm_reset_at_release: bool,
    /// A step that the trust region ([`MvcgConfig::max_step_rot_deg`], [`MvcgConfig::max_step_trans_rel`]) would
    /// cap is re-solved with a tenfold damping (at least [`MvcgConfig::lm_lambda_init`]) up to three times before the
    /// capped step is tried, and an accepted capped step does not lower the damping [defined here: false, the
    /// capped Gauss-Newton step is tried and the damping lowered when it is accepted. Measured at schedule / 10 with
    /// exact depth and 3 degrees / 3% (18 Dec, loaded): room 24 views 96x72 seed 3 ATE 0.846x -> 0.012x, but the
    /// tabletop's seeds 1-3 0.582x / 0.572x / 0.317x -> 0.640x / 0.606x / 0.852x; not adopted].
    pub lm_cap_raises_damping: bool,
    /// Pixels per view sampled for the photometric term [defined here].
    pub nerf_pixels_per_view: usize,
    /// Huber threshold of the photometric residual (norm of the RGB error, RGB in [0, 1]) [defined here: 0.1]:
    /// pixels the field does not explain (specularities, floaters, occlusions) pull with a bounded force.
    pub nerf_huber: f64,
    /// The photometric pixels are drawn among the pixels whose image gradient magnitude (of the real image's
    /// luminance) is at or above this quantile of the view's; 0 draws from all interior pixels [defined here: 0].
    /// The pose signal of a photometric residual is the image gradient, but the steepest pixels also have the
    /// least linear colour. With the exact ray tracer as the renderer all pixels did better than the upper half;
    /// on the cpu demo's field the upper half did slightly better, so the `cpu` and `test` presets keep 0.5
    /// (BENCHMARKS.md, History, Mv-CG).
    pub nerf_edge_quantile: f64,
    /// A photometric pixel is used only where the field's accumulated opacity is at least this [defined here:
    /// 0.5]: where the field is empty its colour is the background's and carries no pose information.
    pub nerf_min_acc: f64,
    /// The photometric term is linearised (rendered, with per-pixel pose Jacobians) at each coupling step, every
    /// `coupling_interval` steps after the warm-up, and its Gauss-Newton quadratic model
    /// `L0 + g.e + 0.5 e'He` in the pose offset `e = log(T T_c^-1)` from the coupling pose `T_c` stays in the loss
    /// until the next coupling [defined here: false, the paper's "coupled every 100 steps": the term acts at the
    /// coupling step only, and the depth-only steps of the interval undo it wherever the depth determines the
    /// pose]. The `test` and `cpu` presets hold it: there the depth does not determine the poses (see
    /// [`MvcgConfig::nerf_geo_guard`]) and the photometric term is the only pose signal.
    pub nerf_hold_linearisation: bool,
    /// The first coupling is at the start of this free interval (0: at the end of the warm-up) [defined here: 1]:
    /// at the end of the warm-up the poses still carry the full input error (e.g. 1 degree, several pixels), far
    /// outside the basin of a per-pixel photometric linearisation on textured images; after one depth-only interval
    /// the photometric term starts near it.
    pub nerf_first_coupling: usize,
    /// The geometric guard: while the photometric term is active, a step is accepted only when it does not raise
    /// the loss without the photometric term (depth cost on the step's samples, pose prior, scale gauge: the
    /// depth-only path's own acceptance test) as well as lowering the total loss [defined here: true]. A field fitted to perturbed poses has absorbed part of their error and its photometric
    /// optimum is biased towards them; with the guard the photometric term only chooses among the steps that the
    /// depth consistency accepts. Off where the depth carries no pose information of its own: in the pipeline
    /// the R1 depth is stereo on pairs rendered by the same field at the input poses, so the depth cost is
    /// lowest at the input poses (the `test` and `cpu` presets turn it off).
    pub nerf_geo_guard: bool,
    /// Per-view weight of the photometric term by how well the field explains the view [defined here: true]:
    /// `w_i = min(1, median_j L_j / L_i)` with `L_i` the view's photometric loss at the coupling step. A view whose
    /// photometric residual is far above the others' (the field did not fit it, or it is far from the pose that
    /// the field's consistency prefers) is pulled with less weight, since its linearisation is least reliable.
    pub nerf_view_weighting: bool,
    /// The input-pose test [defined here: true]: at each coupling, every view that has moved from its input pose
    /// is rendered at both poses (the same pixels); when the median over those views (at least 3) of the ratio
    /// of the mean Huber photometric loss at the input pose to that at the current pose is below
    /// [`MvcgConfig::nerf_input_pose_ratio`], the field is judged to have fitted the input poses and the
    /// photometric term is switched off for the rest of the run (logged, and said in the output's note). A field
    /// trained on the input poses may fit each view at its own input pose; its pull then only undoes the depth's
    /// correction. A field trained on the perturbed poses of the synthetic room gives median ratios well below 1
    /// (its term alone returns every view to its input pose); unbiased renderers (the exact ray tracer, the cpu
    /// demo's coarse field, a consensus of the views) give ratios around or above 1 (BENCHMARKS.md, History,
    /// Mv-CG). A single view cannot tell the
    /// cases apart (an unbiased renderer also prefers the input pose of a view the depth made worse), so the
    /// decision is taken over all views.
    pub nerf_input_pose_test: bool,
    /// Median loss ratio (input pose / current pose) below which the input-pose test switches the photometric
    /// term off [defined here: 0.75, between the two measured cases above].
    pub nerf_input_pose_ratio: f64,
    /// The view whose pose is held fixed as the gauge; `None`: the refinable view with the most neighbour links.
    pub gauge_view: Option<usize>,
    /// Seed of the pixel sampling.
    pub seed: u64,
}

impl Default for MvcgConfig {
    fn default() -> Self {
        Self {
            num_neighbors: 10,
            max_axis_angle_deg: 60.0,
            min_shared_points: 1,
            m_vote: 2,
            tau_depth_start: 0.15,
            tau_depth_end: 0.01,
            tau_reproj_start: 8.0,
            tau_reproj_end: 1.0,
            ba_tau_depth: 0.05,
            ba_tau_reproj: 2.0,
            lambda_vote: 0.1,
            lambda_nerf: 0.01,
            warmup_steps: 500,
            coupling_interval: 100,
            total_steps: 1000,
            samples_per_view: 1024,
            huber_geo: 0.01,
            huber_vote: 0.001,
            gate_factor: 3.0,
            geo_interp_tol: 0.1,
            geo_target_kept: true,
            geo_visibility_k: 0.0,
            geo_visibility_floor: 0.002,
            geo_interp_inverse: false,
            pose_prior: 0.0,
            pose_prior_centre_factor: 1.0,
            scale_gauge: 1.0,
            reset_corrections_after_warmup: true,
            pose_only_intervals: 2,
            anneal_after_warmup: true,
            revote_after_reset: true,
            revert_inconsistent_intervals: true,
            revert_margin: 0.005,
            revert_to_input: true,
            grid_w: 4,
            grid_h: 3,
            grid_reg: 1e-3,
            normal_radius: 3,
            normal_min_fraction: 0.2,
            max_step_rot_deg: 2.0,
            max_step_trans_rel: 0.05,
            lm_lambda_init: 1e-3,
            lm_lambda_min: 0.0,
            lm_reset_at_release: false,
            lm_cap_raises_damping: false,
            nerf_pixels_per_view: 256,
            nerf_huber: 0.1,
            nerf_edge_quantile: 0.0,
            nerf_min_acc: 0.5,
            nerf_hold_linearisation: false,
            nerf_first_coupling: 1,
            nerf_geo_guard: true,
            nerf_view_weighting: true,
            nerf_input_pose_test: true,
            nerf_input_pose_ratio: 0.75,
            gauge_view: None,
            seed: 0,
        }
    }
}

impl MvcgConfig {
    /// A reduced schedule for tests and small scenes: the same algorithm with fewer steps
    /// (warm-up, interval and total scaled by `1/factor`).
    pub fn scaled_schedule(mut self, factor: usize) -> Self {
        let f = factor.max(1);
        self.warmup_steps = (self.warmup_steps / f).max(1);
        self.coupling_interval = (self.coupling_interval / f).max(1);
        self.total_steps = (self.total_steps / f).max(self.warmup_steps + self.coupling_interval);
        self
    }

    /// Checks the values; the error names the offending field.
    pub fn validate(&self) -> Result<(), MvcgError> {
        let bad = |m: String| Err(MvcgError::Config(m));
        if self.num_neighbors == 0 {
            return bad("num_neighbors must be >= 1".into());
        }
        if self.m_vote == 0 || self.m_vote > self.num_neighbors {
            return bad(format!("m_vote must be in 1..={} (num_neighbors), got {}", self.num_neighbors, self.m_vote));
        }
        for (name, v) in [
            ("tau_depth_start", self.tau_depth_start),
            ("tau_depth_end", self.tau_depth_end),
            ("tau_reproj_start", self.tau_reproj_start),
            ("tau_reproj_end", self.tau_reproj_end),
            ("ba_tau_depth", self.ba_tau_depth),
            ("ba_tau_reproj", self.ba_tau_reproj),
            ("huber_geo", self.huber_geo),
            ("huber_vote", self.huber_vote),
            ("gate_factor", self.gate_factor),
            ("geo_visibility_floor", self.geo_visibility_floor),
            ("max_axis_angle_deg", self.max_axis_angle_deg),
            ("normal_min_fraction", self.normal_min_fraction),
            ("geo_interp_tol", self.geo_interp_tol),
            ("max_step_rot_deg", self.max_step_rot_deg),
            ("max_step_trans_rel", self.max_step_trans_rel),
            ("nerf_huber", self.nerf_huber),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} must be finite and > 0, got {v}"));
            }
        }
        for (name, v) in [
            ("lambda_vote", self.lambda_vote),
            ("geo_visibility_k", self.geo_visibility_k),
            ("lambda_nerf", self.lambda_nerf),
            ("grid_reg", self.grid_reg),
            ("pose_prior", self.pose_prior),
            ("pose_prior_centre_factor", self.pose_prior_centre_factor),
            ("scale_gauge", self.scale_gauge),
            ("revert_margin", self.revert_margin),
            ("nerf_input_pose_ratio", self.nerf_input_pose_ratio),
            ("lm_lambda_init", self.lm_lambda_init),
            ("lm_lambda_min", self.lm_lambda_min),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} must be finite and >= 0, got {v}"));
            }
        }
        if (self.grid_w == 0) != (self.grid_h == 0) || self.grid_w == 1 || self.grid_h == 1 {
            return bad(format!("grid must be 0x0 (off) or at least 2x2, got {}x{}", self.grid_w, self.grid_h));
        }
        if self.coupling_interval == 0 || self.total_steps == 0 {
            return bad("coupling_interval and total_steps must be >= 1".into());
        }
        for (name, v) in [("nerf_edge_quantile", self.nerf_edge_quantile), ("nerf_min_acc", self.nerf_min_acc)] {
            if !(0.0..1.0).contains(&v) {
                return bad(format!("{name} must be in [0, 1), got {v}"));
            }
        }
        if self.lambda_nerf > 0.0 && self.nerf_pixels_per_view == 0 {
            return bad("nerf_pixels_per_view must be >= 1 when lambda_nerf > 0".into());
        }
        if self.samples_per_view == 0 {
            return bad("samples_per_view must be >= 1".into());
        }
        Ok(())
    }

    /// The annealed thresholds `(tau_depth, tau_reproj)` at `step`: linear from start to end over the run up to the
    /// start of the last interval, or, with [`MvcgConfig::anneal_after_warmup`], held at the start during the
    /// warm-up and linear from its end to the start of the last interval.
    pub fn thresholds_at(&self, step: usize) -> (f64, f64) {
        let last = self.total_steps.saturating_sub(self.coupling_interval).max(1);
        let first = if self.anneal_after_warmup { self.warmup_steps.min(last - 1) } else { 0 };
        let f = (step.saturating_sub(first) as f64 / (last - first) as f64).clamp(0.0, 1.0);
        (
            self.tau_depth_start + (self.tau_depth_end - self.tau_depth_start) * f,
            self.tau_reproj_start + (self.tau_reproj_end - self.tau_reproj_start) * f,
        )
    }
}

/// The thresholds of a multi-view confidence vote at fixed thresholds ([`crate::confidence()`]) and its `min_votes`
/// rule ([`crate::min_votes_mask`]) **[defined here]**. The defaults are the pipeline's for the final stereo depth
/// (its `[final_confidence]` table): the depth of a 2-core run is a few pixels of disparity at the far surfaces, its
/// noise a few percent, which Mv-CG's final thresholds (1%, 1 px) would mostly reject.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VoteThresholds {
    /// Relative depth test of a vote.
    pub tau_depth: f64,
    /// Forward-backward reprojection test of a vote (pixels).
    pub tau_reproj: f64,
    /// A pixel is kept (e.g. fused into the mesh) with at least this many votes.
    pub min_votes: u32,
}

impl Default for VoteThresholds {
    fn default() -> Self {
        Self { tau_depth: 0.05, tau_reproj: 2.0, min_votes: 2 }
    }
}

impl VoteThresholds {
    /// The confidence (`votes / num_neighbors`) at and above which a pixel has at least `min_votes` votes.
    pub fn min_confidence(&self, num_neighbors: usize) -> f32 {
        self.min_votes as f32 / num_neighbors.max(1) as f32 - 1e-4
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// With `anneal_after_warmup` the thresholds stay at the start through the warm-up and reach the end at the
    /// last interval; without it they anneal from step 0.
    #[test]
    fn thresholds_anneal_over_the_free_steps() {
        let cfg = MvcgConfig::default().scaled_schedule(10); // warm-up 50, interval 10, 100 steps
        let start = (cfg.tau_depth_start, cfg.tau_reproj_start);
        let end = (cfg.tau_depth_end, cfg.tau_reproj_end);
        let at = |c: &MvcgConfig, step: usize, f: f64| {
            let (d, r) = c.thresholds_at(step);
            let want = (start.0 + (end.0 - start.0) * f, start.1 + (end.1 - start.1) * f);
            assert!((d - want.0).abs() < 1e-12 && (r - want.1).abs() < 1e-12, "step {step}: {:?} vs {want:?}", (d, r));
        };
        at(&cfg, 0, 0.0);
        at(&cfg, 50, 0.0); // held through the warm-up
        at(&cfg, 70, 0.5);
        at(&cfg, 90, 1.0);
        at(&cfg, 99, 1.0);
        let old = MvcgConfig { anneal_after_warmup: false, ..cfg.clone() };
        at(&old, 0, 0.0);
        at(&old, 50, 50.0 / 90.0);
        at(&old, 90, 1.0);
        // a warm-up as long as the run: the end at the last interval, no division by zero
        let long = MvcgConfig { warmup_steps: 1000, ..cfg };
        at(&long, 99, 1.0);
    }
}
