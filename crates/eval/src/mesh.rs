//! Mesh metrics: accuracy, completeness, Chamfer, precision / recall / F1 (MobileBrick conventions), from
//! uniform area-weighted surface samples of each mesh measured to the other mesh's triangles (exact
//! point-to-triangle distance through a BVH), optionally with the GT culled to what the cameras see.

use crate::bvh::TriangleBvh;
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
    /// Mean distance from prediction samples to the GT surface.
    pub accuracy: f64,
    /// Mean distance from GT samples to the predicted surface.
    pub completeness: f64,
    /// accuracy + completeness.
    pub chamfer: f64,
    /// Share of prediction samples within each threshold of the GT (key: threshold as written).
    pub precision: BTreeMap<String, f64>,
    /// Share of GT samples within each threshold of the prediction.
    pub recall: BTreeMap<String, f64>,
    /// Harmonic mean of precision and recall per threshold.
    pub f1: BTreeMap<String, f64>,
    /// The smaller of `pred_samples` and `gt_samples`.
    pub samples: usize,
    /// Samples of the prediction (accuracy, precision).
    #[serde(default)]
    pub pred_samples: usize,
    /// Samples of the GT that were scored (completeness, recall): after the visibility mask, if any.
    #[serde(default)]
    pub gt_samples: usize,
    /// What the samples are measured to: `surface` (the other mesh's triangles, exact) or `samples` (the other
    /// mesh's samples, which adds the sample spacing).
    #[serde(default)]
    pub distance_to: String,
    /// With a visibility mask: the share of the GT samples some view observes (the others are not scored).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gt_visible_fraction: Option<f64>,
}

/// The key of a threshold in the result maps (shortest round-trip decimal, e.g. `0.0025`).
pub fn threshold_key(t: f64) -> String {
    format!("{t}")
}

/// `n` points drawn uniformly by area on the triangles of `mesh` (deterministic for `seed`), in face order.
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
    // (r, u, v) drawn in sequence from the seeded stream, then sorted by r so that one sweep of the CDF finds
    // the triangles (no binary search with a cache miss per step); the samples come out in face order
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut draws: Vec<(f64, f64, f64)> =
        (0..n).map(|_| (rng.random_range(0.0..total), rng.random::<f64>(), rng.random::<f64>())).collect();
    draws.par_sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = Vec::with_capacity(n);
    let mut i = 0usize;
    for (r, mut u, mut v) in draws {
        while i + 1 < cdf.len() && cdf[i] <= r {
            i += 1;
        }
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        let [a, b, c] = mesh.faces[i].map(|k| mesh.vertices[k as usize].cast::<f64>());
        let p: Vector3<f64> = a + (b - a) * u + (c - a) * v;
        out.push([p.x, p.y, p.z]);
    }
    Ok(out)
}

/// Axis-aligned bounds (lower, upper corner) of the vertices of `mesh`; infinite (inverted) when it has none.
pub fn mesh_bounds(mesh: &Mesh) -> (Vector3<f64>, Vector3<f64>) {
    mesh.vertices.iter().fold((Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY)), |(lo, hi), v| {
        (lo.inf(&v.cast::<f64>()), hi.sup(&v.cast::<f64>()))
    })
}

/// `mesh` with only the faces whose centroid lies inside the box `[lo, hi]` (vertices kept as they are): the
/// object-centric evaluation of MobileBrick-style benchmarks, where the prediction is cropped to the bounding box
/// of the object's GT mesh.
pub fn crop_to_box(mesh: &Mesh, lo: Vector3<f64>, hi: Vector3<f64>) -> Mesh {
    let vs = &mesh.vertices;
    let faces = mesh
        .faces
        .iter()
        .filter(|f| {
            f.iter().all(|&i| (i as usize) < vs.len()) && {
                let c = f.iter().map(|&i| vs[i as usize].cast::<f64>()).sum::<Vector3<f64>>() / 3.0;
                (0..3).all(|k| c[k] >= lo[k] && c[k] <= hi[k])
            }
        })
        .copied()
        .collect();
    Mesh { faces, ..mesh.clone() }
}

