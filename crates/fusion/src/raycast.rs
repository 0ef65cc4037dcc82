//! Ray casting of the TSDF volume (docs/method.md section 8, Eq. 20): for every pixel of any pinhole camera, the depth
//! of the first zero crossing (from positive to negative) along the pixel's ray, found by marching, refined by
//! linear interpolation and regula falsi on the trilinearly interpolated TSDF; the surface normal from the
//! TSDF gradient; validity = the ray hit the surface with every sample of the crossing fully observed.

use crate::hash::BlockKey;
use crate::tsdf::{Block, TsdfVolume, block_of, local_index};
use nevstereo_geom::{DepthMap, Image, Pinhole, Pose};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Configuration of ray casting.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RaycastConfig {
    /// Nearest depth (metres along the optical axis) where marching starts; `None` = the volume's `min_depth`.
    pub min_depth: Option<f64>,
    /// Farthest depth; `None` = the volume's `max_depth`.
    pub max_depth: Option<f64>,
    /// Regula-falsi steps after the linear estimate of the crossing.
    pub refine_steps: usize,
    /// Compute normals.
    pub normals: bool,
    /// Use partly observed cells when their observed corners carry at least this share of the trilinear
    /// weight (1 = only fully observed cells). Without it, rays that graze a silhouette miss the foreground
    /// and report the background.
    pub min_partial_weight: f32,
    /// Invalidates hits at depth discontinuities of the ray-cast map: a pixel whose depth differs from a
    /// 4-neighbour's by more than this share of its depth, where linear extrapolation from the opposite neighbour
    /// does not explain the difference (slanted planes are kept), or that borders a missed pixel. Such a pixel's
    /// footprint straddles two surfaces (or a silhouette the voxels blur), so its back-projected depth is
    /// unreliable; completion fills it from the aligned dense depth instead. 0 = off.
    pub discontinuity_rel: f32,
}

impl Default for RaycastConfig {
    fn default() -> Self {
        Self {
            min_depth: None,
            max_depth: None,
            refine_steps: 3,
            normals: true,
            min_partial_weight: 0.5,
            discontinuity_rel: 0.05,
        }
    }
}

/// Output of ray casting one camera.
#[derive(Clone, Debug)]
pub struct RaycastResult {
    /// Depth along the optical axis in metres; 0 where the ray did not hit the surface (invalid).
    pub depth: DepthMap,
    /// Unit surface normals in world coordinates (3 channels, pointing to the free side); zero where invalid.
    pub normals: Option<Image<f32>>,
    /// Pixels with a valid depth.
    pub valid_pixels: u64,
    /// Hits invalidated at depth discontinuities (`RaycastConfig::discontinuity_rel`).
    pub discontinuity_pixels: u64,
}

/// Trilinear sampling with a one-block cache.
pub(crate) struct Sampler<'a> {
    vol: &'a TsdfVolume,
    inv_voxel: f32,
    last_key: BlockKey,
    last: Option<&'a Block>,
    /// Samples of partly observed cells are used when the observed corners carry at least this share of the
    /// trilinear weight (>= 1 = only fully observed cells).
    min_partial_weight: f32,
}

/// A trilinear sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Sample {
    /// No block at the point.
    Empty,
    /// A block, but at least one of the 8 voxels unobserved.
    Unobserved,
    /// The interpolated TSDF value.
    Value(f32),
}

impl<'a> Sampler<'a> {
    pub(crate) fn new(vol: &'a TsdfVolume) -> Self {
        Self {
            vol,
            inv_voxel: (1.0 / vol.config().voxel_size) as f32,
            last_key: BlockKey([i32::MIN; 3]),
            last: None,
            min_partial_weight: 1.0,
        }
    }

