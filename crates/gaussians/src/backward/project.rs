//! Backward of the projection: conic -> 2D covariance -> EWA Jacobian and camera-space covariance -> 3D
//! covariance; pixel mean and depth -> camera point -> world mean; colour -> SH coefficients and view
//! direction -> world mean; opacity -> logit.

use super::covariance::{covariance3d_backward, sigmoid_backward};
use super::raster::SplatGrad;
use crate::model::{Gaussians, SH_COEFFS, SH_REST};
use crate::project::{Splat, View, covariance2d, jacobian_limits};
use crate::sh;
use nalgebra::{Matrix2, Matrix2x3, Vector3};
use rayon::prelude::*;

/// Per-Gaussian parameter gradients of one Gaussian.
struct One {
    mean: [f64; 3],
    log_scale: [f64; 3],
    quat: [f64; 4],
    opacity: f64,
    sh: [[f64; 3]; SH_COEFFS],
}

/// dL/dSigma_2d (symmetric) from dL/d conic (a, b, c) of conic = Sigma_2d^-1.
pub fn conic_backward(conic: [f64; 3], g: [f64; 3]) -> Matrix2<f64> {
    let k = Matrix2::new(conic[0], conic[1], conic[1], conic[2]);
    let gk = Matrix2::new(g[0], 0.5 * g[1], 0.5 * g[1], g[2]);
    -(k * gk * k)
}

/// The gradients of one Gaussian's view-dependent quantities, before they reach its parameters: the camera
/// point `p = W (m - t)`, the world-space 3D covariance (through `Sigma_cam = W Sigma W^T`), the camera-to-mean
/// vector `v = m - t` (through the SH view direction) and the SH coefficients. Both the parameter backward
/// ([`project_backward`]) and the pose backward ([`crate::pose`]) continue from here.
pub(crate) struct ViewGrads {
    pub gp: Vector3<f64>,
    pub g_sigma: nalgebra::Matrix3<f64>,
    pub g_v: Vector3<f64>,
    pub gsh: [[f64; 3]; SH_COEFFS],
}

pub(crate) fn view_grads(g: &Gaussians, i: usize, view: &View, s: &Splat, sg: &SplatGrad) -> ViewGrads {
    let cam = &view.cam;
    let w = view.w();
    let (_, p, j) = covariance2d(g, i, view).expect("a visible Gaussian is in the near/far range");
    // conic -> Sigma_2d -> (J, Sigma_cam)
    let g2 = conic_backward(s.conic, sg.conic);
    let (sigma, _) = crate::project::covariance3d(g, i);
    let sc = w * sigma * w.transpose();
    let g_sc = j.transpose() * g2 * j;
    let g_j: Matrix2x3<f64> = 2.0 * g2 * j * sc;
    let g_sigma = w.transpose() * g_sc * w;
    // camera point: pixel mean, depth, Jacobian
    let lim = jacobian_limits(cam);
    let iz = 1.0 / p.z;
    let iz2 = iz * iz;
    let mut gp = Vector3::new(
        sg.mean[0] * cam.fx * iz,
        sg.mean[1] * cam.fy * iz,
        -sg.mean[0] * cam.fx * p.x * iz2 - sg.mean[1] * cam.fy * p.y * iz2 + sg.depth,
    );
    let rxu = p.x / p.z;
    let ryu = p.y / p.z;
    let rx = rxu.clamp(lim[0], lim[1]);
    let ry = ryu.clamp(lim[2], lim[3]);
    gp.z += -g_j[(0, 0)] * cam.fx * iz2 - g_j[(1, 1)] * cam.fy * iz2
        + g_j[(0, 2)] * cam.fx * rx * iz2
        + g_j[(1, 2)] * cam.fy * ry * iz2;
    if rxu > lim[0] && rxu < lim[1] {
        // d rx / dx = 1/z, d rx / dz = -x/z^2
        gp.x += g_j[(0, 2)] * (-cam.fx * iz) * iz;
        gp.z += g_j[(0, 2)] * (-cam.fx * iz) * (-p.x * iz2);
    }
    if ryu > lim[2] && ryu < lim[3] {
        gp.y += g_j[(1, 2)] * (-cam.fy * iz) * iz;
        gp.z += g_j[(1, 2)] * (-cam.fy * iz) * (-p.y * iz2);
    }
    // colour -> SH and view direction
    let mut gsh = [[0.0; 3]; SH_COEFFS];
    let (dir, len) = sh::normalize((g.mean(i) - view.pose.t).into());
    let gdir = sh::eval_backward(g.sh_degree, &g.sh(i), dir, sg.color, &mut gsh);
    let g_v = Vector3::from(sh::normalize_backward(dir, len, gdir));
    ViewGrads { gp, g_sigma, g_v, gsh }
}

fn one(g: &Gaussians, i: usize, view: &View, s: &Splat, sg: &SplatGrad) -> One {
    let vg = view_grads(g, i, view, s, sg);
    let q = g.quat(i);
    let ls = [g.log_scales[3 * i], g.log_scales[3 * i + 1], g.log_scales[3 * i + 2]];
    let (gls, gq) = covariance3d_backward(ls, q, &vg.g_sigma);
    let mut gmean = view.w().transpose() * vg.gp;
    gmean += vg.g_v;
    One {
        mean: gmean.into(),
        log_scale: gls,
        quat: gq,
        opacity: sigmoid_backward(g.opacities[i], sg.opacity),
        sh: vg.gsh,
    }
}

/// Adds the parameter gradients of every visible Gaussian to `grad` (same shape as `g`).
pub fn project_backward(g: &Gaussians, view: &View, splats: &[Splat], sgrads: &[SplatGrad], grad: &mut Gaussians) {
    let ones: Vec<Option<One>> = (0..g.len())
        .into_par_iter()
        .map(|i| if splats[i].radius > 0 { Some(one(g, i, view, &splats[i], &sgrads[i])) } else { None })
        .collect();
    for (i, o) in ones.into_iter().enumerate() {
        let Some(o) = o else { continue };
        for a in 0..3 {
            grad.means[3 * i + a] += o.mean[a];
            grad.log_scales[3 * i + a] += o.log_scale[a];
            grad.sh_dc[3 * i + a] += o.sh[0][a];
        }
        for a in 0..4 {
            grad.quats[4 * i + a] += o.quat[a];
        }
        grad.opacities[i] += o.opacity;
        for k in 1..SH_COEFFS {
            for c in 0..3 {
                grad.sh_rest[i * SH_REST + (k - 1) * 3 + c] += o.sh[k][c];
            }
        }
    }
}
