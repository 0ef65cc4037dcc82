//! The Mv-CG benchmark and test fixture on the project's exact-GT generator [`nevstereo_synth::SynthScene`]:
//! the furnished room, an orbit of views, poses perturbed with `nevstereo_synth::dataset::perturb_poses` (the
//! `synth --pose-noise-*` options), exact depth from the ray tracer, and the Mv-CG-specific stereo-like
//! corruption of that depth ([`corrupt_depth`]: relative noise, gross outliers, a smooth low-frequency warp on
//! some views). [`evaluate_case`] compares a Mv-CG output with the ground truth.

use nevstereo_geom::{DepthMap, Pose, ViewRenderer};
use nevstereo_mvcg::ViewInput;
use nevstereo_mvcg::metrics::{abs_rel_sum, pose_errors};
use nevstereo_synth::{SceneKind, SynthConfig, SynthScene, Trajectory};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Parameters of a synthetic Mv-CG case.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default)]
pub struct SynthCaseConfig {
    /// Which scene (the benchmark: the room).
    pub scene: SceneKind,
    /// Camera trajectory.
    pub trajectory: Trajectory,
    /// Number of views.
    pub num_views: usize,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// RMS rotation noise of the poses (degrees), `synth --pose-noise-deg`.
    pub pose_noise_deg: f64,
    /// RMS translation noise of the poses as a fraction of the scene extent (the diagonal of its bounds);
    /// converted to `synth --pose-noise-rel` (a fraction of the spread of the camera centres).
    pub pose_noise_extent: f64,
    /// Relative Gaussian depth noise (standard deviation).
    pub depth_noise: f64,
    /// Fraction of pixels replaced by gross outliers (depth x U(0.5, 0.85) or U(1.15, 1.8)).
    pub outlier_frac: f64,
    /// Every `warp_every`-th view (index 1, 1 + k, ...) gets a smooth multiplicative warp (0 = none).
    pub warp_every: usize,
    /// Amplitude of the warp (relative).
    pub warp_amp: f64,
    /// Render the RGB images too (needed by the photometric term and by stereo).
    pub images: bool,
    /// Seed of the scene layout, the trajectory, the pose noise and the depth corruption.
    pub seed: u64,
}

impl Default for SynthCaseConfig {
    fn default() -> Self {
        Self {
            scene: SceneKind::Room,
            trajectory: Trajectory::Orbit,
            num_views: 48,
            width: 160,
            height: 120,
            pose_noise_deg: 1.0,
            pose_noise_extent: 0.01,
            depth_noise: 0.01,
            outlier_frac: 0.10,
            warp_every: 4,
            warp_amp: 0.03,
            images: false,
            seed: 1,
        }
    }
}

/// A synthetic case: the noisy inputs and the exact ground truth.
pub struct SynthCase {
    /// Inputs: perturbed poses, stereo-like depth, images rendered at the true poses (when asked for).
    pub views: Vec<ViewInput>,
    /// True poses.
    pub gt_poses: Vec<Pose>,
    /// Exact depth at the true poses.
    pub gt_depth: Vec<DepthMap>,
    /// Pixels turned into gross outliers.
    pub outlier: Vec<Vec<bool>>,
    /// Views with a warp.
    pub warped: Vec<bool>,
    /// The `synth --pose-noise-rel` value the translation noise was converted to.
    pub pose_noise_rel: f64,
    /// The scene (an exact renderer).
    pub scene: SynthScene,
}

/// Cheap rendering settings for the case images (one sample per pixel, one shadow ray).
pub fn fast_render_config() -> SynthConfig {
    SynthConfig { supersampling: 1, shadow_rays: 1, ..Default::default() }
}

