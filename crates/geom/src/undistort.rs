//! Undistortion of images to a pinhole camera (bilinear resampling).
//!
//! The output keeps the input's size. Its intrinsics are chosen from the undistorted image border (as COLMAP's
//! image undistorter): with `blank_pixels = 0` (the default) the output is the largest axis-aligned rectangle
//! inside the valid area, so every output pixel comes from inside the input image; with `blank_pixels = 1` it is
//! the smallest rectangle that holds the whole undistorted input (every input pixel is kept, the corners are blank).
//! Blank output pixels are 0.

use crate::{Camera, GeomError, Image, Pinhole};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How the output pinhole camera is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct UndistortConfig {
    /// 0 = crop to the valid area (no blank pixels); 1 = keep every input pixel (blank corners); in between,
    /// linear interpolation of the two rectangles.
    pub blank_pixels: f64,
}

impl Default for UndistortConfig {
    fn default() -> Self {
        Self { blank_pixels: 0.0 }
    }
}

/// The normalised, undistorted coordinates of points along the border of the input image.
fn border(cam: &Camera) -> [Vec<(f64, f64)>; 4] {
    let (fx, fy, cx, cy) = cam.focal_principal();
    let (w, h) = (cam.width as f64, cam.height as f64);
    let und = |x: f64, y: f64| cam.undistort((x - cx) / fx, (y - cy) / fy);
    let steps = |n: f64| -> Vec<f64> {
        let mut v: Vec<f64> = (0..n as usize).map(|k| k as f64 + 0.5).collect();
        v.insert(0, 0.0);
        v.push(n);
        v
    };
    let (xs, ys) = (steps(w), steps(h));
    [
        ys.iter().map(|&y| und(0.0, y)).collect(), // left
        ys.iter().map(|&y| und(w, y)).collect(),   // right
        xs.iter().map(|&x| und(x, 0.0)).collect(), // top
        xs.iter().map(|&x| und(x, h)).collect(),   // bottom
    ]
}

/// The pinhole camera (same size as `cam`) that the undistorted image uses; see the module docs.
pub fn undistorted_pinhole(cam: &Camera, cfg: &UndistortConfig) -> Pinhole {
    if cam.is_pinhole() {
        return cam.pinhole();
    }
    let [left, right, top, bottom] = border(cam);
    let all = || left.iter().chain(&right).chain(&top).chain(&bottom);
    let fold = |it: &mut dyn Iterator<Item = f64>, max: bool| {
        it.fold(if max { f64::NEG_INFINITY } else { f64::INFINITY }, |a, b| if max { a.max(b) } else { a.min(b) })
    };
    // inner rectangle: the innermost point of each side; outer: the extreme over the whole border
    let in_x0 = fold(&mut left.iter().map(|p| p.0), true);
    let in_x1 = fold(&mut right.iter().map(|p| p.0), false);
    let in_y0 = fold(&mut top.iter().map(|p| p.1), true);
    let in_y1 = fold(&mut bottom.iter().map(|p| p.1), false);
    let out_x0 = fold(&mut all().map(|p| p.0), false);
    let out_x1 = fold(&mut all().map(|p| p.0), true);
    let out_y0 = fold(&mut all().map(|p| p.1), false);
    let out_y1 = fold(&mut all().map(|p| p.1), true);
    let a = cfg.blank_pixels.clamp(0.0, 1.0);
    let lerp = |i: f64, o: f64| i + a * (o - i);
    let (x0, x1, y0, y1) = (lerp(in_x0, out_x0), lerp(in_x1, out_x1), lerp(in_y0, out_y0), lerp(in_y1, out_y1));
    let (w, h) = (cam.width as f64, cam.height as f64);
    let fx = w / (x1 - x0);
    let fy = h / (y1 - y0);
    Pinhole { fx, fy, cx: -x0 * fx, cy: -y0 * fy, width: cam.width, height: cam.height }
}

