//! Multi-baseline NVS stereo on pairs rendered by the synthetic ray tracer (exact geometry and depth): the fused
//! depth of K > 1 pairs recovers the true depth more finely than the paper's single pair, and matching from both
//! sides leaves fewer bad pixels at occlusions than one side.

use nevstereo_geom::{DepthMap, Image, Pinhole, Pose};
use nevstereo_stereo::{FuseConfig, PairConfig, Rotation, Sgm, match_views, synthesize_views};
use nevstereo_synth::{SceneKind, SynthConfig, SynthScene, Trajectory};

/// (AbsRel over the pixels with a depth, share of GT pixels with a depth, share of GT pixels that are bad: no
/// depth or off by more than 5%).
fn score(depth: &DepthMap, gt: &DepthMap) -> (f64, f64, f64) {
    let (mut s, mut n, mut bad, mut total) = (0.0, 0usize, 0usize, 0usize);
    for (&z, &g) in depth.data.iter().zip(&gt.data) {
        if !Image::<f32>::valid_depth(g) {
            continue;
        }
        total += 1;
        if Image::<f32>::valid_depth(z) {
            let e = ((z - g).abs() / g) as f64;
            s += e;
            n += 1;
            bad += usize::from(e > 0.05);
        } else {
            bad += 1;
        }
    }
    (s / n.max(1) as f64, n as f64 / total.max(1) as f64, bad as f64 / total.max(1) as f64)
}

struct Case {
    scene: SynthScene,
    cam: Pinhole,
    poses: Vec<Pose>,
}

fn case(kind: SceneKind, w: u32, h: u32) -> Case {
    let cfg = SynthConfig { supersampling: 1, shadow_rays: 1, ..Default::default() };
    let scene = SynthScene::with_config(kind, 0, cfg);
    let poses = scene.trajectory(Trajectory::Orbit, 24, 0);
    Case { scene, cam: SynthScene::default_camera(w, h), poses }
}

/// Mean (AbsRel, valid share, bad share) over `views` of the case with `cfg`.
fn run(c: &Case, views: &[usize], cfg: &PairConfig) -> (f64, f64, f64) {
    let sgm = Sgm::default();
    let mut acc = (0.0, 0.0, 0.0);
    for &i in views {
        let others: Vec<Pose> = c.poses.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, p)| *p).collect();
        let pairs = synthesize_views(&c.scene, &c.cam, &c.poses[i], &others, None, None, cfg).unwrap();
        assert_eq!(pairs.len(), cfg.views);
        let (fused, per_pair, _) = match_views(&sgm, &pairs, false, &FuseConfig::default()).unwrap();
        assert_eq!(per_pair.len(), cfg.views);
        let gt = c.scene.render_depth(&c.cam, &c.poses[i]);
        let s = score(&fused, &gt);
        acc = (acc.0 + s.0, acc.1 + s.1, acc.2 + s.2);
    }
    let n = views.len() as f64;
    (acc.0 / n, acc.1 / n, acc.2 / n)
}

#[test]
fn k_views_recover_the_true_depth_more_finely_than_one_pair() {
    let c = case(SceneKind::Tabletop, 160, 120);
    let views = [0, 7, 15];
    let one = run(&c, &views, &PairConfig { views: 1, ..Default::default() });
    let four = run(&c, &views, &PairConfig { views: 4, ..Default::default() });
    eprintln!(
        "K=1: AbsRel {:.4} valid {:.3} bad {:.3}; K=4: AbsRel {:.4} valid {:.3} bad {:.3}",
        one.0, one.1, one.2, four.0, four.1, four.2
    );
    assert!(four.0 < 0.02, "K=4 AbsRel {}", four.0);
    assert!(four.0 <= 0.6 * one.0, "K=4 AbsRel {} against K=1 {}", four.0, one.0);
    assert!(four.1 >= one.1, "K=4 valid share {} below K=1's {}", four.1, one.1);
}

#[test]
fn both_sides_leave_fewer_bad_pixels_at_occlusions_than_one() {
    let c = case(SceneKind::Tabletop, 160, 120);
    let views = [0, 7, 15];
    let one = run(&c, &views, &PairConfig { views: 1, ..Default::default() });
    let two = run(
        &c,
        &views,
        &PairConfig { views: 2, baseline_scales: vec![1.0], allow_vertical: false, ..Default::default() },
    );
    eprintln!(
        "one side: AbsRel {:.4} valid {:.3} bad {:.3}; both sides: AbsRel {:.4} valid {:.3} bad {:.3}",
        one.0, one.1, one.2, two.0, two.1, two.2
    );
    assert!(two.2 < 0.8 * one.2, "bad share both sides {} one side {}", two.2, one.2);
}

#[test]
fn the_extra_views_are_the_other_side_and_larger_baselines() {
    let c = case(SceneKind::Room, 96, 72);
    let others: Vec<Pose> = c.poses[1..].to_vec();
    let cfg = PairConfig { views: 4, ..Default::default() };
    let pairs = synthesize_views(&c.scene, &c.cam, &c.poses[0], &others, None, None, &cfg).unwrap();
    let first = &pairs[0];
    let axis = |r: Rotation| matches!(r, Rotation::R0 | Rotation::R180);
    let scale = |p: &nevstereo_stereo::StereoPair| {
        let unit = 0.1 * p.camera.width as f64 * first.z_ref / p.camera.fx;
        (p.baseline / unit * 100.0).round() / 100.0
    };
    let got: Vec<(Rotation, f64)> = pairs.iter().map(|p| (p.rotation, scale(p))).collect();
    eprintln!("{got:?}");
    assert_eq!(got.len(), 4);
    assert_eq!(got[0], (first.rotation, 1.0));
    // every extra view is a shift along one axis, both sides of it, and the larger baseline too
    let extra = &got[1..];
    assert!(extra.iter().all(|(r, _)| axis(*r) == axis(extra[0].0)), "{got:?}");
    assert!(extra.iter().any(|&(r, _)| r != extra[0].0), "one side only: {got:?}");
    assert!(extra.iter().any(|&(_, s)| s == 2.0), "no larger baseline: {got:?}");
    for p in &pairs {
        // the same reference image, rotated
        assert_eq!(p.to_view(&p.left.rgb).data, first.to_view(&first.left.rgb).data);
        let off = p.left_pose.r.transpose() * (p.right_pose.t - p.left_pose.t);
        assert!((off - nalgebra::Vector3::new(p.baseline, 0.0, 0.0)).norm() < 1e-12);
    }
}
