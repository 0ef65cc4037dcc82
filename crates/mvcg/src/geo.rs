//! The residuals of the joint optimisation and their analytic Jacobians (forward and backward side by side).
//!
//! Parameters of a view (block of [`block_size`] values): the left pose increment `xi = (rho, phi)` of
//! [`nevstereo_geom::Pose::retract`] (6), then the depth correction `a, b, grid...` of [`DepthCorrection`].
//!
//! The geometric residual of a correspondence (pixel p of view i, its projection q into neighbour j) is the
//! point-to-plane distance relative to depth (dense bundle adjustment on depth maps):
//! `r = n_j . (X_i - Y_j) / z0`, with `X_i = T_i (K_i^-1 p) D'_i(p)`, `Y_j = T_j (K_j^-1 q) D'_j(q)`,
//! `n_j = R_j n_cam` the surface normal of view j at q and `z0` the depth of `Y_j` when the correspondence
//! was made. q, the raw depths and the normal are held fixed within a step (ICP-style), so the Jacobian is exact.
//!
//! The vote residual of a kept pixel is the relative change of its depth: `r_v = (D'_i(p) - D_i(p)) / D_i(p)`.

use crate::correction::{DepthCorrection, GridWeights};
use nevstereo_geom::{Pinhole, Pose, Vector3};

/// Parameters per view: 6 pose + 2 affine + grid values.
pub fn block_size(grid_len: usize) -> usize {
    8 + grid_len
}

/// One geometric correspondence, fixed within a step.
#[derive(Clone, Debug)]
pub struct GeoCorr {
    /// The neighbour.
    pub j: usize,
    /// Slot of `j` in the neighbour list of the source view.
    pub slot: usize,
    /// Continuous pixel in the source view.
    pub p: (f64, f64),
    /// Raw (uncorrected) depth of the source pixel.
    pub d_i: f64,
    /// Grid weights at p.
    pub w_i: GridWeights,
    /// Continuous pixel in the neighbour.
    pub q: (f64, f64),
    /// Raw depth of the neighbour at q.
    pub d_j: f64,
    /// Grid weights at q.
    pub w_j: GridWeights,
    /// Surface normal of the neighbour at q, in its camera frame.
    pub n_cam: Vector3<f64>,
    /// Normalising depth.
    pub z0: f64,
}

/// A sparse Jacobian row over the 2B local parameters of an edge (source block first, then neighbour block).
#[derive(Clone, Copy, Debug)]
pub struct SparseRow {
    /// Local parameter indices.
    pub idx: [usize; 24],
    /// Values.
    pub val: [f64; 24],
    /// Number of entries used.
    pub len: usize,
}

impl SparseRow {
    fn new() -> Self {
        Self { idx: [0; 24], val: [0.0; 24], len: 0 }
    }
    #[inline]
    fn push(&mut self, i: usize, v: f64) {
        self.idx[self.len] = i;
        self.val[self.len] = v;
        self.len += 1;
    }
}

/// The state a residual needs of one view.
#[derive(Clone, Copy, Debug)]
pub struct ViewState<'a> {
    /// Intrinsics.
    pub cam: &'a Pinhole,
    /// Camera-to-world pose.
    pub pose: &'a Pose,
    /// Depth correction.
    pub corr: &'a DepthCorrection,
}

/// Geometric residual (forward only).
pub fn geo_residual(vi: &ViewState, vj: &ViewState, c: &GeoCorr) -> f64 {
    let ri = vi.cam.unproject(c.p.0, c.p.1, 1.0);
    let di = vi.corr.scale_at(&c.w_i) * c.d_i + vi.corr.b;
    let x = vi.pose.r * (ri * di) + vi.pose.t;
    let rj = vj.cam.unproject(c.q.0, c.q.1, 1.0);
    let dj = vj.corr.scale_at(&c.w_j) * c.d_j + vj.corr.b;
    let y = vj.pose.r * (rj * dj) + vj.pose.t;
    let n = vj.pose.r * c.n_cam;
    n.dot(&(x - y)) / c.z0
}

