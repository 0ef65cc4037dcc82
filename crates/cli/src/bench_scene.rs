//! The scene of `bench fusion`: a room (the inside of a box) with spheres and boxes in it, rendered exactly by
//! ray intersection, and the camera trajectory through it.

use anyhow::Result;
use nevstereo_fusion::DenseGrid;
use nevstereo_geom::{DepthMap, Image, Matrix3, Pinhole, Pose, Vector3};
use rayon::prelude::*;

/// Name of the scene in the JSON output.
pub const NAME: &str = "analytic-room";

/// The room.
pub struct BenchRoom {
    lo: Vector3<f64>,
    hi: Vector3<f64>,
    spheres: Vec<(Vector3<f64>, f64)>,
    boxes: Vec<(Vector3<f64>, Vector3<f64>)>,
}

impl BenchRoom {
    /// The 4 m x 2.8 m x 4 m room with its furniture.
    pub fn new() -> Result<Self> {
        Ok(Self {
            lo: Vector3::new(-2.0, -1.4, -2.0),
            hi: Vector3::new(2.0, 1.4, 2.0),
            spheres: vec![
                (Vector3::new(0.9, 0.9, 1.1), 0.45),
                (Vector3::new(-1.2, 1.1, -0.8), 0.3),
                (Vector3::new(1.3, -0.6, -1.2), 0.35),
            ],
            boxes: vec![
                (Vector3::new(-1.7, 0.6, 0.8), Vector3::new(-0.9, 1.4, 1.7)),
                (Vector3::new(0.4, 1.0, -1.9), Vector3::new(1.6, 1.4, -1.3)),
            ],
        })
    }

    fn hit(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, usize)> {
        let mut best: Option<(f64, usize)> = None;
        let mut take = |z: f64, id: usize| {
            if z > 1e-6 && best.is_none_or(|(b, _)| z < b) {
                best = Some((z, id));
            }
        };
        for (i, (c, r)) in self.spheres.iter().enumerate() {
            let oc = o - c;
            let (a, b, cc) = (d.dot(d), 2.0 * oc.dot(d), oc.dot(&oc) - r * r);
            let disc = b * b - 4.0 * a * cc;
            if disc >= 0.0 {
                take((-b - disc.sqrt()) / (2.0 * a), i);
            }
        }
        for (i, (lo, hi)) in self.boxes.iter().enumerate() {
            let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
            for a in 0..3 {
                let inv = 1.0 / d[a];
                let (mut ta, mut tb) = ((lo[a] - o[a]) * inv, (hi[a] - o[a]) * inv);
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                }
                t0 = t0.max(ta);
                t1 = t1.min(tb);
            }
            if t0 <= t1 && t0 > 0.0 {
                take(t0, 10 + i);
            }
        }
        let mut zmin = f64::INFINITY;
        let mut wall = 0;
        for a in 0..3 {
            if d[a].abs() > 1e-12 {
                let z = ((if d[a] > 0.0 { self.hi[a] } else { self.lo[a] }) - o[a]) / d[a];
                if z > 0.0 && z < zmin {
                    zmin = z;
                    wall = 2 * a + usize::from(d[a] > 0.0);
                }
            }
        }
        if zmin.is_finite() {
            take(zmin, 20 + wall);
        }
        best
    }

    /// Exact depth and a textured colour image.
    pub fn render(&self, cam: &Pinhole, pose: &Pose) -> Result<(DepthMap, Image<f32>)> {
        let (w, h) = (cam.width as usize, cam.height as usize);
        let rows: Vec<(Vec<f32>, Vec<f32>)> = (0..h)
            .into_par_iter()
            .map(|y| {
                let mut d_row = vec![0.0f32; w];
                let mut c_row = vec![0.0f32; 3 * w];
                for x in 0..w {
                    let dc = Vector3::new((x as f64 + 0.5 - cam.cx) / cam.fx, (y as f64 + 0.5 - cam.cy) / cam.fy, 1.0);
                    let dir = pose.r * dc;
                    if let Some((z, id)) = self.hit(&pose.t, &dir) {
                        d_row[x] = z as f32;
                        let p = pose.t + dir * z;
                        let checker = ((p.x * 4.0).floor() + (p.y * 4.0).floor() + (p.z * 4.0).floor()) as i64 & 1;
                        let base =
                            [0.3 + 0.07 * (id % 7) as f32, 0.5 - 0.05 * (id % 5) as f32, 0.4 + 0.04 * (id % 3) as f32];
                        let s = if checker == 0 { 1.0 } else { 0.7 };
                        for k in 0..3 {
                            c_row[3 * x + k] = base[k] * s;
                        }
                    }
                }
                (d_row, c_row)
            })
            .collect();
        let mut depth = DepthMap::new(cam.width, cam.height, 1);
        let mut color = Image::<f32>::new(cam.width, cam.height, 3);
        for (y, (d, c)) in rows.into_iter().enumerate() {
            depth.data[y * w..(y + 1) * w].copy_from_slice(&d);
            color.data[3 * y * w..3 * (y + 1) * w].copy_from_slice(&c);
        }
        Ok((depth, color))
    }

    /// Distance from a point to the nearest surface of the room.
    pub fn distance(&self, p: &Vector3<f64>) -> f64 {
        let mut d = f64::INFINITY;
        for a in 0..3 {
            d = d.min((p[a] - self.lo[a]).abs()).min((self.hi[a] - p[a]).abs());
        }
        for (c, r) in &self.spheres {
            d = d.min(((p - c).norm() - r).abs());
        }
        for (lo, hi) in &self.boxes {
            let c = (lo + hi) * 0.5;
            let e = (hi - lo) * 0.5;
            let q = (p - c).abs() - e;
            let outside = q.map(|v| v.max(0.0)).norm();
            let inside = q.x.max(q.y).max(q.z).min(0.0);
            d = d.min((outside + inside).abs());
        }
        d
    }
}

