//! Rectified stereo pairs rendered through a [`ViewRenderer`] (docs/method.md section 5).
//!
//! For view i the left camera is the view's own camera, the right camera is shifted along the camera's own x
//! axis by `b = frac * W * Z_ref / f_x` (`Z_ref` = 25th percentile of the sparse-point depths in the view, else of
//! the renderer's depth), so that the disparity at `Z_ref` is `frac * W` pixels. The side is chosen by majority
//! vote of where the neighbouring cameras lie in the view's frame, so the virtual camera stays where the field
//! was trained; a vertical shift is used instead when the neighbours agree more on a vertical side.
//!
//! Shifts other than "to the right" are done by rotating the pair about the optical axis by 90, 180 or 270
//! degrees ([`Rotation`]): both cameras are rendered rotated, so that in the rendered images the second camera is
//! always to the right (`x_right = x_left - d`) and any matcher applies unchanged; [`StereoPair::to_view`] maps
//! a map of the rotated pair back to the view's own pixel grid (an exact pixel permutation).

use crate::{Disparity, PixelState, StereoError, disparity_to_depth};
use nalgebra::{Matrix3, Vector3};
use nevstereo_geom::{DepthMap, DepthPrior, Image, Pinhole, Pose, RenderedView, ViewRenderer};
use serde::{Deserialize, Serialize};

/// Parameters of the pair synthesis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PairConfig {
    /// Disparity at the reference depth as a fraction of the image width (docs/method.md section 5: 0.1).
    pub disparity_frac: f64,
    /// Percentile (0..100) of the view's depths that defines `Z_ref` (docs/method.md section 5: 25).
    pub zref_percentile: f64,
    /// Number of nearest cameras (by centre distance) that vote for the side of the shift.
    pub neighbours: usize,
    /// Allow a vertical shift (the pair rotated by 90 degrees) when the neighbours agree more on a vertical side.
    pub allow_vertical: bool,
    /// Percentile (0..100) of the view's depths taken as the nearest depth for the disparity search range.
    pub near_percentile: f64,
    /// Margin on the largest expected disparity.
    pub disparity_margin: f64,
    /// Virtual views rendered per camera (multi-baseline stereo, [`crate::multi`]); 4 by default (K = 4 against
    /// K = 1: BENCHMARKS.md, NVS stereo). 1 is the paper's setting: one pair, shifted as above. With K > 1 the first pair is that same pair and the K - 1 others are the
    /// candidates (every direction right / left, and down / up when `allow_vertical`, at every scale of
    /// `baseline_scales`) whose shifted centre lies nearest to a camera centre, i.e. inside the trained region;
    /// their depths are fused in the view's inverse depth by [`crate::multi::fuse_depths`].
    pub views: usize,
    /// Baselines of the virtual views as multiples of the first pair's (`disparity_frac`); used when `views > 1`.
    pub baseline_scales: Vec<f64>,
    /// The second images of the K - 1 extra views are rendered with this share of the field's samples per ray
    /// (in (0, 1]; 1: as the first pair). The reference image and the first pair's second image always use all
    /// of them.
    pub extra_sample_scale: f64,
}

impl Default for PairConfig {
    fn default() -> Self {
        Self {
            disparity_frac: 0.1,
            zref_percentile: 25.0,
            neighbours: 8,
            allow_vertical: true,
            near_percentile: 1.0,
            disparity_margin: 1.25,
            views: 4,
            baseline_scales: vec![1.0, 2.0],
            extra_sample_scale: 1.0,
        }
    }
}

/// Rotation of the pair about the optical axis; the shift is along the rotated camera's x axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rotation {
    /// No rotation: the second camera is to the right (+x).
    R0,
    /// 90 degrees: the second camera is below (+y).
    R90,
    /// 180 degrees: the second camera is to the left (-x).
    R180,
    /// 270 degrees: the second camera is above (-y).
    R270,
}

