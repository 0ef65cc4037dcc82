//! A small analytic scene with exact ground truth for the Mv-CG tests and benchmark: a box room with boxes and
//! spheres inside, a procedural texture, cameras on a ring looking outwards, exact ray-surface depth, perturbed
//! poses and stereo-like depth (relative noise, gross outliers, smooth low-frequency warps on some views).
//! [`SynthRoom`] implements [`ViewRenderer`] (with finite-difference pose gradients of the photometric loss).

use crate::ViewInput;
use nalgebra::{Matrix3, Vector6};
use nevstereo_geom::{DepthMap, Image, Pinhole, Pose, PoseGradient, RenderedView, Vector3, ViewRenderer, so3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Parameters of a synthetic Mv-CG case.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default)]
pub struct SynthCaseConfig {
    /// Number of views.
    pub num_views: usize,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Horizontal field of view (degrees).
    pub fov_deg: f64,
    /// Rotation perturbation of every pose (degrees, random axis).
    pub pose_rot_deg: f64,
    /// Translation perturbation of every pose as a fraction of the scene extent (largest room side).
    pub pose_trans_frac: f64,
    /// Relative Gaussian depth noise (standard deviation).
    pub depth_noise: f64,
    /// Fraction of pixels replaced by gross outliers (depth x U(0.5, 0.85) or U(1.15, 1.8)).
    pub outlier_frac: f64,
    /// Every `warp_every`-th view gets a smooth multiplicative warp (0 = none).
    pub warp_every: usize,
    /// Amplitude of the warp (relative).
    pub warp_amp: f64,
    /// Seed.
    pub seed: u64,
}

impl Default for SynthCaseConfig {
    fn default() -> Self {
        Self {
            num_views: 48,
            width: 160,
            height: 120,
            fov_deg: 60.0,
            pose_rot_deg: 1.0,
            pose_trans_frac: 0.01,
            depth_noise: 0.01,
            outlier_frac: 0.10,
            warp_every: 4,
            warp_amp: 0.03,
            seed: 1,
        }
    }
}

/// An axis-aligned box.
#[derive(Clone, Copy, Debug)]
struct Aabb {
    lo: Vector3<f64>,
    hi: Vector3<f64>,
}

/// The room: interior of a box, with boxes and spheres inside.
#[derive(Clone, Debug)]
pub struct SynthRoom {
    half: Vector3<f64>,
    boxes: Vec<Aabb>,
    spheres: Vec<(Vector3<f64>, f64)>,
}

impl Default for SynthRoom {
    fn default() -> Self {
        // a box room 6 x 3 x 5 m with furniture-like boxes and spheres between the camera ring and the walls,
        // so that the depth maps constrain every pose degree of freedom (a bare box room does not: sliding along
        // the walls is invisible in depth)
        let mut rng = ChaCha8Rng::seed_from_u64(12345);
        let half = Vector3::new(3.0, 1.5, 2.5);
        let mut boxes = vec![];
        let mut spheres = vec![];
        for k in 0..16 {
            let th = 2.0 * std::f64::consts::PI * (k as f64 + rng.random_range(0.0..0.6)) / 16.0;
            let rad = rng.random_range(1.8..2.3);
            let c = Vector3::new(rad * th.cos() * 1.1, 0.0, rad * th.sin() * 0.9);
            if k % 3 == 2 {
                let r = rng.random_range(0.2..0.35);
                spheres.push((Vector3::new(c.x, rng.random_range(-0.6..0.9), c.z), r));
            } else {
                let hx = rng.random_range(0.12..0.35);
                let hy = rng.random_range(0.3..1.2);
                let hz = rng.random_range(0.12..0.35);
                let top = if k % 2 == 0 { 1.5 - hy } else { -1.5 + hy };
                boxes.push(Aabb {
                    lo: Vector3::new(c.x - hx, top - hy, c.z - hz),
                    hi: Vector3::new(c.x + hx, top + hy, c.z + hz),
                });
            }
        }
        Self { half, boxes, spheres }
    }
}

impl SynthRoom {
    /// The largest side of the room (the scene extent).
    pub fn extent(&self) -> f64 {
        2.0 * self.half.max()
    }

