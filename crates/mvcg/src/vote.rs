//! Multi-view consistency voting (docs/method.md section 7): depth test and forward-backward reprojection test
//! against every neighbour; confidence `votes / N`; keep at `votes >= m_vote`.

use nevstereo_geom::{ConfidenceMap, DepthMap, Image, Pinhole, Pose, Vector3};
use rayon::prelude::*;

/// One view as the voting sees it: intrinsics, camera-to-world pose and (corrected) depth.
#[derive(Clone, Copy, Debug)]
pub struct VoteView<'a> {
    /// Pinhole intrinsics.
    pub cam: &'a Pinhole,
    /// Camera-to-world pose.
    pub pose: &'a Pose,
    /// Depth map in metres (invalid = not finite or <= 0).
    pub depth: &'a DepthMap,
}

/// Depth at a continuous pixel position (centres at +0.5): bilinear when the four taps are valid and agree
/// within the relative tolerance `rel_tol` (no mixing across depth edges), else the nearest pixel when valid.
pub fn sample_depth(depth: &DepthMap, px: f64, py: f64, rel_tol: f64) -> Option<f64> {
    let (w, h) = (depth.width, depth.height);
    if !(px >= 0.0 && py >= 0.0 && px < w as f64 && py < h as f64) {
        return None;
    }
    let x = (px - 0.5).clamp(0.0, (w - 1) as f64);
    let y = (py - 0.5).clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let t = [depth.get(x0, y0, 0), depth.get(x1, y0, 0), depth.get(x0, y1, 0), depth.get(x1, y1, 0)];
    if t.iter().all(|&d| DepthMap::valid_depth(d)) {
        let lo = t.iter().copied().fold(f32::INFINITY, f32::min) as f64;
        let hi = t.iter().copied().fold(0.0f32, f32::max) as f64;
        if hi - lo <= rel_tol * lo {
            let (fx, fy) = (x - x0 as f64, y - y0 as f64);
            let a = t[0] as f64 * (1.0 - fx) + t[1] as f64 * fx;
            let b = t[2] as f64 * (1.0 - fx) + t[3] as f64 * fx;
            return Some(a * (1.0 - fy) + b * fy);
        }
    }
    let d = depth.get((px as u32).min(w - 1), (py as u32).min(h - 1), 0);
    DepthMap::valid_depth(d).then_some(d as f64)
}

/// Bilinear depth at a continuous pixel position when the four taps are valid and agree within `rel_tol`, else `None`.
/// `inverse`: interpolated in inverse depth (exact on planes, whose inverse depth is affine in the pixel coordinates).
pub fn sample_depth_bilinear(depth: &DepthMap, px: f64, py: f64, rel_tol: f64, inverse: bool) -> Option<f64> {
    let (w, h) = (depth.width, depth.height);
    if !(px >= 0.5 && py >= 0.5 && px <= w as f64 - 0.5 && py <= h as f64 - 0.5) {
        return None;
    }
    let (x, y) = (px - 0.5, py - 0.5);
    let (x0, y0) = ((x.floor() as u32).min(w.saturating_sub(2)), (y.floor() as u32).min(h.saturating_sub(2)));
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let t = [depth.get(x0, y0, 0), depth.get(x1, y0, 0), depth.get(x0, y1, 0), depth.get(x1, y1, 0)];
    if !t.iter().all(|&d| DepthMap::valid_depth(d)) {
        return None;
    }
    let lo = t.iter().copied().fold(f32::INFINITY, f32::min) as f64;
    let hi = t.iter().copied().fold(0.0f32, f32::max) as f64;
    if hi - lo > rel_tol * lo {
        return None;
    }
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let f = |d: f32| if inverse { 1.0 / d as f64 } else { d as f64 };
    let a = f(t[0]) * (1.0 - fx) + f(t[1]) * fx;
    let b = f(t[2]) * (1.0 - fx) + f(t[3]) * fx;
    let v = a * (1.0 - fy) + b * fy;
    Some(if inverse { 1.0 / v } else { v })
}

/// Whether neighbour `j` votes for the world point `x_world` seen at pixel `p` of view `i`.
#[inline]
fn vote_one(vi: &VoteView, vj: &VoteView, p: (f64, f64), x_world: &Vector3<f64>, tau_d: f64, tau_r: f64) -> bool {
    let xj = vj.pose.r.transpose() * (x_world - vj.pose.t);
    if xj.z <= 0.0 {
        return false;
    }
    let Some(q) = vj.cam.project(&xj) else { return false };
    let Some(dj) = sample_depth(vj.depth, q.x, q.y, tau_d) else { return false };
    if (dj - xj.z).abs() >= tau_d * xj.z {
        return false;
    }
    // forward-backward: back-project q with d_j, project into i
    let y = vj.pose.transform_point(&vj.cam.unproject(q.x, q.y, dj));
    let yi = vi.pose.r.transpose() * (y - vi.pose.t);
    match vi.cam.project(&yi) {
        Some(pi) => ((pi.x - p.0).powi(2) + (pi.y - p.1).powi(2)).sqrt() < tau_r,
        None => false,
    }
}

