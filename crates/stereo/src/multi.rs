//! Multi-baseline NVS stereo: K virtual views per camera, each matched with the reference view, the K depths
//! fused in the reference view's inverse depth.
//!
//! The field can render any view, so one camera gets several rectified pairs (`PairConfig::views`): the paper's
//! pair first ([`crate::rig::synthesize_pair_with_prior`]), then the shifts to the right, left, down and up at
//! every scale of `PairConfig::baseline_scales` whose virtual centre lies nearest to a camera centre
//! ([`plan_views`]; a shift along the camera path stays where the field was trained). The reference render is
//! the same for every pair (a rotation of the pair about the optical axis is an exact permutation of its
//! pixels), so only the second images are rendered again.
//!
//! Each pair is matched on its own by the configured matcher, with all of its checks (left-right check,
//! uniqueness, the match outside the second image invalidated): a pixel occluded in the second image of one
//! side is seen from the other side. [`fuse_depths`] then keeps, per pixel, the largest cluster of estimates
//! that agree within `FuseConfig::tol_px` pixels of disparity of each pair, and averages its inverse depths
//! weighted by `(f b)^2` (a disparity error of the same size in every pair: a pair with twice the baseline
//! measures the inverse depth twice as finely).

use crate::rig::{PairConfig, Rotation, StereoPair, near_depth, search_range, synthesize_pair_with_prior};
use crate::{Disparity, Matcher, StereoError, disparity_to_depth, invalidate_outside_right};
use nalgebra::Vector3;
use nevstereo_geom::{DepthMap, DepthPrior, Image, Pinhole, Pose, RenderedView, ViewRenderer};
use serde::{Deserialize, Serialize};

/// How the depths of a camera's K pairs are fused ([`fuse_depths`]); used when `PairConfig::views > 1`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FuseConfig {
    /// Two estimates agree when their inverse depths differ by at most this many pixels of disparity of the
    /// pair of each (`|f_i b_i (1/z_i - 1/z)| <= tol_px`).
    pub tol_px: f64,
    /// A pixel keeps a depth when its largest agreeing cluster has at least this many estimates and is a strict
    /// majority of the pixel's estimates (1: a pixel that only one pair matched keeps that pair's depth, as
    /// with K = 1; two estimates that disagree give no depth).
    pub min_agree: usize,
}

impl Default for FuseConfig {
    fn default() -> Self {
        Self { tol_px: 1.0, min_agree: 1 }
    }
}

/// The extra virtual views of a camera (not the first pair, whose direction is `first` at scale 1): every
/// direction (right and left; down and up when `cfg.allow_vertical`) at every scale of `cfg.baseline_scales`,
/// ranked by the share of the shift that leaves the camera path: the distance of the shifted centre (by
/// `scale * b_dir`, `b_dir` = the direction's unit baseline) to the nearest camera centre, the view's own
/// included, over the shift's length (at most 1; ties: the order of the scales, then right, left, down, up); the
/// first `cfg.views - 1`.
pub fn plan_views(
    pose: &Pose,
    others: &[Pose],
    first: Rotation,
    unit_baseline: impl Fn(Rotation) -> f64,
    cfg: &PairConfig,
) -> Vec<(Rotation, f64)> {
    let mut dirs = vec![Rotation::R0, Rotation::R180];
    if cfg.allow_vertical {
        dirs.extend([Rotation::R90, Rotation::R270]);
    }
    let c = pose.center();
    let mut cand: Vec<(i64, Rotation, f64)> = vec![];
    for &s in &cfg.baseline_scales {
        for &r in &dirs {
            if r == first && s == 1.0 {
                continue;
            }
            let b = s * unit_baseline(r);
            let v = c + pose.r * (r.direction() * b);
            let d = others.iter().map(|o| (o.center() - v).norm()).fold((c - v).norm(), f64::min);
            // in thousandths of the shift, so that equal shares tie exactly
            cand.push(((1e3 * d / b.max(1e-12)).round() as i64, r, s));
        }
    }
    cand.sort_by_key(|a| a.0);
    cand.into_iter().take(cfg.views.saturating_sub(1)).map(|(_, r, s)| (r, s)).collect()
}

