//! Rendering single pixels at continuous positions and the gradient of a pixel's colour with respect to the
//! camera pose (the photometric term of Mv-CG, through [`nevstereo_geom::ViewRenderer`]).
//!
//! For the left increment `exp(xi) * T` of the camera-to-world pose `T = (R, t)`, `xi = (rho, phi)`, to first
//! order `R' = exp(phi) R` and `t' = t + phi x t + rho`, so the camera point of a mean `m` moves by
//! `dp = R^T (-rho - phi x m)`, the camera-to-mean vector `v = m - t` (the SH view direction) by
//! `dv = -rho - phi x t`, and the camera covariance `Sigma_cam = W Sigma W^T` (`W = R'^T`) by
//! `R^T (Sigma [phi]x - [phi]x Sigma) R`. The gradients with respect to `p`, `v` and the world covariance
//! come from the parameter backward ([`crate::backward::project`]); this module only applies those three
//! first-order motions.

use crate::backward::project::view_grads;
use crate::backward::raster::SplatGrad;
use crate::model::Gaussians;
use crate::project::{Splat, View, covariance3d};
use crate::raster::{ALPHA_MAX, Packed, T_MIN, TILE, Tiles, alpha_at, pack};
use crate::render::Forward;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

/// `[a]x`, the cross-product matrix.
fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// dL/dxi (`(rho, phi)`, left increment of the camera-to-world pose) of Gaussian `i` from the gradients `sg`
/// of its splat's screen-space quantities (mean, conic, colour, depth; the opacity does not depend on the pose).
pub fn pose_gradient(g: &Gaussians, i: usize, view: &View, s: &Splat, sg: &SplatGrad) -> [f64; 6] {
    let vg = view_grads(g, i, view, s, sg);
    let m = g.mean(i);
    let t = view.pose.t;
    let a = view.pose.r * vg.gp;
    let rho = -(a + vg.g_v);
    let mut phi = a.cross(&m) + vg.g_v.cross(&t);
    let (sigma, _) = covariance3d(g, i);
    for k in 0..3 {
        let e = skew(&Vector3::ith(k, 1.0));
        phi[k] += vg.g_sigma.component_mul(&(sigma * e - e * sigma)).sum();
    }
    [rho.x, rho.y, rho.z, phi.x, phi.y, phi.z]
}

/// The tile of a continuous pixel position (clamped into the image).
fn tile_of(tiles: &Tiles, px: f64, py: f64) -> usize {
    let t = TILE as f64;
    let tx = ((px / t).floor().max(0.0) as u32).min(tiles.tiles_x - 1);
    let ty = ((py / t).floor().max(0.0) as u32).min(tiles.tiles_y - 1);
    (ty * tiles.tiles_x + tx) as usize
}

/// One blended contribution: the index into the tile's list and the splat's alpha there.
struct Contribution {
    k: usize,
    alpha: f64,
    e: f64,
    d: [f64; 2],
}

/// Blends the packed splats of a tile at (px, py) as [`crate::raster::blend`] does at a pixel centre: colour
/// over `bg`, final transmittance and the blended contributions.
fn blend_point(packed: &[Packed], px: f64, py: f64, bg: [f64; 3]) -> ([f64; 3], f64, Vec<Contribution>) {
    let mut t_ = 1.0;
    let mut c = [0.0; 3];
    let mut used = vec![];
    for (k, p) in packed.iter().enumerate() {
        let Some((alpha, e, d)) = alpha_at(p, px, py) else { continue };
        let next_t = t_ * (1.0 - alpha);
        if next_t <= T_MIN {
            break;
        }
        for ch in 0..3 {
            c[ch] += p.feat[ch] * alpha * t_;
        }
        t_ = next_t;
        used.push(Contribution { k, alpha, e, d });
    }
    for ch in 0..3 {
        c[ch] += t_ * bg[ch];
    }
    (c, t_, used)
}

