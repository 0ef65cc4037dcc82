//! The Mv-CG loop: voting, then damped Gauss-Newton (Levenberg-Marquardt) steps on
//! `L = L_geo + lambda_vote L_vote + lambda_nerf L_nerf (+ a small ridge on the grid)`, with the annealed
//! thresholds, votes recomputed at every coupling interval and the photometric term coupled in every
//! `coupling_interval` steps after the warm-up.

use crate::config::MvcgConfig;
use crate::correction::DepthCorrection;
use crate::geo::{GeoCorr, SparseRow, ViewState, VoteSample, block_size, geo_linearise, geo_residual, huber};
use crate::neighbours::{NeighbourSource, select_neighbours};
use crate::vote::{VoteView, confidence_map, sample_depth_bilinear, vote_all};
use crate::{MvcgError, ViewInput};
use nalgebra::{DMatrix, DVector, Matrix6, Vector6};
use nevstereo_geom::{ConfidenceMap, DepthMap, Pinhole, Pose, Vector3, ViewRenderer};
use nevstereo_io::SparsePoints;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::time::Instant;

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
    /// kept fewer pixels than the interval's start (see [`MvcgConfig::revert_inconsistent_intervals`]).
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
    /// current one (loss ratio <= 1; see [`MvcgConfig::nerf_input_pose_test`]).
    #[serde(default)]
    pub nerf_views_input_preferred: Option<usize>,
    /// At a coupling step: median over the moved views of the photometric loss ratio input pose / current pose
    /// (see [`MvcgConfig::nerf_input_pose_test`]).
    #[serde(default)]
    pub nerf_input_loss_ratio: Option<f64>,
    /// Candidates of this step rejected by the geometric guard ([`MvcgConfig::nerf_geo_guard`]).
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

/// Result of [`run`].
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
}

struct VoteState {
    votes: Vec<Vec<u8>>,
    kept: Vec<Vec<u32>>,
    mask: Vec<Vec<bool>>,
    /// Pixels the dense BA samples (kept at the BA thresholds, see [`MvcgConfig::ba_tau_depth`]).
    ba_kept: Vec<Vec<u32>>,
    ba_mask: Vec<Vec<bool>>,
    normals: Vec<Vec<[f32; 3]>>,
    kept_fraction: f64,
}

struct Problem<'a> {
    cams: Vec<Pinhole>,
    raw: Vec<DepthMap>,
    nbrs: Vec<Vec<usize>>,
    refinable: Vec<bool>,
    gauge: Vec<bool>,
    total_valid: usize,
    /// Median valid depth (the scene scale for the translation cap).
    scale: f64,
    cfg: &'a MvcgConfig,
}

