//! Training end to end on a small synthetic tabletop (64x48, 16 views, every 4th held out) from SfM points
//! jittered by 5 cm: the held-out PSNR, SSIM and expected-depth AbsRel reach levels that a run with a broken
//! (zeroed) position gradient does not reach.

use nevstereo_gaussians::train::{TrainConfig, evaluate, initial, train_from};
use nevstereo_synth::SceneKind;
use nevstereo_synth::dataset::{DatasetConfig, write_dataset};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// Mean AbsRel of the expected depth against the GT depth over the held-out pixels with accumulated
/// opacity above 0.5.
fn depth_absrel(
    g: &nevstereo_gaussians::Gaussians,
    data: &nevstereo_gaussians::data::Dataset,
    root: &std::path::Path,
) -> f64 {
    let scene = nevstereo_io::read_scene(root).unwrap();
    let (mut sum, mut n) = (0.0, 0usize);
    for v in &data.val {
        let i = scene.frame_index(&v.name).unwrap();
        let gt = nevstereo_io::load_depth_gt(&scene, i).unwrap().unwrap();
        let r = nevstereo_gaussians::render(g, &v.view, [0.0; 3]);
        for p in 0..gt.data.len() {
            let (d, a, t) = (r.depth.data[p] as f64, r.alpha.data[p], gt.data[p] as f64);
            if a > 0.5 && t > 0.0 && t.is_finite() {
                sum += (d - t).abs() / t;
                n += 1;
            }
        }
    }
    sum / n.max(1) as f64
}

#[test]
fn trains_small_tabletop_to_a_held_out_psnr() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = DatasetConfig {
        scene: SceneKind::Tabletop,
        views: 16,
        width: 64,
        height: 48,
        holdout: 4,
        points: 1500,
        seed: 3,
        ..Default::default()
    };
    write_dataset(&cfg, dir.path(), &|_| {}).unwrap();
    let data = nevstereo_gaussians::data::load(dir.path(), 4).unwrap();
    assert_eq!((data.train.len(), data.val.len()), (12, 4));
    assert!(data.points.is_some(), "the synthetic data set has sparse points");
    let iters: usize = std::env::var("GS_TEST_ITERS").ok().and_then(|s| s.parse().ok()).unwrap_or(500);
    let mut tc = TrainConfig::with_iters(iters);
    tc.densify.refine_start_iter = 100;
    tc.densify.refine_every = 50;
    tc.densify.max_gaussians = 6000;
    tc.sh_degree_interval = 100;
    let (mut g0, init) = initial(&data, &tc);
    assert_eq!(init, "sfm");
    // jitter the SfM points by 5 cm so that the positions must be optimised, not only the colours
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let jitter: f64 = std::env::var("GS_TEST_JITTER").ok().and_then(|s| s.parse().ok()).unwrap_or(0.05);
    let n = Normal::new(0.0, jitter).unwrap();
    // the position learning rate as a multiple of gsplat's (tuned for 30k steps), for measuring the margin
    let lr_scale: f64 = std::env::var("GS_TEST_LR_MEANS_SCALE").ok().and_then(|s| s.parse().ok()).unwrap_or(1.0);
    tc.lr_means *= lr_scale;
    tc.lr_means_final *= lr_scale;
    if std::env::var_os("GS_TEST_BROKEN_MEANS").is_some() {
        // the broken-gradient reference: the positions do not move (as with a zeroed mean gradient)
        tc.lr_means = 1e-30;
        tc.lr_means_final = 1e-30;
    }
    g0.means.iter_mut().for_each(|m| *m += n.sample(&mut rng));
    let (psnr0, _) = evaluate(&g0, &data.val, tc.background);
    let log = std::env::var_os("GS_TEST_LOG").is_some();
    let t = train_from(&data, &tc, g0.clone(), init, if log { 50 } else { 0 }, |p| eprintln!("{p:?}")).unwrap();
    let (psnr, ssim) = evaluate(&t.gaussians, &data.val, tc.background);
    let (train_psnr, _) = evaluate(&t.gaussians, &data.train, tc.background);
    eprintln!(
        "initial held-out PSNR {psnr0:.2}, trained {psnr:.2} (SSIM {ssim:.3}, train {train_psnr:.2}), {} Gaussians, {:.1} s",
        t.gaussians.len(),
        t.seconds
    );
    let (rel0, rel) = (depth_absrel(&g0, &data, dir.path()), depth_absrel(&t.gaussians, &data, dir.path()));
    eprintln!("held-out expected-depth AbsRel: initial {rel0:.4}, trained {rel:.4}");
    assert!(t.gaussians.len() > 1500, "densification grew the set ({} Gaussians)", t.gaussians.len());
    // Measured (training is deterministic: every reduction runs in a fixed order): PSNR 17.65, SSIM 0.700,
    // AbsRel 0.084 (from 10.48 / 0.150 initially). With the mean gradient zeroed (a broken projection
    // backward; colours, scales and densification still work) the same run gives 17.05, 0.662 and 0.090:
    // each bound below fails for it. That reference is `GS_TEST_BROKEN_MEANS=1` (the positions' learning rate
    // set to 1e-30: Adam moves them by nothing, as with a zeroed gradient; measured 17.05 / 0.662 / 0.0901, the
    // same figures). A larger jitter does not widen the margin at 500 steps: with `GS_TEST_JITTER=0.1` the run
    // gives 16.21 / 0.608 / 0.142 and the broken one 15.86 / 0.577 / 0.133 (better depth).
    assert!(psnr > psnr0 + 6.5, "held-out PSNR {psnr:.2} vs initial {psnr0:.2}");
    assert!(psnr > 17.35, "held-out PSNR {psnr:.2}");
    assert!(ssim > 0.68, "held-out SSIM {ssim:.3}");
    assert!(rel < 0.087 && rel < 0.6 * rel0, "held-out depth AbsRel {rel:.4} (initial {rel0:.4})");
}
