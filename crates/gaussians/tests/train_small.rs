//! Training end to end on a small synthetic tabletop (64x48, 16 views, every 4th held out): the held-out PSNR
//! rises far above that of the initial Gaussians, to a level a broken gradient cannot reach.

use nevstereo_gaussians::train::{TrainConfig, evaluate, initial, train};
use nevstereo_synth::SceneKind;
use nevstereo_synth::dataset::{DatasetConfig, write_dataset};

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
    let iters: usize = std::env::var("GS_TEST_ITERS").ok().and_then(|s| s.parse().ok()).unwrap_or(400);
    let mut tc = TrainConfig::with_iters(iters);
    tc.densify.refine_start_iter = 100;
    tc.densify.refine_every = 50;
    tc.sh_degree_interval = 100;
    let (g0, init) = initial(&data, &tc);
    assert_eq!(init, "sfm");
    let (psnr0, _) = evaluate(&g0, &data.val, tc.background);
    let t = train(&data, &tc, 0, |_| {}).unwrap();
    let (psnr, ssim) = evaluate(&t.gaussians, &data.val, tc.background);
    let (train_psnr, _) = evaluate(&t.gaussians, &data.train, tc.background);
    eprintln!(
        "initial held-out PSNR {psnr0:.2}, trained {psnr:.2} (SSIM {ssim:.3}, train {train_psnr:.2}), {} Gaussians, {:.1} s",
        t.gaussians.len(),
        t.seconds
    );
    assert!(t.gaussians.len() > 1500, "densification grew the set ({} Gaussians)", t.gaussians.len());
    assert!(psnr > psnr0 + 6.0, "held-out PSNR {psnr:.2} vs initial {psnr0:.2}");
    assert!(psnr > 22.0, "held-out PSNR {psnr:.2}");
    assert!(ssim > 0.7, "held-out SSIM {ssim:.3}");
}