/// Distance from each query to its nearest neighbour in `points` (parallel, order kept): the sample-to-sample
/// distance of [`point_metrics`]; for meshes, [`mesh_metrics`] measures to the triangles instead.
pub fn nearest_distances(points: &[[f64; 3]], queries: &[[f64; 3]]) -> Vec<f64> {
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(points);
    queries.par_iter().map(|q| tree.nearest_one::<SquaredEuclidean>(q).distance.sqrt()).collect()
}

/// Distance from each query point to the nearest point of the triangles of `mesh` (exact point-to-triangle
/// distance through a [`TriangleBvh`]; parallel, order kept).
pub fn surface_distances(mesh: &Mesh, queries: &[[f64; 3]]) -> Result<Vec<f64>> {
    Ok(TriangleBvh::new(mesh)?.distances(queries))
}

/// Metrics from the distances of the prediction samples to the GT (`d_pred`) and of the GT samples to the
/// prediction (`d_gt`); a sample counts at threshold `t` when its distance is below `t`.
pub fn metrics_from_distances(d_pred: &[f64], d_gt: &[f64], thresholds: &[f64], distance_to: &str) -> MeshMetrics {
    let accuracy = crate::mean(d_pred);
    let completeness = crate::mean(d_gt);
    let (mut precision, mut recall, mut f1) = (BTreeMap::new(), BTreeMap::new(), BTreeMap::new());
    for &t in thresholds {
        let p = d_pred.iter().filter(|&&d| d < t).count() as f64 / d_pred.len() as f64;
        let r = d_gt.iter().filter(|&&d| d < t).count() as f64 / d_gt.len() as f64;
        let f = if p + r > 0.0 { 2.0 * p * r / (p + r) } else { 0.0 };
        precision.insert(threshold_key(t), p);
        recall.insert(threshold_key(t), r);
        f1.insert(threshold_key(t), f);
    }
    MeshMetrics {
        accuracy,
        completeness,
        chamfer: accuracy + completeness,
        precision,
        recall,
        f1,
        samples: d_pred.len().min(d_gt.len()),
        pred_samples: d_pred.len(),
        gt_samples: d_gt.len(),
        distance_to: distance_to.to_string(),
        gt_visible_fraction: None,
    }
}

/// Metrics between two point sets sampled from the predicted and the GT surfaces, by sample-to-sample
/// nearest-neighbour distances (which include the sample spacing: a surface compared with itself does not score
/// 0; [`mesh_metrics`] measures to the triangles).
pub fn point_metrics(pred: &[[f64; 3]], gt: &[[f64; 3]], thresholds: &[f64]) -> Result<MeshMetrics> {
    if pred.is_empty() || gt.is_empty() {
        return Err(EvalError::Empty(format!("point sets: {} predicted, {} GT points", pred.len(), gt.len())));
    }
    if pred.iter().chain(gt).any(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(EvalError::Invalid("a point or vertex is not finite".into()));
    }
    let d_pred = nearest_distances(gt, pred);
    let d_gt = nearest_distances(pred, gt);
    Ok(metrics_from_distances(&d_pred, &d_gt, thresholds, "samples"))
}

fn check_cfg(cfg: &MeshConfig) -> Result<()> {
    if cfg.samples == 0 {
        return Err(EvalError::Invalid("samples must be > 0".into()));
    }
    if cfg.thresholds.iter().any(|t| !(t.is_finite() && *t > 0.0)) {
        return Err(EvalError::Invalid(format!("thresholds must be finite and > 0: {:?}", cfg.thresholds)));
    }
    Ok(())
}

/// The samples of both meshes and their hierarchies: (pred samples, GT samples, pred BVH, GT BVH).
type Prepared = (Vec<[f64; 3]>, Vec<[f64; 3]>, TriangleBvh, TriangleBvh);

