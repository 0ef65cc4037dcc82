//! Robust affine alignment (Eq. 21) and depth completion (Eqs. 22-23) on depth with known ground truth.

mod common;

use common::*;
use nevstereo_fusion::*;
use nevstereo_geom::{DepthMap, Pinhole, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn gt_depth() -> (DepthMap, Pinhole) {
    let scene = Scene {
        spheres: vec![(Vector3::new(0.2, 0.1, 2.5), 0.6), (Vector3::new(-0.7, -0.3, 3.2), 0.5)],
        room: Some((Vector3::new(-3.0, -2.0, -1.0), Vector3::new(3.0, 2.0, 5.0))),
    };
    let cam = Pinhole::new(120.0, 120.0, 80.0, 60.0, 160, 120);
    // An oblique view into a corner, so that the depth varies over the image.
    let pose = look_at(Vector3::new(-1.5, -0.8, 0.0), Vector3::new(1.5, 0.6, 4.0), Vector3::new(0.0, -1.0, 0.0));
    (scene.render(&cam, &pose).0, cam)
}

#[test]
fn alignment_recovers_alpha_beta_with_30_percent_gross_outliers() {
    let (gt, _) = gt_depth();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for &(alpha, beta) in &[(1.3f64, -0.2f64), (0.7, 0.35), (2.1, 0.05)] {
        // source such that alpha * source + beta = GT (with 0.2% noise), 30% of the pixels gross outliers
        let mut src = gt.clone();
        let mut outliers = 0;
        for v in &mut src.data {
            let g = *v as f64;
            let clean = (g - beta) / alpha;
            *v = if rng.random::<f64>() < 0.3 {
                outliers += 1;
                // one-sided gross errors (the hardest case for a Huber fit)
                (clean * rng.random_range(1.3..4.0)) as f32
            } else {
                (clean * (1.0 + 0.002 * (rng.random::<f64>() * 2.0 - 1.0))) as f32
            };
        }
        assert!(outliers as f64 > 0.28 * src.data.len() as f64);
        let a = align_affine(&gt, &src, &AlignConfig::default()).unwrap();
        assert!(((a.alpha - alpha) / alpha).abs() < 1e-3, "alpha {} vs {alpha}", a.alpha);
        assert!(
            ((a.beta - beta) / beta).abs() < 1e-3 || (a.beta - beta).abs() < 1e-3 * alpha,
            "beta {} vs {beta}",
            a.beta
        );
        assert!((a.inlier_fraction - 0.7).abs() < 0.03, "inlier fraction {}", a.inlier_fraction);
        // Huber alone (no polish) is close but biased by the one-sided outliers: the polish step matters.
        let h = align_affine(&gt, &src, &AlignConfig { polish: false, ..Default::default() }).unwrap();
        assert!(((h.alpha - alpha) / alpha).abs() < 0.05);
    }
}

#[test]
fn alignment_refuses_with_a_reason() {
    let (gt, _) = gt_depth();
    let mut few = DepthMap::new(gt.width, gt.height, 1);
    for i in 0..50 {
        few.data[i * 7] = 1.0 + i as f32 * 0.01;
    }
    let e = align_affine(&gt, &few, &AlignConfig::default()).unwrap_err();
    assert!(e.to_string().contains("only 50 pixels"), "{e}");
    let constant = DepthMap::filled(gt.width, gt.height, 1, 2.0);
    let e = align_affine(&gt, &constant, &AlignConfig::default()).unwrap_err();
    assert!(e.to_string().contains("constant"), "{e}");
    let wrong = DepthMap::new(gt.width + 1, gt.height, 1);
    assert!(matches!(align_affine(&gt, &wrong, &AlignConfig::default()), Err(FusionError::Size(_))));
}

#[test]
fn completion_uses_raycast_then_aligned_dense_and_fills_small_holes() {
    let (gt, _) = gt_depth();
    let (w, h) = (gt.width, gt.height);
    let (alpha, beta) = (1.2f64, 0.1f64);
    // Ray-cast depth: GT where x < 100, invalid elsewhere, with a 3x3 hole inside the valid part.
    let mut rc = gt.clone();
    for y in 0..h {
        for x in 0..w {
            if x >= 100 || ((40..43).contains(&x) && (50..53).contains(&y)) {
                rc.set(x, y, 0, 0.0);
            }
        }
    }
    // Dense depth: the GT through the inverse affine map everywhere except a 2x2 hole at x >= 100 and a
    // large hole (x >= 150).
    let mut dense = gt.clone();
    for y in 0..h {
        for x in 0..w {
            let g = gt.get(x, y, 0) as f64;
            let hole = ((120..122).contains(&x) && (10..12).contains(&y))
                || ((40..43).contains(&x) && (50..53).contains(&y))
                || x >= 150;
            dense.set(x, y, 0, if hole { 0.0 } else { ((g - beta) / alpha) as f32 });
        }
    }
    let c = complete_depth(&rc, &dense, &CompletionConfig { max_hole_pixels: 20, ..Default::default() }).unwrap();
    let a = c.alignment.as_ref().unwrap();
    assert!((a.alpha - alpha).abs() < 1e-4 && (a.beta - beta).abs() < 1e-4);
    for y in 0..h {
        for x in 0..w {
            let (d, s, src, g) = (c.depth.get(x, y, 0), c.sigma.get(x, y, 0), c.source.get(x, y, 0), gt.get(x, y, 0));
            if x < 100 && !((40..43).contains(&x) && (50..53).contains(&y)) {
                assert_eq!(src, DepthSource::Tsdf as u8);
                assert_eq!(d, g);
                assert!((s - 0.05 * d).abs() < 1e-6);
            } else if (40..43).contains(&x) && (50..53).contains(&y) || (120..122).contains(&x) && (10..12).contains(&y)
            {
                assert_eq!(src, DepthSource::Filled as u8, "({x}, {y})");
                assert!(((d - g) / g).abs() < 0.05, "filled ({x}, {y}) {d} vs {g}");
                assert!((s - 0.25 * d).abs() < 1e-6);
            } else if x < 150 {
                assert_eq!(src, DepthSource::Dense as u8);
                assert!(((d - g) / g).abs() < 1e-4, "aligned dense ({x}, {y}) {d} vs {g}");
                assert!((s - 0.25 * d).abs() < 1e-6);
            } else {
                assert_eq!(src, DepthSource::None as u8, "the large hole stays empty");
                assert_eq!(d, 0.0);
            }
        }
    }
    assert_eq!(c.counts.iter().sum::<u64>(), (w * h) as u64);
    assert_eq!(c.counts[DepthSource::Filled as usize], 9 + 4);
}

#[test]
fn completion_of_views_fuses_filtered_depth_and_completes_each_view() {
    let scene = Scene {
        spheres: vec![(Vector3::new(0.0, 0.0, 0.0), 0.5)],
        room: Some((Vector3::new(-2.0, -2.0, -2.0), Vector3::new(2.03, 2.01, 2.02))),
    };
    let cam = Pinhole::new(60.0, 60.0, 40.0, 30.0, 80, 60);
    let poses = sphere_cameras(12, Vector3::zeros(), 1.4);
    let gts: Vec<DepthMap> = poses.iter().map(|p| scene.render(&cam, p).0).collect();
    // Filtered depth: GT with the right third rejected; dense: GT scaled by 1/1.1 everywhere.
    let filtered: Vec<DepthMap> = gts
        .iter()
        .map(|g| {
            let mut f = g.clone();
            for y in 0..60 {
                for x in 54..80 {
                    f.set(x, y, 0, f32::NAN);
                }
            }
            f
        })
        .collect();
    let dense: Vec<DepthMap> =
        gts.iter().map(|g| DepthMap { data: g.data.iter().map(|v| v / 1.1).collect(), ..g.clone() }).collect();
    let views: Vec<CompletionView> = (0..poses.len())
        .map(|i| CompletionView { cam: &cam, pose: &poses[i], filtered: &filtered[i], dense: &dense[i] })
        .collect();
    let (out, vol) =
        complete_views(&views, &TsdfConfig { voxel_size: 0.03, ..Default::default() }, &CompletionConfig::default())
            .unwrap();
    assert!(vol.num_blocks() > 0);
    for (c, g) in out.iter().zip(&gts) {
        let a = c.alignment.as_ref().unwrap();
        assert!((a.alpha - 1.1).abs() < 0.01, "alpha {}", a.alpha);
        let mut err = 0.0;
        let mut n = 0;
        for (d, gv) in c.depth.data.iter().zip(&g.data) {
            if *gv > 0.0 && *d > 0.0 {
                err += ((d - gv) / gv).abs() as f64;
                n += 1;
            }
        }
        assert!(n > 4000);
        let absrel = err / n as f64;
        assert!(absrel < 0.01, "AbsRel of the completed depth {absrel}");
        assert!(c.counts[DepthSource::Tsdf as usize] > 1000, "{:?}", c.counts);
    }
}