/// A precomputed undistortion: for every output pixel, the position in the input image to sample.
#[derive(Clone, Debug)]
pub struct UndistortMap {
    /// The distorted input camera.
    pub source: Camera,
    /// The output pinhole camera.
    pub pinhole: Pinhole,
    /// Per output pixel (row-major), the continuous input position (pixel centres at +0.5); NaN = blank.
    pub map: Vec<[f32; 2]>,
}

impl UndistortMap {
    /// The map for `cam` with the default configuration.
    pub fn new(cam: &Camera) -> Self {
        Self::with_config(cam, &UndistortConfig::default())
    }

    /// The map for `cam` with configuration `cfg`.
    pub fn with_config(cam: &Camera, cfg: &UndistortConfig) -> Self {
        let pin = undistorted_pinhole(cam, cfg);
        let (fx, fy, cx, cy) = cam.focal_principal();
        let (w, h) = (cam.width as f64, cam.height as f64);
        let tol = 1e-6;
        let mut map = vec![[0f32; 2]; (pin.width * pin.height) as usize];
        map.par_chunks_mut(pin.width as usize).enumerate().for_each(|(y, row)| {
            for (x, m) in row.iter_mut().enumerate() {
                let u = (x as f64 + 0.5 - pin.cx) / pin.fx;
                let v = (y as f64 + 0.5 - pin.cy) / pin.fy;
                let (ud, vd) = cam.distort(u, v);
                let (sx, sy) = (fx * ud + cx, fy * vd + cy);
                *m = if sx >= -tol && sy >= -tol && sx <= w + tol && sy <= h + tol && sx.is_finite() && sy.is_finite() {
                    [sx as f32, sy as f32]
                } else {
                    [f32::NAN; 2]
                };
            }
        });
        Self { source: cam.clone(), pinhole: pin, map }
    }

    /// Number of blank output pixels (whose source lies outside the input image).
    pub fn blank_count(&self) -> usize {
        self.map.iter().filter(|m| m[0].is_nan()).count()
    }

    /// Resamples `img` (any channel count; its size must be the source camera's) bilinearly.
    pub fn apply(&self, img: &Image<f32>) -> Result<Image<f32>, GeomError> {
        if img.width != self.source.width || img.height != self.source.height {
            return Err(GeomError::Size(format!(
                "image is {}x{}, the undistortion map is for {}x{}",
                img.width, img.height, self.source.width, self.source.height
            )));
        }
        let c = img.channels as usize;
        let w = self.pinhole.width as usize;
        let mut out = Image::new(self.pinhole.width, self.pinhole.height, img.channels);
        out.data.par_chunks_mut(w * c).enumerate().for_each(|(y, row)| {
            for x in 0..w {
                let m = self.map[y * w + x];
                if m[0].is_nan() {
                    continue;
                }
                for ch in 0..c {
                    row[x * c + ch] = img.sample_bilinear(m[0] as f64, m[1] as f64, ch as u32);
                }
            }
        });
        Ok(out)
    }
}

/// Undistorts `img` to a pinhole camera of the same size (default configuration); returns the image and its
/// intrinsics. The camera is taken at the image's resolution ([`Camera::scaled`]) when the sizes differ.
/// A camera without distortion gives the image back unchanged.
pub fn undistort_image(cam: &Camera, img: &Image<f32>) -> (Image<f32>, Pinhole) {
    let cam = if (cam.width, cam.height) == (img.width, img.height) {
        cam.clone()
    } else {
        cam.scaled(img.width, img.height)
    };
    if cam.is_pinhole() {
        return (img.clone(), cam.pinhole());
    }
    let map = UndistortMap::new(&cam);
    match map.apply(img) {
        Ok(out) => (out, map.pinhole),
        // unreachable: the map is made for the image's size
        Err(_) => (img.clone(), cam.pinhole()),
    }
}

/// Undistorts `img` with a precomputed map (the same map serves every image of a camera).
pub fn undistort_image_with(map: &UndistortMap, img: &Image<f32>) -> Result<(Image<f32>, Pinhole), GeomError> {
    Ok((map.apply(img)?, map.pinhole))
}
