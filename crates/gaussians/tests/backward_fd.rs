//! Finite-difference tests (f64, tiny sizes) of every backward pass, separately and end to end.

mod common;

use common::*;
use nalgebra::{Matrix2, Matrix3, Vector3};
use nevstereo_gaussians::Gaussians;
use nevstereo_gaussians::backward::covariance::{covariance3d_backward, sigmoid_backward};
use nevstereo_gaussians::backward::project::{conic_backward, project_backward};
use nevstereo_gaussians::backward::raster::{SplatGrad, blend_backward};
use nevstereo_gaussians::backward::{PixelGrads, backward};
use nevstereo_gaussians::model::sigmoid;
use nevstereo_gaussians::project::{Splat, covariance3d, project, project_one};
use nevstereo_gaussians::raster::{bin, blend};
use nevstereo_gaussians::render::forward;
use nevstereo_gaussians::sh;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn flat(g: &Gaussians) -> Vec<f64> {
    g.groups().iter().flat_map(|v| v.iter().copied()).collect()
}

fn unflat(like: &Gaussians, x: &[f64]) -> Gaussians {
    let mut g = like.clone();
    let mut o = 0;
    for v in g.groups_mut() {
        let n = v.len();
        v.copy_from_slice(&x[o..o + n]);
        o += n;
    }
    g
}

#[test]
fn sh_backward_matches_fd_at_every_degree() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for deg in 0..=3 {
        let mut c = [[0.0; 3]; 16];
        c.iter_mut().flatten().for_each(|v| *v = rng.random_range(-0.4..0.4));
        c[0] = [1.0, 1.2, 0.9];
        let d = [0.3, -0.5, 0.81];
        let w = [0.7, -1.1, 0.4];
        let loss = |c: &[[f64; 3]; 16], d: [f64; 3]| {
            let (rgb, _) = sh::eval(deg, c, d);
            rgb[0] * w[0] + rgb[1] * w[1] + rgb[2] * w[2]
        };
        let mut gc = [[0.0; 3]; 16];
        let gd = sh::eval_backward(deg, &c, d, w, &mut gc);
        let cf: Vec<f64> = c.iter().flatten().copied().collect();
        let nc = numeric(&cf, 1e-6, |x| {
            let mut cc = [[0.0; 3]; 16];
            cc.iter_mut().flatten().zip(x).for_each(|(a, b)| *a = *b);
            loss(&cc, d)
        });
        let gcf: Vec<f64> = gc.iter().flatten().copied().collect();
        assert_close(&format!("sh coeffs deg {deg}"), &gcf, &nc, 1e-7);
        if deg > 0 {
            let nd = numeric(&d, 1e-6, |x| loss(&c, [x[0], x[1], x[2]]));
            assert_close(&format!("sh direction deg {deg}"), &gd, &nd, 1e-7);
        }
    }
    // direction normalisation
    let v = [0.4, -1.3, 2.2];
    let (u, n) = sh::normalize(v);
    let gw = [0.3, 0.9, -0.2];
    let a = sh::normalize_backward(u, n, gw);
    let num = numeric(&v, 1e-6, |x| {
        let (u, _) = sh::normalize([x[0], x[1], x[2]]);
        u[0] * gw[0] + u[1] * gw[1] + u[2] * gw[2]
    });
    assert_close("normalize", &a, &num, 1e-7);
}

#[test]
fn covariance3d_backward_matches_fd() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let g = tiny(3, 3);
    for i in 0..g.len() {
        let gs = sym3(&mut rng);
        let loss = |g: &Gaussians| covariance3d(g, i).0.component_mul(&gs).sum();
        let ls = [g.log_scales[3 * i], g.log_scales[3 * i + 1], g.log_scales[3 * i + 2]];
        let (gls, gq) = covariance3d_backward(ls, g.quat(i), &gs);
        let x: Vec<f64> = ls.iter().copied().chain(g.quat(i)).collect();
        let num = numeric(&x, 1e-6, |x| {
            let mut h = g.clone();
            h.log_scales[3 * i..3 * i + 3].copy_from_slice(&x[..3]);
            h.quats[4 * i..4 * i + 4].copy_from_slice(&x[3..]);
            loss(&h)
        });
        assert_close("log_scale", &gls, &num[..3], 1e-7);
        assert_close("quaternion (raw, normalised inside)", &gq, &num[3..], 1e-7);
    }
    let a = sigmoid_backward(0.3, 1.7);
    let n = numeric(&[0.3], 1e-6, |x| 1.7 * sigmoid(x[0]));
    assert_close("sigmoid", &[a], &n, 1e-8);
}

#[test]
fn conic_backward_matches_fd() {
    let c = [2.3, 0.4, 1.6];
    let gw = [0.8, -0.3, 1.1];
    let conic = |s: &[f64]| {
        let m = Matrix2::new(s[0], s[1], s[1], s[2]);
        let k = m.try_inverse().unwrap();
        [k[(0, 0)], k[(0, 1)], k[(1, 1)]]
    };
    let k = conic(&c);
    let g2 = conic_backward(k, gw);
    let num = numeric(&c, 1e-6, |x| {
        let k = conic(x);
        k[0] * gw[0] + k[1] * gw[1] + k[2] * gw[2]
    });
    // the symmetric matrix gradient: the off-diagonal entry b appears twice
    assert_close("conic", &[g2[(0, 0)], 2.0 * g2[(0, 1)], g2[(1, 1)]], &num, 1e-7);
}

