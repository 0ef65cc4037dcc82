//! Tiny scenes and the finite-difference checker shared by the tests.
#![allow(dead_code)]

use nalgebra::{Matrix3, Vector3};
use nevstereo_gaussians::Gaussians;
use nevstereo_gaussians::model::logit;
use nevstereo_gaussians::project::View;
use nevstereo_geom::{Pinhole, Pose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// An 8x8 camera at the origin looking down +z (slightly rotated so no axis is special).
pub fn view8() -> View {
    let r = nevstereo_geom::so3::exp(&Vector3::new(0.05, -0.08, 0.03));
    View { cam: Pinhole::new(9.0, 8.5, 4.1, 3.9, 8, 8), pose: Pose::new(r, Vector3::new(0.02, -0.01, 0.03)) }
}

/// `n` random Gaussians in front of [`view8`], covering a few pixels each, SH degree 3.
pub fn tiny(n: usize, seed: u64) -> Gaussians {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut g = Gaussians::empty(3);
    let v = view8();
    for _ in 0..n {
        let z = rng.random_range(2.0..4.0);
        let pc = Vector3::new(rng.random_range(-0.35..0.35) * z, rng.random_range(-0.35..0.35) * z, z);
        let pw = v.pose.r * pc + v.pose.t;
        g.means.extend_from_slice(pw.as_slice());
        for _ in 0..3 {
            g.log_scales.push((rng.random_range(0.08..0.25f64) * z / 4.0).ln());
        }
        for _ in 0..4 {
            g.quats.push(rng.random_range(-1.0..1.0));
        }
        g.opacities.push(logit(rng.random_range(0.3..0.8)));
        for _ in 0..3 {
            g.sh_dc.push(rng.random_range(-0.5..1.5));
        }
        for _ in 0..45 {
            g.sh_rest.push(rng.random_range(-0.3..0.3));
        }
    }
    g
}

/// A random symmetric 3x3 matrix.
pub fn sym3(rng: &mut ChaCha8Rng) -> Matrix3<f64> {
    let a = Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0));
    a + a.transpose()
}

/// Central difference of `f` at `x` in every coordinate.
pub fn numeric(x: &[f64], h: f64, mut f: impl FnMut(&[f64]) -> f64) -> Vec<f64> {
    let mut xs = x.to_vec();
    (0..x.len())
        .map(|i| {
            let x0 = xs[i];
            xs[i] = x0 + h;
            let fp = f(&xs);
            xs[i] = x0 - h;
            let fm = f(&xs);
            xs[i] = x0;
            (fp - fm) / (2.0 * h)
        })
        .collect()
}

/// Asserts `analytic` matches `numeric` to `rel` of the largest magnitude (and that they are not all zero).
pub fn assert_close(name: &str, analytic: &[f64], numeric: &[f64], rel: f64) {
    assert_eq!(analytic.len(), numeric.len(), "{name}: lengths");
    let scale = numeric.iter().chain(analytic).fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(scale > 1e-8, "{name}: all gradients are zero (the test would not test anything)");
    for (i, (a, n)) in analytic.iter().zip(numeric).enumerate() {
        assert!((a - n).abs() <= rel * scale, "{name}[{i}]: analytic {a:.9e} vs numeric {n:.9e} (scale {scale:.3e})");
    }
}
