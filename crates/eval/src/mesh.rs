//! Mesh metrics: accuracy, completeness, Chamfer, precision / recall / F1 (MobileBrick conventions),
//! from uniform area-weighted surface samples and k-d tree nearest neighbours.

use crate::{EvalError, Result};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Vector3;
use nevstereo_io::Mesh;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Settings of [`mesh_metrics`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MeshConfig {
    /// Surface samples drawn from each mesh (uniform by area).
    pub samples: usize,
    /// Distance thresholds (metres) of precision / recall / F1; the paper uses 2.5 mm and 5 mm.
    pub thresholds: Vec<f64>,
    /// Seed of the surface sampling.
    pub seed: u64,
}

impl Default for MeshConfig {
    fn default() -> Self {
        Self { samples: 200_000, thresholds: vec![0.0025, 0.005], seed: 0 }
    }
}

/// Mesh metrics; distances in the meshes' unit (metres), ratios in [0, 1].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeshMetrics {
    /// Mean distance from prediction samples to the GT samples.
    pub accuracy: f64,
    /// Mean distance from GT samples to the prediction samples.
    pub completeness: f64,
    /// accuracy + completeness.
    pub chamfer: f64,
    /// Share of prediction samples within each threshold of the GT (key: threshold as written).
    pub precision: BTreeMap<String, f64>,
    /// Share of GT samples within each threshold of the prediction.
    pub recall: BTreeMap<String, f64>,
    /// Harmonic mean of precision and recall per threshold.
    pub f1: BTreeMap<String, f64>,
    /// Samples drawn from the prediction and from the GT.
    pub samples: usize,
}

/// The key of a threshold in the result maps (shortest round-trip decimal, e.g. `0.0025`).
pub fn threshold_key(t: f64) -> String {
    format!("{t}")
}