    /// Ray parameter of the first hit along `o + t d` (t > 0), `d` not necessarily unit.
    pub fn intersect(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
        // leaving the room
        let mut t = f64::INFINITY;
        for k in 0..3 {
            if d[k] > 1e-12 {
                t = t.min((self.half[k] - o[k]) / d[k]);
            } else if d[k] < -1e-12 {
                t = t.min((-self.half[k] - o[k]) / d[k]);
            }
        }
        for b in &self.boxes {
            let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
            for k in 0..3 {
                if d[k].abs() < 1e-12 {
                    if o[k] < b.lo[k] || o[k] > b.hi[k] {
                        t0 = f64::INFINITY;
                    }
                    continue;
                }
                let (a, c) = ((b.lo[k] - o[k]) / d[k], (b.hi[k] - o[k]) / d[k]);
                t0 = t0.max(a.min(c));
                t1 = t1.min(a.max(c));
            }
            if t0 <= t1 && t0 > 1e-9 {
                t = t.min(t0);
            }
        }
        for (c, r) in &self.spheres {
            let oc = o - c;
            let (a, b, cc) = (d.norm_squared(), 2.0 * oc.dot(d), oc.norm_squared() - r * r);
            let disc = b * b - 4.0 * a * cc;
            if disc >= 0.0 {
                let s = (-b - disc.sqrt()) / (2.0 * a);
                if s > 1e-9 {
                    t = t.min(s);
                }
            }
        }
        t.is_finite().then_some(t)
    }

    /// Procedural colour of a world point (smooth, RGB in [0, 1]).
    pub fn color(p: &Vector3<f64>) -> [f32; 3] {
        let r = 0.5 + 0.3 * (3.0 * p.x + 1.3 * p.y).sin() + 0.15 * (7.1 * p.z + 2.0 * p.x).sin();
        let g = 0.5 + 0.3 * (2.7 * p.z - 1.9 * p.y).sin() + 0.15 * (6.3 * p.x + 1.1 * p.z).cos();
        let b = 0.5 + 0.3 * (2.1 * p.y + 2.9 * p.x).cos() + 0.15 * (5.7 * p.y - 3.3 * p.z).sin();
        [r as f32, g as f32, b as f32]
    }

    /// Depth (along the optical axis) and colour at a continuous pixel.
    pub fn shade(&self, cam: &Pinhole, pose: &Pose, px: f64, py: f64) -> (f32, [f32; 3]) {
        let dc = Vector3::new((px - cam.cx) / cam.fx, (py - cam.cy) / cam.fy, 1.0);
        let d = pose.r * dc;
        match self.intersect(&pose.t, &d) {
            Some(t) => (t as f32, Self::color(&(pose.t + d * t))),
            None => (f32::NAN, [0.0; 3]),
        }
    }
}

impl ViewRenderer for SynthRoom {
    fn render(&self, cam: &Pinhole, pose: &Pose) -> Result<RenderedView, String> {
        let (w, h) = (cam.width, cam.height);
        let px: Vec<(f32, [f32; 3])> = (0..w * h)
            .into_par_iter()
            .map(|k| self.shade(cam, pose, (k % w) as f64 + 0.5, (k / w) as f64 + 0.5))
            .collect();
        let depth = Image { width: w, height: h, channels: 1, data: px.iter().map(|x| x.0).collect() };
        let rgb = Image { width: w, height: h, channels: 3, data: px.iter().flat_map(|x| x.1).collect() };
        Ok(RenderedView { rgb, depth, expected_depth: None, accumulation: None })
    }

    fn photometric_pose_gradient(
        &self,
        cam: &Pinhole,
        pose: &Pose,
        pixels: &[[f64; 2]],
        target: &[[f32; 3]],
    ) -> Option<Result<PoseGradient, String>> {
        if pixels.len() != target.len() || pixels.is_empty() {
            return Some(Err(format!("{} pixels vs {} targets", pixels.len(), target.len())));
        }
        let loss_at = |p: &Pose| -> f64 {
            let s: f64 = pixels
                .iter()
                .zip(target)
                .map(|(q, t)| {
                    let c = self.shade(cam, p, q[0], q[1]).1;
                    (0..3).map(|k| ((c[k] - t[k]) as f64).powi(2)).sum::<f64>() / 3.0
                })
                .sum();
            s / pixels.len() as f64
        };
        let loss = loss_at(pose);
        let h = 1e-4;
        let mut grad = Vector6::zeros();
        for k in 0..6 {
            let mut xi = Vector6::zeros();
            xi[k] = h;
            let a = loss_at(&pose.retract(&xi));
            let b = loss_at(&pose.retract(&(-xi)));
            grad[k] = (a - b) / (2.0 * h);
        }
        Some(Ok(PoseGradient { loss, grad }))
    }
}

