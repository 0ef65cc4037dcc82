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
        let mlp_start = model.mlp_start();
        self.chunks[..nchunks].par_iter_mut().enumerate().for_each(|(ci, ch)| {
            ch.grad_mlp.iter_mut().for_each(|v| *v = 0.0);
            ch.losses = [0.0; 4];
            let nk = lvs[kn].n;
            let mut g_rgb = [[0.0f32; 3]; RAYS_PER_CHUNK];
            // per-ray losses and the compositing backward of the proposal levels
            for r in 0..RAYS_PER_CHUNK {
                let ray = ci * RAYS_PER_CHUNK + r;
                let valid = ray < n_rays;
                let sk = &lvs[kn].s[ray * (nk + 1)..(ray + 1) * (nk + 1)];
                let wk = &lvs[kn].w[ray * nk..(ray + 1) * nk];
                {
                    let gw = &mut ch.lv[kn].g_w[r * nk..(r + 1) * nk];
                    gw.iter_mut().for_each(|v| *v = 0.0);
                    if valid {
                        let out = self_rgb(&ch.rgb[r * nk * 3..(r + 1) * nk * 3], wk, bgs[ray]);
                        let l = charbonnier(out, target[ray], eps, 1.0 / (3.0 * b), &mut g_rgb[r]);
                        ch.losses[0] += l as f64 / 3.0;
                        for c in 0..3 {
                            let e = (out[c] - target[ray][c]) as f64;
                            ch.losses[1] += e * e / 3.0;
                        }
                        let dl = distortion(sk, wk, cfg.distortion_weight as f32 / b, gw);
                        ch.losses[2] += dl as f64;
                    }
                }
                for k in 0..kn {
                    let n = lvs[k].n;
                    let lc = &mut ch.lv[k];
                    let gw = &mut lc.g_w[r * n..(r + 1) * n];
                    gw.iter_mut().for_each(|v| *v = 0.0);
                    if valid {
                        let l = interlevel(
                            sk,
                            wk,
                            &lvs[k].s[ray * (n + 1)..(ray + 1) * (n + 1)],
                            &lvs[k].w[ray * n..(ray + 1) * n],
                            cfg.interlevel_blurs[k] as f32,
                            f32::EPSILON,
                            cfg.interlevel_weight as f32 / (b * n as f32),
                            gw,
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
                        Some(&lc.g_w[r * n..(r + 1) * n]),
                        &mut lc.g_sigma,
                        None,
                    );
                    sigma_to_raw(lc, model.dmlps[k].out_dim(), r, n);
                }
            }
            // the NeRF level (compositing, colour head, its density MLP), then the proposals' density MLPs
            nerf_backward(model, params, &lvs[kn], bgs, ci, &g_rgb, true, cfg.bottleneck, ch);
            let gdm = &mut ch.grad_mlp[..model.cmlp_off - mlp_start];
            for k in 0..kn {
                density_backward(model, params, k, &mut ch.lv[k], gdm, &mut ch.scratch);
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
                to_level_major(&chunks[ci].lv[k].gfeat, rows_c, nl, nf, gl);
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
        let nf = grid.features;
        let res: Vec<f32> = grid.levels.iter().map(|l| l.res as f32).collect();
        let gp = model.grid_params(params, kn);
        let bgs = &self.bg;
        let per_chunk: Vec<Vec<([f64; 3], [f64; 3])>> = self.chunks[..nchunks]
            .par_iter_mut()
            .enumerate()
            .map(|(ci, ch)| {
                let rows = RAYS_PER_CHUNK * n;
                let mut g = [[0.0f32; 3]; RAYS_PER_CHUNK];
                for (r, gr) in g.iter_mut().enumerate() {
                    let ray = ci * RAYS_PER_CHUNK + r;
                    if ray < n_rays {
                        *gr = g_rgb[ray];
                    }
                }
                let cin = model.cmlp.in_dim();
                let bn = cfg.bottleneck;
                nerf_backward(model, params, lb, bgs, ci, &g, false, cin, ch);
                // row-major feature gradient -> level-major
                let mut glm = vec![0.0f32; rows * grid.out_dim()];
                to_level_major(&ch.lv[kn].gfeat, rows, nl, nf, &mut glm);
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
                        let (rot, rev) = eval_pattern(i);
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

/// The one backward of the NeRF level for chunk `ci`, shared by the training and the ray backward: per ray the
/// compositing backward from the colour gradient `g_rgb[r]` (plus, when `with_gw`, the weight gradients the
/// losses left in the chunk's `g_w`), the colour head (its input gradient, `gx_cols` columns, into `ch.g_xc`;
/// its parameter gradients into `gcm`), the bottleneck gradient into the density output gradient, and the
/// level's density MLP ([`density_backward`], parameter gradients into `gdm`, feature gradients row-major into
/// the chunk's `gfeat`).
fn nerf_backward(
    model: &Model,
    params: &[f32],
    lb: &LevelBuf,
    bgs: &[[f32; 3]],
    ci: usize,
    g_rgb: &[[f32; 3]; RAYS_PER_CHUNK],
    with_gw: bool,
    gx_cols: usize,
    ch: &mut Chunk,
) {
    let kn = model.num_levels() - 1;
    let n = lb.n;
    let rows = RAYS_PER_CHUNK * n;
    let dout = model.dmlps[kn].out_dim();
    let Chunk { lv, xc, acts_c, rgb, g_c, g_out_c, g_xc, scratch, grad_mlp, .. } = ch;
    let (gdm, gcm) = grad_mlp.split_at_mut(model.cmlp_off - model.mlp_start());
    let lc = &mut lv[kn];
    for r in 0..RAYS_PER_CHUNK {
        let ray = ci * RAYS_PER_CHUNK + r;
        let g_w = if with_gw { Some(&lc.g_w[r * n..(r + 1) * n]) } else { None };
        composite_backward(
            &lb.t[ray * (n + 1)..(ray + 1) * (n + 1)],
            &lc.sigma[r * n..(r + 1) * n],
            Some(&rgb[r * n * 3..(r + 1) * n * 3]),
            bgs[ray],
            &lb.w[ray * n..(ray + 1) * n],
            g_rgb[r],
            g_w,
            &mut lc.g_sigma,
            Some(&mut g_c[r * n * 3..(r + 1) * n * 3]),
        );
        sigma_to_raw(lc, dout, r, n);
    }
    // colour head: sigmoid, MLP, the bottleneck columns of its input gradient into the density output gradient
    for ((g, gc), c) in g_out_c.iter_mut().zip(g_c.iter()).zip(rgb.iter()) {
        *g = gc * c * (1.0 - c);
    }
    let bn = model.cfg.bottleneck;
    mlp_backward(
        &model.cmlp,
        model.cmlp_params(params),
        xc,
        rows,
        acts_c,
        g_out_c,
        gcm,
        Some((g_xc.as_mut_slice(), gx_cols)),
        scratch,
    );
    for i in 0..rows {
        lc.gout_d[i * dout + 1..(i + 1) * dout].copy_from_slice(&g_xc[i * gx_cols..i * gx_cols + bn]);
    }
    density_backward(model, params, kn, lc, gdm, scratch);
}

/// The density-MLP backward of level `k` for one chunk (the only one, for every level and both backward
/// passes): from the chunk's output gradient `gout_d`, parameter gradients added into the level's part of
/// `gdm` (the density MLPs' gradients, from the first), feature gradients row-major into `gfeat`.
fn density_backward(
    model: &Model,
    params: &[f32],
    k: usize,
    lc: &mut LevelChunk,
    gdm: &mut [f32],
    scratch: &mut [f32],
) {
    let rows = lc.sigma.len();
    let off = model.dmlp_off[k] - model.mlp_start();
    let dm = &model.dmlps[k];
    mlp_backward(
        dm,
        model.dmlp_params(params, k),
        &lc.feat,
        rows,
        &lc.acts_d,
        &lc.gout_d,
        &mut gdm[off..off + dm.params],
        Some((&mut lc.gfeat, model.grids[k].out_dim())),
        scratch,
    );
}

/// The density column of ray `r`'s output gradient from its `g_sigma`: sigma = exp(raw - 1), so d / d raw =
/// sigma (zero where the forward clamped).
fn sigma_to_raw(lc: &mut LevelChunk, dout: usize, r: usize, n: usize) {
    for j in 0..n {
        let i = r * n + j;
        lc.gout_d[i * dout] = lc.g_sigma[j] * lc.sigma[i] * (lc.sigma[i] < 1.0e13) as u8 as f32;
    }
}

/// Row-major features (`rows` x levels x features) into the level-major layout of the encoding.
fn to_level_major(src: &[f32], rows: usize, nl: usize, nf: usize, dst: &mut [f32]) {
    let lf = nl * nf;
    for l in 0..nl {
        for i in 0..rows {
            for f in 0..nf {
                dst[(l * rows + i) * nf + f] = src[i * lf + l * nf + f];
            }
        }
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
pub(super) fn interval_points_backward(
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
                gsu += gaw[j * nl + l] as f64 * erf_weight_grad(su, res[l] as f64);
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
