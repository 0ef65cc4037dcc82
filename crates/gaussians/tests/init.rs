//! Initialisation: the grid 3-NN distances equal a brute-force search (isolated points included); random
//! Gaussians lie in the box; SfM colours become the DC coefficients.

use nalgebra::Vector3;
use nevstereo_gaussians::init::{INIT_OPACITY, from_points, knn3_mean_sq, random};
use nevstereo_gaussians::sh::C0;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn grid_knn_matches_brute_force() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut pts: Vec<Vector3<f64>> = (0..600)
        .map(|_| Vector3::new(rng.random_range(0.0..1.0), rng.random_range(0.0..0.2), rng.random_range(0.0..3.0)))
        .collect();
    pts.push(Vector3::new(40.0, -30.0, 9.0)); // far from everything
    pts.push(Vector3::new(0.5, 0.1, 1.5)); // a duplicate-ish point
    pts.push(Vector3::new(0.5, 0.1, 1.5));
    let got = knn3_mean_sq(&pts);
    for (i, p) in pts.iter().enumerate() {
        let mut d: Vec<f64> =
            pts.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, q)| (q - p).norm_squared()).collect();
        d.sort_by(|a, b| a.total_cmp(b));
        let want = ((d[0] + d[1] + d[2]) / 3.0).max(1e-7);
        assert!((got[i] - want).abs() <= 1e-12 * want.max(1.0), "point {i}: {} vs {want}", got[i]);
    }
}

#[test]
fn random_and_point_initialisation() {
    let (lo, hi) = (Vector3::new(-1.0, 0.0, 2.0), Vector3::new(1.0, 0.5, 3.0));
    let g = random(300, lo, hi, 3, 4);
    assert_eq!(g.len(), 300);
    g.check().unwrap();
    for i in 0..g.len() {
        let m = g.mean(i);
        assert!((0..3).all(|a| m[a] >= lo[a] && m[a] < hi[a]), "mean {m:?} outside the box");
        assert!((g.opacity(i) - INIT_OPACITY).abs() < 1e-12);
    }
    let g = from_points(&[Vector3::zeros(), Vector3::x(), Vector3::y(), Vector3::z()], &[[0.2, 0.5, 0.9]; 4], 3);
    assert!((g.sh_dc[0] * C0 + 0.5 - 0.2).abs() < 1e-12 && (g.sh_dc[2] * C0 + 0.5 - 0.9).abs() < 1e-12);
    // the origin's three neighbours are at distance 1: scale 1 (log 0)
    assert!(g.log_scales[0].abs() < 1e-12);
}
