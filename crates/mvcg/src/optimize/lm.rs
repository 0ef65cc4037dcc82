//! One damped Gauss-Newton (Levenberg-Marquardt) step: the active parameters, up to four damped solves with the
//! pose update capped per view, the candidate's loss on the step's samples and its acceptance.

use super::gauge::{pose_prior, scale_gauge};
use super::hessian::BlockHessian;
use super::system::{Samples, System, evaluate};
use super::{Problem, State};
use crate::correction::DepthCorrection;
use nalgebra::Vector6;
use nevstereo_geom::Pose;

/// What a step did.
pub(super) struct StepOutcome {
    /// Whether a candidate was accepted.
    pub(super) accepted: bool,
    /// Total loss of the last candidate (the start loss when none was tried).
    pub(super) loss_candidate: f64,
    /// Largest rotation (degrees) and camera-centre update of a view, means over the moved views.
    pub(super) max_rot: f64,
    pub(super) max_tr: f64,
    pub(super) mean_rot: f64,
    pub(super) mean_tr: f64,
    /// Candidates rejected by the geometric guard.
    pub(super) guard_rejections: usize,
}

/// The parameters the step optimises (ascending): per refinable view its pose (when free and not the gauge) and the
/// correction entries the data touch (when `corrections_free`, see [`crate::MvcgConfig::pose_only_intervals`]). The gauge view's pose fixes the rigid motion of its component; the scale
/// gauge the common scale.
pub(super) fn active_parameters(
    prob: &Problem,
    h: &BlockHessian,
    poses_free: bool,
    corrections_free: bool,
) -> Vec<usize> {
    let (v, bsz) = (prob.cams.len(), prob.bsz);
    let mut active = Vec::with_capacity(v * bsz);
    for i in 0..v {
        if !prob.refinable[i] {
            continue;
        }
        if poses_free && !prob.gauge[i] {
            active.extend(i * bsz..i * bsz + 6);
        }
        if !corrections_free {
            continue;
        }
        active.extend((i * bsz + 6..(i + 1) * bsz).filter(|&k| h.diag(k) > 0.0));
    }
    active
}

/// Tries up to four damped solves of `sys` over `active`; accepts the first candidate that lowers the loss (and
/// passes the geometric guard when the photometric term is active, `nerf_on`) and updates the state and the damping.
pub(super) fn damped_step(
    prob: &Problem,
    st: &mut State,
    init_poses: &[Pose],
    sys: &System,
    samples: &[Samples],
    active: &[usize],
    nerf_on: bool,
) -> StepOutcome {
    let cfg = prob.cfg;
    let mut o = StepOutcome {
        accepted: false,
        loss_candidate: sys.loss,
        max_rot: 0.0,
        max_tr: 0.0,
        mean_rot: 0.0,
        mean_tr: 0.0,
        guard_rejections: 0,
    };
    let lm_before = st.lm_lambda;
    if !active.is_empty() && sys.num_geo > 0 {
        for attempt in 0..4 {
            let Some(delta) = st.solver.solve_damped(&sys.h, &sys.g, active, st.lm_lambda, sys.rank1.as_ref()) else {
                st.lm_lambda = (st.lm_lambda * 10.0).min(1e8);
                continue;
            };
            let (cand_poses, cand_corr, capped) = candidate(prob, &st.poses, &st.corr, active, delta.as_slice());
            if capped && cfg.lm_cap_raises_damping && attempt < 3 {
                // a step beyond the trust region: damp it into the region rather than scale it down
                st.lm_lambda = (st.lm_lambda * 10.0).max(cfg.lm_lambda_init).min(1e8);
                continue;
            }
            let depth_cand = evaluate(prob, &cand_poses, &cand_corr, samples, sys.ng, sys.nv);
            let base_cand =
                depth_cand + pose_prior(&cand_poses, init_poses, prob.scale, cfg).0 + scale_gauge(prob, &cand_corr);
            let mut lc = base_cand;
            if nerf_on {
                lc += cfg.lambda_nerf * st.nerf.model_loss(&cand_poses, cfg);
            }
            o.loss_candidate = lc;
            // the geometric guard: with the photometric term active a step must not raise the loss without
            // it (depth cost, pose prior, scale gauge: the acceptance test of the depth-only path, so that
            // a vanishing lambda_nerf gives the depth-only result)
            let guard_ok =
                !(cfg.nerf_geo_guard && nerf_on) || base_cand <= sys.depth_cost + sys.loss_prior + sys.loss_scale;
            if !guard_ok {
                o.guard_rejections += 1;
            }
            if lc.is_finite() && lc <= sys.loss && guard_ok {
                o.accepted = true;
                (o.max_rot, o.max_tr, o.mean_rot, o.mean_tr) = update_sizes(&st.poses, &cand_poses);
                st.poses = cand_poses;
                st.corr = cand_corr;
                if !(capped && cfg.lm_cap_raises_damping) {
                    st.lm_lambda = (st.lm_lambda / 3.0).max(cfg.lm_lambda_min);
                }
                break;
            }
            st.lm_lambda = (st.lm_lambda * 4.0).min(1e8);
        }
    }
    if !o.accepted && nerf_on {
        // a rejected step with the photometric term (e.g. by the geometric guard) leaves the damping of the
        // depth BA as it was: raised four times it would slow the depth-only steps that follow
        st.lm_lambda = lm_before;
    }
    o
}

