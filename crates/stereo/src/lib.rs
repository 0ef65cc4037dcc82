//! nevstereo-stereo: stereo pair synthesis from a renderer (docs/method.md section 5) and stereo matching
//! (docs/method.md section 6).
//!
//! - [`Matcher`]: the one matcher interface; every matcher returns a [`Disparity`] (left-view disparity in
//!   pixels plus a per-pixel [`PixelState`]: matched and checked, filled by post-processing, or invalid).
//! - [`sgm::Sgm`]: the built-in Semi-Global Matcher (Hirschmueller 2008) with census cost, 8 paths,
//!   gradient-adapted P2, uniqueness ratio, sub-pixel parabola fit, left-right check and speckle filter.
//! - [`onnx::OnnxMatcher`]: learned stereo models (FoundationStereo contract, CREStereo / RAFT-Stereo adapters)
//!   through ONNX Runtime loaded at run time.
//! - [`rig`]: rectified stereo pairs rendered through [`nevstereo_geom::ViewRenderer`].
//! - [`multi`]: multi-baseline NVS stereo: K pairs per camera (several baselines, both sides, horizontal and
//!   vertical), each matched, their depths fused in the view's inverse depth.
//! - [`disparity_to_depth`]: `Z = f_x b / d`; invalid stays invalid.

pub mod multi;
pub mod onnx;
pub mod post;
pub mod rig;
pub mod sgm;
pub mod synthetic;

use nevstereo_geom::{DepthMap, Image};
use serde::{Deserialize, Serialize};

pub use multi::{FuseConfig, fuse_depths, match_views, synthesize_views};
pub use onnx::{Adapter, FixedSize, OnnxConfig, OnnxMatcher};
pub use rig::{PairConfig, Rotation, StereoPair, synthesize_pair};
pub use sgm::{Sgm, SgmConfig};
pub use synthetic::{SyntheticPair, synthetic_pair};

/// Errors of the stereo crate.
#[derive(Debug, thiserror::Error)]
pub enum StereoError {
    /// The two images of a pair differ in size.
    #[error("left and right images differ in size: left {lw}x{lh}, right {rw}x{rh}")]
    SizeMismatch { lw: u32, lh: u32, rw: u32, rh: u32 },
    /// The disparity range is not usable.
    #[error("invalid disparity range: {0}")]
    DisparityRange(String),
    /// An image is not usable (empty, wrong channel count, ...).
    #[error("invalid image: {0}")]
    BadImage(String),
    /// A configuration value is out of range.
    #[error("invalid configuration: {0}")]
    Config(String),
    /// ONNX Runtime could not be loaded or used.
    #[error("ONNX Runtime: {0}")]
    Onnx(String),
    /// The renderer failed.
    #[error("renderer: {0}")]
    Render(String),
}

/// State of one disparity pixel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum PixelState {
    /// No disparity (failed a check and was not filled).
    Invalid = 0,
    /// Matched and passed every check of the matcher.
    Valid = 1,
    /// Not matched reliably; the value was filled by post-processing (e.g. from the background side of an
    /// occlusion or from the inside of the left image border). Never treat as measured.
    Filled = 2,
}

/// A left-view disparity map: `x_right = x_left - d`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Disparity {
    /// Disparity in pixels (1 channel); NaN where the state is [`PixelState::Invalid`].
    pub disp: Image<f32>,
    /// Per-pixel [`PixelState`] as `u8` (1 channel).
    pub state: Image<u8>,
}