impl Rotation {
    /// The shift direction in the view's camera frame.
    pub fn direction(self) -> Vector3<f64> {
        match self {
            Rotation::R0 => Vector3::new(1.0, 0.0, 0.0),
            Rotation::R90 => Vector3::new(0.0, 1.0, 0.0),
            Rotation::R180 => Vector3::new(-1.0, 0.0, 0.0),
            Rotation::R270 => Vector3::new(0.0, -1.0, 0.0),
        }
    }
    /// Name of the shift direction in the view's image: right, down, left, up.
    pub fn name(self) -> &'static str {
        match self {
            Rotation::R0 => "right",
            Rotation::R90 => "down",
            Rotation::R180 => "left",
            Rotation::R270 => "up",
        }
    }
    /// Rotated camera axes (columns) in the view's camera frame.
    pub(crate) fn matrix(self) -> Matrix3<f64> {
        let x = self.direction();
        let z = Vector3::new(0.0, 0.0, 1.0);
        let y = z.cross(&x);
        Matrix3::from_columns(&[x, y, z])
    }
    /// The intrinsics of the rotated camera (same pixels, permuted).
    pub fn camera(self, c: &Pinhole) -> Pinhole {
        let (w, h) = (c.width as f64, c.height as f64);
        match self {
            Rotation::R0 => *c,
            Rotation::R90 => Pinhole::new(c.fy, c.fx, c.cy, w - c.cx, c.height, c.width),
            Rotation::R180 => Pinhole::new(c.fx, c.fy, w - c.cx, h - c.cy, c.width, c.height),
            Rotation::R270 => Pinhole::new(c.fy, c.fx, h - c.cy, c.cx, c.height, c.width),
        }
    }
    /// Pixel of the rotated image that shows pixel (x, y) of a `w` x `h` view.
    pub fn map(self, x: u32, y: u32, w: u32, h: u32) -> (u32, u32) {
        match self {
            Rotation::R0 => (x, y),
            Rotation::R90 => (y, w - 1 - x),
            Rotation::R180 => (w - 1 - x, h - 1 - y),
            Rotation::R270 => (h - 1 - y, x),
        }
    }
    /// Maps a map on the pixel grid of the view into the rotated pair's grid (the inverse of
    /// [`Rotation::to_view`]).
    pub fn from_view<T: Copy + Default>(self, img: &Image<T>) -> Image<T> {
        let (w, h) = (img.width, img.height);
        let (rw, rh) = if matches!(self, Rotation::R90 | Rotation::R270) { (h, w) } else { (w, h) };
        let mut out = Image::new(rw, rh, img.channels);
        let c = img.channels as usize;
        for y in 0..h {
            for x in 0..w {
                let (u, v) = self.map(x, y, w, h);
                let (s, d) = (img.idx(x, y), out.idx(u, v));
                out.data[d..d + c].copy_from_slice(&img.data[s..s + c]);
            }
        }
        out
    }
    /// Maps a map of the rotated pair back to the pixel grid of the `w` x `h` view.
    pub fn to_view<T: Copy + Default>(self, img: &Image<T>, w: u32, h: u32) -> Image<T> {
        let mut out = Image::new(w, h, img.channels);
        let c = img.channels as usize;
        for y in 0..h {
            for x in 0..w {
                let (u, v) = self.map(x, y, w, h);
                let (s, d) = (img.idx(u, v), out.idx(x, y));
                out.data[d..d + c].copy_from_slice(&img.data[s..s + c]);
            }
        }
        out
    }
}

/// One rendered, rectified pair.
#[derive(Clone, Debug)]
pub struct StereoPair {
    /// The view's own camera.
    pub view_camera: Pinhole,
    /// The view's pose (camera-to-world).
    pub view_pose: Pose,
    /// Camera of both rendered images (the view's camera rotated by `rotation`).
    pub camera: Pinhole,
    /// Pose of the first (reference) rendered image: the view's position, rotated about the optical axis.
    pub left_pose: Pose,
    /// Pose of the second image: `left_pose` shifted by `baseline` along its own x axis.
    pub right_pose: Pose,
    /// Rotation of the pair (gives the shift direction in the view).
    pub rotation: Rotation,
    /// Baseline in scene units.
    pub baseline: f64,
    /// Reference depth.
    pub z_ref: f64,
    /// Where `z_ref` came from: "sparse_points" or "renderer_depth".
    pub z_ref_source: String,
    /// Disparities the matcher must search (0 .. max_disp).
    pub max_disp: u32,
    /// The reference render (rotated frame): RGB and the renderer's depth.
    pub left: RenderedView,
    /// The second render (rotated frame), RGB.
    pub right: Image<f32>,
}

