//! The votes of the current state (SPEC.md section 7): kept masks at the annealed thresholds, the dense BA's
//! sample masks and normals, and the consistency check of an ended interval.

use super::Problem;
use super::normals::normals_from_depth;
use crate::correction::DepthCorrection;
use crate::vote::{VoteView, vote_all};
use nevstereo_geom::{DepthMap, Pose};
use rayon::prelude::*;

/// Votes, kept pixels and masks of every view, and the normals the dense BA uses.
pub(super) struct VoteState {
    pub(super) votes: Vec<Vec<u8>>,
    pub(super) kept: Vec<Vec<u32>>,
    pub(super) mask: Vec<Vec<bool>>,
    /// Pixels the dense BA samples (kept at the BA thresholds, see [`crate::MvcgConfig::ba_tau_depth`]).
    pub(super) ba_kept: Vec<Vec<u32>>,
    pub(super) ba_mask: Vec<Vec<bool>>,
    pub(super) normals: Vec<Vec<[f32; 3]>>,
    pub(super) kept_fraction: f64,
}

/// The consistency check of an ended interval: the votes of its start state `(p0, c0)` at the thresholds `th`, and
/// whether the interval is to be reverted (the start state keeps more than `revert_margin` more of the valid pixels
/// than the current state, whose votes are `vs`).
pub(super) fn check_interval(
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

/// Votes, kept masks and normals with the current poses and corrections: the filter at the annealed thresholds
/// `(tau_d, tau_r)`, the dense BA's sample mask at `max(annealed, ba)` thresholds.
pub(super) fn revote(
    prob: &Problem,
    poses: &[Pose],
    corr: &[DepthCorrection],
    (tau_d, tau_r): (f64, f64),
) -> VoteState {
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