/// Runs Mv-CG on the views. `points` (sparse SfM points with tracks) drive the neighbour selection when given;
/// `renderer` enables the photometric term (it needs [`ViewInput::image`] and a renderer that returns per-pixel pose
/// Jacobians).
pub fn run(
    views: &[ViewInput],
    points: Option<&SparsePoints>,
    renderer: Option<&dyn ViewRenderer>,
    cfg: &MvcgConfig,
) -> Result<MvcgOutput, MvcgError> {
    let t0 = Instant::now();
    cfg.validate()?;
    if views.is_empty() {
        return Err(MvcgError::Input("no views".into()));
    }
    let v = views.len();
    let mut raw = Vec::with_capacity(v);
    let mut valid = vec![0usize; v];
    let mut nonfinite = vec![0usize; v];
    for (i, view) in views.iter().enumerate() {
        let d = &view.depth;
        if d.width != view.camera.width || d.height != view.camera.height || d.channels != 1 {
            return Err(MvcgError::Input(format!(
                "view {} ('{}'): depth is {}x{}x{}, camera is {}x{} (1 channel expected)",
                i, view.name, d.width, d.height, d.channels, view.camera.width, view.camera.height
            )));
        }
        if d.data.len() != (d.width * d.height) as usize {
            return Err(MvcgError::Input(format!("view {} ('{}'): depth buffer has the wrong length", i, view.name)));
        }
        if let Some(img) = &view.image
            && (!img.same_size(d) || img.channels != 3)
        {
            return Err(MvcgError::Input(format!(
                "view {} ('{}'): image is {}x{}x{}, depth is {}x{} (RGB expected)",
                i, view.name, img.width, img.height, img.channels, d.width, d.height
            )));
        }
        if !view.pose.is_finite() {
            return Err(MvcgError::Input(format!("view {} ('{}'): pose is not finite", i, view.name)));
        }
        let mut r = d.clone();
        for x in r.data.iter_mut() {
            if !x.is_finite() {
                nonfinite[i] += 1;
            }
            if DepthMap::valid_depth(*x) {
                valid[i] += 1;
            } else {
                *x = f32::NAN;
            }
        }
        if nonfinite[i] > 0 {
            tracing::warn!("view '{}': {} non-finite depth values treated as invalid", view.name, nonfinite[i]);
        }
        if valid[i] == 0 {
            tracing::warn!("view '{}': no valid depth; kept in the output but not refined", view.name);
        }
        raw.push(r);
    }
    let usable: Vec<bool> = valid.iter().map(|&n| n > 0).collect();
    let init_poses: Vec<Pose> = views.iter().map(|x| x.pose).collect();
    let (nbrs, nsrc) = select_neighbours(
        &init_poses,
        &usable,
        points,
        cfg.num_neighbors,
        cfg.max_axis_angle_deg,
        cfg.min_shared_points,
    );
    let refinable: Vec<bool> = (0..v).map(|i| usable[i] && !nbrs[i].is_empty()).collect();
    for i in 0..v {
        if usable[i] && nbrs[i].is_empty() {
            tracing::warn!("view '{}': no neighbour; kept, flagged, pose left unrefined", views[i].name);
        }
    }
    let gauge = choose_gauges(&nbrs, &refinable, cfg.gauge_view)?;
    let raw_ref = raw.clone();
    let prob = Problem {
        cams: views.iter().map(|x| x.camera).collect(),
        raw,
        nbrs,
        refinable,
        gauge,
        total_valid: valid.iter().sum(),
        scale: median_depth(&raw_ref),
        cfg,
    };

    // photometric term availability
    let have_images = views.iter().any(|x| x.image.is_some());
    let (mut photometric, mut note) = match (renderer, have_images) {
        (None, _) => (false, "photometric term off: no radiance field given".to_string()),
        (Some(_), false) => (false, "photometric term off: no images given".to_string()),
        (Some(_), true) if cfg.lambda_nerf == 0.0 => (false, "photometric term off: lambda_nerf = 0".to_string()),
        (Some(_), true) => (true, "photometric term on".to_string()),
    };

    let mut poses = init_poses.clone();
    let mut corr: Vec<DepthCorrection> = (0..v).map(|_| DepthCorrection::identity(cfg.grid_w, cfg.grid_h)).collect();
    let bsz = block_size(cfg.grid_w * cfg.grid_h);
    let mut lm_lambda = cfg.lm_lambda_init.max(cfg.lm_lambda_min);
    let mut log = Vec::with_capacity(cfg.total_steps);
    let mut vs = revote(&prob, &poses, &corr, cfg.thresholds_at(0));
    let mut step_time = 0.0;
    // the state at the start of the current interval of free poses, for the consistency check
    let mut snapshot: Option<(Vec<Pose>, Vec<DepthCorrection>)> = None;
    let mut reverted_intervals = 0usize;
    let mut nerf_models: Vec<Option<NerfModel>> = vec![None; v];
    let nerf_cands: Vec<Vec<u32>> = if photometric {
        views
            .par_iter()
            .map(|x| x.image.as_ref().map(|im| edge_pixels(im, cfg.nerf_edge_quantile)).unwrap_or_default())
            .collect()
    } else {
        vec![vec![]; v]
    };
    for step in 0..cfg.total_steps {
        let ts = Instant::now();
        let (tau_d, tau_r) = cfg.thresholds_at(step);
        let revoted = step > 0 && step.is_multiple_of(cfg.coupling_interval);
        let mut interval_reverted = false;
        let mut checked = None;
        if revoted {
            vs = revote(&prob, &poses, &corr, (tau_d, tau_r));
            if let Some((p0, c0)) = snapshot.take() {
                let (old, revert) = check_interval(&prob, &vs, &p0, &c0, (tau_d, tau_r));
                checked = Some((old.kept_fraction, vs.kept_fraction));
                if revert {
                    poses = p0;
                    corr = c0;
                    vs = old;
                    interval_reverted = true;
                    reverted_intervals += 1;
                }
            }
        }
        let poses_free = step >= cfg.warmup_steps;
        if step == cfg.warmup_steps && step > 0 && cfg.reset_corrections_after_warmup {
            // the warm-up's corrections were fitted to the unrefined poses and absorb their errors (pose and depth
            // correction are nearly degenerate on depth alone); they are refitted jointly with the poses
            corr.iter_mut().for_each(|c| *c = DepthCorrection::identity(cfg.grid_w, cfg.grid_h));
        }
        if poses_free && cfg.revert_inconsistent_intervals && snapshot.is_none() {
            snapshot = Some((poses.clone(), corr.clone()));
        }
        let coupled = photometric
            && poses_free
            && step >= cfg.warmup_steps + cfg.nerf_first_coupling * cfg.coupling_interval
            && (step - cfg.warmup_steps).is_multiple_of(cfg.coupling_interval);
        // correspondences and vote samples for this step
        let samples: Vec<(Vec<GeoCorr>, Vec<VoteSample>)> =
            (0..v).into_par_iter().map(|i| build_samples(&prob, &vs, &poses, &corr, i, step, tau_d)).collect();
        let num_geo: usize = samples.iter().map(|s| s.0.len()).sum();
        let num_vote: usize = samples.iter().map(|s| s.1.len()).sum();
        let ng = num_geo.max(1) as f64;
        let nv = num_vote.max(1) as f64;
        // linearise
        let acc: Vec<ViewAcc> =
            (0..v).into_par_iter().map(|i| linearise_view(&prob, &poses, &corr, i, &samples[i], bsz)).collect();
        let p = v * bsz;
        let mut h = DMatrix::<f64>::zeros(p, p);
        let mut g = DVector::<f64>::zeros(p);
        let (mut lg, mut lv) = (0.0, 0.0);
        for (i, a) in acc.iter().enumerate() {
            lg += a.loss_geo;
            lv += a.loss_vote;
            let e2 = 2 * bsz;
            for (slot, &j) in prob.nbrs[i].iter().enumerate() {
                let map = |k: usize| if k < bsz { i * bsz + k } else { j * bsz + k - bsz };
                let hb = &a.edge_h[slot * e2 * e2..(slot + 1) * e2 * e2];
                let gb = &a.edge_g[slot * e2..(slot + 1) * e2];
                for r in 0..e2 {
                    g[map(r)] += gb[r] / ng;
                    for c in 0..e2 {
                        let val = hb[r * e2 + c];
                        if val != 0.0 {
                            h[(map(r), map(c))] += val / ng;
                        }
                    }
                }
            }
            let wv = cfg.lambda_vote / nv;
            for r in 0..bsz {
                g[i * bsz + r] += a.self_g[r] * wv;
                for c in 0..bsz {
                    h[(i * bsz + r, i * bsz + c)] += a.self_h[r * bsz + c] * wv;
                }
            }
        }
        let (loss_reg, reg_w) = grid_reg(&corr, cfg);
        for (i, c) in corr.iter().enumerate() {
            for (k, gv) in c.grid.iter().enumerate() {
                let idx = i * bsz + 8 + k;
                h[(idx, idx)] += 2.0 * reg_w;
                g[idx] += 2.0 * reg_w * gv;
            }
        }
        let (loss_prior, prior_w) = pose_prior(&poses, &init_poses, prob.scale, cfg);
        if poses_free && prior_w > 0.0 {
            for i in 0..v {
                let r = prior_residual(&poses[i], &init_poses[i], prob.scale, cfg.pose_prior_centre_factor);
                let j = prior_jacobian(&poses[i], prob.scale, cfg.pose_prior_centre_factor);
                let (jr, jj) = (j.transpose() * r, j.transpose() * j);
                for a in 0..6 {
                    g[i * bsz + a] += 2.0 * prior_w * jr[a];
                    for b in 0..6 {
                        h[(i * bsz + a, i * bsz + b)] += 2.0 * prior_w * jj[(a, b)];
                    }
                }
            }
        }
        let loss_scale = scale_gauge(&prob, &corr);
        if cfg.scale_gauge > 0.0 {
            let refin: Vec<usize> = (0..v).filter(|&i| prob.refinable[i]).collect();
            let nr = refin.len().max(1) as f64;
            let m = refin.iter().map(|&i| corr[i].a - 1.0).sum::<f64>() / nr;
            for &i in &refin {
                g[i * bsz + 6] += 2.0 * cfg.scale_gauge * m / nr;
                for &j in &refin {
                    h[(i * bsz + 6, j * bsz + 6)] += 2.0 * cfg.scale_gauge / (nr * nr);
                }
            }
        }
        // the depth cost (geometric + vote + ridge) on this step's samples, as `evaluate` computes it
        let depth_cost = lg / ng + cfg.lambda_vote * lv / nv + loss_reg;
        let mut guard_rejections = 0usize;
        let mut loss = depth_cost + loss_prior + loss_scale;
        // photometric coupling: relinearise at the coupling steps, then the held quadratic models
        let mut loss_nerf = None;
        let mut nerf_pixels = None;
        let mut nerf_views_input_preferred = None;
        let mut nerf_input_loss_ratio = None;
        if coupled {
            match linearise_photometric(&prob, views, renderer, &poses, &init_poses, &nerf_cands, step)? {
                None => {
                    tracing::warn!("the renderer gives no pose Jacobians; photometric term switched off");
                    photometric = false;
                    note = "photometric term off: the renderer cannot differentiate with respect to the pose".into();
                    nerf_models.iter_mut().for_each(|m| *m = None);
                }
                Some(pm)
                    if cfg.nerf_input_pose_test
                        && pm.tested >= 3
                        && pm.median_ratio.is_some_and(|r| r < cfg.nerf_input_pose_ratio) =>
                {
                    let msg = format!(
                        "the field explains the moved views much better at their input poses than at the refined \
                         ones (median photometric loss ratio {:.2} < {}, {} of {} views lower at the input pose): \
                         it has fitted the input poses, so its photometric term would only pull the views back",
                        pm.median_ratio.unwrap_or(f64::NAN),
                        cfg.nerf_input_pose_ratio,
                        pm.input_preferred,
                        pm.tested
                    );
                    tracing::warn!("step {step}: {msg}; photometric term switched off");
                    photometric = false;
                    note = format!("photometric term off from step {step}: {msg}");
                    nerf_models.iter_mut().for_each(|m| *m = None);
                    nerf_pixels = Some(0);
                    nerf_views_input_preferred = Some(pm.input_preferred);
                    nerf_input_loss_ratio = pm.median_ratio;
                }
                Some(pm) => {
                    nerf_models = pm.models;
                    nerf_pixels = Some(pm.pixels);
                    nerf_views_input_preferred = Some(pm.input_preferred);
                    nerf_input_loss_ratio = pm.median_ratio;
                }
            }
        }
        let nerf_active = photometric && poses_free && (coupled || cfg.nerf_hold_linearisation);
        if nerf_active {
            let (ln, wn) = nerf_model_loss(&nerf_models, &poses, cfg);
            if wn > 0.0 {
                for (i, m) in nerf_models.iter().enumerate() {
                    let Some(m) = m else { continue };
                    let e = poses[i].compose(&m.pose.inverse()).log();
                    let gr = m.g + m.h * e;
                    for r in 0..6 {
                        g[i * bsz + r] += wn * m.w * gr[r];
                        for c in 0..6 {
                            h[(i * bsz + r, i * bsz + c)] += wn * m.w * m.h[(r, c)];
                        }
                    }
                }
                loss_nerf = Some(ln);
                loss += cfg.lambda_nerf * ln;
            }
        }
        let coupled = coupled && photometric;
        // active parameters
        let mut active = Vec::with_capacity(p);
        for i in 0..v {
            if !prob.refinable[i] {
                continue;
            }
            if poses_free && !prob.gauge[i] {
                active.extend(i * bsz..i * bsz + 6);
            }
            active.extend((i * bsz + 6..(i + 1) * bsz).filter(|&k| h[(k, k)] > 0.0));
        }
        let mut accepted = false;
        let mut loss_candidate = loss;
        let (mut max_rot, mut max_tr, mut mean_rot, mut mean_tr) = (0.0f64, 0.0f64, 0.0, 0.0);
        let lm_before = lm_lambda;
        if !active.is_empty() && num_geo > 0 {
            for _attempt in 0..4 {
                let Some(delta) = solve_damped(&h, &g, &active, lm_lambda) else {
                    lm_lambda = (lm_lambda * 10.0).min(1e8);
                    continue;
                };
                let mut full = vec![0.0; p];
                for (k, &idx) in active.iter().enumerate() {
                    full[idx] = delta[k];
                }
                // trust region: cap the pose update of every view
                let (cap_rot, cap_tr) = (cfg.max_step_rot_deg.to_radians(), cfg.max_step_trans_rel * prob.scale);
                for i in 0..v {
                    let d = &mut full[i * bsz..i * bsz + 6];
                    let rn = (d[3] * d[3] + d[4] * d[4] + d[5] * d[5]).sqrt();
                    let tn = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                    let f = (if rn > cap_rot { cap_rot / rn } else { 1.0 }).min(if tn > cap_tr {
                        cap_tr / tn
                    } else {
                        1.0
                    });
                    if f < 1.0 {
                        d.iter_mut().for_each(|x| *x *= f);
                    }
                }
                let mut cand_poses = poses.clone();
                let mut cand_corr = corr.clone();
                for i in 0..v {
                    let d = &full[i * bsz..(i + 1) * bsz];
                    if d[..6].iter().any(|x| *x != 0.0) {
                        cand_poses[i] = poses[i].retract(&Vector6::from_column_slice(&d[..6]));
                    }
                    cand_corr[i].add(&d[6..]);
                }
                let depth_cand = evaluate(&prob, &cand_poses, &cand_corr, &samples, ng, nv);
                let base_cand = depth_cand
                    + pose_prior(&cand_poses, &init_poses, prob.scale, cfg).0
                    + scale_gauge(&prob, &cand_corr);
                let mut lc = base_cand;
                if loss_nerf.is_some() {
                    lc += cfg.lambda_nerf * nerf_model_loss(&nerf_models, &cand_poses, cfg).0;
                }
                loss_candidate = lc;
                // the geometric guard: with the photometric term active a step must not raise the loss without
                // it (depth cost, pose prior, scale gauge: the acceptance test of the depth-only path, so that
                // a vanishing lambda_nerf gives the depth-only result)
                let guard_ok =
                    !(cfg.nerf_geo_guard && loss_nerf.is_some()) || base_cand <= depth_cost + loss_prior + loss_scale;
                if !guard_ok {
                    guard_rejections += 1;
                }
                if lc.is_finite() && lc <= loss && guard_ok {
                    accepted = true;
                    let mut n = 0usize;
                    for i in 0..v {
                        if cand_poses[i] != poses[i] {
                            let rot = poses[i].rotation_angle_to(&cand_poses[i]).to_degrees();
                            let tr = (cand_poses[i].t - poses[i].t).norm();
                            max_rot = max_rot.max(rot);
                            max_tr = max_tr.max(tr);
                            mean_rot += rot;
                            mean_tr += tr;
                            n += 1;
                        }
                    }
                    if n > 0 {
                        mean_rot /= n as f64;
                        mean_tr /= n as f64;
                    }
                    poses = cand_poses;
                    corr = cand_corr;
                    lm_lambda = (lm_lambda / 3.0).max(cfg.lm_lambda_min);
                    break;
                }
                lm_lambda = (lm_lambda * 4.0).min(1e8);
            }
        }
        if !accepted && loss_nerf.is_some() {
            // a rejected step with the photometric term (e.g. by the geometric guard) leaves the damping of the
            // depth BA as it was: raised four times it would slow the depth-only steps that follow
            lm_lambda = lm_before;
        }
        let ms = ts.elapsed().as_secs_f64() * 1e3;
        step_time += ms;
        log.push(StepLog {
            step,
            poses_free,
            coupled,
            revoted,
            interval_reverted,
            kept_fraction_interval_start: checked.map(|c| c.0),
            kept_fraction_checked: checked.map(|c| c.1),
            loss_geo: lg / ng,
            loss_vote: lv / nv,
            loss_nerf,
            nerf_pixels,
            nerf_views_input_preferred,
            nerf_input_loss_ratio,
            guard_rejections,
            loss,
            loss_candidate,
            accepted,
            lm_lambda,
            num_geo,
            kept_fraction: vs.kept_fraction,
            tau_depth: tau_d,
            tau_reproj: tau_r,
            max_rot_update_deg: max_rot,
            max_trans_update: max_tr,
            mean_rot_update_deg: mean_rot,
            mean_trans_update: mean_tr,
            ms,
        });
        if !cfg.nerf_hold_linearisation {
            // the model acts at its coupling step only
            nerf_models.iter_mut().for_each(|m| *m = None);
        }
    }
    // final vote at the end thresholds (the last interval checked like the others)
    let end = (cfg.tau_depth_end, cfg.tau_reproj_end);
    let mut vs = revote(&prob, &poses, &corr, end);
    if let Some((p0, c0)) = snapshot.take() {
        let (old, revert) = check_interval(&prob, &vs, &p0, &c0, end);
        if let Some(l) = log.last_mut() {
            l.kept_fraction_interval_start = Some(old.kept_fraction);
            l.kept_fraction_checked = Some(vs.kept_fraction);
            l.interval_reverted = revert;
        }
        if revert {
            poses = p0;
            corr = c0;
            vs = old;
            reverted_intervals += 1;
        }
    }
    if reverted_intervals > 0 {
        tracing::warn!(
            "Mv-CG: {reverted_intervals} interval(s) of pose updates reverted: they lowered the multi-view consistency"
        );
    }
    let mut depth = Vec::with_capacity(v);
    let mut confidence = Vec::with_capacity(v);
    let mut reports = Vec::with_capacity(v);
    for i in 0..v {
        let cam = &prob.cams[i];
        let mut d = corr[i].apply_map(&prob.raw[i]);
        let mut kept = 0usize;
        for (k, x) in d.data.iter_mut().enumerate() {
            if vs.mask[i][k] && DepthMap::valid_depth(*x) {
                kept += 1;
            } else {
                *x = 0.0;
            }
        }
        depth.push(d);
        confidence.push(confidence_map(&vs.votes[i], cam.width, cam.height, cfg.num_neighbors));
        let mut flags = vec![];
        if valid[i] == 0 {
            flags.push("no_valid_depth".to_string());
        } else if prob.nbrs[i].is_empty() {
            flags.push("no_neighbour".to_string());
        }
        if nonfinite[i] > 0 {
            flags.push("nonfinite_depth".to_string());
        }
        reports.push(ViewReport {
            name: views[i].name.clone(),
            valid_pixels: valid[i],
            nonfinite_pixels: nonfinite[i],
            neighbours: prob.nbrs[i].clone(),
            neighbour_source: nsrc[i],
            refined: prob.refinable[i],
            gauge: prob.gauge[i],
            kept_pixels: kept,
            kept_fraction: kept as f64 / valid[i].max(1) as f64,
            flags,
            correction: corr[i].clone(),
            rotation_change_deg: init_poses[i].rotation_angle_to(&poses[i]).to_degrees(),
            translation_change: (poses[i].t - init_poses[i].t).norm(),
        });
    }
    let steps = cfg.total_steps.max(1) as f64;
    Ok(MvcgOutput {
        poses,
        depth,
        confidence,
        views: reports,
        log,
        photometric,
        photometric_note: note,
        kept_fraction: vs.kept_fraction,
        seconds: t0.elapsed().as_secs_f64(),
        seconds_per_step: step_time / steps / 1e3,
        reverted_intervals,
    })
}