/// A synthetic case: the noisy inputs and the exact ground truth.
#[derive(Clone, Debug)]
pub struct SynthCase {
    /// Inputs: perturbed poses, stereo-like depth, images rendered at the true poses.
    pub views: Vec<ViewInput>,
    /// True poses.
    pub gt_poses: Vec<Pose>,
    /// Exact depth at the true poses.
    pub gt_depth: Vec<DepthMap>,
    /// Pixels turned into gross outliers.
    pub outlier: Vec<Vec<bool>>,
    /// Views with a warp.
    pub warped: Vec<bool>,
    /// The scene.
    pub room: SynthRoom,
}

/// A camera-to-world pose at `c` looking along `f` (OpenCV axes, world y down).
pub fn look_dir(c: Vector3<f64>, f: Vector3<f64>) -> Pose {
    let z = f.normalize();
    let x = Vector3::new(0.0, 1.0, 0.0).cross(&z).normalize();
    let y = z.cross(&x);
    Pose::new(Matrix3::from_columns(&[x, y, z]), c)
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(1e-12..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

fn unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(gauss(rng), gauss(rng), gauss(rng));
        if v.norm() > 1e-6 {
            return v.normalize();
        }
    }
}

/// The true ring trajectory: cameras on a circle of radius 1 m looking along the ring (tangent turned 0.3 rad outwards).
pub fn ring_poses(n: usize) -> Vec<Pose> {
    (0..n)
        .map(|k| {
            let th = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
            let c = Vector3::new(th.cos(), 0.4 * (3.0 * th).sin(), 0.9 * th.sin());
            let a = th + std::f64::consts::FRAC_PI_2 - 0.3;
            look_dir(c, Vector3::new(a.cos(), 0.15 * (2.0 * th).sin() + 0.1, a.sin()))
        })
        .collect()
}

/// Builds a case from the true poses `gt_poses` (see [`ring_poses`]).
pub fn make_case_with_poses(cfg: &SynthCaseConfig, gt_poses: Vec<Pose>) -> SynthCase {
    let room = SynthRoom::default();
    let f = cfg.width as f64 * 0.5 / (cfg.fov_deg.to_radians() * 0.5).tan();
    let cam = Pinhole::new(f, f, cfg.width as f64 * 0.5, cfg.height as f64 * 0.5, cfg.width, cfg.height);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let ext = room.extent();
    let n = gt_poses.len();
    let mut views = Vec::with_capacity(n);
    let mut gt_depth = Vec::with_capacity(n);
    let mut outlier = Vec::with_capacity(n);
    let mut warped = Vec::with_capacity(n);
    for (i, gt) in gt_poses.iter().enumerate() {
        let rv = room.render(&cam, gt).expect("the synthetic renderer does not fail");
        let rot = so3::exp(&(unit(&mut rng) * cfg.pose_rot_deg.to_radians()));
        let noisy = Pose::new(rot * gt.r, gt.t + unit(&mut rng) * cfg.pose_trans_frac * ext);
        let warp = cfg.warp_every > 0 && i % cfg.warp_every == 1;
        let (ph1, ph2) = (rng.random_range(0.0..2.0), rng.random_range(0.0..2.0));
        let mut d = rv.depth.clone();
        let mut out = vec![false; d.data.len()];
        for (k, x) in d.data.iter_mut().enumerate() {
            if !DepthMap::valid_depth(*x) {
                continue;
            }
            let mut v = *x as f64 * (1.0 + cfg.depth_noise * gauss(&mut rng));
            if warp {
                let u = ((k as u32 % cfg.width) as f64 + 0.5) / cfg.width as f64;
                let w = ((k as u32 / cfg.width) as f64 + 0.5) / cfg.height as f64;
                let pi = std::f64::consts::PI;
                v *= 1.0 + cfg.warp_amp * (pi * (0.8 * u + ph1)).cos() * (pi * (0.6 * w + ph2)).cos();
            }
            if rng.random_range(0.0..1.0) < cfg.outlier_frac {
                out[k] = true;
                v = *x as f64
                    * if rng.random_range(0.0..1.0) < 0.5 {
                        rng.random_range(0.5..0.85)
                    } else {
                        rng.random_range(1.15..1.8)
                    };
            }
            *x = v as f32;
        }
        views.push(ViewInput {
            name: format!("view_{i:04}.png"),
            camera: cam,
            pose: noisy,
            depth: d,
            image: Some(rv.rgb),
        });
        gt_depth.push(rv.depth);
        outlier.push(out);
        warped.push(warp);
    }
    SynthCase { views, gt_poses, gt_depth, outlier, warped, room }
}