impl StereoPair {
    /// Maps a map of the rotated pair back to the view's own pixel grid.
    pub fn to_view<T: Copy + Default>(&self, img: &Image<T>) -> Image<T> {
        self.rotation.to_view(img, self.view_camera.width, self.view_camera.height)
    }

    /// Depth in the view's own pixel grid from a disparity of the rotated pair (`Z = f b / d`, the focal length
    /// along the shift; invalid stays invalid; filled pixels only when `with_filled`).
    pub fn depth(&self, disp: &Disparity, with_filled: bool) -> DepthMap {
        self.to_view(&disparity_to_depth(disp, self.camera.fx, self.baseline, with_filled))
    }

    /// The disparity state in the view's own pixel grid.
    pub fn state(&self, disp: &Disparity) -> Image<u8> {
        self.to_view(&disp.state)
    }
}

/// `p`-th percentile (0..100) of the values, by nearest rank on the sorted values.
fn percentile(mut v: Vec<f64>, p: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let k = ((p / 100.0) * (v.len() - 1) as f64).round() as usize;
    Some(v[k.min(v.len() - 1)])
}

/// Depths (camera z) of the world points that project into the view.
pub fn point_depths(cam: &Pinhole, pose: &Pose, points: &[Vector3<f64>]) -> Vec<f64> {
    let inv = pose.inverse();
    points
        .iter()
        .filter_map(|p| {
            let q = inv.transform_point(p);
            cam.project(&q).filter(|px| cam.in_image(px)).map(|_| q.z)
        })
        .collect()
}

/// The side of the shift from the `k` nearest other cameras (by centre distance), in the view's frame: the axis
/// is the one along which the neighbours spread more (`sum |x|` against `sum |y|`; vertical only when allowed and
/// strictly larger), so that a shift along it lands between trained cameras; the side on that axis is the
/// majority vote of the neighbours' signs (ties: the sign of the sum, then right / down).
pub fn choose_rotation(pose: &Pose, others: &[Pose], k: usize, allow_vertical: bool) -> Rotation {
    let c = pose.center();
    let mut near: Vec<(f64, Vector3<f64>)> = others
        .iter()
        .map(|o| o.center() - c)
        .filter(|d| d.norm() > 1e-12)
        .map(|d| (d.norm(), pose.r.transpose() * d))
        .collect();
    near.sort_by(|a, b| a.0.total_cmp(&b.0));
    near.truncate(k.max(1));
    let side = |f: &dyn Fn(&Vector3<f64>) -> f64| {
        let pos = near.iter().filter(|(_, d)| f(d) > 0.0).count();
        let neg = near.iter().filter(|(_, d)| f(d) < 0.0).count();
        let sum: f64 = near.iter().map(|(_, d)| f(d)).sum();
        neg > pos || (neg == pos && sum < 0.0)
    };
    let spread_x: f64 = near.iter().map(|(_, d)| d.x.abs()).sum();
    let spread_y: f64 = near.iter().map(|(_, d)| d.y.abs()).sum();
    if allow_vertical && spread_y > spread_x {
        if side(&|d| d.y) { Rotation::R270 } else { Rotation::R90 }
    } else if side(&|d| d.x) {
        Rotation::R180
    } else {
        Rotation::R0
    }
}

/// Renders the pair of one view. `others` are the other cameras (for the side vote); `points` are world points
/// seen in the view (e.g. the SfM points of its tracks), `None` or empty to use the renderer's depth for `Z_ref`.
pub fn synthesize_pair(
    renderer: &dyn ViewRenderer,
    cam: &Pinhole,
    pose: &Pose,
    others: &[Pose],
    points: Option<&[Vector3<f64>]>,
    cfg: &PairConfig,
) -> Result<StereoPair, StereoError> {
    synthesize_pair_with_prior(renderer, cam, pose, others, points, None, cfg)
}