fn prepare(pred: &Mesh, gt: &Mesh, cfg: &MeshConfig) -> Result<Prepared> {
    check_cfg(cfg)?;
    let side = |m: &Mesh, seed: u64| -> Result<(Vec<[f64; 3]>, TriangleBvh)> {
        let (s, b) = rayon::join(|| sample_surface(m, cfg.samples, seed), || TriangleBvh::new(m));
        Ok((s?, b?))
    };
    let (p, g) = rayon::join(|| side(pred, cfg.seed), || side(gt, cfg.seed.wrapping_add(1)));
    let (p, bp) = p.map_err(|e| prefix("predicted mesh", e))?;
    let (g, bg) = g.map_err(|e| prefix("GT mesh", e))?;
    Ok((p, g, bp, bg))
}

/// Accuracy, completeness, Chamfer and precision / recall / F1 of a predicted mesh against the GT mesh:
/// `cfg.samples` area-weighted samples of each mesh (seeded), each measured to the nearest point of the other
/// mesh's triangles (exact point-to-triangle distance), so a mesh compared with itself scores 0 and F1 = 1.
pub fn mesh_metrics(pred: &Mesh, gt: &Mesh, cfg: &MeshConfig) -> Result<MeshMetrics> {
    let (p, g, bp, bg) = prepare(pred, gt, cfg)?;
    let (d_pred, d_gt) = rayon::join(|| bg.distances(&p), || bp.distances(&g));
    Ok(metrics_from_distances(&d_pred, &d_gt, &cfg.thresholds, "surface"))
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

/// The depth tolerance of the visibility test: a point is observed when it lies within `abs + rel * z` (metres)
/// of the observed depth `z`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct VisibilityTolerance {
    /// Absolute part, metres.
    pub abs: f64,
    /// Part relative to the depth.
    pub rel: f64,
}

impl From<f64> for VisibilityTolerance {
    fn from(abs: f64) -> Self {
        Self { abs, rel: 0.0 }
    }
}

impl VisibilityTolerance {
    /// The tolerance at depth `z`.
    pub fn at(&self, z: f64) -> f64 {
        self.abs + self.rel * z
    }
}

/// How the GT surface the cameras observe is found.
#[derive(Clone, Copy)]
pub enum Visibility<'a> {
    /// From each view's GT depth map: a sample is seen when it projects into the image and its depth agrees
    /// with the GT depth around that pixel.
    Depth(&'a [VisibilityView<'a>]),
    /// By ray casting the GT mesh from each camera (pinhole, camera-to-world pose): a sample is seen when it
    /// projects into the image and no GT surface lies on the ray more than the tolerance before it.
    Raycast(&'a [(nevstereo_geom::Pinhole, nevstereo_geom::Pose)]),
}

impl Visibility<'_> {
    /// Number of cameras.
    pub fn len(&self) -> usize {
        match self {
            Visibility::Depth(v) => v.len(),
            Visibility::Raycast(v) => v.len(),
        }
    }

    /// True when there is no camera.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Whether the camera point `c` (camera frame) agrees with the GT depth of `v`: it projects into the image and one
/// of the (up to) four pixels around its projection has a valid depth within the tolerance of its z (the four,
/// not only the nearest pixel, so that surfaces seen at a grazing angle, where the depth changes by more than
/// the tolerance across a pixel, are not lost; an occluded point is farther than that behind all four).
fn seen_by(v: &VisibilityView, c: &Vector3<f64>, tol: VisibilityTolerance) -> bool {
    if c.z.is_nan() || c.z <= 0.0 {
        return false;
    }
    let Some(px) = v.cam.project(c) else { return false };
    if !v.cam.in_image(&px) {
        return false;
    }
    let (w, h) = (v.depth.width as i64, v.depth.height as i64);
    let x0 = (px.x - 0.5).floor() as i64;
    let y0 = (px.y - 0.5).floor() as i64;
    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
        let (x, y) = (x0 + dx, y0 + dy);
        if x < 0 || y < 0 || x >= w || y >= h {
            continue;
        }
        let z = v.depth.get(x as u32, y as u32, 0) as f64;
        if z > 0.0 && z.is_finite() && (z - c.z).abs() < tol.at(z) {
            return true;
        }
    }
    false
}