/// The stereo-like corruption of an exact depth map (Mv-CG-specific): relative Gaussian noise `noise`, a
/// fraction `outlier_frac` of gross outliers, and, when `warp` is given, the smooth multiplicative warp
/// `1 + amp cos(pi (0.8 u + ph1)) cos(pi (0.6 v + ph2))` over normalised pixel coordinates. Returns the
/// corrupted depth and the outlier mask. Deterministic for the `rng` state.
pub fn corrupt_depth(
    depth: &DepthMap,
    noise: f64,
    outlier_frac: f64,
    warp: Option<f64>,
    rng: &mut ChaCha8Rng,
) -> (DepthMap, Vec<bool>) {
    let (w, h) = (depth.width, depth.height);
    let (ph1, ph2) = (rng.random_range(0.0..2.0), rng.random_range(0.0..2.0));
    let mut d = depth.clone();
    let mut out = vec![false; d.data.len()];
    let pi = std::f64::consts::PI;
    for (k, x) in d.data.iter_mut().enumerate() {
        if !DepthMap::valid_depth(*x) {
            *x = 0.0;
            continue;
        }
        let g: f64 = StandardNormal.sample(rng);
        let mut v = *x as f64 * (1.0 + noise * g);
        if let Some(amp) = warp {
            let u = ((k as u32 % w) as f64 + 0.5) / w as f64;
            let t = ((k as u32 / w) as f64 + 0.5) / h as f64;
            v *= 1.0 + amp * (pi * (0.8 * u + ph1)).cos() * (pi * (0.6 * t + ph2)).cos();
        }
        if rng.random_range(0.0..1.0) < outlier_frac {
            out[k] = true;
            v = *x as f64
                * if rng.random_range(0.0..1.0) < 0.5 {
                    rng.random_range(0.5..0.85)
                } else {
                    rng.random_range(1.15..1.8)
                };
        }
        *x = v as f32;
    }
    (d, out)
}

/// The `synth --pose-noise-rel` value (a fraction of the RMS distance of the camera centres from their
/// centroid) that gives an RMS translation noise of `frac_extent` times `extent`.
pub fn pose_noise_rel_for_extent(poses: &[Pose], extent: f64, frac_extent: f64) -> f64 {
    let n = poses.len().max(1) as f64;
    let c = poses.iter().fold(nevstereo_geom::Vector3::zeros(), |a, p| a + p.t) / n;
    let spread = (poses.iter().map(|p| (p.t - c).norm_squared()).sum::<f64>() / n).sqrt();
    if spread > 0.0 { frac_extent * extent / spread } else { 0.0 }
}

/// Builds a case from the true poses `gt_poses` (see [`make_case`] for the trajectory).
pub fn make_case_with_poses(cfg: &SynthCaseConfig, gt_poses: Vec<Pose>) -> SynthCase {
    let scene = SynthScene::with_config(cfg.scene, cfg.seed, fast_render_config());
    let cam = SynthScene::default_camera(cfg.width, cfg.height);
    let rel = pose_noise_rel_for_extent(&gt_poses, scene.extent(), cfg.pose_noise_extent);
    let noisy = nevstereo_synth::dataset::perturb_poses(&gt_poses, cfg.pose_noise_deg, rel, cfg.seed);
    let rendered: Vec<(DepthMap, Option<nevstereo_geom::Image<f32>>)> = gt_poses
        .par_iter()
        .map(|p| {
            if cfg.images {
                let v = scene.render_view(&cam, p);
                (v.depth, Some(v.rgb))
            } else {
                (scene.render_depth(&cam, p), None)
            }
        })
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5eed_d3b7);
    let n = gt_poses.len();
    let (mut views, mut gt_depth, mut outlier, mut warped) =
        (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
    for (i, (depth, rgb)) in rendered.into_iter().enumerate() {
        let warp = cfg.warp_every > 0 && i % cfg.warp_every == 1;
        let (d, out) = corrupt_depth(&depth, cfg.depth_noise, cfg.outlier_frac, warp.then_some(cfg.warp_amp), &mut rng);
        views.push(ViewInput { name: format!("view_{i:04}.png"), camera: cam, pose: noisy[i], depth: d, image: rgb });
        gt_depth.push(depth);
        outlier.push(out);
        warped.push(warp);
    }
    SynthCase { views, gt_poses, gt_depth, outlier, warped, pose_noise_rel: rel, scene }
}

