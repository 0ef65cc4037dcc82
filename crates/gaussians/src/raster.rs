//! Tile binning (16x16 tiles, a per-tile depth sort) and front-to-back alpha blending.
//!
//! Per pixel (centre at +0.5) the splats of its tile are visited near to far:
//! `alpha = min(0.99, o exp(-sigma))` with `sigma = 0.5 (a dx^2 + c dy^2) + b dx dy`; splats with
//! `sigma < 0` or `alpha < 1/255` are skipped; blending stops before the splat that would bring the
//! transmittance below 1e-4. Colour and depth are blended with the weights `alpha T`; the median depth is the
//! depth of the splat at which the accumulated opacity crosses 0.5.

use crate::project::Splat;
use rayon::prelude::*;

/// Tile side in pixels.
pub const TILE: u32 = 16;
/// Largest alpha of one splat.
pub const ALPHA_MAX: f64 = 0.99;
/// Smallest alpha that is blended.
pub const ALPHA_MIN: f64 = 1.0 / 255.0;
/// Blending stops when the transmittance would fall below this.
pub const T_MIN: f64 = 1e-4;

/// Splats binned to tiles, each tile's list sorted by depth.
#[derive(Clone, Debug)]
pub struct Tiles {
    pub width: u32,
    pub height: u32,
    pub tiles_x: u32,
    pub tiles_y: u32,
    /// Per tile, the range `[start, end)` into `ids`.
    pub ranges: Vec<[usize; 2]>,
    /// Splat indices, grouped by tile, near to far within a tile.
    pub ids: Vec<u32>,
}

/// The tile rectangle `[x0, x1) x [y0, y1)` a splat covers.
fn tile_rect(s: &Splat, tx: u32, ty: u32) -> [u32; 4] {
    let r = s.radius as f64;
    let (rx, ry) = (s.extent[0].min(r), s.extent[1].min(r));
    let t = TILE as f64;
    let clampi = |v: f64, hi: u32| (v.max(0.0) as u32).min(hi);
    [
        clampi(((s.mean[0] - rx) / t).floor(), tx),
        clampi(((s.mean[0] + rx) / t).ceil(), tx),
        clampi(((s.mean[1] - ry) / t).floor(), ty),
        clampi(((s.mean[1] + ry) / t).ceil(), ty),
    ]
}

/// Bins the visible splats (`radius > 0`) to the tiles of a `width` x `height` image and sorts each tile.
pub fn bin(splats: &[Splat], width: u32, height: u32) -> Tiles {
    let tiles_x = width.div_ceil(TILE);
    let tiles_y = height.div_ceil(TILE);
    let mut keys: Vec<(u64, u32)> = splats
        .par_iter()
        .enumerate()
        .filter(|(_, s)| s.radius > 0)
        .flat_map_iter(|(i, s)| {
            let [x0, x1, y0, y1] = tile_rect(s, tiles_x, tiles_y);
            // positive f32 bit patterns sort like the values
            let d = (s.depth as f32).to_bits() as u64;
            (y0..y1).flat_map(move |y| (x0..x1).map(move |x| ((((y * tiles_x + x) as u64) << 32) | d, i as u32)))
        })
        .collect();
    keys.par_sort_unstable();
    let n_tiles = (tiles_x * tiles_y) as usize;
    let mut ranges = vec![[0usize; 2]; n_tiles];
    let mut k = 0;
    for (t, r) in ranges.iter_mut().enumerate() {
        r[0] = k;
        while k < keys.len() && (keys[k].0 >> 32) as usize == t {
            k += 1;
        }
        r[1] = k;
    }
    Tiles { width, height, tiles_x, tiles_y, ranges, ids: keys.into_iter().map(|k| k.1).collect() }
}

/// The compact per-splat data the blending loop reads.
#[derive(Clone, Copy)]
pub(crate) struct Packed {
    pub mean: [f64; 2],
    pub conic: [f64; 3],
    pub opacity: f64,
    /// r, g, b, depth
    pub feat: [f64; 4],
    /// sigma beyond which alpha is surely below [`ALPHA_MIN`] (skips the exponential in the tails).
    pub sigma_max: f64,
}

