//! The backward passes of [`Workspace`]: training (losses, MLPs, grids) and to the ray origins and directions
//! (for pose gradients).

use super::*;

impl Workspace {
    /// Training backward after [`Workspace::forward`]: losses against `target`, gradients of every parameter
    /// added into `grad` (zeroed by the caller or by Adam). Returns the batch-mean loss terms.
    pub fn backward(&mut self, model: &Model, params: &[f32], target: &[[f32; 3]], grad: &mut [f32]) -> StepLosses {
        let n_rays = self.n_rays;
        assert_eq!(target.len(), n_rays);
        let padded = n_rays.div_ceil(RAYS_PER_CHUNK) * RAYS_PER_CHUNK;
        let nchunks = padded / RAYS_PER_CHUNK;
        let cfg = &model.cfg;
        let kn = model.num_levels() - 1;
        let b = n_rays as f32;
        let eps = cfg.charbonnier_eps as f32;
        let group = model.group();
        let lvs = &self.lv;
        let bgs = &self.bg;
        let cp = model.cmlp_params(params);
        let mlp_start = model.mlp_start();
        self.chunks[..nchunks].par_iter_mut().enumerate().for_each(|(ci, ch)| {
            ch.grad_mlp.iter_mut().for_each(|v| *v = 0.0);
            ch.losses = [0.0; 4];
            let nk = lvs[kn].n;
            let rows_k = RAYS_PER_CHUNK * nk;
            // per-ray losses and the compositing backward of every level
            for r in 0..RAYS_PER_CHUNK {
                let ray = ci * RAYS_PER_CHUNK + r;
                let valid = ray < n_rays;
                let sk = &lvs[kn].s[ray * (nk + 1)..(ray + 1) * (nk + 1)];
                let wk = &lvs[kn].w[ray * nk..(ray + 1) * nk];
                let mut g_rgb = [0.0f32; 3];
                {
                    let lc = &mut ch.lv[kn];
                    lc.g_w.iter_mut().for_each(|v| *v = 0.0);
                    if valid {
                        let out = self_rgb(&ch.rgb[r * nk * 3..(r + 1) * nk * 3], wk, bgs[ray]);
                        let l = charbonnier(out, target[ray], eps, 1.0 / (3.0 * b), &mut g_rgb);
                        ch.losses[0] += l as f64 / 3.0;
                        for c in 0..3 {
                            let e = (out[c] - target[ray][c]) as f64;
                            ch.losses[1] += e * e / 3.0;
                        }
                        let dl = distortion(sk, wk, cfg.distortion_weight as f32 / b, &mut lc.g_w);
                        ch.losses[2] += dl as f64;
                    }
                }
                for k in 0..kn {
                    let n = lvs[k].n;
                    let lc = &mut ch.lv[k];
                    lc.g_w.iter_mut().for_each(|v| *v = 0.0);
                    if valid {
                        let l = interlevel(
                            sk,
                            wk,
                            &lvs[k].s[ray * (n + 1)..(ray + 1) * (n + 1)],
                            &lvs[k].w[ray * n..(ray + 1) * n],
                            cfg.interlevel_blurs[k] as f32,
                            f32::EPSILON,
                            cfg.interlevel_weight as f32 / (b * n as f32),
                            &mut lc.g_w,
                            &mut ch.tmp,
                        );
                        ch.losses[3] += l as f64 / n as f64;
                    }
                    let t = &lvs[k].t[ray * (n + 1)..(ray + 1) * (n + 1)];
                    composite_backward(
                        t,
                        &lc.sigma[r * n..(r + 1) * n],
                        None,
                        [0.0; 3],
                        &lvs[k].w[ray * n..(ray + 1) * n],
                        [0.0; 3],
                        Some(&lc.g_w),
                        &mut lc.g_sigma,
                        None,
                    );
                    let dout = model.dmlps[k].out_dim();
                    for j in 0..n {
                        let i = r * n + j;
                        lc.gout_d[i * dout] = lc.g_sigma[j] * lc.sigma[i] * (lc.sigma[i] < 1.0e13) as u8 as f32;
                    }
                }
                let lc = &mut ch.lv[kn];
                let t = &lvs[kn].t[ray * (nk + 1)..(ray + 1) * (nk + 1)];
                composite_backward(
                    t,
                    &lc.sigma[r * nk..(r + 1) * nk],
                    Some(&ch.rgb[r * nk * 3..(r + 1) * nk * 3]),
                    bgs[ray],
                    wk,
                    g_rgb,
                    Some(&lc.g_w),
                    &mut lc.g_sigma,
                    Some(&mut ch.g_c[r * nk * 3..(r + 1) * nk * 3]),
                );
                let dout = model.dmlps[kn].out_dim();
                for j in 0..nk {
                    let i = r * nk + j;
                    lc.gout_d[i * dout] = lc.g_sigma[j] * lc.sigma[i] * (lc.sigma[i] < 1.0e13) as u8 as f32;
                }
            }
            // colour head
            for ((g, gc), c) in ch.g_out_c.iter_mut().zip(&ch.g_c).zip(&ch.rgb) {
                *g = gc * c * (1.0 - c);
            }
            let bn = cfg.bottleneck;
            let (gdm, gcm) = ch.grad_mlp.split_at_mut(model.cmlp_off - mlp_start);
            mlp_backward(
                &model.cmlp,
                cp,
                &ch.xc,
                rows_k,
                &ch.acts_c,
                &ch.g_out_c,
                gcm,
                Some((&mut ch.g_xc, bn)),
                &mut ch.scratch,
            );
            {
                let lc = &mut ch.lv[kn];
                let dout = model.dmlps[kn].out_dim();
                for i in 0..rows_k {
                    lc.gout_d[i * dout + 1..(i + 1) * dout].copy_from_slice(&ch.g_xc[i * bn..(i + 1) * bn]);
                }
            }
            // density MLPs, then the features back into the level-major chunk blocks
            for k in 0..=kn {
                let n = lvs[k].n;
                let rows = RAYS_PER_CHUNK * n;
                let grid = &model.grids[k];
                let lf = grid.out_dim();
                let lc = &mut ch.lv[k];
                let off = model.dmlp_off[k] - mlp_start;
                let dm = &model.dmlps[k];
                mlp_backward(
                    dm,
                    model.dmlp_params(params, k),
                    &lc.feat,
                    rows,
                    &lc.acts_d,
                    &lc.gout_d,
                    &mut gdm[off..off + dm.params],
                    Some((&mut lc.gfeat, lf)),
                    &mut ch.scratch,
                );
            }
        });
        // scatter feature gradients into level-major chunk blocks (parallel over chunks, per level)
        for k in 0..=kn {
            let n = self.lv[k].n;
            let grid = &model.grids[k];
            let lf = grid.out_dim();
            let nf = grid.features;
            let nl = grid.num_levels();
            let rows_c = RAYS_PER_CHUNK * n;
            let chunks = &self.chunks;
            self.lv[k].gfeat[..padded * n * lf].par_chunks_mut(rows_c * lf).enumerate().for_each(|(ci, gl)| {
                let src = &chunks[ci].lv[k].gfeat;
                for l in 0..nl {
                    for i in 0..rows_c {
                        for f in 0..nf {
                            gl[(l * rows_c + i) * nf + f] = src[i * lf + l * nf + f];
                        }
                    }
                }
            });
        }
        // MLP gradients in chunk order
        {
            let gm = &mut grad[mlp_start..];
            for ch in &self.chunks[..nchunks] {
                for (a, v) in gm.iter_mut().zip(&ch.grad_mlp) {
                    *a += *v;
                }
            }
        }
        // grid gradients: level-parallel per grid
        for k in 0..=kn {
            let n = self.lv[k].n;
            let grid = &model.grids[k];
            let lf = grid.out_dim();
            let nl = grid.num_levels();
            let rows_c = RAYS_PER_CHUNK * n;
            let lb = &self.lv[k];
            let parts: Vec<EncodeBatch<'_, f32>> = (0..nchunks)
                .map(|ci| EncodeBatch {
                    pts: &lb.pts[ci * rows_c * group..(ci + 1) * rows_c * group],
                    group,
                    aw: Some(&lb.aw[ci * rows_c * group * nl..(ci + 1) * rows_c * group * nl]),
                    gout: &lb.gfeat[ci * rows_c * lf..(ci + 1) * rows_c * lf],
                })
                .collect();
            let go = model.grid_off[k];
            encode_backward(grid, &parts, &mut grad[go..go + grid.params]);
        }
        let mut l = [0.0f64; 4];
        for ch in &self.chunks[..nchunks] {
            for i in 0..4 {
                l[i] += ch.losses[i];
            }
        }
        let nb = n_rays.max(1) as f64;
        StepLosses { data: l[0] / nb, mse: l[1] / nb, distortion: l[2] / nb, interlevel: l[3] / nb }
    }

