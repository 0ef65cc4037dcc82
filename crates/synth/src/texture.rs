//! Surface appearance: procedural multi-scale textures (value noise, checkers, stripes) and photo textures
//! cut from the real images in `../shared/data`.

use nevstereo_geom::Image;
use std::path::PathBuf;
use std::sync::OnceLock;

/// One layer of a procedural texture; `freq` is in cycles per metre of the surface coordinates.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Layer {
    Noise { freq: f32, amp: f32 },
    Checker { freq: f32, amp: f32 },
    Stripes { freq: f32, amp: f32, angle: f32 },
}

/// How a material gets its albedo.
#[derive(Clone, Debug)]
pub(crate) enum Albedo {
    /// Uniform colour.
    Solid([f32; 3]),
    /// `mix(a, b, clamp(0.5 + sum of layers))`.
    Procedural { a: [f32; 3], b: [f32; 3], layers: Vec<Layer>, seed: u32, offset: [f32; 2] },
    /// A photo texture (index into the photo set), repeating every `size` metres, multiplied by `tint`.
    Photo { index: usize, size: f32, tint: [f32; 3], offset: [f32; 2] },
}

#[inline]
fn hash(x: i32, y: i32, seed: u32) -> f32 {
    let mut h =
        (x as u32).wrapping_mul(0x8da6_b343) ^ (y as u32).wrapping_mul(0xd816_3841) ^ seed.wrapping_mul(0xcb1a_b31f);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    (h & 0x00ff_ffff) as f32 / 16_777_215.0
}