impl Disparity {
    /// A map of the given size with every pixel invalid.
    pub fn invalid(width: u32, height: u32) -> Self {
        Self { disp: Image::filled(width, height, 1, f32::NAN), state: Image::new(width, height, 1) }
    }
    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.disp.width
    }
    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.disp.height
    }
    /// State of pixel index `i` (row-major).
    pub fn state_at(&self, i: usize) -> PixelState {
        match self.state.data[i] {
            1 => PixelState::Valid,
            2 => PixelState::Filled,
            _ => PixelState::Invalid,
        }
    }
    /// The disparity where the state is valid (or also filled, if `with_filled`), `+inf` elsewhere
    /// (the PFM convention for "unknown").
    pub fn to_image(&self, with_filled: bool) -> Image<f32> {
        let data = self
            .disp
            .data
            .iter()
            .zip(&self.state.data)
            .map(|(&d, &s)| {
                if s == PixelState::Valid as u8 || (with_filled && s == PixelState::Filled as u8) {
                    d
                } else {
                    f32::INFINITY
                }
            })
            .collect();
        Image { width: self.disp.width, height: self.disp.height, channels: 1, data }
    }
    /// Fractions of (valid, filled, invalid) pixels.
    pub fn fractions(&self) -> (f64, f64, f64) {
        let n = self.state.data.len().max(1) as f64;
        let mut c = [0usize; 3];
        for &s in &self.state.data {
            c[(s as usize).min(2)] += 1;
        }
        (c[1] as f64 / n, c[2] as f64 / n, c[0] as f64 / n)
    }
}

/// A stereo matcher: rectified left and right images (RGB 3 channels or grey 1 channel, values in [0, 1])
/// to a left-view disparity map searched in `0 .. max_disp` (exclusive, as OpenCV's `numDisparities`).
pub trait Matcher: Sync {
    /// Short name for logs and reports.
    fn name(&self) -> String;
    /// Computes the left-view disparity.
    fn compute(&self, left: &Image<f32>, right: &Image<f32>, max_disp: u32) -> Result<Disparity, StereoError>;
}

/// Checks a pair and a disparity range before matching.
pub fn check_pair(left: &Image<f32>, right: &Image<f32>, max_disp: u32) -> Result<(), StereoError> {
    if !left.same_size(right) {
        return Err(StereoError::SizeMismatch { lw: left.width, lh: left.height, rw: right.width, rh: right.height });
    }
    if left.channels != right.channels {
        return Err(StereoError::BadImage(format!(
            "left has {} channels, right has {}",
            left.channels, right.channels
        )));
    }
    for (name, im) in [("left", left), ("right", right)] {
        if im.width == 0 || im.height == 0 {
            return Err(StereoError::BadImage(format!("{name} image is empty")));
        }
        if !(im.channels == 1 || im.channels == 3) {
            return Err(StereoError::BadImage(format!("{name} image has {} channels (need 1 or 3)", im.channels)));
        }
        if im.data.len() != im.num_pixels() * im.channels as usize {
            return Err(StereoError::BadImage(format!("{name} image buffer does not match its size")));
        }
    }
    if max_disp == 0 {
        return Err(StereoError::DisparityRange("the maximum disparity must be positive".into()));
    }
    if max_disp > left.width {
        return Err(StereoError::DisparityRange(format!(
            "the maximum disparity {max_disp} exceeds the image width {}",
            left.width
        )));
    }
    Ok(())
}

/// Depth from a left-view disparity: `Z = f_x * baseline / d` for pixels whose state is valid (and filled ones
/// too when `with_filled`) and whose disparity is positive; every other pixel is 0 (invalid depth).
pub fn disparity_to_depth(disp: &Disparity, fx: f64, baseline: f64, with_filled: bool) -> DepthMap {
    let fb = (fx * baseline.abs()) as f32;
    let data = disp
        .disp
        .data
        .iter()
        .zip(&disp.state.data)
        .map(|(&d, &s)| {
            let ok = s == PixelState::Valid as u8 || (with_filled && s == PixelState::Filled as u8);
            if ok && d.is_finite() && d > 0.0 { fb / d } else { 0.0 }
        })
        .collect();
    Image { width: disp.disp.width, height: disp.disp.height, channels: 1, data }
}