    #[inline]
    fn block(&mut self, key: BlockKey) -> Option<&'a Block> {
        if key != self.last_key {
            self.last_key = key;
            self.last = self.vol.find(key).map(|i| &self.vol.blocks()[i as usize]);
        }
        self.last
    }

    #[inline]
    fn voxel(&mut self, g: [i32; 3]) -> Option<(f32, f32)> {
        let b = self.block(BlockKey([block_of(g[0]), block_of(g[1]), block_of(g[2])]))?;
        let i = local_index(g);
        Some((b.tsdf[i], b.weight[i]))
    }

    /// Trilinear TSDF at a world point.
    pub(crate) fn sample(&mut self, p: [f32; 3]) -> Sample {
        let g = [p[0] * self.inv_voxel, p[1] * self.inv_voxel, p[2] * self.inv_voxel];
        let g0 = [g[0].floor(), g[1].floor(), g[2].floor()];
        let f = [g[0] - g0[0], g[1] - g0[1], g[2] - g0[2]];
        let gi = [g0[0] as i32, g0[1] as i32, g0[2] as i32];
        let mut v = [0.0f32; 8];
        let mut observed = 0u8;
        let same = (gi[0] & 7) < 7 && (gi[1] & 7) < 7 && (gi[2] & 7) < 7;
        if same {
            let Some(b) = self.block(BlockKey([block_of(gi[0]), block_of(gi[1]), block_of(gi[2])])) else {
                return Sample::Empty;
            };
            let i0 = local_index(gi);
            for (c, vc) in v.iter_mut().enumerate() {
                let i = i0 + (c & 1) + 8 * ((c >> 1) & 1) + 64 * ((c >> 2) & 1);
                if b.weight[i] > 0.0 {
                    observed |= 1 << c;
                    *vc = b.tsdf[i];
                }
            }
        } else {
            let mut any_block = false;
            for (c, vc) in v.iter_mut().enumerate() {
                let gc = [gi[0] + (c & 1) as i32, gi[1] + ((c >> 1) & 1) as i32, gi[2] + ((c >> 2) & 1) as i32];
                if let Some((t, w)) = self.voxel(gc) {
                    any_block = true;
                    if w > 0.0 {
                        observed |= 1 << c;
                        *vc = t;
                    }
                }
            }
            if !any_block {
                return Sample::Empty;
            }
        }
        if observed == 0xff {
            let lx = |a: f32, b: f32| a + (b - a) * f[0];
            let c00 = lx(v[0], v[1]);
            let c10 = lx(v[2], v[3]);
            let c01 = lx(v[4], v[5]);
            let c11 = lx(v[6], v[7]);
            let c0 = c00 + (c10 - c00) * f[1];
            let c1 = c01 + (c11 - c01) * f[1];
            return Sample::Value(c0 + (c1 - c0) * f[2]);
        }
        if observed == 0 || self.min_partial_weight >= 1.0 {
            return Sample::Unobserved;
        }
        // Partly observed cell (at silhouettes and the edges of the observed surface): trilinear weights of the
        // observed corners, renormalised, when they carry enough of the total weight.
        let (mut sw, mut sv) = (0.0f32, 0.0f32);
        for (c, &vc) in v.iter().enumerate() {
            if observed & (1 << c) != 0 {
                let w = (if c & 1 != 0 { f[0] } else { 1.0 - f[0] })
                    * (if c & 2 != 0 { f[1] } else { 1.0 - f[1] })
                    * (if c & 4 != 0 { f[2] } else { 1.0 - f[2] });
                sw += w;
                sv += w * vc;
            }
        }
        if sw >= self.min_partial_weight { Sample::Value(sv / sw) } else { Sample::Unobserved }
    }

    /// Normalised TSDF gradient (central differences of trilinear samples, one voxel apart).
    pub(crate) fn normal(&mut self, p: [f32; 3]) -> Option<[f32; 3]> {
        let h = 1.0 / self.inv_voxel;
        let mut n = [0.0f32; 3];
        for a in 0..3 {
            let mut q0 = p;
            let mut q1 = p;
            q0[a] -= h;
            q1[a] += h;
            match (self.sample(q0), self.sample(q1)) {
                (Sample::Value(v0), Sample::Value(v1)) => n[a] = v1 - v0,
                _ => return None,
            }
        }
        let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        (l > 0.0).then(|| [n[0] / l, n[1] / l, n[2] / l])
    }
}