/// The K pairs of one camera (`cfg.views`; the first is [`synthesize_pair_with_prior`]'s pair, the others those
/// of [`plan_views`], rendered with the same reference image and their own second image; with a `prior`, the
/// second images are rendered with the prior forward-warped to them).
pub fn synthesize_views(
    renderer: &dyn ViewRenderer,
    cam: &Pinhole,
    pose: &Pose,
    others: &[Pose],
    points: Option<&[Vector3<f64>]>,
    prior: Option<&DepthPrior>,
    cfg: &PairConfig,
) -> Result<Vec<StereoPair>, StereoError> {
    synthesize_views_with(renderer, renderer, cam, pose, others, points, prior, cfg)
}

/// [`synthesize_views`] with the second images of the extra views (not the first pair) rendered by `extra`
/// (e.g. the same field at fewer samples per ray, `PairConfig::extra_sample_scale`).
#[allow(clippy::too_many_arguments)]
pub fn synthesize_views_with(
    renderer: &dyn ViewRenderer,
    extra: &dyn ViewRenderer,
    cam: &Pinhole,
    pose: &Pose,
    others: &[Pose],
    points: Option<&[Vector3<f64>]>,
    prior: Option<&DepthPrior>,
    cfg: &PairConfig,
) -> Result<Vec<StereoPair>, StereoError> {
    if cfg.views == 0 {
        return Err(StereoError::Config("pairs.views must be at least 1".into()));
    }
    if cfg.views > 1 && !cfg.baseline_scales.iter().all(|s| s.is_finite() && *s > 0.0) {
        return Err(StereoError::Config(format!(
            "pairs.baseline_scales {:?} must all be positive",
            cfg.baseline_scales
        )));
    }
    let first = synthesize_pair_with_prior(renderer, cam, pose, others, points, prior, cfg)?;
    if cfg.views == 1 {
        return Ok(vec![first]);
    }
    // the reference render and the prior on the view's own grid
    let rgb = first.to_view(&first.left.rgb);
    let depth = first.to_view(&first.left.depth);
    let z_near = near_depth(cfg, &depth).unwrap_or(first.z_ref);
    // the baseline of a direction at scale 1: the same disparity at z_ref as a fraction of the rotated width
    let unit = |r: Rotation| {
        let rc = r.camera(cam);
        cfg.disparity_frac * rc.width as f64 * first.z_ref / rc.fx
    };
    let plan = plan_views(pose, others, first.rotation, unit, cfg);
    let mut out = vec![first.clone()];
    for (rotation, scale) in plan {
        let rcam = rotation.camera(cam);
        let left_pose = Pose::new(pose.r * rotation.matrix(), pose.t);
        let baseline = scale * unit(rotation);
        let right_pose = Pose::new(left_pose.r, left_pose.t + left_pose.r * Vector3::new(baseline, 0.0, 0.0));
        let right_prior = prior.map(|p| {
            let lp = DepthPrior { depth: rotation.from_view(&p.depth), sigma: rotation.from_view(&p.sigma) };
            crate::rig::warp_prior_to_right(&lp, rcam.fx, baseline)
        });
        let right = extra.render_with_prior(&rcam, &right_pose, right_prior.as_ref()).map_err(StereoError::Render)?.rgb;
        let left = RenderedView {
            rgb: rotation.from_view(&rgb),
            depth: rotation.from_view(&depth),
            expected_depth: None,
            accumulation: None,
        };
        out.push(StereoPair {
            view_camera: *cam,
            view_pose: *pose,
            camera: rcam,
            left_pose,
            right_pose,
            rotation,
            baseline,
            z_ref: first.z_ref,
            z_ref_source: first.z_ref_source.clone(),
            max_disp: search_range(cfg, &rcam, baseline, z_near),
            left,
            right,
        });
    }
    Ok(out)
}

/// What [`match_pair`] needs of a pair besides its images.
#[derive(Clone, Copy, Debug)]
pub struct PairGeometry {
    /// The view's own camera.
    pub view_camera: Pinhole,
    /// The rotated camera of the pair's images.
    pub camera: Pinhole,
    /// The rotation of the pair.
    pub rotation: Rotation,
    /// The baseline.
    pub baseline: f64,
    /// Disparities searched.
    pub max_disp: u32,
}

