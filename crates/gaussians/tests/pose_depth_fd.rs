//! Finite-difference tests (f64, tiny sizes) of the colour's pose Jacobian (the `ViewRenderer` of trained
//! Gaussians, for Mv-CG's photometric term) and of the refined backbone's depth loss, alone and through the
//! whole backward pass.

mod common;

use common::*;
use nalgebra::Vector6;
use nevstereo_gaussians::GsRenderer;
use nevstereo_gaussians::backward::{PixelGrads, backward};
use nevstereo_gaussians::depth_loss::{DepthTarget, MIN_ALPHA, depth_loss};
use nevstereo_gaussians::render::forward;
use nevstereo_geom::ViewRenderer;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const PIXELS: [[f64; 2]; 6] = [[2.3, 3.7], [4.1, 4.6], [5.5, 2.2], [3.3, 5.9], [6.7, 6.1], [1.2, 1.4]];

#[test]
fn pose_jacobian_of_the_colour_matches_fd() {
    for seed in [1, 2, 3] {
        let v = view8();
        let r = GsRenderer::new(tiny(40, seed), [0.2, 0.1, 0.3]);
        let jac = r.photometric_pose_jacobians(&v.cam, &v.pose, &PIXELS).unwrap().unwrap();
        // the pixels see the Gaussians (the test would not test anything otherwise)
        let accs: Vec<f64> = jac.iter().map(|p| p.acc.unwrap()).collect();
        assert!(accs.iter().filter(|a| **a > 0.3).count() >= 4, "seed {seed}: pixels see too little: {accs:?}");
        let colour = |xi: &[f64]| {
            let pose = v.pose.retract(&Vector6::from_column_slice(xi));
            r.render_pixels(&v.cam, &pose, &PIXELS).unwrap().unwrap()
        };
        // the pixel render equals the Jacobian call's colour
        for (a, b) in colour(&[0.0; 6]).iter().zip(&jac) {
            assert_eq!(a.0, b.rgb);
        }
        for (p, pj) in jac.iter().enumerate() {
            for ch in 0..3 {
                let num = numeric(&[0.0; 6], 1e-6, |xi| colour(xi)[p].0[ch]);
                assert_close(&format!("seed {seed} pixel {p} channel {ch}"), &pj.jac[ch], &num, 2e-5);
            }
        }
    }
}

fn random_target(n: usize, rng: &mut ChaCha8Rng) -> DepthTarget {
    let mut t = DepthTarget { depth: vec![], sigma: vec![] };
    for i in 0..n {
        // a few pixels without a prior
        let valid = i % 7 != 3;
        t.depth.push(if valid { rng.random_range(2.0..4.0) } else { f32::NAN });
        t.sigma.push(rng.random_range(0.05..0.5));
    }
    t
}

#[test]
fn depth_loss_backward_matches_fd() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let n = 40;
    let a: Vec<f64> = (0..n).map(|i| if i % 9 == 4 { 0.01 } else { rng.random_range(0.2..1.0) }).collect();
    let dsum: Vec<f64> = a.iter().map(|a| a * rng.random_range(1.5..4.5)).collect();
    let t = random_target(n, &mut rng);
    let (l, gs, ga) = depth_loss(&dsum, &a.iter().map(|a| 1.0 - a).collect::<Vec<_>>(), &t, 0.3);
    assert!(l > 0.0);
    let f = |s: &[f64], a: &[f64]| depth_loss(s, &a.iter().map(|a| 1.0 - a).collect::<Vec<_>>(), &t, 0.3).0;
    assert_close("d loss / d depth sum", &gs, &numeric(&dsum, 1e-6, |s| f(s, &a)), 1e-6);
    assert_close("d loss / d opacity", &ga, &numeric(&a, 1e-6, |x| f(&dsum, x)), 1e-6);
    // pixels without a prior or below MIN_ALPHA are not supervised
    for p in 0..n {
        if !t.valid(p) || a[p] < MIN_ALPHA {
            assert_eq!((gs[p], ga[p]), (0.0, 0.0), "pixel {p}");
        }
    }
}

#[test]
fn depth_loss_through_the_renderer_matches_fd() {
    let v = view8();
    let g = tiny(14, 7);
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let t = random_target(64, &mut rng);
    let loss = |g: &nevstereo_gaussians::Gaussians| {
        let f = forward(g, &v, [0.0; 3]);
        depth_loss(&f.blended.depth, &f.blended.final_t, &t, 1.0)
    };
    let fwd = forward(&g, &v, [0.0; 3]);
    let (_, gs, ga) = loss(&g);
    let pg = PixelGrads { color: vec![[0.0; 3]; 64], depth: gs, alpha: ga };
    let mut grad = g.zeros_like();
    backward(&g, &v, &fwd, &pg, &mut grad);
    for (name, k) in [("means", 0usize), ("log-scales", 1), ("opacities", 3)] {
        let x = g.groups()[k].clone();
        let num = numeric(&x, 1e-6, |x| {
            let mut h = g.clone();
            h.groups_mut()[k].copy_from_slice(x);
            loss(&h).0
        });
        assert_close(&format!("depth loss / {name}"), grad.groups()[k], &num, 1e-5);
    }
}
