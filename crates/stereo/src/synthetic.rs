//! A synthetic rectified stereo pair with exact ground-truth disparity, for tests and benchmarks: a slanted,
//! textured background plane and textured fronto-parallel boxes in front of it (occlusions included).

use nevstereo_geom::Image;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A synthetic pair and its ground truth.
#[derive(Clone, Debug)]
pub struct SyntheticPair {
    /// Left image, RGB in [0, 1].
    pub left: Image<f32>,
    /// Right image, RGB in [0, 1].
    pub right: Image<f32>,
    /// Exact left-view disparity (pixels) at every pixel.
    pub disp: Image<f32>,
}

/// Band-limited value noise: a sum of octaves of bilinearly interpolated random lattices.
struct Texture {
    grids: Vec<(f64, usize, Vec<[f32; 3]>)>,
}

impl Texture {
    fn new(rng: &mut ChaCha8Rng) -> Self {
        let grids = [4.0, 8.0, 16.0]
            .iter()
            .map(|&cell| {
                let n = 128usize;
                let v = (0..n * n).map(|_| [rng.random::<f32>(), rng.random::<f32>(), rng.random::<f32>()]).collect();
                (cell, n, v)
            })
            .collect();
        Self { grids }
    }

    /// Colour at continuous texture coordinates (pixels).
    fn at(&self, u: f64, v: f64) -> [f32; 3] {
        let mut out = [0f32; 3];
        let mut wsum = 0f32;
        for (k, (cell, n, g)) in self.grids.iter().enumerate() {
            let (x, y) = (u / cell, v / cell);
            let (x0, y0) = (x.floor(), y.floor());
            let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
            let idx = |i: f64, j: f64| (i.rem_euclid(*n as f64) as usize) + (j.rem_euclid(*n as f64) as usize) * n;
            let (a, b, c, d) = (g[idx(x0, y0)], g[idx(x0 + 1.0, y0)], g[idx(x0, y0 + 1.0)], g[idx(x0 + 1.0, y0 + 1.0)]);
            let wk = 1.0 / (1 << k) as f32;
            for ch in 0..3 {
                let top = a[ch] * (1.0 - fx) + b[ch] * fx;
                let bot = c[ch] * (1.0 - fx) + d[ch] * fx;
                out[ch] += wk * (top * (1.0 - fy) + bot * fy);
            }
            wsum += wk;
        }
        out.map(|v| (v / wsum).clamp(0.0, 1.0))
    }
}

/// One surface: disparity `a + b x + c y` (x, y = left-image pixel centre) over a left-image rectangle.
struct Layer {
    a: f64,
    b: f64,
    c: f64,
    rect: Option<[f64; 4]>, // x0, y0, x1, y1 in left-image pixels; None = everywhere
    tex: Texture,
}

impl Layer {
    fn disp(&self, x: f64, y: f64) -> f64 {
        self.a + self.b * x + self.c * y
    }
    fn covers(&self, x: f64, y: f64) -> bool {
        self.rect.is_none_or(|[x0, y0, x1, y1]| x >= x0 && x < x1 && y >= y0 && y < y1)
    }
    /// The left-image x seen at right-image position `xr` on row `y` (`xr = x - d(x, y)`).
    fn left_x(&self, xr: f64, y: f64) -> f64 {
        (xr + self.a + self.c * y) / (1.0 - self.b)
    }
}

/// A `width` x `height` pair whose disparities lie in `[0.15, 0.9] * max_disp`; deterministic for a seed.
pub fn synthetic_pair(width: u32, height: u32, max_disp: u32, seed: u64) -> SyntheticPair {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (w, h, md) = (width as f64, height as f64, max_disp as f64);
    let mut layers =
        vec![Layer { a: 0.15 * md, b: 0.15 * md / w, c: 0.1 * md / h, rect: None, tex: Texture::new(&mut rng) }];
    for k in 0..4 {
        let (bw, bh) = (rng.random_range(0.15..0.3) * w, rng.random_range(0.15..0.3) * h);
        let (x0, y0) = (rng.random_range(0.05..0.95) * w - bw / 2.0, rng.random_range(0.1..0.9) * h - bh / 2.0);
        let d = md * (0.45 + 0.12 * k as f64);
        layers.push(Layer {
            a: d,
            b: 0.0,
            c: 0.0,
            rect: Some([x0, y0, x0 + bw, y0 + bh]),
            tex: Texture::new(&mut rng),
        });
    }
    let mut left = Image::new(width, height, 3);
    let mut right = Image::new(width, height, 3);
    let mut disp = Image::new(width, height, 1);
    for yi in 0..height {
        let y = yi as f64 + 0.5;
        for xi in 0..width {
            let x = xi as f64 + 0.5;
            // left: the nearest (largest disparity) layer covering the pixel
            let l = layers
                .iter()
                .filter(|l| l.covers(x, y))
                .max_by(|a, b| a.disp(x, y).total_cmp(&b.disp(x, y)))
                .unwrap_or(&layers[0]);
            let c = l.tex.at(x, y);
            for (ch, v) in c.iter().enumerate() {
                left.set(xi, yi, ch as u32, *v);
            }
            disp.set(xi, yi, 0, l.disp(x, y) as f32);
            // right: the nearest layer whose left-image point lands on this right pixel
            let mut best: Option<(f64, [f32; 3])> = None;
            for l in &layers {
                let xl = l.left_x(x, y);
                if l.covers(xl, y) {
                    let d = l.disp(xl, y);
                    if best.is_none_or(|(bd, _)| d > bd) {
                        best = Some((d, l.tex.at(xl, y)));
                    }
                }
            }
            let c = best.map(|b| b.1).unwrap_or([0.5; 3]);
            for (ch, v) in c.iter().enumerate() {
                right.set(xi, yi, ch as u32, *v);
            }
        }
    }
    SyntheticPair { left, right, disp }
}
