//! The canonical hash-grid NeRF training step of `../shared/PEERS.md`: exactly the work of
//! `../shared/peers/nerf_jax.py` (B rays x S stratified samples, L-level hash grid with instant-ngp primes,
//! density MLP L*F -> 64 -> 16 without biases, colour MLP (15 + 16) -> 64 -> 64 -> 3, alpha compositing,
//! MSE, backward, Adam over every parameter), built from the kernels of [`nevstereo_field::backend::cpu`].

use nevstereo_field::backend::cpu::adam::{AdamHyper, Segment, adam_step};
use nevstereo_field::backend::cpu::composite::{composite_backward, composite_forward};
use nevstereo_field::backend::cpu::encode::{
    EncodeBatch, GridLayout, INSTANT_NGP_PRIMES, encode_backward, encode_forward,
};
use nevstereo_field::backend::cpu::mlp::{MlpLayout, mlp_backward, mlp_forward};
use nevstereo_field::backend::cpu::pages::advise_huge;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Sizes of the canonical step (defaults = the peer script's defaults).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct PeerConfig {
    /// Rays per batch.
    pub rays: usize,
    /// Stratified samples per ray.
    pub samples: usize,
    /// Hash-grid levels.
    pub levels: usize,
    /// Features per level.
    pub features: usize,
    /// log2 of the table size.
    pub log2_table: u32,
    /// Coarsest resolution.
    pub nmin: f64,
    /// Finest resolution.
    pub nmax: f64,
    /// Learning rate (constant, as the peer).
    pub lr: f64,
}

impl Default for PeerConfig {
    fn default() -> Self {
        Self { rays: 4096, samples: 64, levels: 16, features: 2, log2_table: 19, nmin: 16.0, nmax: 2048.0, lr: 1e-2 }
    }
}

impl PeerConfig {
    /// A tiny canonical step for tests (64 rays, 16 samples, 4 levels of 2 features, 2^12 entries).
    pub fn tiny() -> Self {
        Self { rays: 64, samples: 16, levels: 4, features: 2, log2_table: 12, nmax: 128.0, ..Default::default() }
    }
}

const RAYS_PER_CHUNK: usize = 32;
/// Chunks per block of the level-by-level encoding (1024 rays, 65536 points).
const BLOCK_CHUNKS: usize = 32;
/// Geometry features from the density MLP to the colour MLP.
pub const GEO: usize = 15;
/// Width of the direction encoding.
pub const DIRENC: usize = 16;

/// A batch of rays: origins, unit directions, target colours.
pub type RayBatch = (Vec<[f32; 3]>, Vec<[f32; 3]>, Vec<[f32; 3]>);

/// Per-chunk scratch buffers, allocated once.
struct Chunk {
    feat: Vec<f32>,
    gfeat: Vec<f32>,
    acts_d: Vec<f32>,
    xc: Vec<f32>,
    acts_c: Vec<f32>,
    sigma: Vec<f32>,
    rgb: Vec<f32>,
    w: Vec<f32>,
    g_sigma: Vec<f32>,
    g_c: Vec<f32>,
    g_out_c: Vec<f32>,
    g_xc: Vec<f32>,
    g_out_d: Vec<f32>,
    scratch: Vec<f32>,
    grad_mlp: Vec<f32>,
    loss: f64,
    t: [f64; 4],
    t_enc: f64,
}

/// The canonical trainer: parameters, Adam state and all per-step buffers.
pub struct PeerTrainer {
    /// The configuration.
    pub cfg: PeerConfig,
    grid: GridLayout,
    dmlp: MlpLayout,
    cmlp: MlpLayout,
    params: Vec<f32>,
    grad: Vec<f32>,
    m: Vec<f32>,
    v: Vec<f32>,
    step: u64,
    pts: Vec<[f32; 3]>,
    feat: Vec<f32>,
    gfeat: Vec<f32>,
    chunks: Vec<Chunk>,
    /// Seconds of the last step spent in: ray chunks (encode + MLPs + compositing, forward and backward),
    /// the MLP-gradient reduction, the table backward, Adam.
    pub phase_s: [f64; 4],
}

