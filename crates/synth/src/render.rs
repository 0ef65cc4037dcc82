//! The ray tracer: anti-aliased Lambertian shading with ambient light and soft shadows from area lights,
//! and exact depth at the pixel centre.

use crate::SynthScene;
use crate::bvh::refine_t;
use nalgebra::Vector3;
use nevstereo_geom::{DepthMap, Image, Pinhole, Pose, RenderedView, ViewRenderer};
use rayon::prelude::*;

#[inline]
fn f3(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// A fixed jitter in [0, 1) of light sample `k`: the same for every pixel, so that a uniform surface
/// stays noise-free (a per-pixel jitter would add fake texture for stereo matching).
#[inline]
fn jitter(k: u32) -> f32 {
    let mut h = k.wrapping_mul(0xc2b2_ae3d) ^ 0x85eb_ca77;
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^= h >> 16;
    (h >> 8) as f32 / 16_777_216.0
}

/// Sub-sample offsets inside a pixel: an `n x n` grid rotated by atan(1/2), wrapped into the pixel.
pub(crate) fn subsample_offsets(n: u32) -> Vec<[f64; 2]> {
    if n <= 1 {
        return vec![[0.5, 0.5]];
    }
    let th = 0.5f64.atan();
    let (s, c) = th.sin_cos();
    let mut out = Vec::with_capacity((n * n) as usize);
    for j in 0..n {
        for i in 0..n {
            let (gx, gy) = ((i as f64 + 0.5) / n as f64 - 0.5, (j as f64 + 0.5) / n as f64 - 0.5);
            let (rx, ry) = (c * gx - s * gy + 0.5, s * gx + c * gy + 0.5);
            out.push([rx.rem_euclid(1.0), ry.rem_euclid(1.0)]);
        }
    }
    out
}

impl SynthScene {
    /// Exact depth (along the optical axis) of the surface seen through the continuous pixel position
    /// (px, py); `None` when the ray leaves the scene.
    pub fn depth_at(&self, cam: &Pinhole, pose: &Pose, px: f64, py: f64) -> Option<f64> {
        let (o, d) = cam.ray(pose, px, py);
        let t = self.trace_exact(&o, &d)?;
        Some(t * d.dot(&pose.forward()))
    }

    /// Exact distance along the unit ray `o + t d` to the first surface (f32 traversal, f64 refinement).
    pub fn trace_exact(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let hit = self.bvh.intersect(f3(o), f3(d), f32::INFINITY)?;
        refine_t(&self.layout.geo, hit.tri, o, d).filter(|t| *t > 0.0)
    }

    /// Like [`SynthScene::trace_exact`], also giving the triangle and the barycentrics of the hit.
    pub(crate) fn trace_hit(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, u32, f32, f32)> {
        let hit = self.bvh.intersect(f3(o), f3(d), f32::INFINITY)?;
        let t = refine_t(&self.layout.geo, hit.tri, o, d).filter(|t| *t > 0.0)?;
        Some((t, hit.tri, hit.u, hit.v))
    }

    /// The exact GT depth map of a view (one ray through each pixel centre); 0 where nothing is hit.
    pub fn render_depth(&self, cam: &Pinhole, pose: &Pose) -> DepthMap {
        let (w, h) = (cam.width, cam.height);
        let rows: Vec<Vec<f32>> = (0..h)
            .into_par_iter()
            .map(|y| {
                (0..w).map(|x| self.depth_at(cam, pose, x as f64 + 0.5, y as f64 + 0.5).unwrap_or(0.0) as f32).collect()
            })
            .collect();
        Image { width: w, height: h, channels: 1, data: rows.concat() }
    }

    /// Albedo of the surface at a hit (material texture at the interpolated surface coordinates).
    pub(crate) fn albedo_of(&self, tri: u32, u: f32, v: f32) -> [f32; 3] {
        let g = &self.layout.geo;
        let t = g.tris[tri as usize];
        let w = 1.0 - u - v;
        let (a, b, c) = (g.uv[t[0] as usize], g.uv[t[1] as usize], g.uv[t[2] as usize]);
        let uv = [w * a[0] + u * b[0] + v * c[0], w * a[1] + u * b[1] + v * c[1]];
        self.layout.materials[g.mat[tri as usize] as usize].eval(uv, self.photos)
    }

    /// Radiance along one ray (sub-sample `sub` of a pixel); black when nothing is hit.
    fn shade(&self, o: [f32; 3], d: [f32; 3], sub: u32) -> [f32; 3] {
        let Some(hit) = self.bvh.intersect(o, d, f32::INFINITY) else { return [0.0; 3] };
        let g = &self.layout.geo;
        let p = [o[0] + d[0] * hit.t, o[1] + d[1] * hit.t, o[2] + d[2] * hit.t];
        let mut ng = self.tri_normal[hit.tri as usize];
        if ng[0] * d[0] + ng[1] * d[1] + ng[2] * d[2] > 0.0 {
            ng = ng.map(|v| -v);
        }
        let t = g.tris[hit.tri as usize];
        let w = 1.0 - hit.u - hit.v;
        let (na, nb, nc) = (g.nrm[t[0] as usize], g.nrm[t[1] as usize], g.nrm[t[2] as usize]);
        let mut ns = na * w + nb * hit.u + nc * hit.v;
        let len = ns.norm();
        ns = if len > 1e-12 { ns / len } else { Vector3::new(ng[0], ng[1], ng[2]) };
        if ns.x * ng[0] + ns.y * ng[1] + ns.z * ng[2] < 0.0 {
            ns = -ns;
        }
        let albedo = self.albedo_of(hit.tri, hit.u, hit.v);
        // direct light: shadow ray k of this pixel goes to light k % L, stratum k / L of that light
        let lights = &self.layout.lights;
        let cfg = &self.config;
        let nl = lights.len() as u32;
        let per_pixel = cfg.supersampling.max(1).pow(2) * cfg.shadow_rays.max(1);
        let per_light = per_pixel.div_ceil(nl.max(1));
        let grid = (per_light as f32).sqrt().ceil() as u32;
        let eps = 1e-4 * (1.0 + hit.t);
        let po = [p[0] + ng[0] * eps, p[1] + ng[1] * eps, p[2] + ng[2] * eps];
        let r2 = (self.layout.light_ref * self.layout.light_ref) as f32;
        let mut direct = 0.0f32;
        let sr = cfg.shadow_rays.max(1);
        for r in 0..sr {
            if nl == 0 {
                break;
            }
            let k = sub * sr + r;
            let light = &lights[(k % nl) as usize];
            let s = k / nl;
            let (cx, cy) = (s % grid, s / grid);
            let su = (cx as f32 + jitter(2 * k)) / grid as f32;
            let sv = (cy as f32 + jitter(2 * k + 1)) / grid as f32;
            let q = light.corner + light.eu * su as f64 + light.ev * sv as f64;
            let l = [q.x as f32 - po[0], q.y as f32 - po[1], q.z as f32 - po[2]];
            let dist2 = l[0] * l[0] + l[1] * l[1] + l[2] * l[2];
            let dist = dist2.sqrt();
            if dist < 1e-6 {
                continue;
            }
            let ld = [l[0] / dist, l[1] / dist, l[2] / dist];
            let cos_s = ns.x * ld[0] + ns.y * ld[1] + ns.z * ld[2];
            let cos_g = ng[0] * ld[0] + ng[1] * ld[1] + ng[2] * ld[2];
            let cos_l = ld[2]; // the lights face down
            if cos_s <= 0.0 || cos_g <= 0.0 || cos_l <= 0.0 {
                continue;
            }
            if self.bvh.occluded(po, ld, dist * (1.0 - 1e-4)) {
                continue;
            }
            direct += light.strength * cos_s * cos_l.sqrt() * 2.0 / (1.0 + dist2 / r2) * nl as f32;
        }
        direct /= sr as f32;
        let e = cfg.ambient + cfg.light_gain * direct;
        albedo.map(|a| a * e)
    }

    /// Renders the view: anti-aliased RGB in [0, 1] and the exact depth at each pixel centre.
    pub fn render_view(&self, cam: &Pinhole, pose: &Pose) -> RenderedView {
        let (w, h) = (cam.width, cam.height);
        let offs = subsample_offsets(self.config.supersampling);
        let ns = offs.len() as f32;
        let rows: Vec<(Vec<f32>, Vec<f32>)> = (0..h)
            .into_par_iter()
            .map(|y| {
                let mut rgb = Vec::with_capacity(w as usize * 3);
                let mut depth = Vec::with_capacity(w as usize);
                for x in 0..w {
                    let mut acc = [0.0f32; 3];
                    for (k, o) in offs.iter().enumerate() {
                        let (org, dir) = cam.ray(pose, x as f64 + o[0], y as f64 + o[1]);
                        let c = self.shade(f3(&org), f3(&dir), k as u32);
                        acc[0] += c[0];
                        acc[1] += c[1];
                        acc[2] += c[2];
                    }
                    rgb.extend(acc.map(|v| (v / ns).clamp(0.0, 1.0)));
                    depth.push(self.depth_at(cam, pose, x as f64 + 0.5, y as f64 + 0.5).unwrap_or(0.0) as f32);
                }
                (rgb, depth)
            })
            .collect();
        let mut rgb = Vec::with_capacity((w * h * 3) as usize);
        let mut depth = Vec::with_capacity((w * h) as usize);
        for (r, d) in rows {
            rgb.extend(r);
            depth.extend(d);
        }
        let depth = Image { width: w, height: h, channels: 1, data: depth };
        let acc = Image::from_vec(w, h, 1, depth.data.iter().map(|&d| if d > 0.0 { 1.0 } else { 0.0 }).collect());
        RenderedView {
            rgb: Image { width: w, height: h, channels: 3, data: rgb },
            expected_depth: Some(depth.clone()),
            depth,
            accumulation: acc,
        }
    }
}

impl ViewRenderer for SynthScene {
    fn render(&self, cam: &Pinhole, pose: &Pose) -> Result<RenderedView, String> {
        if cam.width == 0 || cam.height == 0 {
            return Err(format!("synth: empty image size {}x{}", cam.width, cam.height));
        }
        if !(cam.fx.is_finite() && cam.fy.is_finite() && cam.fx != 0.0 && cam.fy != 0.0) {
            return Err(format!("synth: invalid focal lengths fx={} fy={}", cam.fx, cam.fy));
        }
        if !pose.is_finite() {
            return Err("synth: pose is not finite".into());
        }
        Ok(self.render_view(cam, pose))
    }
}