/// Builds the standard case: `cfg.num_views` views on the scene's trajectory.
pub fn make_case(cfg: &SynthCaseConfig) -> SynthCase {
    let scene = SynthScene::with_config(cfg.scene, cfg.seed, fast_render_config());
    let poses = scene.trajectory(cfg.trajectory, cfg.num_views, cfg.seed);
    make_case_with_poses(cfg, poses)
}

impl SynthCase {
    /// Re-renders the images at the true poses (for a case made without them).
    pub fn render_images(&mut self) {
        let imgs: Vec<_> = self
            .views
            .par_iter()
            .zip(&self.gt_poses)
            .map(|(v, p)| self.scene.render(&v.camera, p).map(|r| r.rgb).ok())
            .collect();
        for (v, im) in self.views.iter_mut().zip(imgs) {
            v.image = im;
        }
    }
}

/// Figures of a Mv-CG run on a synthetic case (input vs output).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CaseFigures {
    /// ATE (Sim(3)-aligned) of the input poses.
    pub ate_in: f64,
    /// ATE of the refined poses.
    pub ate_out: f64,
    /// Mean rotation error of the input poses after alignment (degrees).
    pub rot_in_deg: f64,
    /// Mean rotation error of the refined poses (degrees).
    pub rot_out_deg: f64,
    /// Mean relative rotation error of consecutive views, input (degrees).
    pub rel_rot_in_deg: f64,
    /// Mean relative rotation error of consecutive views, output (degrees).
    pub rel_rot_out_deg: f64,
    /// AbsRel of the unfiltered input depth over all valid pixels.
    pub absrel_in: f64,
    /// AbsRel of the filtered output depth over the kept pixels.
    pub absrel_out: f64,
    /// Kept pixels among the non-outlier valid pixels.
    pub kept_non_outlier: f64,
    /// Kept pixels among the gross outliers.
    pub kept_outlier: f64,
}

/// Compares the output poses and depth with the ground truth (`input` = the views given to Mv-CG,
/// `outlier` = the gross-outlier masks, when known).
pub fn evaluate(
    input: &[ViewInput],
    gt_poses: &[Pose],
    gt_depth: &[DepthMap],
    outlier: Option<&[Vec<bool>]>,
    out: &nevstereo_mvcg::MvcgOutput,
) -> Result<CaseFigures, nevstereo_geom::GeomError> {
    let init: Vec<Pose> = input.iter().map(|v| v.pose).collect();
    let e0 = pose_errors(&init, gt_poses)?;
    let e1 = pose_errors(&out.poses, gt_poses)?;
    let n = init.len();
    let rel = |p: &[Pose]| {
        let s: f64 = (0..n)
            .map(|i| {
                let j = (i + 1) % n;
                let a = p[i].inverse().compose(&p[j]);
                let b = gt_poses[i].inverse().compose(&gt_poses[j]);
                a.rotation_angle_to(&b).to_degrees()
            })
            .sum();
        s / n.max(1) as f64
    };
    let (mut s0, mut n0, mut s1, mut n1) = (0.0, 0usize, 0.0, 0usize);
    let (mut good, mut good_kept, mut bad, mut bad_kept) = (0usize, 0usize, 0usize, 0usize);
    for i in 0..n {
        let (a, b) = abs_rel_sum(&input[i].depth, &gt_depth[i], None);
        s0 += a;
        n0 += b;
        let (a, b) = abs_rel_sum(&out.depth[i], &gt_depth[i], None);
        s1 += a;
        n1 += b;
        for k in 0..gt_depth[i].data.len() {
            if !DepthMap::valid_depth(gt_depth[i].data[k]) || !DepthMap::valid_depth(input[i].depth.data[k]) {
                continue;
            }
            let kept = DepthMap::valid_depth(out.depth[i].data[k]);
            if outlier.is_some_and(|o| o[i][k]) {
                bad += 1;
                bad_kept += kept as usize;
            } else {
                good += 1;
                good_kept += kept as usize;
            }
        }
    }
    Ok(CaseFigures {
        ate_in: e0.ate,
        ate_out: e1.ate,
        rot_in_deg: e0.mean_rot_deg,
        rot_out_deg: e1.mean_rot_deg,
        rel_rot_in_deg: rel(&init),
        rel_rot_out_deg: rel(&out.poses),
        absrel_in: s0 / n0.max(1) as f64,
        absrel_out: s1 / n1.max(1) as f64,
        kept_non_outlier: good_kept as f64 / good.max(1) as f64,
        kept_outlier: bad_kept as f64 / bad.max(1) as f64,
    })
}