/// The depth prior of the right camera of a rectified pair: the left prior forward-warped along the baseline
/// (a point at depth z moves by `fx * baseline / z` pixels to the left; depth and sigma are unchanged by the
/// pure sideways shift), z-buffered (the nearest surface wins), holes left without a prior.
pub fn warp_prior_to_right(left: &DepthPrior, fx: f64, baseline: f64) -> DepthPrior {
    let (w, h) = (left.depth.width, left.depth.height);
    let mut depth = DepthMap::new(w, h, 1);
    let mut sigma = DepthMap::new(w, h, 1);
    depth.data.fill(f32::NAN);
    sigma.data.fill(f32::NAN);
    for y in 0..h {
        for x in 0..w {
            let i = left.depth.idx(x, y);
            let (z, s) = (left.depth.data[i], left.sigma.data[i]);
            if !(Image::<f32>::valid_depth(z) && s.is_finite() && s > 0.0) {
                continue;
            }
            let xr = (x as f64 + 0.5 - fx * baseline / z as f64).floor();
            if xr < 0.0 || xr >= w as f64 {
                continue;
            }
            let j = depth.idx(xr as u32, y);
            if depth.data[j].is_nan() || z < depth.data[j] {
                depth.data[j] = z;
                sigma.data[j] = s;
            }
        }
    }
    DepthPrior { depth, sigma }
}

/// [`synthesize_pair`] for a depth-guided renderer (R2, docs/method.md section 9): the left view is rendered with
/// `prior` (d^ and sigma on the view's pixel grid), the right view with the prior forward-warped from the left
/// ([`warp_prior_to_right`]); pixels without a prior use the renderer's own sampling.
pub fn synthesize_pair_with_prior(
    renderer: &dyn ViewRenderer,
    cam: &Pinhole,
    pose: &Pose,
    others: &[Pose],
    points: Option<&[Vector3<f64>]>,
    prior: Option<&DepthPrior>,
    cfg: &PairConfig,
) -> Result<StereoPair, StereoError> {
    if let Some(p) = prior
        && (p.depth.width != cam.width || p.depth.height != cam.height || !p.depth.same_size(&p.sigma))
    {
        return Err(StereoError::Config(format!(
            "depth prior is {}x{} but the camera {}x{}",
            p.depth.width, p.depth.height, cam.width, cam.height
        )));
    }
    if !(cfg.disparity_frac > 0.0 && cfg.disparity_frac < 1.0) {
        return Err(StereoError::Config(format!("disparity_frac {} must be in (0, 1)", cfg.disparity_frac)));
    }
    let rotation = choose_rotation(pose, others, cfg.neighbours, cfg.allow_vertical);
    let rcam = rotation.camera(cam);
    let left_pose = Pose::new(pose.r * rotation.matrix(), pose.t);
    let left_prior =
        prior.map(|p| DepthPrior { depth: rotation.from_view(&p.depth), sigma: rotation.from_view(&p.sigma) });
    let left = renderer.render_with_prior(&rcam, &left_pose, left_prior.as_ref()).map_err(StereoError::Render)?;
    let render_depths: Vec<f64> =
        left.depth.data.iter().filter(|&&z| Image::<f32>::valid_depth(z)).map(|&z| z as f64).collect();
    let sparse = points.map(|p| point_depths(cam, pose, p)).unwrap_or_default();
    let (depths, source) =
        if sparse.is_empty() { (render_depths.clone(), "renderer_depth") } else { (sparse, "sparse_points") };
    let z_ref = percentile(depths.clone(), cfg.zref_percentile)
        .filter(|z| *z > 0.0)
        .ok_or_else(|| StereoError::Render("no valid depth in the view (neither sparse points nor render)".into()))?;
    // the shift is along the rotated x axis, whose focal length is rcam.fx and image width rcam.width
    let baseline = cfg.disparity_frac * rcam.width as f64 * z_ref / rcam.fx;
    let right_pose = Pose::new(left_pose.r, left_pose.t + left_pose.r * Vector3::new(baseline, 0.0, 0.0));
    let right_prior = left_prior.as_ref().map(|p| warp_prior_to_right(p, rcam.fx, baseline));
    let right = renderer.render_with_prior(&rcam, &right_pose, right_prior.as_ref()).map_err(StereoError::Render)?.rgb;
    let near_depths = if render_depths.is_empty() { depths } else { render_depths };
    let z_near = percentile(near_depths, cfg.near_percentile).unwrap_or(z_ref).max(1e-9);
    let max_disp = search_range(cfg, &rcam, baseline, z_near);
    Ok(StereoPair {
        view_camera: *cam,
        view_pose: *pose,
        camera: rcam,
        left_pose,
        right_pose,
        rotation,
        baseline,
        z_ref,
        z_ref_source: source.into(),
        max_disp,
        left,
        right,
    })
}