/// The candidate state of the solution `delta` over the active indices, with every view's pose update capped by
/// the trust region (`max_step_rot_deg`, `max_step_trans_rel` of the scene scale), and whether a view was capped.
fn candidate(
    prob: &Problem,
    poses: &[Pose],
    corr: &[DepthCorrection],
    active: &[usize],
    delta: &[f64],
) -> (Vec<Pose>, Vec<DepthCorrection>, bool) {
    let (cfg, v, bsz) = (prob.cfg, poses.len(), prob.bsz);
    let p = v * bsz;
    let mut full = vec![0.0; p];
    for (k, &idx) in active.iter().enumerate() {
        full[idx] = delta[k];
    }
    // trust region: cap the pose update of every view
    let (cap_rot, cap_tr) = (cfg.max_step_rot_deg.to_radians(), cfg.max_step_trans_rel * prob.scale);
    let mut capped = false;
    for i in 0..v {
        let d = &mut full[i * bsz..i * bsz + 6];
        let rn = (d[3] * d[3] + d[4] * d[4] + d[5] * d[5]).sqrt();
        let tn = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let f = (if rn > cap_rot { cap_rot / rn } else { 1.0 }).min(if tn > cap_tr { cap_tr / tn } else { 1.0 });
        if f < 1.0 {
            d.iter_mut().for_each(|x| *x *= f);
            capped = true;
        }
    }
    let mut cand_poses = poses.to_vec();
    let mut cand_corr = corr.to_vec();
    for i in 0..v {
        let d = &full[i * bsz..(i + 1) * bsz];
        if d[..6].iter().any(|x| *x != 0.0) {
            cand_poses[i] = poses[i].retract(&Vector6::from_column_slice(&d[..6]));
        }
        cand_corr[i].add(&d[6..]);
    }
    (cand_poses, cand_corr, capped)
}

/// `(max rotation deg, max centre shift, mean rotation deg, mean centre shift)` over the views that moved.
fn update_sizes(poses: &[Pose], cand: &[Pose]) -> (f64, f64, f64, f64) {
    let (mut max_rot, mut max_tr, mut mean_rot, mut mean_tr) = (0.0f64, 0.0f64, 0.0, 0.0);
    let mut n = 0usize;
    for i in 0..poses.len() {
        if cand[i] != poses[i] {
            let rot = poses[i].rotation_angle_to(&cand[i]).to_degrees();
            let tr = (cand[i].t - poses[i].t).norm();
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
    (max_rot, max_tr, mean_rot, mean_tr)
}