/// The peer's direction encoding (16 values).
pub fn dir_enc16(d: [f32; 3], out: &mut [f32]) {
    for a in 0..3 {
        out[a] = d[a];
        out[3 + a] = (2.0 * d[a]).sin();
        out[6 + a] = (2.0 * d[a]).cos();
        out[9 + a] = (4.0 * d[a]).sin();
        out[12 + a] = (4.0 * d[a]).cos();
    }
    out[15] = 1.0;
}

impl PeerTrainer {
    /// Allocates everything for `cfg` (seeded initialisation).
    pub fn new(cfg: PeerConfig, seed: u64) -> Self {
        assert!(cfg.rays.is_multiple_of(RAYS_PER_CHUNK), "rays must be a multiple of {RAYS_PER_CHUNK}");
        let grid =
            GridLayout::new(cfg.levels, cfg.features, cfg.log2_table, cfg.nmin, cfg.nmax, false, INSTANT_NGP_PRIMES);
        let lf = grid.out_dim();
        let dmlp = MlpLayout::new(&[lf, 64, 1 + GEO], false);
        let cmlp = MlpLayout::new(&[GEO + DIRENC, 64, 64, 3], false);
        let n = grid.params + dmlp.params + cmlp.params;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut params = vec![0.0f32; n];
        for p in &mut params[..grid.params] {
            *p = rng.random_range(-1e-4..1e-4);
        }
        let (g, rest) = params.split_at_mut(grid.params);
        let _ = g;
        let (dp, cp) = rest.split_at_mut(dmlp.params);
        dmlp.init(dp, &mut rng);
        cmlp.init(cp, &mut rng);
        let rows = RAYS_PER_CHUNK * cfg.samples;
        let nchunks = cfg.rays / RAYS_PER_CHUNK;
        let chunks = (0..nchunks)
            .map(|_| Chunk {
                feat: vec![0.0; rows * lf],
                gfeat: vec![0.0; rows * lf],
                acts_d: vec![0.0; dmlp.act_len(rows)],
                xc: vec![0.0; rows * (GEO + DIRENC)],
                acts_c: vec![0.0; cmlp.act_len(rows)],
                sigma: vec![0.0; rows],
                rgb: vec![0.0; rows * 3],
                w: vec![0.0; cfg.samples],
                g_sigma: vec![0.0; cfg.samples],
                g_c: vec![0.0; rows * 3],
                g_out_c: vec![0.0; rows * 3],
                g_xc: vec![0.0; rows * GEO],
                g_out_d: vec![0.0; rows * (1 + GEO)],
                scratch: vec![0.0; 2 * rows * 64.max(lf)],
                grad_mlp: vec![0.0; dmlp.params + cmlp.params],
                loss: 0.0,
                t: [0.0; 4],
                t_enc: 0.0,
            })
            .collect();
        let total = cfg.rays * cfg.samples;
        let (mut grad, mut m, mut v) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for buf in [&mut params, &mut grad, &mut m, &mut v] {
            advise_huge(buf);
        }
        Self {
            grid,
            dmlp,
            cmlp,
            grad,
            m,
            v,
            params,
            step: 0,
            pts: vec![[0.0; 3]; total],
            feat: vec![0.0; total * lf],
            gfeat: vec![0.0; total * lf],
            chunks,
            cfg,
            phase_s: [0.0; 4],
        }
    }

    /// Number of parameters (grid and MLPs).
    pub fn num_params(&self) -> usize {
        self.params.len()
    }

    /// The parameters (grid, density MLP, colour MLP, in that order).
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// The layouts of the grid, the density MLP and the colour MLP.
    pub fn layouts(&self) -> (&GridLayout, &MlpLayout, &MlpLayout) {
        (&self.grid, &self.dmlp, &self.cmlp)
    }

