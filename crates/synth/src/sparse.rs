//! Sparse GT points with tracks, as an SfM model would give them.

use crate::SynthScene;
use nevstereo_geom::{Pinhole, Pose};
use nevstereo_io::{SparsePoint, SparsePoints};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

impl SynthScene {
    /// Up to `n` points drawn uniformly (area-weighted) on the surface, each with its track: the views
    /// (indices into `poses`) that see it unoccluded inside the image, with the exact projected pixel
    /// positions (centres at +0.5). Only points seen by at least two views are kept; up to `8 n` candidates
    /// are drawn. Deterministic for the scene's seed and `n`.
    pub fn sparse_points(&self, poses: &[Pose], cam: &Pinhole, n: usize) -> SparsePoints {
        let g = &self.layout.geo;
        let mut cdf = Vec::with_capacity(g.tris.len());
        let mut total = 0.0;
        for i in 0..g.tris.len() {
            total += g.tri_area(i);
            cdf.push(total);
        }
        let mut out = SparsePoints::default();
        if total <= 0.0 || poses.is_empty() || n == 0 {
            return out;
        }
        let extent = self.extent();
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ (n as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
        let inv: Vec<Pose> = poses.iter().map(|p| p.inverse()).collect();
        for _ in 0..8 * n {
            if out.points.len() >= n {
                break;
            }
            let r = rng.random_range(0.0..total);
            let tri = cdf.partition_point(|&c| c < r).min(g.tris.len() - 1);
            let (mut u, mut v) = (rng.random::<f64>(), rng.random::<f64>());
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            let [a, b, c] = g.tris[tri].map(|k| g.pos[k as usize]);
            let x = a + (b - a) * u + (c - a) * v;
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
                let albedo = self.albedo_of(tri as u32, u as f32, v as f32);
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