fn splat_loss(s: &Splat, w: &SplatGrad) -> f64 {
    s.mean[0] * w.mean[0]
        + s.mean[1] * w.mean[1]
        + (0..3).map(|a| s.conic[a] * w.conic[a] + s.color[a] * w.color[a]).sum::<f64>()
        + s.opacity * w.opacity
        + s.depth * w.depth
}

#[test]
fn projection_backward_matches_fd() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let g = tiny(5, 5);
    let view = view8();
    let splats = project(&g, &view);
    assert!(splats.iter().all(|s| s.radius > 0), "every tiny Gaussian is visible");
    let sg: Vec<SplatGrad> = (0..g.len())
        .map(|_| SplatGrad {
            mean: [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)],
            conic: [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)],
            opacity: rng.random_range(-1.0..1.0),
            color: [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)],
            depth: rng.random_range(-1.0..1.0),
        })
        .collect();
    let mut grad = g.zeros_like();
    project_backward(&g, &view, &splats, &sg, &mut grad);
    let num = numeric(&flat(&g), 1e-6, |x| {
        let h = unflat(&g, x);
        (0..h.len()).map(|i| splat_loss(&project_one(&h, i, &view), &sg[i])).sum()
    });
    let a = flat(&grad);
    // group by group for a readable failure
    let mut o = 0;
    for (v, name) in grad.groups().iter().zip(nevstereo_gaussians::model::GROUPS) {
        assert_close(&format!("projection -> {name}"), &a[o..o + v.len()], &num[o..o + v.len()], 1e-6);
        o += v.len();
    }
}

fn random_pixel_grads(n: usize, seed: u64) -> PixelGrads {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    PixelGrads {
        color: (0..n).map(|_| [0, 1, 2].map(|_| rng.random_range(-1.0..1.0))).collect(),
        depth: (0..n).map(|_| rng.random_range(-1.0..1.0)).collect(),
        alpha: (0..n).map(|_| rng.random_range(-1.0..1.0)).collect(),
    }
}

fn pixel_loss(b: &nevstereo_gaussians::raster::Blended, pg: &PixelGrads) -> f64 {
    (0..b.color.len())
        .map(|p| {
            (0..3).map(|c| b.color[p][c] * pg.color[p][c]).sum::<f64>()
                + b.depth[p] * pg.depth[p]
                + (1.0 - b.final_t[p]) * pg.alpha[p]
        })
        .sum()
}

#[test]
fn blending_backward_matches_fd() {
    let g = tiny(6, 6);
    let view = view8();
    let splats = project(&g, &view);
    let tiles = bin(&splats, 8, 8);
    let bg = [0.2, 0.5, 0.7];
    let fwd = blend(&splats, &tiles, bg);
    let pg = random_pixel_grads(64, 7);
    let sg = blend_backward(&splats, &tiles, &fwd, bg, &pg);
    let pack = |s: &[Splat]| -> Vec<f64> {
        s.iter()
            .flat_map(|s| {
                [
                    s.mean[0], s.mean[1], s.conic[0], s.conic[1], s.conic[2], s.opacity, s.color[0], s.color[1],
                    s.color[2], s.depth,
                ]
            })
            .collect()
    };
    let x = pack(&splats);
    let num = numeric(&x, 1e-7, |x| {
        let mut s = splats.clone();
        for (i, s) in s.iter_mut().enumerate() {
            let v = &x[10 * i..10 * i + 10];
            *s = Splat {
                mean: [v[0], v[1]],
                conic: [v[2], v[3], v[4]],
                opacity: v[5],
                color: [v[6], v[7], v[8]],
                depth: v[9],
                radius: s.radius,
                extent: s.extent,
            };
        }
        pixel_loss(&blend(&s, &tiles, bg), &pg)
    });
    let a: Vec<f64> = sg
        .iter()
        .flat_map(|s| {
            [
                s.mean[0], s.mean[1], s.conic[0], s.conic[1], s.conic[2], s.opacity, s.color[0], s.color[1],
                s.color[2], s.depth,
            ]
        })
        .collect();
    assert_close("blending", &a, &num, 1e-6);
}

#[test]
fn end_to_end_backward_matches_fd() {
    for (seed, n) in [(8u64, 4usize), (9, 7)] {
        let g = tiny(n, seed);
        let view = view8();
        let bg = [0.1, 0.3, 0.2];
        let pg = random_pixel_grads(64, seed + 100);
        let fwd = forward(&g, &view, bg);
        let mut grad = g.zeros_like();
        let g2d = backward(&g, &view, &fwd, &pg, &mut grad);
        assert_eq!(g2d.len(), n);
        let num = numeric(&flat(&g), 1e-6, |x| pixel_loss(&forward(&unflat(&g, x), &view, bg).blended, &pg));
        let a = flat(&grad);
        let mut o = 0;
        for (v, name) in grad.groups().iter().zip(nevstereo_gaussians::model::GROUPS) {
            assert_close(
                &format!("end to end (seed {seed}) -> {name}"),
                &a[o..o + v.len()],
                &num[o..o + v.len()],
                1e-5,
            );
            o += v.len();
        }
    }
}

#[test]
fn rotation_matrix_is_orthonormal() {
    let g = tiny(2, 10);
    let (s, m) = covariance3d(&g, 0);
    assert!((m * m.transpose() - s).norm() < 1e-12);
    let r = nevstereo_gaussians::project::rotation(nevstereo_gaussians::project::normalize_quat(g.quat(1)).0);
    assert!((r * r.transpose() - Matrix3::identity()).norm() < 1e-12);
    assert!((r.determinant() - 1.0).abs() < 1e-12);
    let _ = Vector3::<f64>::zeros();
}