/// Geometric residual and its Jacobian with respect to the local edge parameters (at zero pose increments).
pub fn geo_linearise(vi: &ViewState, vj: &ViewState, c: &GeoCorr) -> (f64, SparseRow) {
    let bsz = block_size(vi.corr.grid.len());
    let ri = vi.cam.unproject(c.p.0, c.p.1, 1.0);
    let di = vi.corr.scale_at(&c.w_i) * c.d_i + vi.corr.b;
    let rw_i = vi.pose.r * ri;
    let x = rw_i * di + vi.pose.t;
    let rj = vj.cam.unproject(c.q.0, c.q.1, 1.0);
    let dj = vj.corr.scale_at(&c.w_j) * c.d_j + vj.corr.b;
    let rw_j = vj.pose.r * rj;
    let y = rw_j * dj + vj.pose.t;
    let n = vj.pose.r * c.n_cam;
    let iz = 1.0 / c.z0;
    let r = n.dot(&(x - y)) * iz;
    let mut row = SparseRow::new();
    let nx = n.cross(&x) * iz;
    let nz = n * iz;
    // source pose: d r / d rho_i = n / z, d r / d phi_i = (X x n) / z
    for k in 0..3 {
        row.push(k, nz[k]);
    }
    for k in 0..3 {
        row.push(3 + k, -nx[k]);
    }
    let si = n.dot(&rw_i) * iz;
    row.push(6, si * c.d_i);
    row.push(7, si);
    if !vi.corr.grid.is_empty() {
        for &(k, w) in &c.w_i {
            row.push(8 + k, si * c.d_i * w);
        }
    }
    // neighbour pose: d r / d rho_j = -n / z, d r / d phi_j = (n x X) / z
    for k in 0..3 {
        row.push(bsz + k, -nz[k]);
    }
    for k in 0..3 {
        row.push(bsz + 3 + k, nx[k]);
    }
    let sj = -n.dot(&rw_j) * iz;
    row.push(bsz + 6, sj * c.d_j);
    row.push(bsz + 7, sj);
    if !vj.corr.grid.is_empty() {
        for &(k, w) in &c.w_j {
            row.push(bsz + 8 + k, sj * c.d_j * w);
        }
    }
    (r, row)
}

/// One vote sample: a kept pixel of the source view and its confidence.
#[derive(Clone, Debug)]
pub struct VoteSample {
    /// Raw depth.
    pub d: f64,
    /// Grid weights at the pixel.
    pub w: GridWeights,
    /// Confidence `votes / N`.
    pub conf: f64,
}

/// Vote residual (relative depth change) and its Jacobian over the view's depth parameters
/// (local indices within the view block: 6 = a, 7 = b, 8.. = grid).
pub fn vote_linearise(corr: &DepthCorrection, s: &VoteSample) -> (f64, SparseRow) {
    let d2 = corr.scale_at(&s.w) * s.d + corr.b;
    let r = (d2 - s.d) / s.d;
    let mut row = SparseRow::new();
    row.push(6, 1.0);
    row.push(7, 1.0 / s.d);
    if !corr.grid.is_empty() {
        for &(k, w) in &s.w {
            row.push(8 + k, w);
        }
    }
    (r, row)
}

