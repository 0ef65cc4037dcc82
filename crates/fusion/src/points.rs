//! The run's point cloud: the valid pixels of depth maps back-projected to world points, coloured from their
//! images, with normals from the depth map's local gradient, voxel-downsampled (one averaged point per occupied
//! voxel), as `ns-export pointcloud` writes one from depth rather than from a mesh.
//!
//! Normal of a pixel: the cross product of the central differences of its back-projected neighbours along x and
//! y (one-sided at a missing neighbour), oriented to face its camera. A difference across a depth jump (the two
//! depths differ by more than `max_rel_step` of the pixel's depth) is not used; a pixel with no usable
//! difference along x or y gets the direction to its camera as its normal (documented rule, counted in
//! [`DepthPointsStats::view_normals`]).

use crate::DepthFrame;
use nalgebra::Vector3;
use nevstereo_geom::{DepthMap, Pinhole};
use nevstereo_io::PointCloud;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// What [`depth_points`] did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DepthPointsStats {
    /// Valid depth pixels back-projected.
    pub pixels: usize,
    /// Points written (occupied voxels).
    pub points: usize,
    /// Pixels whose normal is the direction to their camera (no usable neighbour along x or y).
    pub view_normals: usize,
}

#[derive(Default, Clone, Copy)]
struct Acc {
    pos: Vector3<f64>,
    col: Vector3<f64>,
    nrm: Vector3<f64>,
    n: u32,
}

/// Camera-frame point of pixel (x, y), if its depth is valid.
fn point(cam: &Pinhole, d: &DepthMap, x: i64, y: i64) -> Option<Vector3<f64>> {
    if x < 0 || y < 0 || x >= d.width as i64 || y >= d.height as i64 {
        return None;
    }
    let z = d.get(x as u32, y as u32, 0);
    DepthMap::valid_depth(z).then(|| cam.unproject_pixel(x as u32, y as u32, z as f64))
}

/// The difference of the neighbours of `p` along one axis (`a` before, `b` after), without a depth jump.
fn diff(p: &Vector3<f64>, a: Option<Vector3<f64>>, b: Option<Vector3<f64>>, max_rel: f64) -> Option<Vector3<f64>> {
    let near = |q: &Option<Vector3<f64>>| q.filter(|q| (q.z - p.z).abs() <= max_rel * p.z);
    match (near(&a), near(&b)) {
        (Some(a), Some(b)) => Some(b - a),
        (None, Some(b)) => Some(b - p),
        (Some(a), None) => Some(p - a),
        (None, None) => None,
    }
}

