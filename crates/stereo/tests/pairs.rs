//! Stereo pairs rendered by the synthetic ray tracer (exact geometry) and matched by SGM: depth AbsRel < 2% on
//! textured surfaces, for a horizontal and a vertical (rotated) pair; baseline and disparity range as specified.

use nalgebra::Vector3;
use nevstereo_geom::{DepthMap, Image, Pinhole, Pose};
use nevstereo_stereo::{Matcher, PairConfig, Rotation, Sgm, StereoPair, synthesize_pair};
use nevstereo_synth::{SceneKind, SynthConfig, SynthScene, Trajectory};

fn scene() -> SynthScene {
    let cfg = SynthConfig { supersampling: 1, shadow_rays: 1, ..Default::default() };
    SynthScene::with_config(SceneKind::Tabletop, 0, cfg)
}

/// Mean AbsRel of `depth` against `gt` on textured pixels away from depth edges, and the share of such pixels
/// that have a depth.
fn abs_rel_textured(depth: &DepthMap, gt: &DepthMap, rgb: &Image<f32>) -> (f64, f64, usize) {
    let (w, h) = (gt.width as i64, gt.height as i64);
    let grey = |x: i64, y: i64| {
        let p = rgb.pixel(x as u32, y as u32);
        (p[0] + p[1] + p[2]) / 3.0
    };
    let (mut sum, mut n, mut total) = (0f64, 0usize, 0usize);
    for y in 3..h - 3 {
        for x in 3..w - 3 {
            let g = gt.get(x as u32, y as u32, 0);
            if !Image::<f32>::valid_depth(g) {
                continue;
            }
            // textured: local standard deviation of the grey value in a 5x5 window
            let (mut s, mut s2, mut edge) = (0f32, 0f32, false);
            for dy in -2..=2 {
                for dx in -2..=2 {
                    let v = grey(x + dx, y + dy);
                    s += v;
                    s2 += v * v;
                    let gn = gt.get((x + dx) as u32, (y + dy) as u32, 0);
                    edge |= !Image::<f32>::valid_depth(gn) || ((gn - g) / g).abs() > 0.02;
                }
            }
            let var = s2 / 25.0 - (s / 25.0).powi(2);
            if edge || var.sqrt() < 0.03 {
                continue;
            }
            total += 1;
            let z = depth.get(x as u32, y as u32, 0);
            if Image::<f32>::valid_depth(z) {
                sum += ((z - g).abs() / g) as f64;
                n += 1;
            }
        }
    }
    (sum / n.max(1) as f64, n as f64 / total.max(1) as f64, total)
}

fn check_pair(s: &SynthScene, cam: &Pinhole, pose: &Pose, pair: &StereoPair, what: &str) {
    // the disparity at Z_ref is 10% of the width along the shift
    let d_ref = pair.camera.fx * pair.baseline / pair.z_ref;
    assert!((d_ref - 0.1 * pair.camera.width as f64).abs() < 1e-9, "{what}: disparity at Z_ref {d_ref}");
    // the second camera is shifted along the first one's x axis only
    let off = pair.left_pose.r.transpose() * (pair.right_pose.t - pair.left_pose.t);
    assert!((off - Vector3::new(pair.baseline, 0.0, 0.0)).norm() < 1e-12, "{what}: offset {off:?}");
    let disp = Sgm::default().compute(&pair.left.rgb, &pair.right, pair.max_disp).unwrap();
    let depth = pair.depth(&disp, false);
    assert_eq!((depth.width, depth.height), (cam.width, cam.height));
    let gt = s.render_depth(cam, pose);
    let rgb = pair.to_view(&pair.left.rgb);
    let (abs_rel, coverage, n) = abs_rel_textured(&depth, &gt, &rgb);
    eprintln!(
        "{what}: rotation {:?}, baseline {:.4}, z_ref {:.3} ({}), max_disp {}, AbsRel {:.4} on {n} textured pixels, \
         coverage {:.3}",
        pair.rotation, pair.baseline, pair.z_ref, pair.z_ref_source, pair.max_disp, abs_rel, coverage
    );
    assert!(n > 5000, "{what}: only {n} textured pixels");
    assert!(abs_rel < 0.02, "{what}: AbsRel {abs_rel}");
    // near surfaces (the table edge at the bottom) have disparities far above 10% of the width: pixels whose
    // match lies outside the second image, occlusions and checked-out pixels have no depth
    assert!(coverage > 0.45, "{what}: coverage {coverage}");
}

