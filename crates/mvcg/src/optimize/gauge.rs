//! The gauge of the optimisation: one view fixed per connected component, the scale gauge on the mean depth
//! scale (a rank-one term of the normal equations, solved by the sparse solver through Sherman-Morrison), and the
//! weak pose prior towards the initial poses.

use super::Problem;
use super::hessian::BlockHessian;
use crate::MvcgError;
use crate::config::MvcgConfig;
use crate::correction::DepthCorrection;
use nalgebra::{DVector, Matrix6, Vector6};
use nevstereo_geom::Pose;

/// One gauge per connected component of the (undirected) neighbour graph of the refinable views:
/// `preferred` when given, else the view with the most neighbour links (lowest index on ties).
pub(super) fn choose_gauges(
    nbrs: &[Vec<usize>],
    refinable: &[bool],
    preferred: Option<usize>,
) -> Result<Vec<bool>, MvcgError> {
    let v = nbrs.len();
    if let Some(p) = preferred
        && (p >= v || !refinable[p])
    {
        return Err(MvcgError::Config(format!("gauge_view {p} is not a refinable view (of {v})")));
    }
    let mut parent: Vec<usize> = (0..v).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    let mut degree = vec![0usize; v];
    for i in 0..v {
        for &j in &nbrs[i] {
            if refinable[i] && refinable[j] {
                degree[i] += 1;
                degree[j] += 1;
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                if a != b {
                    parent[a.max(b)] = a.min(b);
                }
            }
        }
    }
    let mut best: Vec<Option<usize>> = vec![None; v];
    for i in 0..v {
        if !refinable[i] {
            continue;
        }
        let r = find(&mut parent, i);
        let better = match best[r] {
            None => true,
            Some(b) => {
                if Some(i) == preferred {
                    true
                } else if Some(b) == preferred {
                    false
                } else {
                    degree[i] > degree[b]
                }
            }
        };
        if better {
            best[r] = Some(i);
        }
    }
    let mut gauge = vec![false; v];
    let comps = best.iter().flatten().count();
    if comps > 1 {
        tracing::warn!("the neighbour graph has {comps} connected components; one gauge view fixed in each");
    }
    for b in best.into_iter().flatten() {
        gauge[b] = true;
    }
    Ok(gauge)
}

/// The scale gauge `scale_gauge * (mean_i (a_i - 1))^2` over the refinable views: depth-only BA cannot see a
/// common scale of all depths and camera baselines, so its mean is held at 1 (each view's own scale stays free).
pub(super) fn scale_gauge(prob: &Problem, corr: &[DepthCorrection]) -> f64 {
    if prob.cfg.scale_gauge == 0.0 {
        return 0.0;
    }
    let refin: Vec<usize> = (0..corr.len()).filter(|&i| prob.refinable[i]).collect();
    let m = refin.iter().map(|&i| corr[i].a - 1.0).sum::<f64>() / refin.len().max(1) as f64;
    prob.cfg.scale_gauge * m * m
}

/// The scale gauge's Gauss-Newton term: its gradient is added to `g`; its Hessian `c u u^T` (`u` the indicator of
/// the refinable views' `a` entries) is returned as `(c, indices of u)` for the solver (a dense block over all views
/// if it were added to the block-sparse Hessian).
pub(super) fn add_scale_gauge(
    prob: &Problem,
    corr: &[DepthCorrection],
    g: &mut DVector<f64>,
) -> Option<(f64, Vec<usize>)> {
    let (cfg, v, bsz) = (prob.cfg, corr.len(), prob.bsz);
    if cfg.scale_gauge <= 0.0 {
        return None;
    }
    let refin: Vec<usize> = (0..v).filter(|&i| prob.refinable[i]).collect();
    let nr = refin.len().max(1) as f64;
    let m = refin.iter().map(|&i| corr[i].a - 1.0).sum::<f64>() / nr;
    for &i in &refin {
        g[i * bsz + 6] += 2.0 * cfg.scale_gauge * m / nr;
    }
    Some((2.0 * cfg.scale_gauge / (nr * nr), refin.iter().map(|&i| i * bsz + 6).collect()))
}