impl From<&StereoPair> for PairGeometry {
    fn from(p: &StereoPair) -> Self {
        Self {
            view_camera: p.view_camera,
            camera: p.camera,
            rotation: p.rotation,
            baseline: p.baseline,
            max_disp: p.max_disp,
        }
    }
}

/// One pair matched: the disparity of the rotated pair, the matches that fall outside the second image by the
/// `expected_depth` of the reference view (rotated frame) invalidated ([`invalidate_outside_right`]), and the
/// depth in the view's own grid (filled pixels only when `with_filled`). Returns the depth and the number of
/// matched pixels invalidated.
pub fn match_pair(
    matcher: &dyn Matcher,
    left: &Image<f32>,
    right: &Image<f32>,
    expected_depth: &Image<f32>,
    g: &PairGeometry,
    with_filled: bool,
) -> Result<(DepthMap, Disparity, usize), StereoError> {
    let mut disp = matcher.compute(left, right, g.max_disp)?;
    let border = invalidate_outside_right(&mut disp, expected_depth, g.camera.fx, g.baseline);
    let depth = g.rotation.to_view(
        &disparity_to_depth(&disp, g.camera.fx, g.baseline, with_filled),
        g.view_camera.width,
        g.view_camera.height,
    );
    Ok((depth, disp, border))
}

/// Fuses the depths of one view's pairs (each on the view's grid, with `f b` of its pair in pixels x scene
/// units): per pixel, the largest cluster of estimates whose inverse depths agree with one of them within
/// `cfg.tol_px` pixels of each pair's disparity (ties: the larger sum of weights); the pixel keeps the weighted
/// mean inverse depth of that cluster (weights `(f b)^2`) when the cluster has at least `cfg.min_agree` members
/// and more than half of the pixel's estimates, else no depth (0). One estimate passes unchanged.
pub fn fuse_depths(est: &[(&DepthMap, f64)], cfg: &FuseConfig) -> Result<DepthMap, StereoError> {
    let first = est.first().ok_or_else(|| StereoError::Config("no depth to fuse".into()))?.0;
    if let Some((d, _)) = est.iter().find(|(d, _)| !d.same_size(first)) {
        return Err(StereoError::SizeMismatch { lw: first.width, lh: first.height, rw: d.width, rh: d.height });
    }
    if est.len() == 1 {
        return Ok(first.clone());
    }
    let mut out = DepthMap::new(first.width, first.height, 1);
    let mut u = Vec::with_capacity(est.len());
    for (i, o) in out.data.iter_mut().enumerate() {
        u.clear();
        for (d, fb) in est {
            let z = d.data[i];
            if Image::<f32>::valid_depth(z) {
                u.push((1.0 / z as f64, *fb));
            }
        }
        if u.is_empty() {
            continue;
        }
        let mut best = (0usize, 0.0f64, 0.0f64); // (count, weight, weighted sum of u)
        for &(uj, _) in &u {
            let (mut n, mut ws, mut s) = (0usize, 0.0, 0.0);
            for &(ui, fb) in &u {
                if (fb * (ui - uj)).abs() <= cfg.tol_px {
                    let w = fb * fb;
                    n += 1;
                    ws += w;
                    s += w * ui;
                }
            }
            if n > best.0 || (n == best.0 && ws > best.1) {
                best = (n, ws, s);
            }
        }
        if best.0 >= cfg.min_agree.max(1) && 2 * best.0 > u.len() {
            *o = (best.1 / best.2) as f32;
        }
    }
    Ok(out)
}