    /// A random batch like the peer's: origins near (0, 0, -1.5), directions around +z, random targets.
    pub fn random_batch(&self, rng: &mut ChaCha8Rng) -> RayBatch {
        let b = self.cfg.rays;
        let mut o = Vec::with_capacity(b);
        let mut d = Vec::with_capacity(b);
        let mut t = Vec::with_capacity(b);
        for _ in 0..b {
            o.push([rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2) - 1.5]);
            let n: [f32; 3] =
                [rng.sample(rand_distr_normal()), rng.sample(rand_distr_normal()), rng.sample(rand_distr_normal())];
            let v = [n[0] * 0.2, n[1] * 0.2, n[2] * 0.2 + 1.0];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            d.push([v[0] / l, v[1] / l, v[2] / l]);
            t.push([rng.random_range(0.0..1.0), rng.random_range(0.0..1.0), rng.random_range(0.0..1.0)]);
        }
        (o, d, t)
    }

    /// One training step (forward, backward, Adam); returns the MSE loss.
    pub fn step(&mut self, o: &[[f32; 3]], d: &[[f32; 3]], target: &[[f32; 3]]) -> f64 {
        let s = self.cfg.samples;
        let b = self.cfg.rays;
        assert!(o.len() == b && d.len() == b && target.len() == b);
        let lf = self.grid.out_dim();
        let rows = RAYS_PER_CHUNK * s;
        let (gparams, rest) = self.params.split_at(self.grid.params);
        let (dparams, cparams) = rest.split_at(self.dmlp.params);
        let (grid, dmlp, cmlp) = (&self.grid, &self.dmlp, &self.cmlp);
        let delta = 2.0 / s as f32;
        let tedges: Vec<f32> = (0..=s).map(|k| 0.5 + k as f32 * delta).collect();
        let loss_scale = 1.0 / (3 * b) as f32;
        let t0 = std::time::Instant::now();
        let nf = grid.features;
        let nlev = grid.num_levels();
        // One parallel loop over ray chunks does everything per chunk (sample points, the encoding of all
        // levels, both MLPs, compositing and the backward to the features): one fork-join per step instead of
        // one per level, so a descheduled worker delays the step once, not at every level.
        // One parallel loop over blocks of ray chunks does everything (sample points, the encoding of all
        // levels, both MLPs, compositing and the backward to the features): one fork-join per step instead of
        // one per level, so a descheduled worker delays the step once, not at every level. Inside a block the
        // encoding runs level by level over all the block's points, so each level's table is reused from the
        // cache by BLOCK_CHUNKS chunks instead of being evicted by the other levels after every chunk.
        let brows = rows * BLOCK_CHUNKS;
        self.chunks
            .par_chunks_mut(BLOCK_CHUNKS)
            .zip(self.pts.par_chunks_mut(brows))
            .zip(self.feat.par_chunks_mut(brows * lf))
            .zip(self.gfeat.par_chunks_mut(brows * lf))
            .with_max_len(1)
            .enumerate()
            .for_each(|(bi, (((block, pts), feat_lm), gfeat))| {
                let nb = block.len();
                let brows = nb * rows;
                // sample points (midpoints, as the peer), mapped to the unit cube and clipped
                for r in 0..nb * RAYS_PER_CHUNK {
                    let (oo, dd) =
                        (o[bi * BLOCK_CHUNKS * RAYS_PER_CHUNK + r], d[bi * BLOCK_CHUNKS * RAYS_PER_CHUNK + r]);
                    for k in 0..s {
                        let t = 0.5 + (k as f32 + 0.5) * delta;
                        let p = &mut pts[r * s + k];
                        for a in 0..3 {
                            p[a] = ((oo[a] + dd[a] * t) * 0.25 + 0.5).clamp(0.0, 1.0 - 1e-6);
                        }
                    }
                }
                let ce = std::time::Instant::now();
                encode_forward(grid, gparams, pts, 1, None, feat_lm);
                block[0].t_enc = ce.elapsed().as_secs_f64();
                for (cj, ch) in block.iter_mut().enumerate() {
                    let ci = bi * BLOCK_CHUNKS + cj;
                    let r0 = ci * RAYS_PER_CHUNK;
                    let c0 = std::time::Instant::now();
                    // level-major block -> row-major MLP input of the chunk
                    for l in 0..nlev {
                        let src = &feat_lm[(l * brows + cj * rows) * nf..(l * brows + (cj + 1) * rows) * nf];
                        for i in 0..rows {
                            for f in 0..nf {
                                ch.feat[i * lf + l * nf + f] = src[i * nf + f];
                            }
                        }
                    }
                    let c1 = std::time::Instant::now();
                    let od = mlp_forward(dmlp, dparams, &ch.feat, rows, &mut ch.acts_d);
                    let hd = &ch.acts_d[od..od + rows * (1 + GEO)];
                    for r in 0..RAYS_PER_CHUNK {
                        let mut enc = [0.0f32; DIRENC];
                        dir_enc16(d[r0 + r], &mut enc);
                        for k in 0..s {
                            let i = r * s + k;
                            ch.sigma[i] = (hd[i * (1 + GEO)] - 1.0).min(40.0).exp();
                            let x = &mut ch.xc[i * (GEO + DIRENC)..(i + 1) * (GEO + DIRENC)];
                            x[..GEO].copy_from_slice(&hd[i * (1 + GEO) + 1..(i + 1) * (1 + GEO)]);
                            x[GEO..].copy_from_slice(&enc);
                        }
                    }
                    let oc = mlp_forward(cmlp, cparams, &ch.xc, rows, &mut ch.acts_c);
                    for (c, raw) in ch.rgb.iter_mut().zip(&ch.acts_c[oc..oc + rows * 3]) {
                        *c = 1.0 / (1.0 + (-raw).exp());
                    }
                    let c2 = std::time::Instant::now();
                    let mut loss = 0.0f64;
                    for r in 0..RAYS_PER_CHUNK {
                        let sig = &ch.sigma[r * s..(r + 1) * s];
                        let col = &ch.rgb[r * s * 3..(r + 1) * s * 3];
                        let out = composite_forward(&tedges, sig, Some(col), [0.0; 3], &mut ch.w);
                        let tg = target[r0 + r];
                        let mut g = [0.0f32; 3];
                        for k in 0..3 {
                            let e = out.rgb[k] - tg[k];
                            loss += (e * e) as f64;
                            g[k] = 2.0 * e * loss_scale;
                        }
                        composite_backward(
                            &tedges,
                            sig,
                            Some(col),
                            [0.0; 3],
                            &ch.w,
                            g,
                            None,
                            &mut ch.g_sigma,
                            Some(&mut ch.g_c[r * s * 3..(r + 1) * s * 3]),
                        );
                        for k in 0..s {
                            let i = r * s + k;
                            // density = exp(raw - 1): d/d raw = density (zero where clamped)
                            let raw = hd[i * (1 + GEO)] - 1.0;
                            ch.g_out_d[i * (1 + GEO)] = if raw < 40.0 { ch.g_sigma[k] * ch.sigma[i] } else { 0.0 };
                        }
                    }
                    for ((g, gc), c) in ch.g_out_c.iter_mut().zip(&ch.g_c).zip(&ch.rgb) {
                        *g = gc * c * (1.0 - c);
                    }
                    ch.loss = loss;
                    let c3 = std::time::Instant::now();
                    ch.grad_mlp.iter_mut().for_each(|v| *v = 0.0);
                    let (gd, gc) = ch.grad_mlp.split_at_mut(dmlp.params);
                    mlp_backward(
                        cmlp,
                        cparams,
                        &ch.xc,
                        rows,
                        &ch.acts_c,
                        &ch.g_out_c,
                        gc,
                        Some((&mut ch.g_xc, GEO)),
                        &mut ch.scratch,
                    );
                    for i in 0..rows {
                        ch.g_out_d[i * (1 + GEO) + 1..(i + 1) * (1 + GEO)]
                            .copy_from_slice(&ch.g_xc[i * GEO..(i + 1) * GEO]);
                    }
                    mlp_backward(
                        dmlp,
                        dparams,
                        &ch.feat,
                        rows,
                        &ch.acts_d,
                        &ch.g_out_d,
                        gd,
                        Some((&mut ch.gfeat, lf)),
                        &mut ch.scratch,
                    );
                    for l in 0..nlev {
                        let dst = &mut gfeat[(l * brows + cj * rows) * nf..(l * brows + (cj + 1) * rows) * nf];
                        for i in 0..rows {
                            for f in 0..nf {
                                dst[i * nf + f] = ch.gfeat[i * lf + l * nf + f];
                            }
                        }
                    }
                    let c4 = std::time::Instant::now();
                    ch.t = [
                        (c1 - c0).as_secs_f64(),
                        (c2 - c1).as_secs_f64(),
                        (c3 - c2).as_secs_f64(),
                        (c4 - c3).as_secs_f64(),
                    ];
                }
            });
        if std::env::var_os("NEVSTEREO_PEER_PROFILE").is_some() {
            let mut tt = [0.0; 4];
            for c in &self.chunks {
                for k in 0..4 {
                    tt[k] += c.t[k];
                }
            }
            eprintln!("encode forward (thread-seconds) {:.3}", self.chunks.iter().map(|c| c.t_enc).sum::<f64>());
            eprintln!(
                "chunk phases (thread-seconds): gather {:.3} mlp_fwd {:.3} composite {:.3} mlp_bwd {:.3}",
                tt[0], tt[1], tt[2], tt[3]
            );
        }
        let t1 = std::time::Instant::now();
        // MLP gradients: reduce the chunks in a fixed order
        let gm = &mut self.grad[self.grid.params..];
        for ch in &self.chunks {
            for (a, b) in gm.iter_mut().zip(&ch.grad_mlp) {
                *a += *b;
            }
        }
        let t2 = std::time::Instant::now();
        let parts: Vec<EncodeBatch<'_, f32>> = self
            .pts
            .chunks(brows)
            .zip(self.gfeat.chunks(brows * lf))
            .map(|(p, g)| EncodeBatch { pts: p, group: 1, aw: None, gout: g })
            .collect();
        encode_backward(&self.grid, &parts, &mut self.grad[..self.grid.params]);
        let t3 = std::time::Instant::now();
        self.step += 1;
        let n = self.params.len();
        adam_step(
            &mut self.params,
            &mut self.grad,
            &mut self.m,
            &mut self.v,
            self.step,
            self.cfg.lr,
            &AdamHyper { beta1: 0.9, beta2: 0.99, eps: 1e-15 },
            &[Segment { start: 0, end: n, l2: 0.0 }],
        );
        let t4 = std::time::Instant::now();
        self.phase_s =
            [(t1 - t0).as_secs_f64(), (t2 - t1).as_secs_f64(), (t3 - t2).as_secs_f64(), (t4 - t3).as_secs_f64()];
        self.chunks.iter().map(|c| c.loss).sum::<f64>() / (3 * b) as f64
    }
}

/// A standard normal distribution for `Rng::sample` (Box-Muller), to avoid another dependency.
fn rand_distr_normal() -> StdNormal {
    StdNormal
}

/// Standard normal samples by Box-Muller.
struct StdNormal;
impl rand::distr::Distribution<f32> for StdNormal {
    fn sample<G: Rng + ?Sized>(&self, rng: &mut G) -> f32 {
        let u1: f64 = rng.random_range(1e-12..1.0);
        let u2: f64 = rng.random_range(0.0..1.0);
        ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canonical_step_learns_a_fixed_batch() {
        let cfg = PeerConfig::tiny();
        let mut t = PeerTrainer::new(cfg, 0);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (o, d, tg) = t.random_batch(&mut rng);
        let first = t.step(&o, &d, &tg);
        let mut last = first;
        for _ in 0..60 {
            last = t.step(&o, &d, &tg);
        }
        assert!(last < 0.3 * first, "loss {first} -> {last}");
    }
}
