//! The in-memory image type shared by every crate.

use serde::{Deserialize, Serialize};

/// A row-major image with `channels` interleaved channels: pixel (x, y) channel c is at
/// `data[(y * width + x) * channels + c]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Image<T> {
    pub width: u32,
    pub height: u32,
    pub channels: u32,
    pub data: Vec<T>,
}

/// Depth in metres along the optical axis; a value that is not finite or not > 0 is invalid.
pub type DepthMap = Image<f32>;
/// Confidence in [0, 1].
pub type ConfidenceMap = Image<f32>;

impl<T: Copy + Default> Image<T> {
    pub fn new(width: u32, height: u32, channels: u32) -> Self {
        Self { width, height, channels, data: vec![T::default(); width as usize * height as usize * channels as usize] }
    }
    pub fn filled(width: u32, height: u32, channels: u32, v: T) -> Self {
        Self { width, height, channels, data: vec![v; width as usize * height as usize * channels as usize] }
    }
}

impl<T: Copy> Image<T> {
    /// Wraps a buffer; `None` when its length does not match the size.
    pub fn from_vec(width: u32, height: u32, channels: u32, data: Vec<T>) -> Option<Self> {
        (data.len() == (width as usize) * (height as usize) * (channels as usize)).then_some(Self {
            width,
            height,
            channels,
            data,
        })
    }
    #[inline]
    pub fn idx(&self, x: u32, y: u32) -> usize {
        (y as usize * self.width as usize + x as usize) * self.channels as usize
    }
    #[inline]
    pub fn get(&self, x: u32, y: u32, c: u32) -> T {
        self.data[self.idx(x, y) + c as usize]
    }
    #[inline]
    pub fn set(&mut self, x: u32, y: u32, c: u32, v: T) {
        let i = self.idx(x, y) + c as usize;
        self.data[i] = v;
    }
    #[inline]
    pub fn pixel(&self, x: u32, y: u32) -> &[T] {
        let i = self.idx(x, y);
        &self.data[i..i + self.channels as usize]
    }
    pub fn num_pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }
    pub fn same_size<U>(&self, o: &Image<U>) -> bool {
        self.width == o.width && self.height == o.height
    }
}

impl Image<f32> {
    /// Bilinear sample of channel `c` at a continuous position (pixel centres at +0.5), clamped to the border.
    pub fn sample_bilinear(&self, px: f64, py: f64, c: u32) -> f32 {
        let x = (px - 0.5).clamp(0.0, (self.width - 1) as f64);
        let y = (py - 0.5).clamp(0.0, (self.height - 1) as f64);
        let (x0, y0) = (x.floor() as u32, y.floor() as u32);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let a = self.get(x0, y0, c) * (1.0 - fx) + self.get(x1, y0, c) * fx;
        let b = self.get(x0, y1, c) * (1.0 - fx) + self.get(x1, y1, c) * fx;
        a * (1.0 - fy) + b * fy
    }
    /// The one image resize of the project: area average over each output pixel's footprint in the input
    /// (non-finite values are left out of the average; a footprint with none gives NaN). Downscaling averages
    /// every input pixel it covers; upscaling repeats the nearest one.
    pub fn resize_area(&self, w: u32, h: u32) -> Image<f32> {
        let mut out = Image::new(w, h, self.channels);
        let sx = self.width as f64 / w as f64;
        let sy = self.height as f64 / h as f64;
        for y in 0..h {
            let (y0, y1) = ((y as f64 * sy) as u32, (((y + 1) as f64 * sy).ceil() as u32).min(self.height));
            for x in 0..w {
                let (x0, x1) = ((x as f64 * sx) as u32, (((x + 1) as f64 * sx).ceil() as u32).min(self.width));
                for c in 0..self.channels {
                    let mut s = 0.0;
                    let mut n = 0.0;
                    for yy in y0..y1.max(y0 + 1) {
                        for xx in x0..x1.max(x0 + 1) {
                            let v = self.get(xx.min(self.width - 1), yy.min(self.height - 1), c);
                            if v.is_finite() {
                                s += v;
                                n += 1.0;
                            }
                        }
                    }
                    out.set(x, y, c, if n > 0.0 { s / n } else { f32::NAN });
                }
            }
        }
        out
    }
    /// Nearest-neighbour resize (the source pixel under each target pixel's centre, every channel): for depth,
    /// which must never blend two surfaces.
    pub fn resize_nearest(&self, w: u32, h: u32) -> Image<f32> {
        let mut out = Image::new(w, h, self.channels);
        for y in 0..h {
            let sy = (((y as f64 + 0.5) * self.height as f64 / h as f64) as u32).min(self.height - 1);
            for x in 0..w {
                let sx = (((x as f64 + 0.5) * self.width as f64 / w as f64) as u32).min(self.width - 1);
                for c in 0..self.channels {
                    out.set(x, y, c, self.get(sx, sy, c));
                }
            }
        }
        out
    }
    /// True when the depth value is valid (finite and > 0).
    #[inline]
    pub fn valid_depth(v: f32) -> bool {
        v.is_finite() && v > 0.0
    }
}
