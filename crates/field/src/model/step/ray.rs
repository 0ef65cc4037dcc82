//! The backward of a rendered batch to its rays' origins and directions over the [`Backend`] seam (as
//! [`crate::model::Workspace::backward_rays`] on the CPU): after [`super::forward`] with [`super::Pass::Eval`],
//! the NeRF level's compositing, colour head and density MLP backward on the backend, the encoding's backward to
//! the points and per-level weights (`encode_backward_points`), then on the host the direction encoding's and
//! the multisample geometry's backward (`interval_points_backward`), with the sample intervals held fixed as in
//! training. The parameters' gradients the MLP kernels also accumulate are not used.

use super::*;
use crate::model::backward::interval_points_backward;

/// The gradient of `sum_r g_rgb[r] . rgb[r]` with respect to each ray's origin and direction (normalised units),
/// after [`super::forward`] of `rays` with [`super::Pass::Eval`] on the same workspace.
pub fn ray_backward<B: Backend>(
    b: &B,
    model: &Model,
    st: &mut DeviceState<B>,
    ws: &mut StepWorkspace<B>,
    rays: &Rays,
    g_rgb: &[[f32; 3]],
) -> Result<Vec<([f64; 3], [f64; 3])>, B::Error> {
    let nr = ws.rays;
    assert!(rays.len() == nr && g_rgb.len() == nr, "{} rays, {} gradients, a batch of {nr}", rays.len(), g_rgb.len());
    let cfg = &model.cfg;
    let (kn, group) = (model.num_levels() - 1, model.group());
    let nerf = ws.lv.last_mut().expect("levels");
    let nk = nerf.n;
    let flat: Vec<f32> = g_rgb.iter().flatten().copied().collect();
    b.write(&mut ws.g_rgb, &flat)?;
    // the per-ray background folded into the weight gradient (d rgb / d w_i = c_i - bg), as the training backward
    let mut gw = vec![0.0f32; nr * nk];
    for ray in 0..nr {
        let gb: f32 = (0..3).map(|c| g_rgb[ray][c] * ws.bg[ray][c]).sum();
        gw[ray * nk..(ray + 1) * nk].iter_mut().for_each(|v| *v = -gb);
    }
    b.write(&mut nerf.g_w, &gw)?;
    // the colour head's whole input gradient: the bottleneck and the direction encoding
    let (rows, bn, cin) = (nr * nk, cfg.bottleneck, model.cmlp.in_dim());
    let mut full = b.zeros::<f32>("g_xc (rays)", rows * cin)?;
    let g_xc = nerf_head_backward(b, model, st, ws, Some(&mut full))?;
    let nerf = ws.lv.last_mut().expect("levels");
    // the density MLP to the features, then the encoding to the points and weights
    let (grid, dm) = (&model.grids[kn], &model.dmlps[kn]);
    let d = &mut st.tensors[kn + 1 + kn];
    b.mlp_backward(
        dm,
        &d.p,
        &nerf.feat,
        rows,
        &nerf.acts,
        &nerf.gout,
        &mut d.g,
        Some((&mut nerf.gfeat, grid.out_dim())),
        &mut ws.scratch,
    )?;
    let (nl, nf) = (grid.num_levels(), grid.features);
    let glm = transpose(&b.read(&nerf.gfeat)?, rows, nl, nf, true);
    b.write(&mut nerf.gfeat_lm, &glm)?;
    let mut gpts = b.zeros::<[f32; 3]>("point gradient (rays)", rows * group)?;
    let mut gaw = b.zeros::<f32>("weight gradient (rays)", rows * group * nl)?;
    let table = &st.tensors[kn].p;
    b.encode_backward_points(grid, table, &nerf.pts, group, Some(&nerf.aw), &nerf.gfeat_lm, &mut gpts, Some(&mut gaw))?;
    let (gpts, gaw, t) = (b.read(&gpts)?, b.read(&gaw)?, b.read(&nerf.t)?);
    let res: Vec<f32> = grid.levels.iter().map(|l| l.res as f32).collect();
    let per_ray = |ray: usize| {
        let (o, dir) = (rays.o[ray].map(|v| v as f64), rays.d[ray].map(|v| v as f64));
        let (mut go, mut gd) = ([0.0f64; 3], [0.0f64; 3]);
        let mut genc = vec![0.0f32; model.direnc];
        for j in 0..nk {
            let i = ray * nk + j;
            for (a, v) in genc.iter_mut().zip(&g_xc[i * cin + bn..(i + 1) * cin]) {
                *a += *v;
            }
        }
        let gdir = dir_encode_backward(rays.d[ray], cfg.dir_freqs, &genc);
        for a in 0..3 {
            gd[a] += gdir[a] as f64;
        }
        for i in 0..nk {
            let (t0, t1) = (t[ray * (nk + 1) + i] as f64, t[ray * (nk + 1) + i + 1] as f64);
            // the evaluation's patterns, as the forward drew them
            let (rot, rev) = eval_pattern(i);
            let base = (ray * nk + i) * group;
            let (gp, ga) = (&gpts[base..base + group], &gaw[base * nl..(base + group) * nl]);
            let rad = rays.radius[ray] as f64;
            interval_points_backward(o, dir, rad, t0, t1, rot, rev, group, &res, gp, ga, &mut go, &mut gd);
        }
        (go, gd)
    };
    Ok((0..nr).into_par_iter().map(per_ray).collect())
}