impl TsdfVolume {
    /// Ray-casts the volume from a pinhole camera at a camera-to-world pose.
    pub fn raycast(&self, cam: &Pinhole, pose: &Pose, cfg: &RaycastConfig) -> RaycastResult {
        let vc = self.config();
        let near = cfg.min_depth.unwrap_or(vc.min_depth).max(1e-6) as f32;
        let far = cfg.max_depth.unwrap_or(vc.max_depth) as f32;
        let voxel = vc.voxel_size as f32;
        let trunc = vc.truncation() as f32;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let r = pose.r.cast::<f32>();
        let o = pose.t.cast::<f32>();
        let (fx, fy, cx, cy) = (cam.fx as f32, cam.fy as f32, cam.cx as f32, cam.cy as f32);
        let rows: Vec<(Vec<f32>, Vec<f32>)> = (0..h)
            .into_par_iter()
            .map(|y| {
                let mut s = Sampler::new(self);
                s.min_partial_weight = cfg.min_partial_weight;
                let mut d_row = vec![0.0f32; w];
                let mut n_row = if cfg.normals { vec![0.0f32; 3 * w] } else { Vec::new() };
                for x in 0..w {
                    let dc = nalgebra::Vector3::new((x as f32 + 0.5 - cx) / fx, (y as f32 + 0.5 - cy) / fy, 1.0);
                    let dw = r * dc;
                    let inv_len = 1.0 / dw.norm();
                    let at = |z: f32| {
                        let p = o + dw * z;
                        [p.x, p.y, p.z]
                    };
                    let mut z = near;
                    let mut prev: Option<(f32, f32)> = None;
                    let mut hit = None;
                    while z <= far {
                        match s.sample(at(z)) {
                            Sample::Empty => {
                                prev = None;
                                z += 0.5 * trunc * inv_len;
                            }
                            Sample::Unobserved => {
                                prev = None;
                                z += voxel * inv_len;
                            }
                            Sample::Value(f) => {
                                if let Some((zp, fp)) = prev
                                    && fp > 0.0
                                    && f <= 0.0
                                {
                                    hit = refine(&mut s, &at, (zp, fp), (z, f), cfg.refine_steps);
                                    break;
                                }
                                prev = Some((z, f));
                                // At most one voxel, so that thin structures (a negative band of a voxel or two) are not stepped over.
                                let step = if f > 0.0 { (0.8 * f * trunc).clamp(0.5 * voxel, voxel) } else { voxel };
                                z += step * inv_len;
                            }
                        }
                    }
                    if let Some(zh) = hit {
                        d_row[x] = zh;
                        if cfg.normals
                            && let Some(n) = s.normal(at(zh))
                        {
                            n_row[3 * x..3 * x + 3].copy_from_slice(&n);
                        }
                    }
                }
                (d_row, n_row)
            })
            .collect();
        let mut depth = DepthMap::new(cam.width, cam.height, 1);
        let mut normals = cfg.normals.then(|| Image::<f32>::new(cam.width, cam.height, 3));
        for (y, (d, n)) in rows.into_iter().enumerate() {
            depth.data[y * w..(y + 1) * w].copy_from_slice(&d);
            if let Some(nm) = normals.as_mut() {
                nm.data[3 * y * w..3 * (y + 1) * w].copy_from_slice(&n);
            }
        }
        let discontinuity_pixels = if cfg.discontinuity_rel > 0.0 {
            let flags = discontinuities(&depth, cfg.discontinuity_rel);
            let mut n = 0u64;
            for (i, f) in flags.iter().enumerate() {
                if *f {
                    n += 1;
                    depth.data[i] = 0.0;
                    if let Some(nm) = normals.as_mut() {
                        nm.data[3 * i..3 * i + 3].fill(0.0);
                    }
                }
            }
            n
        } else {
            0
        };
        let valid_pixels = depth.data.iter().filter(|&&d| d > 0.0).count() as u64;
        RaycastResult { depth, normals, valid_pixels, discontinuity_pixels }
    }
}

/// Valid pixels of a depth map at a discontinuity (see `RaycastConfig::discontinuity_rel`).
fn discontinuities(depth: &DepthMap, rel: f32) -> Vec<bool> {
    let (w, h) = (depth.width as i64, depth.height as i64);
    let at = |x: i64, y: i64| -> Option<f32> {
        (x >= 0 && y >= 0 && x < w && y < h).then(|| depth.data[(y * w + x) as usize])
    };
    (0..h)
        .into_par_iter()
        .flat_map_iter(|y| {
            (0..w).map(move |x| {
                let d = depth.data[(y * w + x) as usize];
                if d <= 0.0 {
                    return false;
                }
                [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)].iter().any(|&(dx, dy)| {
                    let Some(q) = at(x + dx, y + dy) else { return false };
                    if q <= 0.0 {
                        return true;
                    }
                    if (q - d).abs() <= rel * d {
                        return false;
                    }
                    match at(x - dx, y - dy) {
                        Some(o) if o > 0.0 => (q - (2.0 * d - o)).abs() > rel * d,
                        _ => true,
                    }
                })
            })
        })
        .collect()
}

/// Zero crossing between `a` (positive) and `b` (non-positive): linear estimate, then regula falsi.
fn refine(s: &mut Sampler, at: &impl Fn(f32) -> [f32; 3], a: (f32, f32), b: (f32, f32), steps: usize) -> Option<f32> {
    let (mut za, mut fa) = a;
    let (mut zb, mut fb) = b;
    let mut zc = za + (zb - za) * fa / (fa - fb);
    for _ in 0..steps {
        match s.sample(at(zc)) {
            Sample::Value(fc) => {
                if fc.abs() < 1e-6 {
                    break;
                }
                if fc > 0.0 {
                    za = zc;
                    fa = fc;
                } else {
                    zb = zc;
                    fb = fc;
                }
                zc = za + (zb - za) * fa / (fa - fb);
            }
            _ => break,
        }
    }
    zc.is_finite().then_some(zc)
}
