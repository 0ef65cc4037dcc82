//! The normal equations of a step: the dense BA's geometric term and the vote term linearised per view, the ridge
//! on the correction grid and the pose prior, assembled into the block-sparse Hessian ([`BlockHessian`]); the loss
//! of a candidate on the same samples.

use super::Problem;
use super::gauge::{add_pose_prior, add_scale_gauge, pose_prior, scale_gauge};
use super::hessian::BlockHessian;
use crate::config::MvcgConfig;
use crate::correction::DepthCorrection;
use crate::geo::{GeoCorr, SparseRow, ViewState, VoteSample, geo_linearise, geo_residual, huber};
use nalgebra::DVector;
use nevstereo_geom::Pose;
use rayon::prelude::*;

/// The samples of one view: geometric correspondences and vote samples ([`super::samples::build_samples`]).
pub(super) type Samples = (Vec<GeoCorr>, Vec<VoteSample>);

/// The linearised depth problem of one step (the photometric term is added by the caller).
pub(super) struct System {
    /// Gauss-Newton Hessian (block-sparse: a view's own block and one per neighbouring pair).
    pub(super) h: BlockHessian,
    /// Gradient.
    pub(super) g: DVector<f64>,
    /// Geometric correspondences over all views.
    pub(super) num_geo: usize,
    /// Normalisers of the geometric and the vote term (counts, at least 1).
    pub(super) ng: f64,
    pub(super) nv: f64,
    /// Sums of the geometric and the (confidence-weighted) vote losses.
    pub(super) lg: f64,
    pub(super) lv: f64,
    /// The depth cost (geometric + vote + ridge) on this step's samples, as [`evaluate`] computes it.
    pub(super) depth_cost: f64,
    /// Pose prior and scale gauge losses.
    pub(super) loss_prior: f64,
    pub(super) loss_scale: f64,
    /// The scale gauge's rank-one Hessian `c u u^T`: `(c, the indices where u is 1)` ([`add_scale_gauge`]).
    pub(super) rank1: Option<(f64, Vec<usize>)>,
    /// Total loss at the start of the step.
    pub(super) loss: f64,
}

/// Linearises every view on its samples and assembles the normal equations with the ridge, the pose prior (when
/// the poses are free) and the scale gauge (its gradient; its rank-one Hessian kept apart for the solver).
pub(super) fn assemble(
    prob: &Problem,
    poses: &[Pose],
    corr: &[DepthCorrection],
    init_poses: &[Pose],
    samples: &[Samples],
    poses_free: bool,
) -> System {
    let (cfg, v, bsz) = (prob.cfg, poses.len(), prob.bsz);
    let num_geo: usize = samples.iter().map(|s| s.0.len()).sum();
    let num_vote: usize = samples.iter().map(|s| s.1.len()).sum();
    let ng = num_geo.max(1) as f64;
    let nv = num_vote.max(1) as f64;
    // linearise
    let acc: Vec<ViewAcc> =
        (0..v).into_par_iter().map(|i| linearise_view(prob, poses, corr, i, &samples[i], bsz)).collect();
    let mut h = BlockHessian::new(bsz, &prob.nbrs);
    let mut g = DVector::<f64>::zeros(v * bsz);
    let (mut lg, mut lv) = (0.0, 0.0);
    for (i, a) in acc.iter().enumerate() {
        lg += a.loss_geo;
        lv += a.loss_vote;
        let e2 = 2 * bsz;
        for (slot, &j) in prob.nbrs[i].iter().enumerate() {
            let gb = &a.edge_g[slot * e2..(slot + 1) * e2];
            for (r, gv) in gb.iter().enumerate() {
                let idx = if r < bsz { i * bsz + r } else { j * bsz + r - bsz };
                g[idx] += gv / ng;
            }
            h.add_edge(i, j, &a.edge_h[slot * e2 * e2..(slot + 1) * e2 * e2], 1.0 / ng);
        }
        let wv = cfg.lambda_vote / nv;
        for r in 0..bsz {
            g[i * bsz + r] += a.self_g[r] * wv;
            for c in 0..bsz {
                h.add_diag(i, r, c, a.self_h[r * bsz + c] * wv);
            }
        }
    }
    let (loss_reg, reg_w) = grid_reg(corr, cfg);
    for (i, c) in corr.iter().enumerate() {
        for (k, gv) in c.grid.iter().enumerate() {
            h.add_diag(i, 8 + k, 8 + k, 2.0 * reg_w);
            g[i * bsz + 8 + k] += 2.0 * reg_w * gv;
        }
    }
    let (loss_prior, prior_w) = pose_prior(poses, init_poses, prob.scale, cfg);
    if poses_free && prior_w > 0.0 {
        add_pose_prior(prob, poses, init_poses, prior_w, &mut h, &mut g);
    }
    let loss_scale = scale_gauge(prob, corr);
    let rank1 = add_scale_gauge(prob, corr, &mut g);
    // the depth cost (geometric + vote + ridge) on this step's samples, as `evaluate` computes it
    let depth_cost = lg / ng + cfg.lambda_vote * lv / nv + loss_reg;
    let loss = depth_cost + loss_prior + loss_scale;
    System { h, g, num_geo, ng, nv, lg, lv, depth_cost, loss_prior, loss_scale, rank1, loss }
}

/// The normal-equation blocks of one view: one `2 bsz x 2 bsz` block per neighbour edge, its own vote block.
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

/// Linearises the geometric and vote samples of view `i` at the current state.
fn linearise_view(
    prob: &Problem,
    poses: &[Pose],
    corr: &[DepthCorrection],
    i: usize,
    (geo, vsm): &Samples,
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
pub(super) fn grid_reg(corr: &[DepthCorrection], cfg: &MvcgConfig) -> (f64, f64) {
    let w = cfg.grid_reg / corr.len().max(1) as f64;
    (w * corr.iter().flat_map(|c| c.grid.iter()).map(|g| g * g).sum::<f64>(), w)
}

/// Geometric + vote + ridge loss of a candidate on fixed samples.
pub(super) fn evaluate(
    prob: &Problem,
    poses: &[Pose],
    corr: &[DepthCorrection],
    samples: &[Samples],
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
