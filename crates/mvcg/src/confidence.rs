//! The multi-view confidence of a set of depth maps with given poses, as a stage of its own (SPEC.md section 7):
//! neighbour selection, voting at fixed thresholds, `votes / N` maps, and the `min_votes` rule. The pipeline
//! runs it on the final stereo depth with the refined poses (which pixels the mesh fuses).

use crate::config::{MvcgConfig, VoteThresholds};
use crate::neighbours::select_neighbours;
use crate::vote::{VoteView, confidence_map, vote_all};
use nevstereo_geom::{ConfidenceMap, DepthMap};
use nevstereo_io::SparsePoints;

/// The confidence maps `votes / N` (`N = cfg.num_neighbors`) of the views: the neighbours of every view with valid
/// depth (by shared `points` when given, else geometric, with `cfg`'s `num_neighbors`, `max_axis_angle_deg`,
/// `min_shared_points`), then the depth and forward-backward reprojection tests of every pixel against them at
/// the thresholds `th.tau_depth`, `th.tau_reproj`. Pixels without valid depth have confidence 0.
pub fn confidence(
    views: &[VoteView],
    points: Option<&SparsePoints>,
    cfg: &MvcgConfig,
    th: &VoteThresholds,
) -> Vec<ConfidenceMap> {
    let poses: Vec<_> = views.iter().map(|v| *v.pose).collect();
    let usable: Vec<bool> = views.iter().map(|v| v.depth.data.iter().any(|&z| DepthMap::valid_depth(z))).collect();
    let (nb, _) =
        select_neighbours(&poses, &usable, points, cfg.num_neighbors, cfg.max_axis_angle_deg, cfg.min_shared_points);
    let votes = vote_all(views, &nb, th.tau_depth, th.tau_reproj);
    votes.iter().zip(views).map(|(v, w)| confidence_map(v, w.depth.width, w.depth.height, cfg.num_neighbors)).collect()
}

/// The `min_votes` rule on a confidence map of [`confidence`]: `true` where the pixel has at least `th.min_votes`
/// of the `cfg.num_neighbors` votes (confidence `>= min_votes / N - 1e-4`).
pub fn min_votes_mask(conf: &ConfidenceMap, cfg: &MvcgConfig, th: &VoteThresholds) -> Vec<bool> {
    let min_conf = th.min_confidence(cfg.num_neighbors);
    conf.data.iter().map(|&c| c >= min_conf).collect()
}

/// `depth` with the pixels that fail the `min_votes` rule ([`min_votes_mask`]) set to 0 (invalid); `conf` is the
/// depth's confidence map (same size).
pub fn keep_min_votes(depth: &DepthMap, conf: &ConfidenceMap, cfg: &MvcgConfig, th: &VoteThresholds) -> DepthMap {
    let min_conf = th.min_confidence(cfg.num_neighbors);
    DepthMap {
        data: depth.data.iter().zip(&conf.data).map(|(&z, &c)| if c >= min_conf { z } else { 0.0 }).collect(),
        ..depth.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nevstereo_geom::{Matrix3, Pinhole, Pose, Vector3};

    /// Three cameras side by side looking at the plane z = 4; view 2's depth is 3% off.
    #[test]
    fn consistent_views_are_confident_and_the_rule_keeps_them() {
        let cam = Pinhole::new(40.0, 40.0, 20.0, 15.0, 40, 30);
        let poses: Vec<Pose> =
            (0..3).map(|i| Pose::new(Matrix3::identity(), Vector3::new(0.1 * i as f64, 0.0, 0.0))).collect();
        let depth = [4.0, 4.0, 4.12].map(|z| DepthMap::filled(40, 30, 1, z));
        let views: Vec<VoteView> = (0..3).map(|i| VoteView { cam: &cam, pose: &poses[i], depth: &depth[i] }).collect();
        let cfg = MvcgConfig { num_neighbors: 2, ..MvcgConfig::default() };
        let th = VoteThresholds { tau_depth: 0.01, tau_reproj: 1.0, min_votes: 1 };
        let conf = confidence(&views, None, &cfg, &th);
        // the centre pixel of view 0 is seen by both others; only view 1 agrees
        let k = 15 * 40 + 20;
        assert_eq!(conf[0].data[k], 0.5);
        assert_eq!(conf[2].data[k], 0.0);
        assert!(min_votes_mask(&conf[0], &cfg, &th)[k]);
        let kept = keep_min_votes(&depth[2], &conf[2], &cfg, &th);
        assert_eq!(kept.data[k], 0.0);
        assert_eq!(keep_min_votes(&depth[0], &conf[0], &cfg, &th).data[k], 4.0);
        // two votes needed: view 0 has one
        let th2 = VoteThresholds { min_votes: 2, ..th };
        assert!(!min_votes_mask(&conf[0], &cfg, &th2)[k]);
    }
}