/// `(loss, weight)` of the weak prior `weight * sum |r_i|^2` (`weight = pose_prior / V`, `r_i` from
/// [`prior_residual`]) that keeps the directions the data do not determine near the initial poses.
pub(super) fn pose_prior(poses: &[Pose], init: &[Pose], scale: f64, cfg: &MvcgConfig) -> (f64, f64) {
    let w = cfg.pose_prior / poses.len().max(1) as f64;
    if w == 0.0 {
        return (0.0, 0.0);
    }
    (
        w * poses
            .iter()
            .zip(init)
            .map(|(p, q)| prior_residual(p, q, scale, cfg.pose_prior_centre_factor).norm_squared())
            .sum::<f64>(),
        w,
    )
}

/// Adds the pose prior's gradient and Gauss-Newton Hessian (weight `prior_w` from [`pose_prior`]) to `(h, g)`.
pub(super) fn add_pose_prior(
    prob: &Problem,
    poses: &[Pose],
    init_poses: &[Pose],
    prior_w: f64,
    h: &mut BlockHessian,
    g: &mut DVector<f64>,
) {
    let (cfg, bsz) = (prob.cfg, prob.bsz);
    for i in 0..poses.len() {
        let r = prior_residual(&poses[i], &init_poses[i], prob.scale, cfg.pose_prior_centre_factor);
        let j = prior_jacobian(&poses[i], prob.scale, cfg.pose_prior_centre_factor);
        let (jr, jj) = (j.transpose() * r, j.transpose() * j);
        for a in 0..6 {
            g[i * bsz + a] += 2.0 * prior_w * jr[a];
            for b in 0..6 {
                h.add_diag(i, a, b, 2.0 * prior_w * jj[(a, b)]);
            }
        }
    }
}

/// The pose prior's residual `(sqrt(f) (c - c0) / scale, log(R R0^T))`: the camera centre's offset relative to the
/// scene scale (median depth), weighted by the centre factor `f`, and the rotation offset in radians. Not
/// `log(T T0^-1)`: its translation part of a camera turned about its own centre is `-phi x c`, so that a prior on it
/// prefers turning the camera about the world origin, which moves the centre (by 0.5 phi at a distance of 0.5 from
/// the origin).
fn prior_residual(p: &Pose, q: &Pose, scale: f64, f: f64) -> Vector6<f64> {
    let dc = (p.t - q.t) * (f.sqrt() / scale);
    let dr = nevstereo_geom::so3::log(&(p.r * q.r.transpose()));
    Vector6::new(dc.x, dc.y, dc.z, dr.x, dr.y, dr.z)
}

/// Jacobian of [`prior_residual`] with respect to the left increment `exp(xi) * p` at `xi = 0` (rotation part
/// to first order in the offset): `dc = rho + phi x c`, `dR = phi`.
fn prior_jacobian(p: &Pose, scale: f64, f: f64) -> Matrix6<f64> {
    let mut j = Matrix6::zeros();
    let scale = scale / f.sqrt();
    let hc = nevstereo_geom::so3::hat(&p.t);
    for a in 0..3 {
        j[(a, a)] = 1.0 / scale;
        j[(3 + a, 3 + a)] = 1.0;
        for b in 0..3 {
            j[(a, 3 + b)] = -hc[(a, b)] / scale;
        }
    }
    j
}

#[cfg(test)]
mod tests {
    use super::*;
    use nevstereo_geom::Vector3;

    #[test]
    fn prior_jacobian_matches_finite_differences() {
        let p = Pose::exp(&Vector6::new(0.3, -0.2, 0.5, 0.1, 0.4, -0.2));
        let q = p.retract(&Vector6::new(0.01, -0.02, 0.005, 0.003, -0.004, 0.002));
        let (scale, h, f) = (0.7, 1e-6, 4.0);
        let j = prior_jacobian(&p, scale, f);
        for k in 0..6 {
            let e = Vector6::ith(k, h);
            let fd = (prior_residual(&p.retract(&e), &q, scale, f) - prior_residual(&p.retract(&(-e)), &q, scale, f))
                / (2.0 * h);
            // the rotation part is exact to first order in the (small) offset from q
            let err = (fd - j.column(k)).norm();
            assert!(err < 0.02 * (1.0 + fd.norm()), "column {k}: fd {fd:?} vs {:?}", j.column(k));
        }
        // a camera turned about its own centre: no translation residual
        let turn = Pose { r: nevstereo_geom::so3::exp(&Vector3::new(0.0, 0.01, 0.0)) * p.r, t: p.t };
        assert!(prior_residual(&turn, &p, scale, f).fixed_rows::<3>(0).norm() < 1e-15);
    }
}