/// Huber loss `rho(r)` and IRLS weight `psi(r) / r`.
#[inline]
pub fn huber(r: f64, delta: f64) -> (f64, f64) {
    let a = r.abs();
    if a <= delta { (0.5 * r * r, 1.0) } else { (delta * (a - 0.5 * delta), delta / a) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector6;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn rand_pose(rng: &mut ChaCha8Rng) -> Pose {
        let xi = Vector6::from_fn(|_, _| rng.random_range(-0.5..0.5));
        Pose::exp(&xi)
    }

    fn rand_corr(rng: &mut ChaCha8Rng) -> DepthCorrection {
        let mut c = DepthCorrection::identity(4, 3);
        c.a = 1.0 + rng.random_range(-0.1..0.1);
        c.b = rng.random_range(-0.1..0.1);
        c.grid.iter_mut().for_each(|g| *g = rng.random_range(-0.05..0.05));
        c
    }

    /// Finite-difference check of the analytic Jacobians of the geometric and vote residuals (f64).
    #[test]
    fn geo_and_vote_jacobians_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let cam_i = Pinhole::new(100.0, 95.0, 40.0, 30.0, 80, 60);
        let cam_j = Pinhole::new(90.0, 90.0, 41.0, 29.0, 80, 60);
        for _ in 0..20 {
            let (pi, pj) = (rand_pose(&mut rng), rand_pose(&mut rng));
            let (ci, cj) = (rand_corr(&mut rng), rand_corr(&mut rng));
            let c = GeoCorr {
                j: 1,
                slot: 0,
                p: (rng.random_range(0.0..80.0), rng.random_range(0.0..60.0)),
                d_i: rng.random_range(1.0..4.0),
                w_i: ci.weights(rng.random_range(0.0..80.0), rng.random_range(0.0..60.0), 80, 60),
                q: (rng.random_range(0.0..80.0), rng.random_range(0.0..60.0)),
                d_j: rng.random_range(1.0..4.0),
                w_j: cj.weights(rng.random_range(0.0..80.0), rng.random_range(0.0..60.0), 80, 60),
                n_cam: Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), -1.0).normalize(),
                z0: rng.random_range(1.0..4.0),
            };
            let bsz = block_size(12);
            let f = |delta: &[f64]| {
                let (mut pi2, mut pj2, mut ci2, mut cj2) = (pi, pj, ci.clone(), cj.clone());
                pi2 = pi2.retract(&Vector6::from_column_slice(&delta[0..6]));
                ci2.add(&delta[6..bsz]);
                pj2 = pj2.retract(&Vector6::from_column_slice(&delta[bsz..bsz + 6]));
                cj2.add(&delta[bsz + 6..2 * bsz]);
                geo_residual(
                    &ViewState { cam: &cam_i, pose: &pi2, corr: &ci2 },
                    &ViewState { cam: &cam_j, pose: &pj2, corr: &cj2 },
                    &c,
                )
            };
            let (r, row) = geo_linearise(
                &ViewState { cam: &cam_i, pose: &pi, corr: &ci },
                &ViewState { cam: &cam_j, pose: &pj, corr: &cj },
                &c,
            );
            let zero = vec![0.0; 2 * bsz];
            assert!((r - f(&zero)).abs() < 1e-12);
            let mut dense = vec![0.0; 2 * bsz];
            for k in 0..row.len {
                dense[row.idx[k]] += row.val[k];
            }
            let h = 1e-6;
            for k in 0..2 * bsz {
                let mut a = zero.clone();
                a[k] = h;
                let mut b = zero.clone();
                b[k] = -h;
                let fd = (f(&a) - f(&b)) / (2.0 * h);
                assert!((fd - dense[k]).abs() < 1e-6 * (1.0 + fd.abs()), "param {k}: fd {fd} analytic {}", dense[k]);
            }
            // vote residual
            let s = VoteSample { d: c.d_i, w: c.w_i, conf: 0.5 };
            let (rv, rowv) = vote_linearise(&ci, &s);
            let fv = |delta: &[f64]| {
                let mut c2 = ci.clone();
                c2.add(delta);
                vote_linearise(&c2, &s).0
            };
            assert!((rv - fv(&vec![0.0; bsz - 6])).abs() < 1e-14);
            let mut dv = vec![0.0; bsz];
            for k in 0..rowv.len {
                dv[rowv.idx[k]] += rowv.val[k];
            }
            for k in 6..bsz {
                let mut a = vec![0.0; bsz - 6];
                a[k - 6] = h;
                let mut b = vec![0.0; bsz - 6];
                b[k - 6] = -h;
                let fd = (fv(&a) - fv(&b)) / (2.0 * h);
                assert!((fd - dv[k]).abs() < 1e-7, "vote param {k}");
            }
        }
    }

    #[test]
    fn huber_is_continuous() {
        let (a, _) = huber(0.01, 0.01);
        let (b, w) = huber(0.0100001, 0.01);
        assert!((a - b).abs() < 1e-8 && w < 1.0);
    }
}