/// Value noise in [0, 1] with smooth interpolation.
#[inline]
fn value_noise(x: f32, y: f32, seed: u32) -> f32 {
    let (xf, yf) = (x.floor(), y.floor());
    let (xi, yi) = (xf as i32, yf as i32);
    let (fx, fy) = (x - xf, y - yf);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let a = hash(xi, yi, seed);
    let b = hash(xi + 1, yi, seed);
    let c = hash(xi, yi + 1, seed);
    let d = hash(xi + 1, yi + 1, seed);
    let top = a + (b - a) * sx;
    let bot = c + (d - c) * sx;
    top + (bot - top) * sy
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

impl Albedo {
    /// Albedo at surface coordinates `uv` (metres).
    pub fn eval(&self, uv: [f32; 2], photos: &[Image<f32>]) -> [f32; 3] {
        match self {
            Albedo::Solid(c) => *c,
            Albedo::Procedural { a, b, layers, seed, offset } => {
                let (u, v) = (uv[0] + offset[0], uv[1] + offset[1]);
                let mut s = 0.5;
                for (k, l) in layers.iter().enumerate() {
                    s += match *l {
                        Layer::Noise { freq, amp } => {
                            (value_noise(u * freq, v * freq, seed.wrapping_add(k as u32)) - 0.5) * 2.0 * amp
                        }
                        Layer::Checker { freq, amp } => {
                            let c = ((u * freq).floor() as i64 + (v * freq).floor() as i64).rem_euclid(2);
                            (c as f32 - 0.5) * amp
                        }
                        Layer::Stripes { freq, amp, angle } => {
                            let w = u * angle.cos() + v * angle.sin();
                            (w * freq * std::f32::consts::TAU).sin() * 0.5 * amp
                        }
                    };
                }
                mix(*a, *b, s.clamp(0.0, 1.0))
            }
            Albedo::Photo { index, size, tint, offset } => {
                let Some(img) = photos.get(*index % photos.len().max(1)) else {
                    // no photo set: a multi-scale noise of the tint keeps the surface textured
                    let (u, v) = (uv[0] + offset[0], uv[1] + offset[1]);
                    let f = 4.0 / size;
                    let n = 0.6 * value_noise(u * f, v * f, *index as u32)
                        + 0.4 * value_noise(u * f * 4.0, v * f * 4.0, *index as u32 + 7);
                    let s = 0.5 + n;
                    return [tint[0] * s * 0.7, tint[1] * s * 0.7, tint[2] * s * 0.7];
                };
                let fx = ((uv[0] + offset[0]) / size).rem_euclid(1.0) * img.width as f32;
                let fy = ((uv[1] + offset[1]) / size).rem_euclid(1.0) * img.height as f32;
                let c = sample_wrap(img, fx, fy);
                [c[0] * tint[0], c[1] * tint[1], c[2] * tint[2]]
            }
        }
    }
}

/// Bilinear sample with wrap-around (pixel centres at +0.5).
fn sample_wrap(img: &Image<f32>, fx: f32, fy: f32) -> [f32; 3] {
    let (w, h) = (img.width as i64, img.height as i64);
    let (x, y) = (fx - 0.5, fy - 0.5);
    let (x0, y0) = (x.floor(), y.floor());
    let (tx, ty) = (x - x0, y - y0);
    let (xi, yi) = (x0 as i64, y0 as i64);
    let px = |dx: i64, dy: i64| {
        let i = (((yi + dy).rem_euclid(h) * w + (xi + dx).rem_euclid(w)) * 3) as usize;
        [img.data[i], img.data[i + 1], img.data[i + 2]]
    };
    let (a, b, c, d) = (px(0, 0), px(1, 0), px(0, 1), px(1, 1));
    let mut out = [0.0; 3];
    for k in 0..3 {
        let top = a[k] + (b[k] - a[k]) * tx;
        let bot = c[k] + (d[k] - c[k]) * tx;
        out[k] = top + (bot - top) * ty;
    }
    out
}

/// Images from `../shared/data` used as photo textures.
const PHOTO_SOURCES: [&str; 6] = [
    "multiview/kermit/kermit000.jpg",
    "stereo/motorcycle/motorcycle_left.png",
    "stereo/aloe/aloeL.jpg",
    "multiview/kermit/kermit006.jpg",
    "rgbd/open3d_rgbd/RGBD/color/00000.jpg",
    "multiview/lund_door/images/DSC_0001.JPG",
];

/// Side of the square photo texture crops.
const PHOTO_SIZE: u32 = 256;

fn load_photo(path: &PathBuf) -> Result<Image<f32>, String> {
    let img = image::open(path).map_err(|e| format!("{}: {e}", path.display()))?.to_rgb8();
    let (w, h) = img.dimensions();
    let side = w.min(h) * 3 / 4;
    if side < 16 {
        return Err(format!("{}: image too small for a texture ({w}x{h})", path.display()));
    }
    let crop = image::imageops::crop_imm(&img, (w - side) / 2, (h - side) / 2, side, side).to_image();
    let small = image::imageops::resize(&crop, PHOTO_SIZE, PHOTO_SIZE, image::imageops::FilterType::Triangle);
    let data = small.as_raw().iter().map(|&v| v as f32 / 255.0).collect();
    Image::from_vec(PHOTO_SIZE, PHOTO_SIZE, 3, data).ok_or_else(|| "texture size".to_string())
}

/// The photo textures (loaded once per process). Missing or unreadable images are skipped with a warning;
/// an empty set makes every photo material fall back to its tint colour (also warned).
pub(crate) fn photos() -> &'static [Image<f32>] {
    static PHOTOS: OnceLock<Vec<Image<f32>>> = OnceLock::new();
    PHOTOS.get_or_init(|| {
        let root = nevstereo_io::shared::data_root();
        let mut out = Vec::new();
        for rel in PHOTO_SOURCES {
            let p = root.join(rel);
            if !p.exists() {
                continue;
            }
            match load_photo(&p) {
                Ok(img) => out.push(img),
                Err(e) => tracing::warn!("synth: photo texture skipped: {e}"),
            }
        }
        if out.is_empty() {
            tracing::warn!(
                "synth: no photo textures found under {} (set NEVSTEREO_DATA, or run scripts/fetch-data.sh); photo materials use plain colours",
                root.display()
            );
        }
        out
    })
}