/// Compares a Mv-CG output with the ground truth of its case.
pub fn evaluate_case(
    case: &SynthCase,
    out: &nevstereo_mvcg::MvcgOutput,
) -> Result<CaseFigures, nevstereo_geom::GeomError> {
    evaluate(&case.views, &case.gt_poses, &case.gt_depth, Some(&case.outlier), out)
}

/// The exact ray tracer as the photometric renderer: [`ViewRenderer::photometric_pose_jacobians`] by central
/// finite differences, each pixel traced through a 1x1 camera centred on it (the case renders with one sample per
/// pixel, so this is the same colour as the full render).
pub struct ExactPhotometric<'a>(pub &'a SynthScene);

impl ViewRenderer for ExactPhotometric<'_> {
    fn render(&self, cam: &nevstereo_geom::Pinhole, pose: &Pose) -> Result<nevstereo_geom::RenderedView, String> {
        self.0.render(cam, pose)
    }

    /// Central finite differences of each pixel's traced colour in the six pose coordinates, with a step of half a
    /// pixel (`0.5 / fx` in each coordinate): the case's images are traced with one sample per pixel, so their
    /// colours are piecewise constant and a tiny step gives a zero or an unbounded slope; half a pixel gives the
    /// slope of the pixel-scale image, as a band-limited renderer (the field) has it.
    fn photometric_pose_jacobians(
        &self,
        cam: &nevstereo_geom::Pinhole,
        pose: &Pose,
        pixels: &[[f64; 2]],
    ) -> Option<Result<Vec<nevstereo_geom::PixelPoseJacobian>, String>> {
        let colour = |p: &Pose, q: &[f64; 2]| trace_pixel(self.0, cam, p, q);
        let h = 0.5 / cam.fx;
        let plus: Vec<Pose> = (0..6).map(|k| pose.retract(&(nalgebra::Vector6::ith(k, h)))).collect();
        let minus: Vec<Pose> = (0..6).map(|k| pose.retract(&(nalgebra::Vector6::ith(k, -h)))).collect();
        let out = pixels
            .iter()
            .map(|q| {
                let mut jac = [[0.0; 6]; 3];
                for k in 0..6 {
                    let (a, b) = (colour(&plus[k], q), colour(&minus[k], q));
                    for c in 0..3 {
                        jac[c][k] = (a[c] - b[c]) / (2.0 * h);
                    }
                }
                nevstereo_geom::PixelPoseJacobian { rgb: colour(pose, q), jac, acc: None }
            })
            .collect();
        Some(Ok(out))
    }

    fn render_pixels(
        &self,
        cam: &nevstereo_geom::Pinhole,
        pose: &Pose,
        pixels: &[[f64; 2]],
    ) -> Option<Result<Vec<nevstereo_geom::PixelColour>, String>> {
        Some(Ok(pixels.iter().map(|q| (trace_pixel(self.0, cam, pose, q), None)).collect()))
    }
}

/// The traced colour of one continuous pixel position: a 1x1 camera centred on it.
fn trace_pixel(scene: &SynthScene, cam: &nevstereo_geom::Pinhole, pose: &Pose, q: &[f64; 2]) -> [f64; 3] {
    let c1 = nevstereo_geom::Pinhole::new(cam.fx, cam.fy, cam.cx - q[0] + 0.5, cam.cy - q[1] + 0.5, 1, 1);
    let c = scene.render_view(&c1, pose).rgb.data;
    [c[0] as f64, c[1] as f64, c[2] as f64]
}