pub(crate) fn pack(splats: &[Splat], ids: &[u32]) -> Vec<Packed> {
    ids.iter()
        .map(|&i| {
            let s = &splats[i as usize];
            Packed {
                mean: s.mean,
                conic: s.conic,
                opacity: s.opacity,
                feat: [s.color[0], s.color[1], s.color[2], s.depth],
                sigma_max: (s.opacity / ALPHA_MIN).ln() + 1e-6,
            }
        })
        .collect()
}

/// The alpha of a packed splat at pixel centre (px, py), `None` when it is skipped.
#[inline]
pub(crate) fn alpha_at(p: &Packed, px: f64, py: f64) -> Option<(f64, f64, [f64; 2])> {
    let dx = p.mean[0] - px;
    let dy = p.mean[1] - py;
    let sigma = 0.5 * (p.conic[0] * dx * dx + p.conic[2] * dy * dy) + p.conic[1] * dx * dy;
    if !(0.0..=p.sigma_max).contains(&sigma) {
        return None;
    }
    let e = (-sigma).exp();
    let alpha = (p.opacity * e).min(ALPHA_MAX);
    if alpha < ALPHA_MIN { None } else { Some((alpha, e, [dx, dy])) }
}

/// The blended image, per pixel (row-major).
#[derive(Clone, Debug)]
pub struct Blended {
    pub width: u32,
    pub height: u32,
    /// Colour including the background.
    pub color: Vec<[f64; 3]>,
    /// Sum of depth x weight (not normalised).
    pub depth: Vec<f64>,
    /// Median depth (0 where the accumulated opacity never reaches 0.5).
    pub median_depth: Vec<f64>,
    /// Final transmittance (1 - accumulated opacity).
    pub final_t: Vec<f64>,
    /// Per pixel, how many entries of its tile list were visited (the last blended one + 1).
    pub n_contrib: Vec<u32>,
}

/// One pixel's results: index, colour, depth sum, median depth, final T, contributors.
type PixelOut = (usize, [f64; 3], f64, f64, f64, u32);

/// Blends the binned splats front to back over the background `bg`.
pub fn blend(splats: &[Splat], tiles: &Tiles, bg: [f64; 3]) -> Blended {
    let (w, h) = (tiles.width, tiles.height);
    let n = (w * h) as usize;
    let per_tile: Vec<Vec<PixelOut>> = (0..tiles.ranges.len())
        .into_par_iter()
        .map(|t| {
            let [a, b] = tiles.ranges[t];
            let packed = pack(splats, &tiles.ids[a..b]);
            let tx = t as u32 % tiles.tiles_x;
            let ty = t as u32 / tiles.tiles_x;
            let mut out = Vec::with_capacity((TILE * TILE) as usize);
            for y in ty * TILE..((ty + 1) * TILE).min(h) {
                for x in tx * TILE..((tx + 1) * TILE).min(w) {
                    let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                    let mut t_ = 1.0;
                    let mut c = [0.0; 3];
                    let mut d = 0.0;
                    let mut med = 0.0;
                    let mut last = 0u32;
                    for (k, p) in packed.iter().enumerate() {
                        let Some((alpha, _, _)) = alpha_at(p, px, py) else { continue };
                        let next_t = t_ * (1.0 - alpha);
                        if next_t <= T_MIN {
                            break;
                        }
                        let wgt = alpha * t_;
                        for ch in 0..3 {
                            c[ch] += p.feat[ch] * wgt;
                        }
                        d += p.feat[3] * wgt;
                        if t_ > 0.5 && next_t <= 0.5 {
                            med = p.feat[3];
                        }
                        t_ = next_t;
                        last = k as u32 + 1;
                    }
                    for ch in 0..3 {
                        c[ch] += t_ * bg[ch];
                    }
                    out.push(((y * w + x) as usize, c, d, med, t_, last));
                }
            }
            out
        })
        .collect();
    let mut o = Blended {
        width: w,
        height: h,
        color: vec![[0.0; 3]; n],
        depth: vec![0.0; n],
        median_depth: vec![0.0; n],
        final_t: vec![1.0; n],
        n_contrib: vec![0; n],
    };
    for tile in per_tile {
        for (i, c, d, m, t, l) in tile {
            o.color[i] = c;
            o.depth[i] = d;
            o.median_depth[i] = m;
            o.final_t[i] = t;
            o.n_contrib[i] = l;
        }
    }
    o
}