/// Votes of every pixel of view `i` from its neighbours (0 where the depth of `i` is invalid).
pub fn vote_view(views: &[VoteView], i: usize, neighbours: &[usize], tau_d: f64, tau_r: f64) -> Vec<u8> {
    let vi = &views[i];
    let (w, h) = (vi.depth.width, vi.depth.height);
    let mut out = vec![0u8; (w * h) as usize];
    if neighbours.is_empty() {
        return out;
    }
    out.par_chunks_mut(w as usize).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let d = vi.depth.get(x as u32, y as u32, 0);
            if !DepthMap::valid_depth(d) {
                continue;
            }
            let p = (x as f64 + 0.5, y as f64 + 0.5);
            let xw = vi.pose.transform_point(&vi.cam.unproject(p.0, p.1, d as f64));
            let n = neighbours.iter().filter(|&&j| vote_one(vi, &views[j], p, &xw, tau_d, tau_r)).count();
            *o = n.min(255) as u8;
        }
    });
    out
}

/// Votes of every view (parallel over views and rows).
pub fn vote_all(views: &[VoteView], neighbours: &[Vec<usize>], tau_d: f64, tau_r: f64) -> Vec<Vec<u8>> {
    (0..views.len()).into_par_iter().map(|i| vote_view(views, i, &neighbours[i], tau_d, tau_r)).collect()
}

/// The confidence map `votes / n` of one view.
pub fn confidence_map(votes: &[u8], width: u32, height: u32, n: usize) -> ConfidenceMap {
    let data = votes.iter().map(|&v| (v as f32 / n.max(1) as f32).min(1.0)).collect();
    Image { width, height, channels: 1, data }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nevstereo_geom::Matrix3;

    /// Two cameras looking at the plane z = 4 from x = 0 and x = 0.5.
    fn plane_setup(noise_view1: f32) -> (Pinhole, Vec<Pose>, Vec<DepthMap>) {
        let cam = Pinhole::new(40.0, 40.0, 20.0, 15.0, 40, 30);
        let poses = vec![
            Pose::new(Matrix3::identity(), Vector3::new(0.0, 0.0, 0.0)),
            Pose::new(Matrix3::identity(), Vector3::new(0.5, 0.0, 0.0)),
        ];
        let d0 = DepthMap::filled(40, 30, 1, 4.0);
        let d1 = DepthMap::filled(40, 30, 1, 4.0 * (1.0 + noise_view1));
        (cam, poses, vec![d0, d1])
    }

    #[test]
    fn consistent_views_vote_and_inconsistent_do_not() {
        for (noise, expect) in [(0.0f32, true), (0.03, false)] {
            let (cam, poses, depths) = plane_setup(noise);
            let views: Vec<VoteView> =
                (0..2).map(|i| VoteView { cam: &cam, pose: &poses[i], depth: &depths[i] }).collect();
            let votes = vote_view(&views, 0, &[1], 0.01, 1.0);
            // left part of view 0 (x < 20 - 5 = 15 px) is outside view 1 (shifted 0.5 m = 5 px at 4 m)
            assert_eq!(votes[(10 * 40 + 30) as usize] == 1, expect, "noise {noise}");
            assert_eq!(votes[(10 * 40 + 1) as usize], 0, "outside the neighbour");
        }
    }

    /// Inverse-depth interpolation is exact on a slanted plane; depth interpolation lies behind it.
    #[test]
    fn inverse_depth_interpolation_is_exact_on_planes() {
        let cam = Pinhole::new(40.0, 40.0, 20.0, 15.0, 40, 30);
        // the plane n.X = 1 with n = (0.6, 0, 0.8) / 2: depth z = 1 / (n . K^-1 p)
        let n = Vector3::new(0.3, 0.0, 0.4);
        let z = |px: f64, py: f64| 1.0 / n.dot(&cam.unproject(px, py, 1.0));
        let mut d = DepthMap::filled(40, 30, 1, 1.0);
        for y in 0..30 {
            for x in 0..40 {
                d.data[(y * 40 + x) as usize] = z(x as f64 + 0.5, y as f64 + 0.5) as f32;
            }
        }
        let (px, py) = (10.3, 7.8);
        let exact = z(px, py);
        let inv = sample_depth_bilinear(&d, px, py, 0.2, true).unwrap();
        let lin = sample_depth_bilinear(&d, px, py, 0.2, false).unwrap();
        assert!((inv - exact).abs() < 2e-6 * exact, "inverse {inv} vs {exact}");
        assert!(lin - exact > 10.0 * (inv - exact).abs(), "depth interpolation {lin} vs {exact}");
    }

    #[test]
    fn sample_depth_does_not_mix_edges() {
        let mut d = DepthMap::filled(4, 1, 1, 1.0);
        d.data[2] = 5.0;
        d.data[3] = 5.0;
        assert_eq!(sample_depth(&d, 2.0, 0.5, 0.05), Some(5.0)); // nearest at the edge
        assert!((sample_depth(&d, 1.0, 0.5, 0.05).unwrap() - 1.0).abs() < 1e-12);
        d.data[0] = f32::NAN;
        assert_eq!(sample_depth(&d, 0.7, 0.5, 0.05), None);
    }
}
