//! The L1 + D-SSIM loss: its backward against f64 finite differences, and SSIM's fixed points.

mod common;

use common::*;
use nevstereo_gaussians::loss::{loss, psnr, ssim};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn img(w: usize, h: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..w * h).map(|_| [0, 1, 2].map(|_| rng.random_range(0.0..1.0))).collect()
}

#[test]
fn loss_backward_matches_fd() {
    let (w, h) = (13, 9); // larger than the window on one side, smaller on the other
    let pred = img(w, h, 1);
    let target = img(w, h, 2);
    for lambda in [0.2, 1.0] {
        let (_, g) = loss(&pred, &target, w, h, lambda);
        let x: Vec<f64> = pred.iter().flatten().copied().collect();
        let num = numeric(&x, 1e-6, |x| {
            let p: Vec<[f64; 3]> = x.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
            loss(&p, &target, w, h, lambda).0
        });
        let a: Vec<f64> = g.iter().flatten().copied().collect();
        assert_close(&format!("loss lambda {lambda}"), &a, &num, 1e-6);
    }
}

#[test]
fn ssim_and_psnr_of_identical_and_different_images() {
    let a = img(20, 16, 3);
    assert!((ssim(&a, &a, 20, 16) - 1.0).abs() < 1e-12);
    assert!(loss(&a, &a, 20, 16, 0.2).0.abs() < 1e-12);
    let b = img(20, 16, 4);
    let s = ssim(&a, &b, 20, 16);
    assert!(s < 0.3, "independent noise images have SSIM {s}");
    let c: Vec<[f64; 3]> = a.iter().map(|p| p.map(|v| v + 0.1)).collect();
    // clamping at 1 lowers the error, so PSNR is at least 20 dB (mse <= 0.01)
    assert!(psnr(&c, &a) >= 20.0 - 1e-9);
}