/// The disparities to search (`0 .. max_disp`) for a pair of camera `rcam` (rotated) and baseline `baseline`
/// whose nearest depth is `z_near`: the disparity there with the margin, rounded up to 16, at most the width - 1.
pub(crate) fn search_range(cfg: &PairConfig, rcam: &Pinhole, baseline: f64, z_near: f64) -> u32 {
    let d_max = (cfg.disparity_margin * rcam.fx * baseline / z_near).ceil() as u32;
    d_max.div_ceil(16).saturating_mul(16).clamp(16, rcam.width.saturating_sub(1).max(1))
}

/// The nearest depth of a render for the search range (`near_percentile` of its valid depths).
pub(crate) fn near_depth(cfg: &PairConfig, depth: &DepthMap) -> Option<f64> {
    let v: Vec<f64> = depth.data.iter().filter(|&&z| Image::<f32>::valid_depth(z)).map(|&z| z as f64).collect();
    percentile(v, cfg.near_percentile).map(|z| z.max(1e-9))
}

/// Count of valid (matched) pixels of a disparity in the view's grid; a helper for reports.
pub fn valid_count(state: &Image<u8>) -> usize {
    state.data.iter().filter(|&&s| s == PixelState::Valid as u8).count()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotated_cameras_see_the_same_pixels() {
        let cam = Pinhole::new(100.0, 90.0, 33.0, 21.0, 64, 40);
        let pose = Pose::identity();
        let p = Vector3::new(0.3123, -0.2077, 2.0); // not on a pixel boundary
        let px = cam.project(&p).unwrap();
        let (x, y) = (px.x.floor() as u32, px.y.floor() as u32);
        for r in [Rotation::R0, Rotation::R90, Rotation::R180, Rotation::R270] {
            let rc = r.camera(&cam);
            let rp = Pose::new(pose.r * r.matrix(), pose.t);
            let q = rp.inverse().transform_point(&p);
            let rpx = rc.project(&q).unwrap();
            let (u, v) = r.map(x, y, cam.width, cam.height);
            assert_eq!((rpx.x.floor() as u32, rpx.y.floor() as u32), (u, v), "{r:?}");
            // the shift direction is the rotated x axis
            assert!((rp.r.column(0) - pose.r * r.direction()).norm() < 1e-12);
        }
    }

    #[test]
    fn the_side_follows_the_neighbours() {
        let pose = Pose::identity();
        let at = |x: f64, y: f64| Pose::new(Matrix3::identity(), Vector3::new(x, y, 0.0));
        assert_eq!(choose_rotation(&pose, &[at(1.0, 0.1), at(2.0, -0.1), at(-1.5, 0.0)], 8, true), Rotation::R0);
        assert_eq!(choose_rotation(&pose, &[at(-1.0, 0.1), at(-2.0, -0.1), at(1.5, 0.0)], 8, true), Rotation::R180);
        // all neighbours above, split left/right, spread more vertically: vertical shift upwards
        let up = [at(1.0, -1.0), at(-1.0, -1.2), at(0.5, -2.0), at(-0.5, -1.5)];
        assert_eq!(choose_rotation(&pose, &up, 8, true), Rotation::R270);
        assert!(matches!(choose_rotation(&pose, &up, 8, false), Rotation::R0 | Rotation::R180));
    }

    #[test]
    fn percentile_by_rank() {
        assert_eq!(percentile(vec![4.0, 1.0, 3.0, 2.0, 5.0], 25.0), Some(2.0));
        assert_eq!(percentile(vec![], 25.0), None);
    }
}
