//! The Mv-CG loop: voting, then damped Gauss-Newton (Levenberg-Marquardt) steps on
//! `L = L_geo + lambda_vote L_vote + lambda_nerf L_nerf (+ a small ridge on the grid)`, with the annealed
//! thresholds, votes recomputed at every coupling interval and the photometric term coupled in every
//! `coupling_interval` steps after the warm-up.
//!
//! [`run`] is the loop; the parts live next to it: the input checks and the fixed problem (`inputs`), the votes
//! of the current state and the interval check (`votes`, with `normals`), the step's samples (`samples`), its
//! normal equations (`system`, with the gauge and the pose prior in `gauge`), the damped step (`lm`), the
//! photometric term (`photometric`) and the output types (`report`).

mod gauge;
mod hessian;
mod inputs;
mod lm;
mod normals;
mod photometric;
mod report;
mod samples;
mod solve;
mod system;
mod votes;

pub use report::{MvcgOutput, StepLog, ViewReport};

use crate::config::MvcgConfig;
use crate::correction::DepthCorrection;
use crate::neighbours::NeighbourSource;
use crate::vote::confidence_map;
use crate::{MvcgError, ViewInput};
use nevstereo_geom::{ConfidenceMap, DepthMap, Pinhole, Pose, ViewRenderer};
use nevstereo_io::SparsePoints;
use photometric::{CouplingLog, Photometric};
use rayon::prelude::*;
use std::time::Instant;
use system::Samples;
use votes::{VoteState, check_interval, revote};

/// The fixed part of the problem ([`inputs::build_problem`]).
struct Problem<'a> {
    cams: Vec<Pinhole>,
    /// Input depth, NaN where invalid.
    raw: Vec<DepthMap>,
    nbrs: Vec<Vec<usize>>,
    /// How the neighbours were chosen.
    nsrc: Vec<NeighbourSource>,
    refinable: Vec<bool>,
    gauge: Vec<bool>,
    total_valid: usize,
    /// Valid and non-finite input depth pixels per view.
    valid: Vec<usize>,
    nonfinite: Vec<usize>,
    /// Median valid depth (the scene scale for the translation cap).
    scale: f64,
    /// Parameters per view (pose, affine, grid).
    bsz: usize,
    cfg: &'a MvcgConfig,
}

/// What the steps change.
struct State {
    poses: Vec<Pose>,
    corr: Vec<DepthCorrection>,
    /// Votes at the current thresholds (recomputed at every coupling interval).
    vs: VoteState,
    lm_lambda: f64,
    /// The state at the start of the current interval of free poses, for the consistency check.
    snapshot: Option<(Vec<Pose>, Vec<DepthCorrection>)>,
    reverted_intervals: usize,
    nerf: Photometric,
    /// The sparse solver (its symbolic factorisation is reused while the active set is unchanged).
    solver: solve::SparseSolver,
}

/// The inputs of every step.
struct Inputs<'a> {
    prob: &'a Problem<'a>,
    views: &'a [ViewInput],
    renderer: Option<&'a dyn ViewRenderer>,
    init_poses: &'a [Pose],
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
    let init_poses: Vec<Pose> = views.iter().map(|x| x.pose).collect();
    let prob = inputs::build_problem(views, &init_poses, points, cfg)?;
    let nerf = Photometric::new(views, renderer, cfg);
    let corr: Vec<DepthCorrection> =
        (0..views.len()).map(|_| DepthCorrection::identity(cfg.grid_w, cfg.grid_h)).collect();
    let vs = revote(&prob, &init_poses, &corr, cfg.thresholds_at(0));
    let mut st = State {
        poses: init_poses.clone(),
        corr,
        vs,
        lm_lambda: cfg.lm_lambda_init.max(cfg.lm_lambda_min),
        snapshot: None,
        reverted_intervals: 0,
        nerf,
        solver: solve::SparseSolver::default(),
    };
    let inp = Inputs { prob: &prob, views, renderer, init_poses: &init_poses };
    let mut log = Vec::with_capacity(cfg.total_steps);
    let mut step_time = 0.0;
    for step in 0..cfg.total_steps {
        let l = run_step(&inp, &mut st, step)?;
        step_time += l.ms;
        log.push(l);
    }
    let reverted_to_input = final_vote(&prob, &mut st, &mut log, &init_poses);
    let (depth, confidence, reports) = outputs(&prob, &st, views, &init_poses);
    let steps = cfg.total_steps.max(1) as f64;
    Ok(MvcgOutput {
        poses: st.poses,
        depth,
        confidence,
        views: reports,
        log,
        photometric: st.nerf.on,
        photometric_note: st.nerf.note,
        kept_fraction: st.vs.kept_fraction,
        seconds: t0.elapsed().as_secs_f64(),
        seconds_per_step: step_time / steps / 1e3,
        reverted_intervals: st.reverted_intervals,
        reverted_to_input,
    })
}