/// Matches every pair of one view ([`match_pair`], the reference render's depth as the expected depth) and fuses
/// their depths ([`fuse_depths`]; with one pair, that pair's depth). Returns the fused depth, the depth of each
/// pair and the number of matched pixels invalidated in all.
pub fn match_views(
    matcher: &dyn Matcher,
    pairs: &[StereoPair],
    with_filled: bool,
    cfg: &FuseConfig,
) -> Result<(DepthMap, Vec<DepthMap>, usize), StereoError> {
    let mut depths = vec![];
    let mut border = 0;
    for p in pairs {
        let (d, _, b) = match_pair(matcher, &p.left.rgb, &p.right, &p.left.depth, &p.into(), with_filled)?;
        depths.push(d);
        border += b;
    }
    let est: Vec<(&DepthMap, f64)> = depths.iter().zip(pairs).map(|(d, p)| (d, p.camera.fx * p.baseline)).collect();
    let fused = fuse_depths(&est, cfg)?;
    Ok((fused, depths, border))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fusion_keeps_the_agreeing_cluster() {
        // pixel 0: three pairs agree near 2.0, one outlier; pixel 1: two disagree; pixel 2: one estimate;
        // pixel 3: none
        let d = |v: [f32; 4]| Image::from_vec(4, 1, 1, v.to_vec()).unwrap();
        let a = d([2.0, 2.0, 3.0, 0.0]);
        let b = d([2.01, 4.0, 0.0, 0.0]);
        let c = d([1.99, 0.0, 0.0, 0.0]);
        let e = d([5.0, 0.0, 0.0, 0.0]);
        let cfg = FuseConfig { tol_px: 1.0, min_agree: 1 };
        // f b = 100: disparities 50, 49.75, 50.25 agree within 1 px, 20 does not
        let f = fuse_depths(&[(&a, 100.0), (&b, 100.0), (&c, 100.0), (&e, 100.0)], &cfg).unwrap();
        let mean = 3.0 / (1.0 / 2.0 + 1.0 / 2.01 + 1.0 / 1.99);
        assert!((f.data[0] as f64 - mean).abs() < 1e-5, "{}", f.data[0]);
        assert_eq!(f.data[1], 0.0, "two that disagree give no depth");
        assert_eq!(f.data[2], 3.0);
        assert_eq!(f.data[3], 0.0);
        // weights (f b)^2: a pair with 3x the baseline counts 9x
        let g = fuse_depths(&[(&d([2.0; 4]), 100.0), (&d([2.004; 4]), 300.0)], &cfg).unwrap();
        let want = (1.0 + 9.0) / (1.0 / 2.0 + 9.0 / 2.004);
        assert!((g.data[0] as f64 - want).abs() < 1e-5);
        // min_agree 2: a lone estimate is dropped
        let h = fuse_depths(&[(&a, 100.0), (&b, 100.0)], &FuseConfig { tol_px: 1.0, min_agree: 2 }).unwrap();
        assert_eq!((h.data[0] > 0.0, h.data[2]), (true, 0.0));
        let e = fuse_depths(&[(&a, 1.0), (&Image::new(3, 1, 1), 1.0)], &cfg).unwrap_err().to_string();
        assert!(e.contains("differ in size"), "{e}");
    }

    #[test]
    fn the_plan_prefers_shifts_along_the_camera_path() {
        // cameras on a horizontal line 0.1 apart: horizontal shifts land on cameras, vertical ones leave the line
        let at = |x: f64| Pose::new(nalgebra::Matrix3::identity(), Vector3::new(x, 0.0, 0.0));
        let others: Vec<Pose> = [-0.2, -0.1, 0.1, 0.2].iter().map(|&x| at(x)).collect();
        let cfg = PairConfig { views: 4, baseline_scales: vec![1.0, 2.0], ..Default::default() };
        let plan = plan_views(&at(0.0), &others, Rotation::R0, |_| 0.1, &cfg);
        assert_eq!(plan, vec![(Rotation::R180, 1.0), (Rotation::R0, 2.0), (Rotation::R180, 2.0)]);
        // with K = 6 the vertical shifts at scale 1 come next
        let plan = plan_views(&at(0.0), &others, Rotation::R0, |_| 0.1, &PairConfig { views: 6, ..cfg.clone() });
        assert_eq!(&plan[3..], &[(Rotation::R90, 1.0), (Rotation::R270, 1.0)]);
        assert!(plan_views(&at(0.0), &others, Rotation::R0, |_| 0.1, &PairConfig { views: 1, ..cfg }).is_empty());
    }
}