    /// Backward to the rays after an evaluation [`Workspace::forward`]: for per-ray colour gradients `g_rgb`
    /// (d loss / d composited colour), returns d loss / d origin and d loss / d direction per ray, with the
    /// sample intervals held fixed (they are stop-gradient, as in training).
    pub fn backward_rays(
        &mut self,
        model: &Model,
        params: &[f32],
        rays: &Rays,
        g_rgb: &[[f32; 3]],
    ) -> Vec<([f64; 3], [f64; 3])> {
        let n_rays = self.n_rays;
        let padded = n_rays.div_ceil(RAYS_PER_CHUNK) * RAYS_PER_CHUNK;
        let nchunks = padded / RAYS_PER_CHUNK;
        let kn = model.num_levels() - 1;
        let cfg = &model.cfg;
        let group = model.group();
        let lb = &self.lv[kn];
        let n = lb.n;
        let grid = &model.grids[kn];
        let nl = grid.num_levels();
        let lf = grid.out_dim();
        let nf = grid.features;
        let res: Vec<f32> = grid.levels.iter().map(|l| l.res as f32).collect();
        let cp = model.cmlp_params(params);
        let gp = model.grid_params(params, kn);
        let bgs = &self.bg;
        let mlp_start = model.mlp_start();
        let per_chunk: Vec<Vec<([f64; 3], [f64; 3])>> = self.chunks[..nchunks]
            .par_iter_mut()
            .enumerate()
            .map(|(ci, ch)| {
                let rows = RAYS_PER_CHUNK * n;
                let lc = &mut ch.lv[kn];
                for r in 0..RAYS_PER_CHUNK {
                    let ray = ci * RAYS_PER_CHUNK + r;
                    let g = if ray < n_rays { g_rgb[ray] } else { [0.0; 3] };
                    composite_backward(
                        &lb.t[ray * (n + 1)..(ray + 1) * (n + 1)],
                        &lc.sigma[r * n..(r + 1) * n],
                        Some(&ch.rgb[r * n * 3..(r + 1) * n * 3]),
                        bgs[ray],
                        &lb.w[ray * n..(ray + 1) * n],
                        g,
                        None,
                        &mut lc.g_sigma,
                        Some(&mut ch.g_c[r * n * 3..(r + 1) * n * 3]),
                    );
                    let dout = model.dmlps[kn].out_dim();
                    for j in 0..n {
                        let i = r * n + j;
                        lc.gout_d[i * dout] = lc.g_sigma[j] * lc.sigma[i] * (lc.sigma[i] < 1.0e13) as u8 as f32;
                    }
                }
                for ((g, gc), c) in ch.g_out_c.iter_mut().zip(&ch.g_c).zip(&ch.rgb) {
                    *g = gc * c * (1.0 - c);
                }
                let cin = model.cmlp.in_dim();
                let bn = cfg.bottleneck;
                let (gdm, gcm) = ch.grad_mlp.split_at_mut(model.cmlp_off - mlp_start);
                mlp_backward(
                    &model.cmlp,
                    cp,
                    &ch.xc,
                    rows,
                    &ch.acts_c,
                    &ch.g_out_c,
                    gcm,
                    Some((&mut ch.g_xc, cin)),
                    &mut ch.scratch,
                );
                let dout = model.dmlps[kn].out_dim();
                for i in 0..rows {
                    lc.gout_d[i * dout + 1..(i + 1) * dout].copy_from_slice(&ch.g_xc[i * cin..i * cin + bn]);
                }
                let off = model.dmlp_off[kn] - mlp_start;
                let dm = &model.dmlps[kn];
                mlp_backward(
                    dm,
                    model.dmlp_params(params, kn),
                    &lc.feat,
                    rows,
                    &lc.acts_d,
                    &lc.gout_d,
                    &mut gdm[off..off + dm.params],
                    Some((&mut lc.gfeat, lf)),
                    &mut ch.scratch,
                );
                // row-major feature gradient -> level-major
                let mut glm = vec![0.0f32; rows * lf];
                for l in 0..nl {
                    for i in 0..rows {
                        for f in 0..nf {
                            glm[(l * rows + i) * nf + f] = lc.gfeat[i * lf + l * nf + f];
                        }
                    }
                }
                let p0 = ci * rows * group;
                let pts = &lb.pts[p0..p0 + rows * group];
                let aw = &lb.aw[p0 * nl..(p0 + rows * group) * nl];
                let mut gpts = vec![[0.0f32; 3]; rows * group];
                let mut gaw = vec![0.0f32; rows * group * nl];
                encode_backward_points(grid, gp, pts, group, Some(aw), &glm, &mut gpts, Some(&mut gaw));
                let mut out = Vec::with_capacity(RAYS_PER_CHUNK);
                for r in 0..RAYS_PER_CHUNK {
                    let ray = ci * RAYS_PER_CHUNK + r;
                    if ray >= n_rays {
                        continue;
                    }
                    let o = rays.o[ray].map(|v| v as f64);
                    let d = rays.d[ray].map(|v| v as f64);
                    let mut go = [0.0f64; 3];
                    let mut gd = [0.0f64; 3];
                    // view-direction encoding
                    let mut genc = vec![0.0f32; model.direnc];
                    for j in 0..n {
                        let i = r * n + j;
                        for (a, v) in genc.iter_mut().zip(&ch.g_xc[i * cin + bn..(i + 1) * cin]) {
                            *a += *v;
                        }
                    }
                    let gdir = dir_encode_backward(rays.d[ray], cfg.dir_freqs, &genc);
                    for a in 0..3 {
                        gd[a] += gdir[a] as f64;
                    }
                    for i in 0..n {
                        let t0 = lb.t[ray * (n + 1) + i] as f64;
                        let t1 = lb.t[ray * (n + 1) + i + 1] as f64;
                        let (rot, rev) = (if i % 2 == 1 { std::f64::consts::FRAC_PI_6 } else { 0.0 }, i % 2 == 1);
                        let base = (r * n + i) * group;
                        interval_points_backward(
                            o,
                            d,
                            rays.radius[ray] as f64,
                            t0,
                            t1,
                            rot,
                            rev,
                            group,
                            &res,
                            &gpts[base..base + group],
                            &gaw[base * nl..(base + group) * nl],
                            &mut go,
                            &mut gd,
                        );
                    }
                    out.push((go, gd));
                }
                out
            })
            .collect();
        per_chunk.into_iter().flatten().collect()
    }
}