/// Builds the standard case: the ring trajectory with `cfg.num_views` views.
pub fn make_case(cfg: &SynthCaseConfig) -> SynthCase {
    make_case_with_poses(cfg, ring_poses(cfg.num_views))
}

/// Figures of a Mv-CG run on a synthetic case (input vs output).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CaseFigures {
    /// ATE (Sim(3)-aligned) of the input poses.
    pub ate_in: f64,
    /// ATE of the refined poses.
    pub ate_out: f64,
    /// Mean rotation error of the input poses after alignment (degrees).
    pub rot_in_deg: f64,
    /// Mean rotation error of the refined poses (degrees).
    pub rot_out_deg: f64,
    /// Mean relative rotation error of consecutive views, input (degrees).
    pub rel_rot_in_deg: f64,
    /// Mean relative rotation error of consecutive views, output (degrees).
    pub rel_rot_out_deg: f64,
    /// AbsRel of the unfiltered input depth over all valid pixels.
    pub absrel_in: f64,
    /// AbsRel of the filtered output depth over the kept pixels.
    pub absrel_out: f64,
    /// Kept pixels among the non-outlier valid pixels.
    pub kept_non_outlier: f64,
    /// Kept pixels among the gross outliers.
    pub kept_outlier: f64,
}

/// Compares a Mv-CG output with the ground truth of its case.
pub fn evaluate_case(case: &SynthCase, out: &crate::MvcgOutput) -> Result<CaseFigures, nevstereo_geom::GeomError> {
    use crate::metrics::{abs_rel_sum, pose_errors};
    let init: Vec<Pose> = case.views.iter().map(|v| v.pose).collect();
    let e0 = pose_errors(&init, &case.gt_poses)?;
    let e1 = pose_errors(&out.poses, &case.gt_poses)?;
    let n = init.len();
    let rel = |p: &[Pose]| {
        let s: f64 = (0..n)
            .map(|i| {
                let j = (i + 1) % n;
                let a = p[i].inverse().compose(&p[j]);
                let b = case.gt_poses[i].inverse().compose(&case.gt_poses[j]);
                a.rotation_angle_to(&b).to_degrees()
            })
            .sum();
        s / n as f64
    };
    let (mut s0, mut n0, mut s1, mut n1) = (0.0, 0usize, 0.0, 0usize);
    let (mut good, mut good_kept, mut bad, mut bad_kept) = (0usize, 0usize, 0usize, 0usize);
    for i in 0..n {
        let (a, b) = abs_rel_sum(&case.views[i].depth, &case.gt_depth[i], None);
        s0 += a;
        n0 += b;
        let (a, b) = abs_rel_sum(&out.depth[i], &case.gt_depth[i], None);
        s1 += a;
        n1 += b;
        for k in 0..case.outlier[i].len() {
            if !DepthMap::valid_depth(case.gt_depth[i].data[k]) || !DepthMap::valid_depth(case.views[i].depth.data[k]) {
                continue;
            }
            let kept = DepthMap::valid_depth(out.depth[i].data[k]);
            if case.outlier[i][k] {
                bad += 1;
                bad_kept += kept as usize;
            } else {
                good += 1;
                good_kept += kept as usize;
            }
        }
    }
    Ok(CaseFigures {
        ate_in: e0.ate,
        ate_out: e1.ate,
        rot_in_deg: e0.mean_rot_deg,
        rot_out_deg: e1.mean_rot_deg,
        rel_rot_in_deg: rel(&init),
        rel_rot_out_deg: rel(&out.poses),
        absrel_in: s0 / n0.max(1) as f64,
        absrel_out: s1 / n1.max(1) as f64,
        kept_non_outlier: good_kept as f64 / good.max(1) as f64,
        kept_outlier: bad_kept as f64 / bad.max(1) as f64,
    })
}