/// Pinhole camera with a 60 degree horizontal field of view.
pub fn camera(width: u32, height: u32) -> Pinhole {
    let f = 0.5 * width as f64 / (30f64.to_radians()).tan();
    Pinhole::new(f, f, 0.5 * width as f64, 0.5 * height as f64, width, height)
}

/// Camera `i` of `n`: a loop through the room at varying height, looking outwards and around.
pub fn trajectory(i: usize, n: usize) -> Pose {
    let s = i as f64 / n as f64 * std::f64::consts::TAU;
    let eye = Vector3::new(0.8 * s.cos(), 0.1 * (2.0 * s).sin(), 0.7 * s.sin());
    let yaw = 1.5 * s + 0.3 * (3.0 * s).sin();
    let pitch = 0.25 * (2.0 * s).cos();
    let fwd = Vector3::new(yaw.cos() * pitch.cos(), pitch.sin(), yaw.sin() * pitch.cos());
    let up = Vector3::new(0.0, -1.0, 0.0);
    let x = up.cross(&fwd).normalize();
    let y = fwd.cross(&x);
    Pose::new(Matrix3::from_columns(&[x, y, fwd]), eye)
}

/// The dense field of the marching-cubes benchmark: signed distance (in voxels) to a union of spheres.
pub fn dense_field(n: usize) -> DenseGrid {
    let s = n as f32;
    let spheres = [
        ([0.5 * s, 0.5 * s, 0.5 * s], 0.3 * s),
        ([0.25 * s, 0.3 * s, 0.7 * s], 0.15 * s),
        ([0.75 * s, 0.7 * s, 0.3 * s], 0.18 * s),
        ([0.7 * s, 0.25 * s, 0.75 * s], 0.12 * s),
    ];
    DenseGrid::from_fn([n, n, n], |i, j, k| {
        let p = [i as f32, j as f32, k as f32];
        spheres
            .iter()
            .map(|(c, r)| ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt() - r)
            .fold(f32::INFINITY, f32::min)
    })
}
