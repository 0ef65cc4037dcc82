//! Analytic scenes for the fusion tests: depth maps rendered exactly by ray intersection.
#![allow(dead_code)]

use nevstereo_geom::{DepthMap, Image, Pinhole, Pose, Vector3};
use std::collections::HashMap;

/// A scene made of spheres and (optionally) the inside of an axis-aligned box.
pub struct Scene {
    pub spheres: Vec<(Vector3<f64>, f64)>,
    pub room: Option<(Vector3<f64>, Vector3<f64>)>,
}

impl Scene {
    /// Depth along the optical axis of the first hit of the ray `o + z d` (d with camera z = 1), and the id of the
    /// surface hit (sphere index, or 100 + wall).
    pub fn hit(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, usize)> {
        let mut best: Option<(f64, usize)> = None;
        for (si, (c, r)) in self.spheres.iter().enumerate() {
            let oc = o - c;
            let a = d.dot(d);
            let b = 2.0 * oc.dot(d);
            let cc = oc.dot(&oc) - r * r;
            let disc = b * b - 4.0 * a * cc;
            if disc < 0.0 {
                continue;
            }
            let z = (-b - disc.sqrt()) / (2.0 * a);
            if z > 1e-6 && best.is_none_or(|(bz, _)| z < bz) {
                best = Some((z, si));
            }
        }
        if let Some((lo, hi)) = &self.room {
            // Exit distance from inside the box.
            let mut zmin = f64::INFINITY;
            let mut wall = 0;
            for a in 0..3 {
                if d[a].abs() < 1e-12 {
                    continue;
                }
                let target = if d[a] > 0.0 { hi[a] } else { lo[a] };
                let z = (target - o[a]) / d[a];
                if z > 0.0 && z < zmin {
                    zmin = z;
                    wall = a * 2 + usize::from(d[a] > 0.0);
                }
            }
            if zmin.is_finite() && best.is_none_or(|(bz, _)| zmin < bz) {
                best = Some((zmin, 100 + wall));
            }
        }
        best
    }

    /// Distance from a point to the nearest surface.
    pub fn distance(&self, p: &Vector3<f64>) -> f64 {
        let mut d = f64::INFINITY;
        for (c, r) in &self.spheres {
            d = d.min(((p - c).norm() - r).abs());
        }
        if let Some((lo, hi)) = &self.room {
            for a in 0..3 {
                d = d.min((p[a] - lo[a]).abs()).min((hi[a] - p[a]).abs());
            }
        }
        d
    }

    /// Exact depth map and a colour image (a smooth colour per surface).
    pub fn render(&self, cam: &Pinhole, pose: &Pose) -> (DepthMap, Image<f32>) {
        let mut depth = DepthMap::new(cam.width, cam.height, 1);
        let mut color = Image::<f32>::new(cam.width, cam.height, 3);
        for y in 0..cam.height {
            for x in 0..cam.width {
                let dc = Vector3::new((x as f64 + 0.5 - cam.cx) / cam.fx, (y as f64 + 0.5 - cam.cy) / cam.fy, 1.0);
                let d = pose.r * dc;
                if let Some((z, id)) = self.hit(&pose.t, &d) {
                    depth.set(x, y, 0, z as f32);
                    let c = surface_color(id);
                    for k in 0..3 {
                        color.set(x, y, k, c[k as usize]);
                    }
                }
            }
        }
        (depth, color)
    }
}

/// The colour of a surface id.
pub fn surface_color(id: usize) -> [f32; 3] {
    match id {
        0 => [0.9, 0.2, 0.1],
        1 => [0.1, 0.8, 0.2],
        _ => [0.2 + 0.1 * (id % 5) as f32, 0.3, 0.7],
    }
}

/// Camera-to-world pose at `eye` looking at `target` (OpenCV axes; `up` roughly world up).
pub fn look_at(eye: Vector3<f64>, target: Vector3<f64>, up: Vector3<f64>) -> Pose {
    let z = (target - eye).normalize();
    let x = z.cross(&up).normalize();
    let y = z.cross(&x);
    let r = nevstereo_geom::Matrix3::from_columns(&[x, y, z]);
    Pose::new(r, eye)
}

/// `n` cameras on a Fibonacci sphere of radius `radius` around `centre`, looking at it.
pub fn sphere_cameras(n: usize, centre: Vector3<f64>, radius: f64) -> Vec<Pose> {
    let ga = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - y * y).sqrt();
            let th = ga * i as f64;
            let dir = Vector3::new(r * th.cos(), y, r * th.sin());
            let up = if y.abs() > 0.9 { Vector3::new(1.0, 0.0, 0.0) } else { Vector3::new(0.0, 1.0, 0.0) };
            look_at(centre + dir * radius, centre, up)
        })
        .collect()
}

/// Checks that a mesh is a closed, consistently oriented 2-manifold: each directed edge appears once and its
/// reverse once. Returns the number of edges that violate it.
pub fn open_or_bad_edges(faces: &[[u32; 3]]) -> usize {
    let mut dir: HashMap<(u32, u32), u32> = HashMap::new();
    for f in faces {
        for k in 0..3 {
            *dir.entry((f[k], f[(k + 1) % 3])).or_default() += 1;
        }
    }
    let mut bad = 0;
    for (&(a, b), &n) in &dir {
        if n != 1 || dir.get(&(b, a)).copied() != Some(1) {
            bad += 1;
        }
    }
    bad
}

/// Number of vertices with exactly the same position as an earlier one (a vertex made twice).
pub fn duplicate_vertices(v: &[Vector3<f32>]) -> usize {
    let mut set = std::collections::HashSet::new();
    v.iter().filter(|p| !set.insert([p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])).count()
}