/// One step: the votes at a new interval (and the check of the ended one), the samples, the normal equations,
/// the photometric coupling and the damped step.
fn run_step(inp: &Inputs, st: &mut State, step: usize) -> Result<StepLog, MvcgError> {
    let (prob, cfg) = (inp.prob, inp.prob.cfg);
    let ts = Instant::now();
    let (tau_d, tau_r) = cfg.thresholds_at(step);
    let revoted = step > 0 && step.is_multiple_of(cfg.coupling_interval);
    let reset = step == cfg.warmup_steps && step > 0 && cfg.reset_corrections_after_warmup;
    // the warm-up's corrections were fitted to the unrefined poses and absorb their errors (pose and depth
    // correction are nearly degenerate on depth alone); they are refitted jointly with the poses
    let reset_corrections =
        |st: &mut State| st.corr.iter_mut().for_each(|c| *c = DepthCorrection::identity(cfg.grid_w, cfg.grid_h));
    if reset && cfg.revote_after_reset {
        reset_corrections(st);
    }
    let (mut interval_reverted, mut checked) = (false, None);
    if revoted {
        (interval_reverted, checked) = revote_and_check(prob, st, (tau_d, tau_r));
    } else if reset && cfg.revote_after_reset {
        // the release between two intervals: the votes of the reset corrections
        st.vs = revote(prob, &st.poses, &st.corr, (tau_d, tau_r));
    }
    let poses_free = step >= cfg.warmup_steps;
    let corrections_released = cfg.pose_only_intervals > 0
        && step == cfg.warmup_steps + cfg.pose_only_intervals * cfg.coupling_interval
        && step > 0;
    if cfg.lm_reset_at_release && ((step == cfg.warmup_steps && step > 0) || corrections_released) {
        // new parameters enter: the damping of the previous problem (often ~1e-28 after a warm-up of accepted
        // steps) says nothing about them
        st.lm_lambda = cfg.lm_lambda_init.max(cfg.lm_lambda_min);
    }
    if reset && !cfg.revote_after_reset {
        reset_corrections(st);
    }
    if poses_free && cfg.revert_inconsistent_intervals && st.snapshot.is_none() {
        st.snapshot = Some((st.poses.clone(), st.corr.clone()));
    }
    let coupled = st.nerf.on
        && poses_free
        && step >= cfg.warmup_steps + cfg.nerf_first_coupling * cfg.coupling_interval
        && (step - cfg.warmup_steps).is_multiple_of(cfg.coupling_interval);
    // correspondences and vote samples for this step
    let samples: Vec<Samples> = (0..prob.cams.len())
        .into_par_iter()
        .map(|i| samples::build_samples(prob, &st.vs, &st.poses, &st.corr, i, step, tau_d))
        .collect();
    let mut sys = system::assemble(prob, &st.poses, &st.corr, inp.init_poses, &samples, poses_free);
    // photometric coupling: relinearise at the coupling steps, then the held quadratic models
    let nerf_log = if coupled {
        st.nerf.couple(prob, inp.views, inp.renderer, &st.poses, inp.init_poses, step)?
    } else {
        CouplingLog::default()
    };
    let mut loss_nerf = None;
    if st.nerf.on
        && poses_free
        && (coupled || cfg.nerf_hold_linearisation)
        && let Some(ln) = st.nerf.add_to_system(prob, &st.poses, &mut sys.h, &mut sys.g)
    {
        loss_nerf = Some(ln);
        sys.loss += cfg.lambda_nerf * ln;
    }
    let coupled = coupled && st.nerf.on;
    let corrections_free = !poses_free || step >= cfg.warmup_steps + cfg.pose_only_intervals * cfg.coupling_interval;
    let active = lm::active_parameters(prob, &sys.h, poses_free, corrections_free);
    let o = lm::damped_step(prob, st, inp.init_poses, &sys, &samples, &active, loss_nerf.is_some());
    let ms = ts.elapsed().as_secs_f64() * 1e3;
    let log = StepLog {
        step,
        poses_free,
        coupled,
        revoted,
        interval_reverted,
        kept_fraction_interval_start: checked.map(|c| c.0),
        kept_fraction_checked: checked.map(|c| c.1),
        loss_geo: sys.lg / sys.ng,
        loss_vote: sys.lv / sys.nv,
        loss_nerf,
        nerf_pixels: nerf_log.pixels,
        nerf_views_input_preferred: nerf_log.views_input_preferred,
        nerf_input_loss_ratio: nerf_log.input_loss_ratio,
        guard_rejections: o.guard_rejections,
        loss: sys.loss,
        loss_candidate: o.loss_candidate,
        accepted: o.accepted,
        lm_lambda: st.lm_lambda,
        num_geo: sys.num_geo,
        kept_fraction: st.vs.kept_fraction,
        tau_depth: tau_d,
        tau_reproj: tau_r,
        max_rot_update_deg: o.max_rot,
        max_trans_update: o.max_tr,
        mean_rot_update_deg: o.mean_rot,
        mean_trans_update: o.mean_tr,
        ms,
    };
    if !cfg.nerf_hold_linearisation {
        // the model acts at its coupling step only
        st.nerf.clear();
    }
    Ok(log)
}