/// The screen-space gradient of each contribution for the colour gradient `gc` (as
/// [`crate::backward::raster::blend_backward`] does for one pixel, without depth or opacity terms).
fn point_backward(
    packed: &[Packed],
    used: &[Contribution],
    t_final: f64,
    bg: [f64; 3],
    gc: [f64; 3],
) -> Vec<SplatGrad> {
    let mut out = vec![SplatGrad::default(); used.len()];
    let mut t_ = t_final;
    let mut s = [bg[0] * t_final, bg[1] * t_final, bg[2] * t_final];
    for (u, lg) in used.iter().zip(out.iter_mut()).rev() {
        let p = &packed[u.k];
        let inv = 1.0 / (1.0 - u.alpha);
        let t_i = t_ * inv;
        let wgt = u.alpha * t_i;
        let mut dalpha = 0.0;
        for ch in 0..3 {
            dalpha += gc[ch] * (p.feat[ch] * t_i - s[ch] * inv);
            s[ch] += p.feat[ch] * wgt;
            lg.color[ch] = wgt * gc[ch];
        }
        t_ = t_i;
        if p.opacity * u.e >= ALPHA_MAX {
            continue;
        }
        let dsigma = -u.alpha * dalpha;
        let [dx, dy] = u.d;
        lg.conic = [0.5 * dx * dx * dsigma, dx * dy * dsigma, 0.5 * dy * dy * dsigma];
        lg.mean = [(p.conic[0] * dx + p.conic[1] * dy) * dsigma, (p.conic[1] * dx + p.conic[2] * dy) * dsigma];
    }
    out
}

/// Per pixel: its colour (over `fwd.bg`, not clamped) and accumulated opacity at continuous positions
/// (pixel centres at +0.5), from a forward pass of the whole view.
pub fn render_points(fwd: &Forward, pixels: &[[f64; 2]]) -> Vec<([f64; 3], f64)> {
    let tiles = &fwd.tiles;
    let packed = packed_tiles(fwd, pixels);
    pixels
        .par_iter()
        .map(|&[px, py]| {
            let tp = &packed[tile_of(tiles, px, py)];
            let (c, t, _) = blend_point(tp, px, py, fwd.bg);
            (c, 1.0 - t)
        })
        .collect()
}

/// The packed splat lists of the tiles the pixels fall in (empty for the others).
fn packed_tiles(fwd: &Forward, pixels: &[[f64; 2]]) -> Vec<Vec<Packed>> {
    let tiles = &fwd.tiles;
    let mut need = vec![false; tiles.ranges.len()];
    for &[px, py] in pixels {
        need[tile_of(tiles, px, py)] = true;
    }
    (0..tiles.ranges.len())
        .into_par_iter()
        .map(|t| {
            if !need[t] {
                return vec![];
            }
            let [a, b] = tiles.ranges[t];
            pack(&fwd.splats, &tiles.ids[a..b])
        })
        .collect()
}

/// One pixel's render and pose Jacobian.
#[derive(Clone, Debug)]
pub struct PointJacobian {
    pub rgb: [f64; 3],
    pub acc: f64,
    /// `d rgb_c / d xi`, one row per channel.
    pub jac: [[f64; 6]; 3],
}

/// The colour of each pixel position and its Jacobian with respect to the left pose increment of `view`.
pub fn pose_jacobians(g: &Gaussians, view: &View, fwd: &Forward, pixels: &[[f64; 2]]) -> Vec<PointJacobian> {
    let tiles = &fwd.tiles;
    let packed = packed_tiles(fwd, pixels);
    pixels
        .par_iter()
        .map(|&[px, py]| {
            let t = tile_of(tiles, px, py);
            let tp = &packed[t];
            let [a, _] = tiles.ranges[t];
            let (c, t_final, used) = blend_point(tp, px, py, fwd.bg);
            let mut jac = [[0.0; 6]; 3];
            for ch in 0..3 {
                let mut gc = [0.0; 3];
                gc[ch] = 1.0;
                let sg = point_backward(tp, &used, t_final, fwd.bg, gc);
                for (u, sgk) in used.iter().zip(&sg) {
                    let i = tiles.ids[a + u.k] as usize;
                    let j = pose_gradient(g, i, view, &fwd.splats[i], sgk);
                    for d in 0..6 {
                        jac[ch][d] += j[d];
                    }
                }
            }
            PointJacobian { rgb: c, acc: 1.0 - t_final, jac }
        })
        .collect()
}