/// Marks as [`PixelState::Invalid`] the left-view pixels whose correspondence, by an expected depth of the
/// left view (for a rendered pair: the renderer's own depth), lies left of the right image's first column
/// (`x + 0.5 < f_x b / z`). No matcher can see those matches: near the left border the search range is cut
/// at `d <= x`, and the best disparity inside it is a small one, that is a far, wrong depth (a small share of
/// the pixels carrying a large share of the error, BENCHMARKS.md, History, Stereo). Pixels without a valid expected
/// depth are left as they are. Returns how many matched ([`PixelState::Valid`]) pixels were invalidated
/// (filled ones are invalidated too, and not counted).
pub fn invalidate_outside_right(disp: &mut Disparity, expected_depth: &Image<f32>, fx: f64, baseline: f64) -> usize {
    let (w, h) = (disp.width() as usize, disp.height() as usize);
    if expected_depth.width as usize != w || expected_depth.height as usize != h {
        return 0;
    }
    let fb = fx * baseline.abs();
    let mut n = 0;
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let z = expected_depth.data[i];
            if !Image::<f32>::valid_depth(z) || disp.state.data[i] == PixelState::Invalid as u8 {
                continue;
            }
            if (x as f64 + 0.5) < fb / z as f64 {
                n += usize::from(disp.state.data[i] == PixelState::Valid as u8);
                disp.state.data[i] = PixelState::Invalid as u8;
                disp.disp.data[i] = f32::NAN;
            }
        }
    }
    n
}

/// Grey values in 0..255 (Rec. 601 luma for RGB) of an image in [0, 1].
pub fn to_gray255(im: &Image<f32>) -> Vec<f32> {
    match im.channels {
        1 => im.data.iter().map(|&v| v * 255.0).collect(),
        _ => im
            .data
            .chunks_exact(im.channels as usize)
            .map(|p| (0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]) * 255.0)
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn correspondences_left_of_the_right_image_are_invalid() {
        // 8 x 1, every pixel valid with disparity 1; expected depth f b / z = 3 px everywhere but at x = 1
        let mut d = Disparity::invalid(8, 1);
        d.disp.data.fill(1.0);
        d.state.data.fill(PixelState::Valid as u8);
        let mut z = Image::filled(8, 1, 1, 2.0f32); // f = 6, b = 1: 3 px
        z.data[1] = 0.0; // no expected depth: left alone
        d.state.data[0] = PixelState::Filled as u8; // invalidated, not counted
        let n = invalidate_outside_right(&mut d, &z, 6.0, 1.0);
        // x + 0.5 < 3 for x = 0, 1, 2; x = 1 has no expected depth, x = 0 was filled
        assert_eq!(n, 1);
        assert_eq!(d.state_at(0), PixelState::Invalid);
        assert_eq!(d.state_at(1), PixelState::Valid);
        assert_eq!(d.state_at(2), PixelState::Invalid);
        assert!(d.disp.data[2].is_nan());
        assert_eq!(d.state_at(3), PixelState::Valid);
        assert_eq!(d.state_at(7), PixelState::Valid);
    }

    #[test]
    fn depth_from_disparity_keeps_invalid() {
        let mut d = Disparity::invalid(3, 1);
        d.disp.data = vec![10.0, 5.0, 0.0];
        d.state.data = vec![PixelState::Valid as u8, PixelState::Filled as u8, PixelState::Valid as u8];
        let z = disparity_to_depth(&d, 100.0, 0.5, false);
        assert_eq!(z.data, vec![5.0, 0.0, 0.0]);
        let z = disparity_to_depth(&d, 100.0, 0.5, true);
        assert_eq!(z.data, vec![5.0, 10.0, 0.0]);
    }

    #[test]
    fn bad_pairs_are_rejected() {
        let a = Image::<f32>::new(10, 5, 3);
        let b = Image::<f32>::new(11, 5, 3);
        let e = check_pair(&a, &b, 4).unwrap_err().to_string();
        assert!(e.contains("differ in size") && e.contains("10x5") && e.contains("11x5"), "{e}");
        let e = check_pair(&a, &a, 0).unwrap_err().to_string();
        assert!(e.contains("must be positive"), "{e}");
        let e = check_pair(&a, &a, 11).unwrap_err().to_string();
        assert!(e.contains("exceeds the image width"), "{e}");
        assert!(check_pair(&a, &a, 10).is_ok());
    }
}
