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
    // the relative depth disagreement of each correspondence (for the visibility test)
    let mut disagreement = Vec::with_capacity(geo.capacity());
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
            let Some(d_j) = sample_depth_bilinear(&prob.raw[j], q.x, q.y, cfg.geo_interp_tol, cfg.geo_interp_inverse)
            else {
                continue;
            };
            let w_j = corr[j].weights(q.x, q.y, cj.width, cj.height);
            let dj2 = corr[j].scale_at(&w_j) * d_j + corr[j].b;
            if dj2 <= 0.0 || (xj.z - dj2).abs() > gate * dj2 {
                continue;
            }
            disagreement.push((xj.z - dj2) / dj2);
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
    if cfg.geo_visibility_k > 0.0 {
        let floor = visibility_floor(cfg, step, gate);
        geo = visibility_test(geo, &disagreement, prob.nbrs[i].len(), cfg.geo_visibility_k, floor);
    }
    (geo, vsm)
}

/// The visibility test's smallest tolerance at `step`: the fixed `gate` until the poses are released, then narrowing
/// geometrically to [`crate::MvcgConfig::geo_visibility_floor`] at the start of the last interval. A narrow test from
/// the start locks the poses where they are (the correspondences that would move them are the ones it rejects).
fn visibility_floor(cfg: &crate::MvcgConfig, step: usize, gate: f64) -> f64 {
    let start = cfg.warmup_steps;
    let end = cfg.total_steps.saturating_sub(cfg.coupling_interval).max(start + 1);
    let f = ((step.saturating_sub(start)) as f64 / (end - start) as f64).clamp(0.0, 1.0);
    let floor = cfg.geo_visibility_floor.min(gate);
    gate * (floor / gate).powf(f)
}

/// The visibility test per neighbouring pair ([`crate::MvcgConfig::geo_visibility_k`]): keeps a correspondence when
/// its relative depth disagreement `e` lies within `max(floor, k 1.4826 MAD)` of the median of its pair's `e`.
fn visibility_test(geo: Vec<GeoCorr>, e: &[f64], slots: usize, k: f64, floor: f64) -> Vec<GeoCorr> {
    let mut per: Vec<Vec<f64>> = vec![vec![]; slots];
    for (c, &x) in geo.iter().zip(e) {
        per[c.slot].push(x);
    }
    let bounds: Vec<(f64, f64)> = per
        .into_iter()
        .map(|mut v| {
            if v.is_empty() {
                return (0.0, 0.0);
            }
            let med = median(&mut v);
            let mut dev: Vec<f64> = v.iter().map(|x| (x - med).abs()).collect();
            (med, (k * 1.4826 * median(&mut dev)).max(floor))
        })
        .collect();
    geo.into_iter()
        .zip(e)
        .filter(|(c, x)| {
            let (med, tol) = bounds[c.slot];
            (**x - med).abs() <= tol
        })
        .map(|(c, _)| c)
        .collect()
}

/// The median of `v` (reorders it; `v` not empty).
fn median(v: &mut [f64]) -> f64 {
    let m = v.len() / 2;
    let (_, x, _) = v.select_nth_unstable_by(m, |a, b| a.total_cmp(b));
    *x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corr(slot: usize) -> GeoCorr {
        GeoCorr {
            j: slot + 1,
            slot,
            p: (0.5, 0.5),
            d_i: 1.0,
            w_i: Default::default(),
            q: (0.5, 0.5),
            d_j: 1.0,
            w_j: Default::default(),
            n_cam: Vector3::new(0.0, 0.0, -1.0),
            z0: 1.0,
        }
    }

    /// Occluded points (the neighbour sees a surface 5% nearer) are rejected, the pair's own spread kept, each pair
    /// with its own tolerance.
    #[test]
    fn visibility_test_rejects_occluded_points_per_pair() {
        let mut geo = vec![];
        let mut e = vec![];
        for k in 0..200 {
            // pair 0: exact depth (tiny spread) with 10% occluded points; pair 1: 1% noise, offset 0.5%
            geo.push(corr(0));
            e.push(if k % 10 == 0 { 0.05 } else { 1e-4 * ((k % 7) as f64 - 3.0) });
            geo.push(corr(1));
            e.push(0.005 + 0.01 * ((k % 9) as f64 - 4.0) / 4.0);
        }
        let kept = visibility_test(geo, &e, 2, 3.0, 0.002);
        let n0 = kept.iter().filter(|c| c.slot == 0).count();
        let n1 = kept.iter().filter(|c| c.slot == 1).count();
        assert_eq!(n0, 180, "pair 0 keeps the visible points only");
        assert_eq!(n1, 200, "pair 1 keeps its whole spread");
    }
}
