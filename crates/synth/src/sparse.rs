//! Sparse GT points with tracks, as an SfM model would give them.

use crate::SynthScene;
use nevstereo_geom::{Pinhole, Pose};
use nevstereo_io::{SparsePoint, SparsePoints};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

impl SynthScene {
    /// Up to `n` points on the visible surface, each with its track: the views (indices into `poses`) that see
    /// it unoccluded inside the image, with the exact projected pixel positions (centres at +0.5). Candidates
    /// are drawn like SfM points: a random view and a random pixel position, back-projected with the exact
    /// depth. Only points seen by at least two views are kept; up to `8 n` candidates are drawn.
    /// Deterministic for the scene's seed and `n`.
    pub fn sparse_points(&self, poses: &[Pose], cam: &Pinhole, n: usize) -> SparsePoints {
        let mut out = SparsePoints::default();
        if poses.is_empty() || n == 0 || cam.width == 0 || cam.height == 0 {
            return out;
        }
        let extent = self.extent();
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ (n as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
        let inv: Vec<Pose> = poses.iter().map(|p| p.inverse()).collect();
        for _ in 0..8 * n {
            if out.points.len() >= n {
                break;
            }
            let v0 = rng.random_range(0..poses.len());
            let (px, py) = (rng.random_range(0.0..cam.width as f64), rng.random_range(0.0..cam.height as f64));
            let (o, d) = cam.ray(&poses[v0], px, py);
            let Some((t, tri, bu, bv)) = self.trace_hit(&o, &d) else { continue };
            let x = o + d * t;
            let mut track = Vec::new();
            for (vi, (pose, w2c)) in poses.iter().zip(&inv).enumerate() {
                let xc = w2c.transform_point(&x);
                let Some(px) = cam.project(&xc) else { continue };
                if !cam.in_image(&px) {
                    continue;
                }
                let dist = (x - pose.t).norm();
                if dist < 1e-9 {
                    continue;
                }
                let dir = (x - pose.t) / dist;
                let Some(t) = self.trace_exact(&pose.t, &dir) else { continue };
                if (t - dist).abs() <= 1e-5 * extent + 1e-6 * dist {
                    track.push((vi, [px.x, px.y]));
                }
            }
            if track.len() >= 2 {
                let albedo = self.albedo_of(tri, bu, bv);
                out.points.push(SparsePoint {
                    xyz: x,
                    rgb: albedo.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8),
                    error: 0.0,
                    track,
                });
            }
        }
        out
    }
}
