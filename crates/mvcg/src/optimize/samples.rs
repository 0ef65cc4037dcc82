//! The samples of a step: the vote samples (kept pixels and their confidence) and the geometric correspondences of
//! the dense BA (kept pixels of a view against its neighbours' depth), fixed for a coupling interval.

use super::Problem;
use super::votes::VoteState;
use crate::correction::DepthCorrection;
use crate::geo::{GeoCorr, VoteSample};
use crate::vote::sample_depth_bilinear;
use nevstereo_geom::{Pose, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The random stream of `(step, view, stream)` for the run's seed.
pub(super) fn step_rng(seed: u64, step: usize, view: usize, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
    rng.set_stream(stream.wrapping_mul(1 << 40) ^ ((step as u64) << 20) ^ view as u64);
    rng
}

/// The vote samples and geometric correspondences of view `i` at `step` (see [`VoteState`]).
pub(super) fn build_samples(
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