/// The samples that at least `min_views` of `views` observe: they project into the image and their depth is within
/// `tol` of the view's GT depth around that pixel (not occluded, not beyond the depth range).
pub fn visible_samples(
    samples: &[[f64; 3]],
    views: &[VisibilityView],
    tol: impl Into<VisibilityTolerance>,
    min_views: usize,
) -> Vec<[f64; 3]> {
    let tol = tol.into();
    let inv: Vec<nevstereo_geom::Pose> = views.iter().map(|v| v.pose.inverse()).collect();
    samples
        .par_iter()
        .filter(|p| {
            let x = Vector3::new(p[0], p[1], p[2]);
            at_least(min_views, inv.iter().zip(views).map(|(w2c, v)| seen_by(v, &w2c.transform_point(&x), tol)))
        })
        .copied()
        .collect()
}

/// True when at least `n` (and at least one) of the lazily evaluated tests hold (stops at the `n`-th).
fn at_least(n: usize, tests: impl Iterator<Item = bool>) -> bool {
    let n = n.max(1);
    tests.filter(|&t| t).take(n).count() >= n
}

/// The samples of the surface of `bvh` that at least `min_views` of the cameras see: they project into the image,
/// lie in front of the camera, and the ray from the camera centre meets no surface more than `tol` (at the
/// sample's distance) before them.
pub fn visible_samples_raycast(
    samples: &[[f64; 3]],
    bvh: &TriangleBvh,
    cams: &[(nevstereo_geom::Pinhole, nevstereo_geom::Pose)],
    tol: impl Into<VisibilityTolerance>,
    min_views: usize,
) -> Vec<[f64; 3]> {
    let tol = tol.into();
    let inv: Vec<nevstereo_geom::Pose> = cams.iter().map(|v| v.1.inverse()).collect();
    samples
        .par_iter()
        .filter(|p| {
            let x = Vector3::new(p[0], p[1], p[2]);
            let seen = inv.iter().zip(cams).map(|(w2c, (cam, pose))| {
                let c = w2c.transform_point(&x);
                if c.z.is_nan() || c.z <= 0.0 || !cam.project(&c).is_some_and(|px| cam.in_image(&px)) {
                    return false;
                }
                let o = pose.t;
                let d = x - o;
                let len = d.norm();
                let t_max = 1.0 - tol.at(len) / len;
                t_max <= 0.0 || bvh.raycast([o.x, o.y, o.z], [d.x, d.y, d.z], 1e-9, t_max).is_none()
            });
            at_least(min_views, seen)
        })
        .copied()
        .collect()
}

