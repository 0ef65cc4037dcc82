//! Backward of the front-to-back blending, per pixel from the last blended splat to the first
//! (the transmittance is recovered by dividing by `1 - alpha`).

use super::PixelGrads;
use crate::project::Splat;
use crate::raster::{ALPHA_MAX, Blended, TILE, Tiles, alpha_at, pack};
use rayon::prelude::*;

/// Gradients with respect to one splat's screen-space quantities.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SplatGrad {
    pub mean: [f64; 2],
    pub conic: [f64; 3],
    /// With respect to the activated opacity.
    pub opacity: f64,
    pub color: [f64; 3],
    pub depth: f64,
}

impl SplatGrad {
    fn add(&mut self, o: &SplatGrad) {
        for a in 0..2 {
            self.mean[a] += o.mean[a];
        }
        for a in 0..3 {
            self.conic[a] += o.conic[a];
            self.color[a] += o.color[a];
        }
        self.opacity += o.opacity;
        self.depth += o.depth;
    }
}

/// dL/d(splat quantities) from the per-pixel gradients `pg` of a forward pass.
pub fn blend_backward(splats: &[Splat], tiles: &Tiles, fwd: &Blended, bg: [f64; 3], pg: &PixelGrads) -> Vec<SplatGrad> {
    let w = tiles.width;
    let h = tiles.height;
    let has_d = !pg.depth.is_empty();
    let has_a = !pg.alpha.is_empty();
    let per_tile: Vec<Vec<SplatGrad>> = (0..tiles.ranges.len())
        .into_par_iter()
        .map(|t| {
            let [a, b] = tiles.ranges[t];
            let packed = pack(splats, &tiles.ids[a..b]);
            let mut local = vec![SplatGrad::default(); packed.len()];
            let tx = t as u32 % tiles.tiles_x;
            let ty = t as u32 / tiles.tiles_x;
            for y in ty * TILE..((ty + 1) * TILE).min(h) {
                for x in tx * TILE..((tx + 1) * TILE).min(w) {
                    let pix = (y * w + x) as usize;
                    let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                    let gc = pg.color[pix];
                    let gd = if has_d { pg.depth[pix] } else { 0.0 };
                    let ga = if has_a { pg.alpha[pix] } else { 0.0 };
                    let t_final = fwd.final_t[pix];
                    let mut t_ = t_final;
                    let mut s = [bg[0] * t_final, bg[1] * t_final, bg[2] * t_final, 0.0];
                    let g4 = [gc[0], gc[1], gc[2], gd];
                    for k in (0..fwd.n_contrib[pix] as usize).rev() {
                        let p = &packed[k];
                        let Some((alpha, e, [dx, dy])) = alpha_at(p, px, py) else { continue };
                        let inv = 1.0 / (1.0 - alpha);
                        let t_i = t_ * inv;
                        let wgt = alpha * t_i;
                        let lg = &mut local[k];
                        let mut dalpha = ga * t_final * inv;
                        for ch in 0..4 {
                            dalpha += g4[ch] * (p.feat[ch] * t_i - s[ch] * inv);
                            s[ch] += p.feat[ch] * wgt;
                        }
                        for ch in 0..3 {
                            lg.color[ch] += wgt * g4[ch];
                        }
                        lg.depth += wgt * gd;
                        t_ = t_i;
                        if p.opacity * e >= ALPHA_MAX {
                            continue; // clamped: alpha does not depend on opacity or position
                        }
                        lg.opacity += e * dalpha;
                        let dsigma = -alpha * dalpha;
                        lg.conic[0] += 0.5 * dx * dx * dsigma;
                        lg.conic[1] += dx * dy * dsigma;
                        lg.conic[2] += 0.5 * dy * dy * dsigma;
                        lg.mean[0] += (p.conic[0] * dx + p.conic[1] * dy) * dsigma;
                        lg.mean[1] += (p.conic[1] * dx + p.conic[2] * dy) * dsigma;
                    }
                }
            }
            local
        })
        .collect();
    let mut out = vec![SplatGrad::default(); splats.len()];
    for (t, local) in per_tile.iter().enumerate() {
        let [a, _] = tiles.ranges[t];
        for (k, lg) in local.iter().enumerate() {
            out[tiles.ids[a + k] as usize].add(lg);
        }
    }
    out
}