#[test]
fn sgm_depth_from_rendered_pairs_is_accurate_on_textured_surfaces() {
    let s = scene();
    let cam = SynthScene::default_camera(320, 240);
    let poses = s.trajectory(Trajectory::Orbit, 12, 0);
    let sparse = s.sparse_points(&poses, &cam, 3000);
    let pts: Vec<Vector3<f64>> =
        sparse.points.iter().filter(|p| p.track.iter().any(|t| t.0 == 0)).map(|p| p.xyz).collect();
    assert!(pts.len() > 50);
    let cfg = PairConfig::default();
    // horizontal: orbit neighbours lie on both sides at the same height
    let pair = synthesize_pair(&s, &cam, &poses[0], &poses[1..], Some(&pts), &cfg).unwrap();
    assert_eq!(pair.z_ref_source, "sparse_points");
    assert!(matches!(pair.rotation, Rotation::R0 | Rotation::R180));
    check_pair(&s, &cam, &poses[0], &pair, "horizontal");

    // vertical: neighbours only above the view (camera -y) and split left/right -> shift up, pair rotated
    let p0 = poses[0];
    let above: Vec<Pose> = [(-0.3, -0.4), (0.3, -0.5), (-0.2, -0.7), (0.25, -0.6)]
        .iter()
        .map(|&(x, y)| Pose::new(p0.r, p0.t + p0.r * Vector3::new(x, y, 0.0)))
        .collect();
    let pair = synthesize_pair(&s, &cam, &p0, &above, Some(&pts), &cfg).unwrap();
    assert_eq!(pair.rotation, Rotation::R270);
    assert_eq!((pair.camera.width, pair.camera.height), (240, 320));
    check_pair(&s, &cam, &p0, &pair, "vertical");

    // without sparse points Z_ref is the 25th percentile of the renderer's depth
    let pair = synthesize_pair(&s, &cam, &p0, &poses[1..], None, &cfg).unwrap();
    assert_eq!(pair.z_ref_source, "renderer_depth");
    let mut z: Vec<f32> =
        s.render_depth(&cam, &p0).data.into_iter().filter(|z| Image::<f32>::valid_depth(*z)).collect();
    z.sort_by(|a, b| a.total_cmp(b));
    let p25 = z[((z.len() - 1) as f64 * 0.25).round() as usize] as f64;
    assert!((pair.z_ref - p25).abs() < 1e-6 * p25, "z_ref {} vs {p25}", pair.z_ref);
}

/// Records the depth priors a pair synthesis passes to the renderer.
struct Recording<'a> {
    inner: &'a SynthScene,
    priors: std::sync::Mutex<Vec<Option<nevstereo_geom::DepthPrior>>>,
}

impl nevstereo_geom::ViewRenderer for Recording<'_> {
    fn render(&self, cam: &Pinhole, pose: &Pose) -> Result<nevstereo_geom::RenderedView, String> {
        self.inner.render(cam, pose)
    }
    fn render_with_prior(
        &self,
        cam: &Pinhole,
        pose: &Pose,
        prior: Option<&nevstereo_geom::DepthPrior>,
    ) -> Result<nevstereo_geom::RenderedView, String> {
        self.priors.lock().unwrap().push(prior.cloned());
        self.inner.render(cam, pose)
    }
}

#[test]
fn r2_priors_follow_the_rotation_and_are_forward_warped_to_the_right_view() {
    use nevstereo_geom::{DepthPrior, ViewRenderer};
    let s = scene();
    let cam = SynthScene::default_camera(160, 120);
    let p0 = s.trajectory(Trajectory::Orbit, 12, 0)[0];
    let gt = s.render_depth(&cam, &p0);
    let sigma = DepthMap { data: gt.data.iter().map(|z| 0.05 * z).collect(), ..gt.clone() };
    let prior = DepthPrior { depth: gt.clone(), sigma };
    // neighbours above: the pair is rotated (R270), so the prior must be rotated with it
    let above: Vec<Pose> = [(-0.3, -0.4), (0.3, -0.5), (-0.2, -0.7), (0.25, -0.6)]
        .iter()
        .map(|&(x, y)| Pose::new(p0.r, p0.t + p0.r * Vector3::new(x, y, 0.0)))
        .collect();
    let rec = Recording { inner: &s, priors: Default::default() };
    let pair = nevstereo_stereo::rig::synthesize_pair_with_prior(
        &rec,
        &cam,
        &p0,
        &above,
        None,
        Some(&prior),
        &PairConfig::default(),
    )
    .unwrap();
    assert_eq!(pair.rotation, Rotation::R270);
    let priors = rec.priors.into_inner().unwrap();
    assert_eq!(priors.len(), 2);
    let (l, r) = (priors[0].as_ref().unwrap(), priors[1].as_ref().unwrap());
    // left: exactly the GT depth of the rotated left camera (same rays, permuted)
    let gl = s.render_depth(&pair.camera, &pair.left_pose);
    let same = l.depth.data.iter().zip(&gl.data).filter(|(a, b)| (*a - *b).abs() <= 1e-4 * b.abs()).count();
    assert_eq!(same, gl.data.len(), "rotated left prior differs from the rotated GT");
    assert_eq!(Rotation::R270.to_view(&l.depth, cam.width, cam.height).data, gt.data);
    // right: the forward warp predicts the right camera's GT depth wherever it leaves no hole
    let gr = s.render_depth(&pair.camera, &pair.right_pose);
    let (mut n, mut good, mut holes) = (0usize, 0usize, 0usize);
    for (p, g) in r.depth.data.iter().zip(&gr.data) {
        if !Image::<f32>::valid_depth(*g) {
            continue;
        }
        if !Image::<f32>::valid_depth(*p) {
            holes += 1;
            continue;
        }
        n += 1;
        if ((p - g) / g).abs() < 0.01 {
            good += 1;
        }
    }
    let total = n + holes;
    assert!(good as f64 > 0.95 * n as f64, "warped right prior: {good} of {n} within 1% of GT");
    // holes: the strip the right camera sees beyond the left image (10% of the width at Z_ref) and disocclusions
    assert!(holes as f64 <= 0.2 * total as f64, "{holes} holes of {total}");
    eprintln!("warped right prior: {good} of {n} within 1% of GT, {holes} holes of {total}");
    // a prior of the wrong size is refused
    let small = DepthPrior { depth: DepthMap::new(10, 10, 1), sigma: DepthMap::new(10, 10, 1) };
    assert!(
        nevstereo_stereo::rig::synthesize_pair_with_prior(
            &s,
            &cam,
            &p0,
            &above,
            None,
            Some(&small),
            &PairConfig::default()
        )
        .is_err()
    );
    let _ = s.render(&cam, &p0).unwrap();
}
