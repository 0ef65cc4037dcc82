//! Initial Gaussians: from SfM points (colour from the point, scale from the mean distance to the three
//! nearest neighbours, identity rotation, opacity 0.1 — the Inria / gsplat initialisation), or uniformly
//! random in a box.

use crate::model::{Gaussians, SH_REST, logit};
use crate::sh::C0;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::collections::HashMap;

/// Initial opacity.
pub const INIT_OPACITY: f64 = 0.1;

/// Mean of the squared distances to the 3 nearest neighbours of every point (a uniform-grid search).
pub fn knn3_mean_sq(points: &[Vector3<f64>]) -> Vec<f64> {
    let n = points.len();
    if n < 2 {
        return vec![0.01; n];
    }
    let lo = points.iter().fold(Vector3::repeat(f64::INFINITY), |a, p| a.inf(p));
    let hi = points.iter().fold(Vector3::repeat(f64::NEG_INFINITY), |a, p| a.sup(p));
    let ext = (hi - lo).map(|v| v.max(1e-9));
    // about two points per cell
    let cell = (ext.x * ext.y * ext.z / (n as f64 / 2.0)).cbrt().max(ext.max() / 1024.0);
    let key = |p: &Vector3<f64>| {
        let c = (p - lo) / cell;
        (c.x as i64, c.y as i64, c.z as i64)
    };
    let mut grid: HashMap<(i64, i64, i64), Vec<usize>> = HashMap::new();
    for (i, p) in points.iter().enumerate() {
        grid.entry(key(p)).or_default().push(i);
    }
    points
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let (cx, cy, cz) = key(p);
            let mut best = [f64::INFINITY; 3];
            let mut r = 0i64;
            loop {
                for dx in -r..=r {
                    for dy in -r..=r {
                        for dz in -r..=r {
                            if dx.abs().max(dy.abs()).max(dz.abs()) != r {
                                continue;
                            }
                            let Some(ids) = grid.get(&(cx + dx, cy + dy, cz + dz)) else { continue };
                            for &j in ids {
                                if j == i {
                                    continue;
                                }
                                let d = (points[j] - p).norm_squared();
                                if d < best[2] {
                                    best[2] = d;
                                    best.sort_by(|a, b| a.total_cmp(b));
                                }
                            }
                        }
                    }
                }
                // every point within r * cell has been seen
                let k = best.iter().filter(|v| v.is_finite()).count();
                if k == 3.min(n - 1) && best[k - 1] <= (r as f64 * cell).powi(2) {
                    break;
                }
                if r >= 16 {
                    // an isolated point: search all of them
                    best = [f64::INFINITY; 3];
                    for (j, q) in points.iter().enumerate() {
                        let d = (q - p).norm_squared();
                        if j != i && d < best[2] {
                            best[2] = d;
                            best.sort_by(|a, b| a.total_cmp(b));
                        }
                    }
                    break;
                }
                r += 1;
            }
            let f: Vec<f64> = best.iter().copied().filter(|v| v.is_finite()).collect();
            (f.iter().sum::<f64>() / f.len() as f64).max(1e-7)
        })
        .collect()
}

/// Gaussians at `points` with colours `rgb` (in [0, 1]).
pub fn from_points(points: &[Vector3<f64>], rgb: &[[f64; 3]], sh_degree: usize) -> Gaussians {
    assert_eq!(points.len(), rgb.len(), "one colour per point");
    let d2 = knn3_mean_sq(points);
    let mut g = Gaussians::empty(sh_degree);
    for (i, p) in points.iter().enumerate() {
        g.means.extend_from_slice(p.as_slice());
        g.log_scales.extend_from_slice(&[d2[i].sqrt().ln(); 3]);
        g.quats.extend_from_slice(&[1.0, 0.0, 0.0, 0.0]);
        g.opacities.push(logit(INIT_OPACITY));
        g.sh_dc.extend(rgb[i].map(|c| (c - 0.5) / C0));
        g.sh_rest.extend_from_slice(&[0.0; SH_REST]);
    }
    g
}

/// From SfM points (their colours).
pub fn from_sparse(sp: &nevstereo_io::SparsePoints, sh_degree: usize) -> Gaussians {
    let pts: Vec<Vector3<f64>> = sp.points.iter().map(|p| p.xyz).collect();
    let rgb: Vec<[f64; 3]> = sp.points.iter().map(|p| p.rgb.map(|c| c as f64 / 255.0)).collect();
    from_points(&pts, &rgb, sh_degree)
}

/// `n` points uniformly random in the box `[lo, hi]` with random colours (gsplat's random initialisation).
pub fn random(n: usize, lo: Vector3<f64>, hi: Vector3<f64>, sh_degree: usize, seed: u64) -> Gaussians {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pts: Vec<Vector3<f64>> = (0..n)
        .map(|_| Vector3::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y), rng.random_range(lo.z..hi.z)))
        .collect();
    let rgb: Vec<[f64; 3]> = (0..n).map(|_| [0, 1, 2].map(|_| rng.random_range(0.0..1.0))).collect();
    from_points(&pts, &rgb, sh_degree)
}