/// Back-projects every valid pixel of every frame, colours it from the frame's image (white without one) and
/// averages the points of each `voxel`-sized cell (position, colour and normal). Deterministic: the points are
/// sorted by their voxel. `voxel <= 0` keeps every pixel.
pub fn depth_points(frames: &[DepthFrame], voxel: f64, max_rel_step: f64) -> (PointCloud, DepthPointsStats) {
    let mut cells: HashMap<[i64; 3], Acc> = HashMap::new();
    let mut stats = DepthPointsStats::default();
    let mut next = 0i64;
    for f in frames {
        let (d, cam) = (f.depth, f.cam);
        for y in 0..d.height as i64 {
            for x in 0..d.width as i64 {
                let Some(p) = point(cam, d, x, y) else { continue };
                stats.pixels += 1;
                let dx = diff(&p, point(cam, d, x - 1, y), point(cam, d, x + 1, y), max_rel_step);
                let dy = diff(&p, point(cam, d, x, y - 1), point(cam, d, x, y + 1), max_rel_step);
                let mut n = match (dx, dy) {
                    (Some(a), Some(b)) => a.cross(&b).try_normalize(1e-12),
                    _ => None,
                }
                .unwrap_or_else(|| {
                    stats.view_normals += 1;
                    -p.normalize()
                });
                if n.dot(&p) > 0.0 {
                    n = -n;
                }
                let w = f.pose.transform_point(&p);
                let nw = f.pose.r * n;
                let col = match f.color {
                    Some(c) if c.channels >= 3 => {
                        let (xu, yu) = (x as u32, y as u32);
                        Vector3::new(c.get(xu, yu, 0) as f64, c.get(xu, yu, 1) as f64, c.get(xu, yu, 2) as f64)
                    }
                    _ => Vector3::new(1.0, 1.0, 1.0),
                };
                let key = if voxel > 0.0 {
                    [(w.x / voxel).floor() as i64, (w.y / voxel).floor() as i64, (w.z / voxel).floor() as i64]
                } else {
                    next += 1;
                    [next, 0, 0]
                };
                let a = cells.entry(key).or_default();
                a.pos += w;
                a.col += col;
                a.nrm += nw;
                a.n += 1;
            }
        }
    }
    let mut keys: Vec<[i64; 3]> = cells.keys().copied().collect();
    keys.sort_unstable();
    let mut pc = PointCloud::default();
    for k in keys {
        let a = cells[&k];
        let n = a.n as f64;
        pc.points.push((a.pos / n).cast::<f32>());
        let c = a.col / n;
        pc.colors.push([c.x, c.y, c.z].map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8));
        // opposite normals of one cell cancel; the first view's direction is then as good as any
        let nn = a.nrm.try_normalize(1e-9).unwrap_or_else(|| Vector3::new(0.0, 0.0, 1.0));
        pc.normals.push(nn.cast::<f32>());
    }
    stats.points = pc.points.len();
    (pc, stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nevstereo_geom::{Image, Pose};

    /// A fronto-parallel plane at depth 2 seen by a camera at the origin looking along +z.
    fn plane(w: u32, h: u32) -> (Pinhole, DepthMap, Image<f32>) {
        let cam = Pinhole::new(40.0, 40.0, w as f64 / 2.0, h as f64 / 2.0, w, h);
        let mut d = Image::new(w, h, 1);
        d.data.fill(2.0);
        let mut rgb = Image::new(w, h, 3);
        rgb.data.fill(0.5);
        (cam, d, rgb)
    }

    #[test]
    fn a_plane_gives_points_on_it_with_normals_facing_the_camera_and_one_point_per_voxel() {
        let (cam, mut d, rgb) = plane(40, 30);
        // a hole and a far patch: no normal across the jump, no point from the hole
        d.data[0] = 0.0;
        for x in 30..40 {
            for y in 20..30 {
                d.data[(y * 40 + x) as usize] = 6.0;
            }
        }
        let pose = Pose::default();
        let frames = [DepthFrame { cam: &cam, pose: &pose, depth: &d, color: Some(&rgb) }];
        let (all, s) = depth_points(&frames, 0.0, 0.05);
        assert_eq!(s.pixels, 40 * 30 - 1);
        assert_eq!(all.points.len(), 40 * 30 - 1);
        assert_eq!(s.view_normals, 0, "every pixel has a neighbour on its own surface along x and y");
        for (p, n) in all.points.iter().zip(&all.normals) {
            let z = if p.z > 4.0 { 6.0 } else { 2.0 };
            assert!((p.z - z).abs() < 1e-5, "{p:?}");
            assert!((n - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-5, "normal {n:?} must face the camera");
        }
        assert!(all.colors.iter().all(|c| *c == [128, 128, 128]));
        // a plain plane spans 1.95 x 1.45 at depth 2: 0.5 voxels make 4 x 4 cells in one layer
        let (cam, d, rgb) = plane(40, 30);
        let frames = [DepthFrame { cam: &cam, pose: &pose, depth: &d, color: Some(&rgb) }];
        let (ds, s2) = depth_points(&frames, 0.5, 0.05);
        assert_eq!((s2.pixels, s2.points, ds.points.len(), ds.normals.len()), (1200, 16, 16, 16));
        assert!(ds.points.iter().all(|p| (p.z - 2.0).abs() < 1e-5 && p.x.abs() < 1.0 && p.y.abs() < 0.75));
    }

    #[test]
    fn an_isolated_pixel_gets_the_direction_to_its_camera() {
        let (cam, mut d, _) = plane(5, 5);
        d.data.fill(0.0);
        d.data[12] = 3.0;
        let pose = Pose { r: nalgebra::Matrix3::identity(), t: Vector3::new(1.0, 0.0, 0.0) };
        let (pc, s) = depth_points(&[DepthFrame { cam: &cam, pose: &pose, depth: &d, color: None }], 0.1, 0.05);
        assert_eq!((s.pixels, s.points, s.view_normals), (1, 1, 1));
        assert!((pc.normals[0] - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-3, "{:?}", pc.normals[0]);
        assert_eq!(pc.colors[0], [255, 255, 255]);
        assert!((pc.points[0].x - 1.0).abs() < 0.02 && (pc.points[0].z - 3.0).abs() < 1e-5);
    }
}