/// [`mesh_metrics`] where completeness and recall count only the GT surface that at least `min_views` cameras
/// observe (the part a reconstruction from those views can recover: the visibility mask of scene-scale
/// benchmarks such as ScanNet or Replica; 1 = any camera), found by `vis` with the depth tolerance `tol`;
/// accuracy and precision are measured against the whole GT surface. `gt_visible_fraction` tells the share of the
/// GT samples kept.
pub fn mesh_metrics_visible(
    pred: &Mesh,
    gt: &Mesh,
    vis: Visibility,
    tol: impl Into<VisibilityTolerance>,
    min_views: usize,
    cfg: &MeshConfig,
) -> Result<MeshMetrics> {
    let tol = tol.into();
    if !(tol.abs >= 0.0 && tol.rel >= 0.0 && tol.at(1.0) > 0.0) {
        return Err(EvalError::Invalid(format!("visibility tolerance must be > 0: {tol:?}")));
    }
    if vis.is_empty() {
        return Err(EvalError::Empty("no camera to tell the visible GT surface".into()));
    }
    let (p, g, bp, bg) = prepare(pred, gt, cfg)?;
    let gv = match vis {
        Visibility::Depth(views) => visible_samples(&g, views, tol, min_views.max(1)),
        Visibility::Raycast(cams) => visible_samples_raycast(&g, &bg, cams, tol, min_views.max(1)),
    };
    if gv.is_empty() {
        return Err(EvalError::Empty(format!(
            "no GT surface sample is visible from {} of the {} cameras",
            min_views.max(1),
            vis.len()
        )));
    }
    let (d_pred, d_gt) = rayon::join(|| bg.distances(&p), || bp.distances(&gv));
    let mut m = metrics_from_distances(&d_pred, &d_gt, &cfg.thresholds, "surface");
    m.gt_visible_fraction = Some(gv.len() as f64 / g.len() as f64);
    Ok(m)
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
    use rand::Rng;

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

    /// A closed, curved test mesh: a UV sphere of radius `r` at `c` (rings x segments quads, two triangles each).
    fn sphere(c: [f32; 3], r: f32, rings: u32, segs: u32) -> Mesh {
        let mut m = Mesh::default();
        for i in 0..=rings {
            let th = std::f32::consts::PI * i as f32 / rings as f32;
            for j in 0..segs {
                let ph = 2.0 * std::f32::consts::PI * j as f32 / segs as f32;
                m.vertices.push(Vector3::new(
                    c[0] + r * th.sin() * ph.cos(),
                    c[1] + r * th.sin() * ph.sin(),
                    c[2] + r * th.cos(),
                ));
            }
        }
        for i in 0..rings {
            for j in 0..segs {
                let a = i * segs + j;
                let b = i * segs + (j + 1) % segs;
                let (c, d) = (a + segs, b + segs);
                m.faces.push([a, c, b]);
                m.faces.push([b, c, d]);
            }
        }
        m
    }

    #[test]
    fn a_mesh_against_itself_is_perfect() {
        let cfg = MeshConfig { samples: 20_000, thresholds: vec![1e-6, 0.0025, 0.005, 0.05], seed: 7 };
        for m in [square(0.3, 0.1), sphere([0.1, -0.2, 1.5], 0.7, 24, 48)] {
            let r = mesh_metrics(&m, &m, &cfg).unwrap();
            assert!(r.accuracy < 1e-12 && r.completeness < 1e-12 && r.chamfer < 1e-12, "{r:?}");
            for k in r.f1.keys() {
                assert_eq!((r.f1[k], r.precision[k], r.recall[k]), (1.0, 1.0, 1.0), "{k}: {r:?}");
            }
            assert_eq!((r.pred_samples, r.gt_samples, r.distance_to.as_str()), (20_000, 20_000, "surface"));
        }
        // the sample-to-sample distances of point_metrics are not 0 (the sample spacing), the reason for the change
        let m = square(0.0, 0.1);
        let a = sample_surface(&m, 20_000, 1).unwrap();
        let b = sample_surface(&m, 20_000, 2).unwrap();
        let p = point_metrics(&a, &b, &[1e-4]).unwrap();
        assert!(p.accuracy > 1e-4 && p.f1["0.0001"] < 0.7, "{p:?}");
    }

    #[test]
    fn plane_offset_along_its_normal() {
        // prediction = GT shifted by d along the normal: accuracy = completeness = d; F1 0 below d, 1 above
        let d = 0.003;
        let gt = square(0.0, 0.1);
        let pred = square(d as f32, 0.1);
        let cfg = MeshConfig { samples: 50_000, thresholds: vec![0.0025, 0.005], seed: 0 };
        let m = mesh_metrics(&pred, &gt, &cfg).unwrap();
        assert!((m.accuracy - d).abs() < 1e-6 * d.max(1.0), "{m:?}");
        assert!((m.completeness - d).abs() < 1e-6, "{m:?}");
        assert!((m.chamfer - m.accuracy - m.completeness).abs() < 1e-15);
        assert_eq!((m.f1["0.0025"], m.f1["0.005"]), (0.0, 1.0), "{m:?}");
        // a prediction covering half of a 0.3 m GT square: precision 1, recall 0.5 plus the band within 5 mm of
        // the diagonal on the other half (5 mm * 0.3 m * sqrt 2 / 0.09 m^2 = 2.36%)
        let gt = square(0.0, 0.3);
        let half = Mesh { faces: vec![[0, 1, 2]], ..gt.clone() };
        let m = mesh_metrics(&half, &gt, &cfg).unwrap();
        assert_eq!(m.precision["0.005"], 1.0);
        let band = 0.005 * 0.3 * 2f64.sqrt() / 0.09;
        assert!((m.recall["0.005"] - (0.5 + band)).abs() < 0.006, "{m:?}");
        assert!(m.accuracy < 1e-12, "{m:?}");
    }

    #[test]
    fn a_translated_mesh_lies_within_the_translation() {
        // any rigid translation by d moves no point farther than d from the original surface
        let m = sphere([0.0, 0.0, 2.0], 0.5, 16, 32);
        let mut r = ChaCha8Rng::seed_from_u64(11);
        for d in [0.001f64, 0.01, 0.05] {
            let dir =
                Vector3::new(r.random::<f64>() - 0.5, r.random::<f64>() - 0.5, r.random::<f64>() - 0.5).normalize();
            let t = (dir * d).cast::<f32>();
            let moved = Mesh { vertices: m.vertices.iter().map(|v| v + t).collect(), ..m.clone() };
            let cfg = MeshConfig { samples: 20_000, thresholds: vec![d * 1.001, 2.0 * d], seed: 3 };
            let s = mesh_metrics(&moved, &m, &cfg).unwrap();
            for k in s.f1.keys() {
                assert_eq!(s.f1[k], 1.0, "d {d}, {k}: {s:?}");
            }
            assert!(s.accuracy <= d && s.completeness <= d && s.accuracy > 0.0, "{s:?}");
        }
    }

    /// The 1M-sample, 1M-triangle timing of the issue: run with
    /// `cargo test --release -p nevstereo-eval -- --ignored --nocapture timing_1m`.
    #[test]
    #[ignore = "a timing (benchmark figure, about 7 s on 2 cores), not a check: run it by hand"]
    fn timing_1m_samples_1m_triangles() {
        // a wavy terrain of 708 x 708 vertices (999,698 triangles) and the same terrain 1 mm higher
        let n = 708u32;
        let terrain = |dz: f32| {
            let mut m = Mesh::default();
            for y in 0..n {
                for x in 0..n {
                    let (u, v) = (x as f32 / n as f32, y as f32 / n as f32);
                    m.vertices.push(Vector3::new(u, v, 0.05 * (9.0 * u).sin() * (7.0 * v).cos() + dz));
                }
            }
            for y in 0..n - 1 {
                for x in 0..n - 1 {
                    let a = y * n + x;
                    m.faces.push([a, a + 1, a + n + 1]);
                    m.faces.push([a, a + n + 1, a + n]);
                }
            }
            m
        };
        let (gt, pred) = (terrain(0.0), terrain(0.001));
        let cfg = MeshConfig { samples: 1_000_000, thresholds: vec![0.0025, 0.005], seed: 0 };
        // the phases, one direction
        let t = std::time::Instant::now();
        let p = sample_surface(&pred, cfg.samples, 0).unwrap();
        let t_sample = t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        let bvh = TriangleBvh::new(&gt).unwrap();
        let t_build = t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        let d = bvh.distances(&p);
        let t_query = t.elapsed().as_secs_f64();
        println!(
            "one direction: sampling {t_sample:.2} s, BVH build {t_build:.2} s, 1M queries {t_query:.2} s (mean {})",
            crate::mean(&d)
        );
        // CPU seconds of this process (user + system), from /proc (Linux), to tell the load of a shared machine
        let cpu = || -> f64 {
            let st = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
            let f: Vec<&str> = st.rsplit(')').next().unwrap_or("").split_whitespace().collect();
            let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN);
            (tick(11) + tick(12)) / 100.0
        };
        let (t, c) = (std::time::Instant::now(), cpu());
        let m = mesh_metrics(&pred, &gt, &cfg).unwrap();
        let (s, c) = (t.elapsed().as_secs_f64(), cpu() - c);
        println!(
            "mesh_metrics: {} + {} samples against {} + {} triangles on {} threads: {s:.2} s wall, {c:.2} s CPU; {m:?}",
            m.pred_samples,
            m.gt_samples,
            pred.faces.len(),
            gt.faces.len(),
            rayon::current_num_threads()
        );
        assert!(m.f1["0.0025"] == 1.0);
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
        let v = mesh_metrics_visible(&pred, &gt, Visibility::Depth(&views), 0.02, 1, &cfg).unwrap();
        let a = mesh_metrics(&pred, &gt, &cfg).unwrap();
        assert_eq!((v.recall["0.01"], v.precision["0.01"], v.f1["0.01"]), (1.0, 1.0, 1.0), "{v:?}");
        // the image shows x, y in [0, 0.25) of the front square: 0.0625 of the 0.27 m^2 of GT
        assert!((v.gt_visible_fraction.unwrap() - 0.0625 / 0.27).abs() < 0.01, "{v:?}");
        assert!((a.recall["0.01"] - 1.0 / 3.0).abs() < 0.02, "{a:?}");
        // the same by ray casting the GT mesh (no depth maps)
        let cams = [(cam, pose)];
        let r = mesh_metrics_visible(&pred, &gt, Visibility::Raycast(&cams), 0.02, 1, &cfg).unwrap();
        assert_eq!(r.f1["0.01"], 1.0, "{r:?}");
        assert!((r.gt_visible_fraction.unwrap() - v.gt_visible_fraction.unwrap()).abs() < 0.005, "{r:?} {v:?}");
        // a relative tolerance works the same here (2% of 1 m)
        let t = VisibilityTolerance { abs: 0.0, rel: 0.02 };
        let w = mesh_metrics_visible(&pred, &gt, Visibility::Depth(&views), t, 1, &cfg).unwrap();
        assert_eq!(w.gt_visible_fraction, v.gt_visible_fraction);
        // one camera cannot give two views of anything
        let e = mesh_metrics_visible(&pred, &gt, Visibility::Depth(&views), 0.02, 2, &cfg).unwrap_err();
        assert!(e.to_string().contains("from 2 of the 1 cameras"), "{e}");
        // a camera that sees nothing: a clear error
        let none = nevstereo_geom::DepthMap::new(40, 40, 1);
        let views = [VisibilityView { cam: &cam, pose: &pose, depth: &none }];
        assert!(mesh_metrics_visible(&pred, &gt, Visibility::Depth(&views), 0.02, 1, &cfg).is_err());
    }

    #[test]
    fn crop_keeps_the_faces_inside_the_box() {
        let mut m = square(0.0, 1.0);
        let b = square(5.0, 1.0);
        let off = m.vertices.len() as u32;
        m.vertices.extend(b.vertices);
        m.faces.extend(b.faces.iter().map(|f| f.map(|v| v + off)));
        let (lo, hi) = mesh_bounds(&square(0.0, 1.0));
        let c = crop_to_box(&m, lo.add_scalar(-0.01), hi.add_scalar(0.01));
        assert_eq!(c.faces, vec![[0, 1, 2], [0, 2, 3]]);
        let r = mesh_metrics(&c, &square(0.0, 1.0), &MeshConfig { samples: 5000, ..Default::default() }).unwrap();
        assert_eq!(r.f1["0.0025"], 1.0);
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