/// `n` points drawn uniformly by area on the triangles of `mesh` (deterministic for `seed`).
pub fn sample_surface(mesh: &Mesh, n: usize, seed: u64) -> Result<Vec<[f64; 3]>> {
    let nv = mesh.vertices.len();
    let mut cdf = Vec::with_capacity(mesh.faces.len());
    let mut total = 0.0;
    for (i, f) in mesh.faces.iter().enumerate() {
        if f.iter().any(|&v| v as usize >= nv) {
            return Err(EvalError::Invalid(format!(
                "face {i} refers to vertex {:?} but the mesh has {nv} vertices",
                f
            )));
        }
        let [a, b, c] = f.map(|v| mesh.vertices[v as usize].cast::<f64>());
        let area = (b - a).cross(&(c - a)).norm() * 0.5;
        if area.is_finite() {
            total += area;
        }
        cdf.push(total);
    }
    if mesh.faces.is_empty() || total <= 0.0 {
        return Err(EvalError::Empty(format!(
            "mesh has no surface ({} vertices, {} faces, area {total})",
            nv,
            mesh.faces.len()
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let r = rng.random_range(0.0..total);
        let i = cdf.partition_point(|&c| c <= r).min(cdf.len() - 1);
        let (mut u, mut v) = (rng.random::<f64>(), rng.random::<f64>());
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        let [a, b, c] = mesh.faces[i].map(|k| mesh.vertices[k as usize].cast::<f64>());
        let p: Vector3<f64> = a + (b - a) * u + (c - a) * v;
        out.push([p.x, p.y, p.z]);
    }
    Ok(out)
}

/// Distance from each query to its nearest neighbour in `points` (parallel, order kept).
pub fn nearest_distances(points: &[[f64; 3]], queries: &[[f64; 3]]) -> Vec<f64> {
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(points);
    queries.par_iter().map(|q| tree.nearest_one::<SquaredEuclidean>(q).distance.sqrt()).collect()
}

/// Metrics between two point sets sampled from the predicted and the GT surfaces.
pub fn point_metrics(pred: &[[f64; 3]], gt: &[[f64; 3]], thresholds: &[f64]) -> Result<MeshMetrics> {
    if pred.is_empty() || gt.is_empty() {
        return Err(EvalError::Empty(format!("point sets: {} predicted, {} GT points", pred.len(), gt.len())));
    }
    if pred.iter().chain(gt).any(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(EvalError::Invalid("a point or vertex is not finite".into()));
    }
    let d_pred = nearest_distances(gt, pred);
    let d_gt = nearest_distances(pred, gt);
    let accuracy = crate::mean(&d_pred);
    let completeness = crate::mean(&d_gt);
    let (mut precision, mut recall, mut f1) = (BTreeMap::new(), BTreeMap::new(), BTreeMap::new());
    for &t in thresholds {
        let p = d_pred.iter().filter(|&&d| d < t).count() as f64 / d_pred.len() as f64;
        let r = d_gt.iter().filter(|&&d| d < t).count() as f64 / d_gt.len() as f64;
        let f = if p + r > 0.0 { 2.0 * p * r / (p + r) } else { 0.0 };
        precision.insert(threshold_key(t), p);
        recall.insert(threshold_key(t), r);
        f1.insert(threshold_key(t), f);
    }
    Ok(MeshMetrics {
        accuracy,
        completeness,
        chamfer: accuracy + completeness,
        precision,
        recall,
        f1,
        samples: pred.len().min(gt.len()),
    })
}

/// Accuracy, completeness, Chamfer and precision / recall / F1 of a predicted mesh against the GT mesh.
pub fn mesh_metrics(pred: &Mesh, gt: &Mesh, cfg: &MeshConfig) -> Result<MeshMetrics> {
    if cfg.samples == 0 {
        return Err(EvalError::Invalid("samples must be > 0".into()));
    }
    let p = sample_surface(pred, cfg.samples, cfg.seed).map_err(|e| prefix("predicted mesh", e))?;
    let g = sample_surface(gt, cfg.samples, cfg.seed.wrapping_add(1)).map_err(|e| prefix("GT mesh", e))?;
    point_metrics(&p, &g, &cfg.thresholds)
}

/// A view that tells which GT surface samples were observed: pinhole camera, camera-to-world pose and GT depth.
pub struct VisibilityView<'a> {
    /// Pinhole camera of the depth map.
    pub cam: &'a nevstereo_geom::Pinhole,
    /// Camera-to-world pose.
    pub pose: &'a nevstereo_geom::Pose,
    /// GT depth (z along the optical axis); invalid pixels see nothing.
    pub depth: &'a nevstereo_geom::DepthMap,
}

/// The samples that at least `min_views` of `views` observe: they project into the image and their depth is within
/// `tol` of the view's GT depth at that pixel (not occluded, not beyond the depth range).
pub fn visible_samples(samples: &[[f64; 3]], views: &[VisibilityView], tol: f64, min_views: usize) -> Vec<[f64; 3]> {
    let inv: Vec<nevstereo_geom::Pose> = views.iter().map(|v| v.pose.inverse()).collect();
    samples
        .par_iter()
        .filter(|p| {
            let x = Vector3::new(p[0], p[1], p[2]);
            let mut seen = 0;
            for (w2c, v) in inv.iter().zip(views) {
                let c = w2c.transform_point(&x);
                if let Some(px) = v.cam.project(&c)
                    && v.cam.in_image(&px)
                {
                    let z = v.depth.get(px.x as u32, px.y as u32, 0) as f64;
                    if z > 0.0 && z.is_finite() && (z - c.z).abs() < tol {
                        seen += 1;
                        if seen >= min_views {
                            return true;
                        }
                    }
                }
            }
            false
        })
        .copied()
        .collect()
}

/// [`mesh_metrics`] where completeness and recall count only the GT surface the `views` observe (the part a
/// reconstruction from those views can recover: the standard visibility mask of multi-view benchmarks);
/// accuracy and precision are measured against the whole GT surface.
pub fn mesh_metrics_visible(
    pred: &Mesh,
    gt: &Mesh,
    views: &[VisibilityView],
    tol: f64,
    cfg: &MeshConfig,
) -> Result<MeshMetrics> {
    if cfg.samples == 0 {
        return Err(EvalError::Invalid("samples must be > 0".into()));
    }
    let p = sample_surface(pred, cfg.samples, cfg.seed).map_err(|e| prefix("predicted mesh", e))?;
    let g = sample_surface(gt, cfg.samples, cfg.seed.wrapping_add(1)).map_err(|e| prefix("GT mesh", e))?;
    let gv = visible_samples(&g, views, tol, 1);
    if gv.is_empty() {
        return Err(EvalError::Empty("no GT surface sample is visible in the GT views".into()));
    }
    let all = point_metrics(&p, &g, &cfg.thresholds)?;
    let vis = point_metrics(&p, &gv, &cfg.thresholds)?;
    let mut f1 = BTreeMap::new();
    for (k, &pr) in &all.precision {
        let r = vis.recall[k];
        f1.insert(k.clone(), if pr + r > 0.0 { 2.0 * pr * r / (pr + r) } else { 0.0 });
    }
    Ok(MeshMetrics {
        accuracy: all.accuracy,
        completeness: vis.completeness,
        chamfer: all.accuracy + vis.completeness,
        precision: all.precision,
        recall: vis.recall,
        f1,
        samples: p.len().min(gv.len()),
    })
}

fn prefix(what: &str, e: EvalError) -> EvalError {
    match e {
        EvalError::Empty(m) => EvalError::Empty(format!("{what}: {m}")),
        EvalError::Invalid(m) => EvalError::Invalid(format!("{what}: {m}")),
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An axis-aligned unit square at height z, split into two triangles.
    fn square(z: f32, size: f32) -> Mesh {
        Mesh {
            vertices: vec![
                Vector3::new(0.0, 0.0, z),
                Vector3::new(size, 0.0, z),
                Vector3::new(size, size, z),
                Vector3::new(0.0, size, z),
            ],
            faces: vec![[0, 1, 2], [0, 2, 3]],
            ..Default::default()
        }
    }

    #[test]
    fn sampling_is_uniform_by_area() {
        // two squares, one 4x the area of the other: 80% of the samples on the big one
        let mut m = square(0.0, 1.0);
        let b = square(5.0, 2.0);
        let off = m.vertices.len() as u32;
        m.vertices.extend(b.vertices);
        m.faces.extend(b.faces.iter().map(|f| f.map(|v| v + off)));
        let s = sample_surface(&m, 20_000, 3).unwrap();
        let frac = s.iter().filter(|p| p[2] > 2.0).count() as f64 / s.len() as f64;
        assert!((frac - 0.8).abs() < 0.01, "share on the big square {frac}");
        // uniform within a square: mean x ~ 0.5 on the small one
        let small: Vec<_> = s.iter().filter(|p| p[2] < 2.0).collect();
        let mx = small.iter().map(|p| p[0]).sum::<f64>() / small.len() as f64;
        assert!((mx - 0.5).abs() < 0.02);
    }

    #[test]
    fn known_offset() {
        // prediction = GT shifted by 3 mm along the normal: accuracy = completeness ~ 3 mm (plus sample spacing),
        // F1 at 2.5 mm ~ 0, F1 at 5 mm = 1
        let gt = square(0.0, 0.1);
        let pred = square(0.003, 0.1);
        let cfg = MeshConfig { samples: 50_000, ..Default::default() };
        let m = mesh_metrics(&pred, &gt, &cfg).unwrap();
        assert!((m.accuracy - 0.003).abs() < 2e-4, "{m:?}");
        assert!((m.completeness - 0.003).abs() < 2e-4, "{m:?}");
        assert!((m.chamfer - m.accuracy - m.completeness).abs() < 1e-15);
        assert!(m.f1["0.0025"] < 0.01, "{m:?}");
        assert!(m.f1["0.005"] > 0.99, "{m:?}");
        // identical meshes: tiny distances, F1 = 1
        let m = mesh_metrics(&gt, &gt, &cfg).unwrap();
        assert!(m.chamfer < 5e-4 && m.f1["0.0025"] > 0.99, "{m:?}");
        // a prediction covering only half of a 0.3 m GT square: precision 1, recall ~ 0.5 (+ 2.4% band
        // within 5 mm of the diagonal)
        let gt = square(0.0, 0.3);
        let half = Mesh { faces: vec![[0, 1, 2]], ..gt.clone() };
        let m = mesh_metrics(&half, &gt, &cfg).unwrap();
        assert!(m.precision["0.005"] > 0.99 && (m.recall["0.005"] - 0.524).abs() < 0.01, "{m:?}");
    }

    #[test]
    fn visibility_mask_limits_recall_to_the_observed_surface() {
        // GT: a 0.3 m square at z = 1 in front of a camera at the origin looking along +z, plus a second square
        // at z = 5 hidden behind it (occluded) and one far to the side (outside the image). The prediction is
        // the front square: recall 1 against the visible GT, ~1/3 against the whole GT; precision 1 either way.
        let mut gt = square(1.0, 0.3);
        for (dx, z) in [(0.0f32, 5.0f32), (50.0, 1.0)] {
            let mut b = square(z, 0.3);
            for v in &mut b.vertices {
                v.x += dx;
            }
            let off = gt.vertices.len() as u32;
            gt.vertices.extend(b.vertices);
            gt.faces.extend(b.faces.iter().map(|f| f.map(|v| v + off)));
        }
        let pred = square(1.0, 0.3);
        let cam = nevstereo_geom::Pinhole::new(100.0, 100.0, 15.0, 15.0, 40, 40);
        let pose = nevstereo_geom::Pose::identity();
        // GT depth: 1 m where the front square is, else nothing
        let mut depth = nevstereo_geom::DepthMap::new(40, 40, 1);
        for y in 0..40 {
            for x in 0..40 {
                let r = cam.unproject_pixel(x, y, 1.0);
                if (0.0..=0.3).contains(&r.x) && (0.0..=0.3).contains(&r.y) {
                    depth.data[(y * 40 + x) as usize] = 1.0;
                }
            }
        }
        let cfg = MeshConfig { samples: 30_000, thresholds: vec![0.01], seed: 0 };
        let views = [VisibilityView { cam: &cam, pose: &pose, depth: &depth }];
        let v = mesh_metrics_visible(&pred, &gt, &views, 0.02, &cfg).unwrap();
        let a = mesh_metrics(&pred, &gt, &cfg).unwrap();
        assert!(v.recall["0.01"] > 0.98 && v.precision["0.01"] > 0.99 && v.f1["0.01"] > 0.98, "{v:?}");
        assert!((a.recall["0.01"] - 1.0 / 3.0).abs() < 0.02, "{a:?}");
        // a camera that sees nothing: a clear error
        let none = nevstereo_geom::DepthMap::new(40, 40, 1);
        let views = [VisibilityView { cam: &cam, pose: &pose, depth: &none }];
        assert!(mesh_metrics_visible(&pred, &gt, &views, 0.02, &cfg).is_err());
    }

    #[test]
    fn bad_input() {
        let gt = square(0.0, 1.0);
        let empty = Mesh::default();
        let e = mesh_metrics(&empty, &gt, &MeshConfig::default()).unwrap_err().to_string();
        assert!(e.contains("predicted mesh") && e.contains("no surface"), "{e}");
        let broken = Mesh { faces: vec![[0, 1, 9]], ..gt.clone() };
        let e = mesh_metrics(&gt, &broken, &MeshConfig::default()).unwrap_err().to_string();
        assert!(e.contains("GT mesh") && e.contains("vertex"), "{e}");
    }
}