/// The consistency check of an ended interval: the votes of its start state `(p0, c0)` at the thresholds `th`, and
/// whether the interval is to be reverted (the start state keeps more than `revert_margin` more of the valid pixels
/// than the current state, whose votes are `vs`).
fn check_interval(
    prob: &Problem,
    vs: &VoteState,
    p0: &[Pose],
    c0: &[DepthCorrection],
    th: (f64, f64),
) -> (VoteState, bool) {
    let old = revote(prob, p0, c0, th);
    let revert = old.kept_fraction > vs.kept_fraction + prob.cfg.revert_margin;
    (old, revert)
}

/// One gauge per connected component of the (undirected) neighbour graph of the refinable views:
/// `preferred` when given, else the view with the most neighbour links (lowest index on ties).
fn choose_gauges(nbrs: &[Vec<usize>], refinable: &[bool], preferred: Option<usize>) -> Result<Vec<bool>, MvcgError> {
    let v = nbrs.len();
    if let Some(p) = preferred
        && (p >= v || !refinable[p])
    {
        return Err(MvcgError::Config(format!("gauge_view {p} is not a refinable view (of {v})")));
    }
    let mut parent: Vec<usize> = (0..v).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    let mut degree = vec![0usize; v];
    for i in 0..v {
        for &j in &nbrs[i] {
            if refinable[i] && refinable[j] {
                degree[i] += 1;
                degree[j] += 1;
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                if a != b {
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
    }
    let mut best: Vec<Option<usize>> = vec![None; v];
    for i in 0..v {
        if !refinable[i] {
            continue;
        }
        let r = find(&mut parent, i);
        let better = match best[r] {
            None => true,
            Some(b) => {
                if Some(i) == preferred {
                    true
                } else if Some(b) == preferred {
                    false
                } else {
                    degree[i] > degree[b]
                }
            }
        };
        if better {
            best[r] = Some(i);
        }
    }
    let mut gauge = vec![false; v];
    let comps = best.iter().flatten().count();
    if comps > 1 {
        tracing::warn!("the neighbour graph has {comps} connected components; one gauge view fixed in each");
    }
    for b in best.into_iter().flatten() {
        gauge[b] = true;
    }
    Ok(gauge)
}

/// Votes, kept masks and normals with the current poses and corrections: the filter at the annealed thresholds
/// `(tau_d, tau_r)`, the dense BA's sample mask at `max(annealed, ba)` thresholds.
fn revote(prob: &Problem, poses: &[Pose], corr: &[DepthCorrection], (tau_d, tau_r): (f64, f64)) -> VoteState {
    let cfg = prob.cfg;
    let corrected: Vec<DepthMap> = prob.raw.par_iter().zip(corr).map(|(d, c)| c.apply_map(d)).collect();
    let vv: Vec<VoteView> =
        (0..prob.raw.len()).map(|i| VoteView { cam: &prob.cams[i], pose: &poses[i], depth: &corrected[i] }).collect();
    let m = cfg.m_vote as u8;
    let masks = |tau_d: f64, tau_r: f64| {
        let mut votes = vote_all(&vv, &prob.nbrs, tau_d, tau_r);
        for (i, vt) in votes.iter_mut().enumerate() {
            if !prob.refinable[i] {
                vt.iter_mut().for_each(|x| *x = 0);
            }
        }
        let mask: Vec<Vec<bool>> = votes.iter().map(|vt| vt.iter().map(|&x| x >= m).collect()).collect();
        let kept: Vec<Vec<u32>> =
            mask.iter().map(|mk| mk.iter().enumerate().filter(|x| *x.1).map(|x| x.0 as u32).collect()).collect();
        (votes, mask, kept)
    };
    let (votes, mask, kept) = masks(tau_d, tau_r);
    let (bd, br) = (tau_d.max(cfg.ba_tau_depth), tau_r.max(cfg.ba_tau_reproj));
    let (ba_mask, ba_kept) = if bd == tau_d && br == tau_r {
        (mask.clone(), kept.clone())
    } else {
        let (_, m2, k2) = masks(bd, br);
        (m2, k2)
    };
    let normals: Vec<Vec<[f32; 3]>> = (0..prob.raw.len())
        .into_par_iter()
        .map(|i| {
            normals_from_depth(&prob.cams[i], &corrected[i], &ba_mask[i], cfg.normal_radius, cfg.normal_min_fraction)
        })
        .collect();
    let nk: usize = kept.iter().map(|k| k.len()).sum();
    VoteState {
        votes,
        kept,
        mask,
        ba_kept,
        ba_mask,
        normals,
        kept_fraction: nk as f64 / prob.total_valid.max(1) as f64,
    }
}

/// Camera-frame unit normals (facing the camera) from the box-smoothed kept depth; NaN where unknown.
fn normals_from_depth(cam: &Pinhole, depth: &DepthMap, mask: &[bool], r: usize, min_frac: f64) -> Vec<[f32; 3]> {
    let (w, h) = (depth.width as usize, depth.height as usize);
    let nan = [f32::NAN; 3];
    let mut out = vec![nan; w * h];
    if w == 0 || h == 0 {
        return out;
    }
    // integral images of the kept depth and of the count
    let mut s = vec![0.0f64; (w + 1) * (h + 1)];
    let mut c = vec![0u32; (w + 1) * (h + 1)];
    for y in 0..h {
        let (mut rs, mut rc) = (0.0, 0u32);
        for x in 0..w {
            let d = depth.data[y * w + x];
            if mask[y * w + x] && DepthMap::valid_depth(d) {
                rs += d as f64;
                rc += 1;
            }
            s[(y + 1) * (w + 1) + x + 1] = s[y * (w + 1) + x + 1] + rs;
            c[(y + 1) * (w + 1) + x + 1] = c[y * (w + 1) + x + 1] + rc;
        }
    }
    let r = r.max(1);
    let smooth = |x: usize, y: usize| -> Option<f64> {
        let (x0, y0, x1, y1) = (x.saturating_sub(r), y.saturating_sub(r), (x + r + 1).min(w), (y + r + 1).min(h));
        let at = |xx: usize, yy: usize| yy * (w + 1) + xx;
        let n = c[at(x1, y1)] + c[at(x0, y0)] - c[at(x0, y1)] - c[at(x1, y0)];
        let area = ((x1 - x0) * (y1 - y0)) as u32;
        if n < 3 || (n as f64) < min_frac * area as f64 {
            return None;
        }
        let sum = s[at(x1, y1)] + s[at(x0, y0)] - s[at(x0, y1)] - s[at(x1, y0)];
        Some(sum / n as f64)
    };
    let pt = |x: usize, y: usize, d: f64| cam.unproject(x as f64 + 0.5, y as f64 + 0.5, d);
    for y in r..h.saturating_sub(r) {
        for x in r..w.saturating_sub(r) {
            let Some(dc) = smooth(x, y) else { continue };
            let (Some(dl), Some(dr), Some(du), Some(dd)) =
                (smooth(x - r, y), smooth(x + r, y), smooth(x, y - r), smooth(x, y + r))
            else {
                continue;
            };
            let lo = dc.min(dl).min(dr).min(du).min(dd);
            let hi = dc.max(dl).max(dr).max(du).max(dd);
            if hi > 1.3 * lo {
                continue;
            }
            let tx = pt(x + r, y, dr) - pt(x - r, y, dl);
            let ty = pt(x, y + r, dd) - pt(x, y - r, du);
            let mut n = tx.cross(&ty);
            let len = n.norm();
            if len <= 0.0 || !len.is_finite() {
                continue;
            }
            n /= len;
            if n.dot(&pt(x, y, dc)) > 0.0 {
                n = -n;
            }
            out[y * w + x] = [n.x as f32, n.y as f32, n.z as f32];
        }
    }
    out
}

fn step_rng(seed: u64, step: usize, view: usize, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
    rng.set_stream(stream.wrapping_mul(1 << 40) ^ ((step as u64) << 20) ^ view as u64);
    rng
}

fn build_samples(
    prob: &Problem,
    vs: &VoteState,
    poses: &[Pose],
    corr: &[DepthCorrection],
    i: usize,
    step: usize,
    tau_d: f64,
) -> (Vec<GeoCorr>, Vec<VoteSample>) {
    let kept = &vs.kept[i];
    let ba_kept = &vs.ba_kept[i];
    if !prob.refinable[i] || ba_kept.is_empty() {
        return (vec![], vec![]);
    }
    let cfg = prob.cfg;
    let gate = cfg.gate_factor * tau_d.max(cfg.ba_tau_depth);
    // the same pixels for a whole coupling interval (votes, kept masks and normals change only between intervals):
    // within an interval the damped Gauss-Newton steps then minimise one deterministic objective instead of
    // random-walking on per-step samples along the directions that depth determines weakly
    let mut rng = step_rng(cfg.seed, step / cfg.coupling_interval, i, 1);
    let cam = &prob.cams[i];
    let (w, h) = (cam.width, cam.height);
    let mut geo = Vec::with_capacity(cfg.samples_per_view * prob.nbrs[i].len());
    let mut vsm = Vec::with_capacity(cfg.samples_per_view);
    // vote term: kept pixels (annealed thresholds) and their confidence
    if !kept.is_empty() {
        for _ in 0..cfg.samples_per_view {
            let pix = kept[rng.random_range(0..kept.len())] as usize;
            let p = ((pix % w as usize) as f64 + 0.5, (pix / w as usize) as f64 + 0.5);
            let d = prob.raw[i].data[pix] as f64;
            let wt = corr[i].weights(p.0, p.1, w, h);
            vsm.push(VoteSample { d, w: wt, conf: vs.votes[i][pix] as f64 / cfg.num_neighbors as f64 });
        }
    }
    for _ in 0..cfg.samples_per_view {
        let pix = ba_kept[rng.random_range(0..ba_kept.len())] as usize;
        let p = ((pix % w as usize) as f64 + 0.5, (pix / w as usize) as f64 + 0.5);
        let d_i = prob.raw[i].data[pix] as f64;
        let w_i = corr[i].weights(p.0, p.1, w, h);
        let di2 = corr[i].scale_at(&w_i) * d_i + corr[i].b;
        if di2 <= 0.0 {
            continue;
        }
        let x = poses[i].transform_point(&cam.unproject(p.0, p.1, di2));
        for (slot, &j) in prob.nbrs[i].iter().enumerate() {
            let cj = &prob.cams[j];
            let xj = poses[j].r.transpose() * (x - poses[j].t);
            let Some(q) = cj.project(&xj) else { continue };
            if !cj.in_image(&q) {
                continue;
            }
            let qi = (q.y as usize) * cj.width as usize + q.x as usize;
            if cfg.geo_target_kept && !vs.ba_mask[j][qi] {
                continue;
            }
            let nc = vs.normals[j][qi];
            if !nc[0].is_finite() {
                continue;
            }
            let Some(d_j) = sample_depth_bilinear(&prob.raw[j], q.x, q.y, cfg.geo_interp_tol) else { continue };
            let w_j = corr[j].weights(q.x, q.y, cj.width, cj.height);
            let dj2 = corr[j].scale_at(&w_j) * d_j + corr[j].b;
            if dj2 <= 0.0 || (xj.z - dj2).abs() > gate * dj2 {
                continue;
            }
            geo.push(GeoCorr {
                j,
                slot,
                p,
                d_i,
                w_i,
                q: (q.x, q.y),
                d_j,
                w_j,
                n_cam: Vector3::new(nc[0] as f64, nc[1] as f64, nc[2] as f64),
                z0: dj2,
            });
        }
    }
    (geo, vsm)
}

struct ViewAcc {
    edge_h: Vec<f64>,
    edge_g: Vec<f64>,
    self_h: Vec<f64>,
    self_g: Vec<f64>,
    loss_geo: f64,
    loss_vote: f64,
}

#[inline]
fn accumulate(hm: &mut [f64], gv: &mut [f64], n: usize, row: &SparseRow, r: f64, wgt: f64) {
    for a in 0..row.len {
        let (ia, va) = (row.idx[a], row.val[a] * wgt);
        gv[ia] += va * r;
        for b in 0..row.len {
            hm[ia * n + row.idx[b]] += va * row.val[b];
        }
    }
}

fn linearise_view(
    prob: &Problem,
    poses: &[Pose],
    corr: &[DepthCorrection],
    i: usize,
    (geo, vsm): &(Vec<GeoCorr>, Vec<VoteSample>),
    bsz: usize,
) -> ViewAcc {
    let nn = prob.nbrs[i].len();
    let e2 = 2 * bsz;
    let mut a = ViewAcc {
        edge_h: vec![0.0; nn * e2 * e2],
        edge_g: vec![0.0; nn * e2],
        self_h: vec![0.0; bsz * bsz],
        self_g: vec![0.0; bsz],
        loss_geo: 0.0,
        loss_vote: 0.0,
    };
    let vi = ViewState { cam: &prob.cams[i], pose: &poses[i], corr: &corr[i] };
    for c in geo {
        let vj = ViewState { cam: &prob.cams[c.j], pose: &poses[c.j], corr: &corr[c.j] };
        let (r, row) = geo_linearise(&vi, &vj, c);
        let (l, w) = huber(r, prob.cfg.huber_geo);
        a.loss_geo += l;
        let (hm, gv) =
            (&mut a.edge_h[c.slot * e2 * e2..(c.slot + 1) * e2 * e2], &mut a.edge_g[c.slot * e2..(c.slot + 1) * e2]);
        accumulate(hm, gv, e2, &row, r, w);
    }
    for s in vsm {
        let (r, row) = crate::geo::vote_linearise(&corr[i], s);
        let (l, w) = huber(r, prob.cfg.huber_vote);
        a.loss_vote += s.conf * l;
        accumulate(&mut a.self_h, &mut a.self_g, bsz, &row, r, w * s.conf);
    }
    a
}

/// `(loss, weight)` of the ridge prior on the grid values: `weight * sum g^2` with `weight = grid_reg / V`.
fn grid_reg(corr: &[DepthCorrection], cfg: &MvcgConfig) -> (f64, f64) {
    let w = cfg.grid_reg / corr.len().max(1) as f64;
    (w * corr.iter().flat_map(|c| c.grid.iter()).map(|g| g * g).sum::<f64>(), w)
}

/// Geometric + vote + ridge loss of a candidate on fixed samples.
fn evaluate(
    prob: &Problem,
    poses: &[Pose],
    corr: &[DepthCorrection],
    samples: &[(Vec<GeoCorr>, Vec<VoteSample>)],
    ng: f64,
    nv: f64,
) -> f64 {
    let per: Vec<(f64, f64)> = (0..samples.len())
        .into_par_iter()
        .map(|i| {
            let vi = ViewState { cam: &prob.cams[i], pose: &poses[i], corr: &corr[i] };
            let lg: f64 = samples[i]
                .0
                .iter()
                .map(|c| {
                    let vj = ViewState { cam: &prob.cams[c.j], pose: &poses[c.j], corr: &corr[c.j] };
                    huber(geo_residual(&vi, &vj, c), prob.cfg.huber_geo).0
                })
                .sum();
            let lv: f64 = samples[i]
                .1
                .iter()
                .map(|s| s.conf * huber(crate::geo::vote_linearise(&corr[i], s).0, prob.cfg.huber_vote).0)
                .sum();
            (lg, lv)
        })
        .collect();
    let (lg, lv) = per.iter().fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
    lg / ng + prob.cfg.lambda_vote * lv / nv + grid_reg(corr, prob.cfg).0
}

/// Solves `(H_aa + lambda diag(H_aa)) d = -g_a` over the active indices by Cholesky.
fn solve_damped(h: &DMatrix<f64>, g: &DVector<f64>, active: &[usize], lambda: f64) -> Option<DVector<f64>> {
    let n = active.len();
    let mut m = DMatrix::<f64>::zeros(n, n);
    let mut b = DVector::<f64>::zeros(n);
    for (a, &ia) in active.iter().enumerate() {
        b[a] = -g[ia];
        for (c, &ic) in active.iter().enumerate() {
            m[(a, c)] = h[(ia, ic)];
        }
        m[(a, a)] += lambda * h[(ia, ia)] + 1e-12;
    }
    let ch = m.cholesky()?;
    let x = ch.solve(&b);
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// The photometric term of one view, linearised at a coupling step: the Gauss-Newton quadratic model
/// `l0 + g.e + 0.5 e'He` of the view's mean per-pixel Huber loss in the left pose offset `e = log(T pose^-1)`.
#[derive(Clone, Debug)]
struct NerfModel {
    pose: Pose,
    l0: f64,
    g: Vector6<f64>,
    h: Matrix6<f64>,
    /// Per-view weight (see [`MvcgConfig::nerf_view_weighting`]).
    w: f64,
}

/// `(weighted mean model loss, weight per view = lambda_nerf / sum of the view weights)` over the views with a model.
fn nerf_model_loss(models: &[Option<NerfModel>], poses: &[Pose], cfg: &MvcgConfig) -> (f64, f64) {
    let (mut sum, mut wsum) = (0.0, 0.0);
    for (i, m) in models.iter().enumerate() {
        let Some(m) = m else { continue };
        let e = poses[i].compose(&m.pose.inverse()).log();
        sum += m.w * (m.l0 + m.g.dot(&e) + 0.5 * e.dot(&(m.h * e)));
        wsum += m.w;
    }
    if wsum <= 0.0 { (0.0, 0.0) } else { (sum / wsum, cfg.lambda_nerf / wsum) }
}

/// Renders the sampled pixels of every refinable, non-gauge view with an image, with their pose Jacobians, and
/// builds the views' quadratic models. `Ok(None)`: the renderer cannot differentiate with respect to the pose.
#[allow(clippy::type_complexity)]
fn linearise_photometric(
    prob: &Problem,
    views: &[ViewInput],
    renderer: Option<&dyn ViewRenderer>,
    poses: &[Pose],
    init_poses: &[Pose],
    cands: &[Vec<u32>],
    step: usize,
) -> Result<Option<PhotometricModels>, MvcgError> {
    let cfg = prob.cfg;
    let rend = renderer.expect("photometric implies a renderer");
    let v = views.len();
    let active: Vec<usize> = (0..v)
        .filter(|&i| prob.refinable[i] && !prob.gauge[i] && views[i].image.is_some() && !cands[i].is_empty())
        .collect();
    // per view: None = the renderer has no Jacobians; Some(Ok((model, pixels used, loss ratio input / current
    // when tested)))
    type ViewResult = Option<Result<(Option<NerfModel>, usize, Option<f64>), String>>;
    let res: Vec<(usize, ViewResult)> = active
        .par_iter()
        .map(|&i| {
            let img = views[i].image.as_ref().expect("filtered above");
            let mut rng = step_rng(cfg.seed, step, i, 2);
            let w = img.width as usize;
            let pix: Vec<usize> =
                (0..cfg.nerf_pixels_per_view).map(|_| cands[i][rng.random_range(0..cands[i].len())] as usize).collect();
            let px: Vec<[f64; 2]> = pix.iter().map(|&k| [(k % w) as f64 + 0.5, (k / w) as f64 + 0.5]).collect();
            // a rendered pixel's residual and Huber (loss, weight); None where it is not usable (empty field,
            // non-finite)
            let residual = |rgb: &[f64; 3], acc: Option<f64>, k: usize| -> Option<([f64; 3], f64, f64)> {
                if acc.is_some_and(|a| a < cfg.nerf_min_acc) {
                    return None;
                }
                let t = img.pixel((k % w) as u32, (k / w) as u32);
                let res: [f64; 3] = std::array::from_fn(|c| rgb[c] - t[c] as f64);
                if !res.iter().all(|x| x.is_finite()) {
                    return None;
                }
                let (lp, wp) = huber((res[0] * res[0] + res[1] * res[1] + res[2] * res[2]).sqrt(), cfg.nerf_huber);
                Some((res, lp, wp))
            };
            let r = (|| -> ViewResult {
                let jac = match rend.photometric_pose_jacobians(&prob.cams[i], &poses[i], &px)? {
                    Ok(j) => j,
                    Err(e) => return Some(Err(e)),
                };
                let cur: Vec<Option<([f64; 3], f64, f64)>> = jac
                    .iter()
                    .zip(&pix)
                    .map(|(pj, &k)| {
                        if pj.jac.iter().flatten().all(|x| x.is_finite()) { residual(&pj.rgb, pj.acc, k) } else { None }
                    })
                    .collect();
                let mut pref = None;
                if cfg.nerf_input_pose_test && poses[i] != init_poses[i] {
                    let at_input = match rend.render_pixels(&prob.cams[i], &init_poses[i], &px)? {
                        Ok(j) => j,
                        Err(e) => return Some(Err(e)),
                    };
                    let (mut lc, mut li, mut n) = (0.0, 0.0, 0usize);
                    for ((c, (rgb, acc)), &k) in cur.iter().zip(&at_input).zip(&pix) {
                        if let (Some(c), Some(p)) = (c, residual(rgb, *acc, k)) {
                            lc += c.1;
                            li += p.1;
                            n += 1;
                        }
                    }
                    pref = (n > 0 && lc > 0.0).then(|| li / lc);
                }
                let (mut l, mut g, mut hm, mut n) = (0.0, Vector6::zeros(), Matrix6::zeros(), 0usize);
                for (pj, c) in jac.iter().zip(&cur) {
                    let Some((res, lp, wp)) = c else { continue };
                    l += lp;
                    for (row, rc) in pj.jac.iter().zip(res) {
                        let j = Vector6::from_column_slice(row);
                        g += j * (wp * rc);
                        hm += j * j.transpose() * *wp;
                    }
                    n += 1;
                }
                if n == 0 {
                    return Some(Ok((None, 0, pref)));
                }
                let nf = n as f64;
                Some(Ok((Some(NerfModel { pose: poses[i], l0: l / nf, g: g / nf, h: hm / nf, w: 1.0 }), n, pref)))
            })();
            (i, r)
        })
        .collect();
    let mut models: Vec<Option<NerfModel>> = vec![None; v];
    let mut used_total = 0usize;
    let mut ratios = vec![];
    for (i, r) in res {
        match r {
            None => return Ok(None),
            Some(Err(msg)) => return Err(MvcgError::Renderer { view: views[i].name.clone(), msg }),
            Some(Ok((m, used, ratio))) => {
                models[i] = m;
                used_total += used;
                ratios.extend(ratio);
            }
        }
    }
    let tested = ratios.len();
    let input_preferred = ratios.iter().filter(|r| **r <= 1.0).count();
    let median_ratio = upper_median(&mut ratios);
    if cfg.nerf_view_weighting {
        let mut ls: Vec<f64> = models.iter().flatten().map(|m| m.l0).collect();
        if let Some(med) = upper_median(&mut ls) {
            for m in models.iter_mut().flatten() {
                m.w = if m.l0 > med && m.l0 > 0.0 { med / m.l0 } else { 1.0 };
            }
        }
    }
    Ok(Some(PhotometricModels { models, pixels: used_total, tested, input_preferred, median_ratio }))
}

/// The element of rank `len / 2` (the upper median for an even count); `None` when empty.
fn upper_median(v: &mut [f64]) -> Option<f64> {
    let k = v.len() / 2;
    (!v.is_empty()).then(|| *v.select_nth_unstable_by(k, f64::total_cmp).1)
}

/// The photometric term's models at a coupling step ([`linearise_photometric`]).
struct PhotometricModels {
    /// Per view (None: no usable pixel, not refinable, the gauge).
    models: Vec<Option<NerfModel>>,
    /// Pixels used over all views.
    pixels: usize,
    /// Views tested by the input-pose test (moved from their input pose).
    tested: usize,
    /// Of those, views the field explains better at the input pose.
    input_preferred: usize,
    /// Median over the tested views of the photometric loss ratio input pose / current pose.
    median_ratio: Option<f64>,
}

/// Pixels (row-major indices, one-pixel border excluded) whose luminance gradient magnitude is at or above the
/// `quantile` of the image's; all interior pixels with quantile 0.
fn edge_pixels(img: &nevstereo_geom::Image<f32>, quantile: f64) -> Vec<u32> {
    let (w, h) = (img.width as usize, img.height as usize);
    if w < 3 || h < 3 {
        return vec![];
    }
    let lum = |x: usize, y: usize| {
        let p = img.pixel(x as u32, y as u32);
        0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]
    };
    let mut mag = Vec::with_capacity((w - 2) * (h - 2));
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let gx = lum(x + 1, y) - lum(x - 1, y);
            let gy = lum(x, y + 1) - lum(x, y - 1);
            mag.push(((y * w + x) as u32, (gx * gx + gy * gy).sqrt()));
        }
    }
    if quantile <= 0.0 {
        return mag.into_iter().map(|m| m.0).collect();
    }
    let mut sorted: Vec<f32> = mag.iter().map(|m| m.1).collect();
    let k = ((sorted.len() as f64 * quantile) as usize).min(sorted.len() - 1);
    sorted.select_nth_unstable_by(k, f32::total_cmp);
    let thr = sorted[k];
    mag.into_iter().filter(|m| m.1 >= thr && m.1 > 0.0).map(|m| m.0).collect()
}

/// Median of the valid depths (subsampled), 1.0 when there is none.
fn median_depth(raw: &[DepthMap]) -> f64 {
    let mut d: Vec<f32> =
        raw.iter().flat_map(|m| m.data.iter().step_by(7).copied().filter(|x| DepthMap::valid_depth(*x))).collect();
    if d.is_empty() {
        return 1.0;
    }
    let k = d.len() / 2;
    d.select_nth_unstable_by(k, f32::total_cmp);
    d[k] as f64
}

/// The scale gauge `scale_gauge * (mean_i (a_i - 1))^2` over the refinable views: depth-only BA cannot see a
/// common scale of all depths and camera baselines, so its mean is held at 1 (each view's own scale stays free).
fn scale_gauge(prob: &Problem, corr: &[DepthCorrection]) -> f64 {
    if prob.cfg.scale_gauge == 0.0 {
        return 0.0;
    }
    let refin: Vec<usize> = (0..corr.len()).filter(|&i| prob.refinable[i]).collect();
    let m = refin.iter().map(|&i| corr[i].a - 1.0).sum::<f64>() / refin.len().max(1) as f64;
    prob.cfg.scale_gauge * m * m
}

/// `(loss, weight)` of the weak prior `weight * sum |r_i|^2` (`weight = pose_prior / V`, `r_i` from
/// [`prior_residual`]) that keeps the directions the data do not determine near the initial poses.
fn pose_prior(poses: &[Pose], init: &[Pose], scale: f64, cfg: &MvcgConfig) -> (f64, f64) {
    let w = cfg.pose_prior / poses.len().max(1) as f64;
    if w == 0.0 {
        return (0.0, 0.0);
    }
    (
        w * poses
            .iter()
            .zip(init)
            .map(|(p, q)| prior_residual(p, q, scale, cfg.pose_prior_centre_factor).norm_squared())
            .sum::<f64>(),
        w,
    )
}

/// The pose prior's residual `(sqrt(f) (c - c0) / scale, log(R R0^T))`: the camera centre's offset relative to the
/// scene scale (median depth), weighted by the centre factor `f`, and the rotation offset in radians. Not `log(T T0^-1)`: its translation part of a camera
/// turned about its own centre is `-phi x c`, so that a prior on it prefers turning the camera about the world
/// origin, which moves the centre (by 0.5 phi at a distance of 0.5 from the origin).
fn prior_residual(p: &Pose, q: &Pose, scale: f64, f: f64) -> Vector6<f64> {
    let dc = (p.t - q.t) * (f.sqrt() / scale);
    let dr = nevstereo_geom::so3::log(&(p.r * q.r.transpose()));
    Vector6::new(dc.x, dc.y, dc.z, dr.x, dr.y, dr.z)
}

/// Jacobian of [`prior_residual`] with respect to the left increment `exp(xi) * p` at `xi = 0` (rotation part
/// to first order in the offset): `dc = rho + phi x c`, `dR = phi`.
fn prior_jacobian(p: &Pose, scale: f64, f: f64) -> Matrix6<f64> {
    let mut j = Matrix6::zeros();
    let scale = scale / f.sqrt();
    let hc = nevstereo_geom::so3::hat(&p.t);
    for a in 0..3 {
        j[(a, a)] = 1.0 / scale;
        j[(3 + a, 3 + a)] = 1.0;
        for b in 0..3 {
            j[(a, 3 + b)] = -hc[(a, b)] / scale;
        }
    }
    j
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prior_jacobian_matches_finite_differences() {
        let p = Pose::exp(&Vector6::new(0.3, -0.2, 0.5, 0.1, 0.4, -0.2));
        let q = p.retract(&Vector6::new(0.01, -0.02, 0.005, 0.003, -0.004, 0.002));
        let (scale, h, f) = (0.7, 1e-6, 4.0);
        let j = prior_jacobian(&p, scale, f);
        for k in 0..6 {
            let e = Vector6::ith(k, h);
            let fd = (prior_residual(&p.retract(&e), &q, scale, f) - prior_residual(&p.retract(&(-e)), &q, scale, f))
                / (2.0 * h);
            // the rotation part is exact to first order in the (small) offset from q
            let err = (fd - j.column(k)).norm();
            assert!(err < 0.02 * (1.0 + fd.norm()), "column {k}: fd {fd:?} vs {:?}", j.column(k));
        }
        // a camera turned about its own centre: no translation residual
        let turn = Pose { r: nevstereo_geom::so3::exp(&Vector3::new(0.0, 0.01, 0.0)) * p.r, t: p.t };
        assert!(prior_residual(&turn, &p, scale, f).fixed_rows::<3>(0).norm() < 1e-15);
    }

    #[test]
    fn normals_of_a_tilted_plane() {
        let cam = Pinhole::new(60.0, 60.0, 40.0, 30.0, 80, 60);
        // plane n . X = 3 in camera coordinates, n tilted
        let n = Vector3::new(0.3, -0.4, -1.0).normalize();
        let mut d = DepthMap::new(80, 60, 1);
        for y in 0..60 {
            for x in 0..80 {
                let r = cam.unproject(x as f64 + 0.5, y as f64 + 0.5, 1.0);
                d.set(x, y, 0, (-3.0 / n.dot(&r)) as f32);
            }
        }
        let mask = vec![true; 80 * 60];
        let nm = normals_from_depth(&cam, &d, &mask, 3, 0.2);
        let mut worst = 0.0f64;
        for y in 5..55 {
            for x in 5..75 {
                let v = nm[y * 80 + x];
                let m = Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64);
                worst = worst.max(m.dot(&n).clamp(-1.0, 1.0).acos().to_degrees());
            }
        }
        // box-smoothed depth is not exactly planar on a tilted plane (depth is not affine in pixels): a few degrees
        assert!(worst < 4.0, "normal error {worst} deg");
    }
}