/// Revotes at the thresholds `th` at the start of an interval and checks the ended interval against its start
/// state, reverting it when it lowered the consistency. Returns `(reverted, (start kept fraction, ended kept
/// fraction) when checked)`.
fn revote_and_check(prob: &Problem, st: &mut State, th: (f64, f64)) -> (bool, Option<(f64, f64)>) {
    st.vs = revote(prob, &st.poses, &st.corr, th);
    let mut reverted = false;
    let mut checked = None;
    if let Some((p0, c0)) = st.snapshot.take() {
        let (old, revert) = check_interval(prob, &st.vs, &p0, &c0, th);
        checked = Some((old.kept_fraction, st.vs.kept_fraction));
        if revert {
            st.poses = p0;
            st.corr = c0;
            st.vs = old;
            reverted = true;
            st.reverted_intervals += 1;
        }
    }
    (reverted, checked)
}

/// The final vote at the end thresholds (the last interval checked like the others, its outcome in the last log
/// line), then, with [`MvcgConfig::revert_to_input`], the check of the whole run against the input: returns whether
/// the input state was restored.
fn final_vote(prob: &Problem, st: &mut State, log: &mut [StepLog], init_poses: &[Pose]) -> bool {
    let cfg = prob.cfg;
    let end = (cfg.tau_depth_end, cfg.tau_reproj_end);
    st.vs = revote(prob, &st.poses, &st.corr, end);
    if let Some((p0, c0)) = st.snapshot.take() {
        let (old, revert) = check_interval(prob, &st.vs, &p0, &c0, end);
        if let Some(l) = log.last_mut() {
            l.kept_fraction_interval_start = Some(old.kept_fraction);
            l.kept_fraction_checked = Some(st.vs.kept_fraction);
            l.interval_reverted = revert;
        }
        if revert {
            st.poses = p0;
            st.corr = c0;
            st.vs = old;
            st.reverted_intervals += 1;
        }
    }
    if st.reverted_intervals > 0 {
        tracing::warn!(
            "Mv-CG: {} interval(s) of pose updates reverted: they lowered the multi-view consistency",
            st.reverted_intervals
        );
    }
    if !cfg.revert_to_input {
        return false;
    }
    // the interval checks compare each interval with its own start (within a margin); this compares the run's
    // result with its input, so that the output is never less consistent than the input by the method's own measure
    let identity: Vec<DepthCorrection> =
        (0..init_poses.len()).map(|_| DepthCorrection::identity(cfg.grid_w, cfg.grid_h)).collect();
    let input = revote(prob, init_poses, &identity, end);
    if input.kept_fraction <= st.vs.kept_fraction + cfg.revert_margin {
        return false;
    }
    tracing::warn!(
        "Mv-CG: the input poses keep {:.1}% of the pixels at the end thresholds, the refined ones {:.1}%: the input \
         poses are returned",
        100.0 * input.kept_fraction,
        100.0 * st.vs.kept_fraction
    );
    st.poses = init_poses.to_vec();
    st.corr = identity;
    st.vs = input;
    true
}

/// The filtered, corrected depth maps (0 where rejected), the confidence maps and the per-view reports of the
/// final state.
fn outputs(
    prob: &Problem,
    st: &State,
    views: &[ViewInput],
    init_poses: &[Pose],
) -> (Vec<DepthMap>, Vec<ConfidenceMap>, Vec<ViewReport>) {
    let (cfg, v) = (prob.cfg, views.len());
    let (poses, corr, vs) = (&st.poses, &st.corr, &st.vs);
    let (valid, nonfinite) = (&prob.valid, &prob.nonfinite);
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
            neighbour_source: prob.nsrc[i],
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
    (depth, confidence, reports)
}