/// Composited colour of one ray from its weights (recomputed, as the forward pass stores only weights).
fn self_rgb(c: &[f32], w: &[f32], bg: [f32; 3]) -> [f32; 3] {
    let mut out = [0.0f32; 3];
    let mut acc = 0.0f32;
    for (i, wi) in w.iter().enumerate() {
        for k in 0..3 {
            out[k] += wi * c[i * 3 + k];
        }
        acc += wi;
    }
    for k in 0..3 {
        out[k] += (1.0 - acc) * bg[k];
    }
    out
}

/// Backward of [`interval_points`] to the ray origin and direction.
#[allow(clippy::too_many_arguments)]
fn interval_points_backward(
    o: [f64; 3],
    d: [f64; 3],
    radius: f64,
    t0: f64,
    t1: f64,
    rot: f64,
    rev: bool,
    group: usize,
    res: &[f32],
    gpts: &[[f32; 3]],
    gaw: &[f32],
    go: &mut [f64; 3],
    gd: &mut [f64; 3],
) {
    let nl = res.len();
    let mut p = [[0.0f64; 3]; HEX];
    let mut sc = [0.0f64; HEX];
    let tm = 0.5 * (t0 + t1);
    if group == HEX {
        hex_points(o, d, radius, t0, t1, rot, rev, &mut p, &mut sc);
    } else {
        for a in 0..3 {
            p[0][a] = o[a] + d[a] * tm;
        }
        sc[0] = radius * tm / std::f64::consts::SQRT_2;
    }
    let mut gp = [[0.0f64; 3]; HEX];
    for j in 0..group {
        let (_, iso) = contract(p[j]);
        let su = 0.5 * sc[j] * iso / 4.0;
        let mut gsu = 0.0;
        if su > 1e-12 {
            for l in 0..nl {
                gsu += gaw[j * nl + l] as f64 * erf_weight(su, res[l] as f64).1;
            }
        }
        let giso = gsu * 0.5 * sc[j] / 4.0;
        let gy = [gpts[j][0] as f64 / 4.0, gpts[j][1] as f64 / 4.0, gpts[j][2] as f64 / 4.0];
        gp[j] = contract_backward(p[j], gy, giso);
    }
    if group == HEX {
        hex_points_backward(d, radius, t0, t1, rot, rev, &gp, go, gd);
    } else {
        for a in 0..3 {
            go[a] += gp[0][a];
            gd[a] += gp[0][a] * tm;
        }
    }
}
