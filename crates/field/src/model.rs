//! The ZipNeRF-style model: proposal levels and the NeRF level, the batched forward pass over rays (sampling,
//! multisampled encoding, MLPs, compositing), the training backward pass (losses, MLPs, grids) and the
//! backward pass to ray origins and directions (for pose gradients).
//!
//! A batch is processed in phases so that each grid is looked up level-major over the whole batch: for every
//! level k, (1) per chunk of rays: intervals, multisample points, erf weights; (2) the encoding of all points;
//! (3) per chunk: MLPs and compositing. Chunks of [`RAYS_PER_CHUNK`] rays own their scratch buffers, so a step
//! allocates nothing and every reduction runs in a fixed order (deterministic for a seed and thread count).

use crate::backend::cpu::adam::Segment;
use crate::backend::cpu::composite::{Composited, composite_backward, composite_forward, surface_median};
use crate::backend::cpu::encode::{
    EncodeBatch, GridLayout, INSTANT_NGP_PRIMES, ZIPNERF_PRIMES, encode_backward, encode_backward_points,
    encode_forward_par,
};
use crate::backend::cpu::losses::{charbonnier, distortion, interlevel};
use crate::backend::cpu::mip::{
    HEX, contract, contract_backward, erf_weight_grad, erf_weights_f32, eval_pattern, hex_points, hex_points_backward,
};
use crate::backend::cpu::mlp::{MlpLayout, mlp_backward, mlp_forward};
use crate::backend::cpu::resample::{RayWarp, sample_intervals, truncated_gaussian_edges};
use crate::config::{FieldConfig, HashPrimes};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

mod backward;
pub mod step;

/// Rays per work item.
pub const RAYS_PER_CHUNK: usize = 16;

/// Network shapes and the layout of the flat parameter vector.
#[derive(Clone, Debug)]
pub struct Model {
    /// The configuration.
    pub cfg: FieldConfig,
    /// Grids of the proposal levels, then the NeRF level.
    pub grids: Vec<GridLayout>,
    /// Density MLPs per level (the NeRF one outputs 1 + bottleneck).
    pub dmlps: Vec<MlpLayout>,
    /// Colour head.
    pub cmlp: MlpLayout,
    grid_off: Vec<usize>,
    dmlp_off: Vec<usize>,
    cmlp_off: usize,
    /// Total parameters.
    pub n_params: usize,
    /// Width of the view-direction encoding.
    pub direnc: usize,
    /// Samples per level.
    pub samples: Vec<usize>,
}

impl Model {
    /// Shapes for a (validated) configuration.
    pub fn new(cfg: &FieldConfig) -> Self {
        let primes = match cfg.primes {
            HashPrimes::Zipnerf => ZIPNERF_PRIMES,
            HashPrimes::InstantNgp => INSTANT_NGP_PRIMES,
        };
        let mut grids = vec![];
        for g in cfg.proposal_grids.iter().chain(std::iter::once(&cfg.nerf_grid)) {
            grids.push(GridLayout::new(
                g.levels,
                g.features,
                g.log2_table,
                g.min_res,
                g.max_res,
                cfg.dense_coarse_levels,
                primes,
            ));
        }
        let k = grids.len() - 1;
        let mut dmlps = vec![];
        for (i, g) in grids.iter().enumerate() {
            let out = if i == k { 1 + cfg.bottleneck } else { 1 };
            dmlps.push(MlpLayout::new(&[g.out_dim(), cfg.density_hidden, out], cfg.mlp_bias));
        }
        let direnc = 3 + 6 * cfg.dir_freqs;
        let mut cdims = vec![cfg.bottleneck + direnc];
        cdims.extend(std::iter::repeat_n(cfg.color_hidden, cfg.color_layers));
        cdims.push(3);
        let cmlp = MlpLayout::new(&cdims, cfg.mlp_bias);
        let mut off = 0;
        let mut grid_off = vec![];
        for g in &grids {
            grid_off.push(off);
            off += g.params;
        }
        let mut dmlp_off = vec![];
        for m in &dmlps {
            dmlp_off.push(off);
            off += m.params;
        }
        let cmlp_off = off;
        off += cmlp.params;
        let mut samples = cfg.proposal_samples.clone();
        samples.push(cfg.nerf_samples);
        Self { cfg: cfg.clone(), grids, dmlps, cmlp, grid_off, dmlp_off, cmlp_off, n_params: off, direnc, samples }
    }

    /// Number of levels (proposals + NeRF).
    pub fn num_levels(&self) -> usize {
        self.grids.len()
    }

    /// Points per interval.
    pub fn group(&self) -> usize {
        if self.cfg.multisample { HEX } else { 1 }
    }

    /// Seeded initialisation: grids U(-1e-4, 1e-4), MLPs he-uniform.
    pub fn init_params(&self, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut p = vec![0.0f32; self.n_params];
        for (g, &o) in self.grids.iter().zip(&self.grid_off) {
            for v in &mut p[o..o + g.params] {
                *v = rng.random_range(-1e-4..1e-4);
            }
        }
        for (m, &o) in self.dmlps.iter().zip(&self.dmlp_off) {
            m.init(&mut p[o..o + m.params], &mut rng);
        }
        self.cmlp.init(&mut p[self.cmlp_off..self.cmlp_off + self.cmlp.params], &mut rng);
        p
    }

    /// Adam segments with the grid-feature L2 coefficient per level (`grid_l2 * 0.5 * mean(V^2)`).
    pub fn segments(&self) -> Vec<Segment> {
        let mut s = vec![];
        for (g, &o) in self.grids.iter().zip(&self.grid_off) {
            for l in &g.levels {
                let n = l.entries * g.features;
                s.push(Segment {
                    start: o + l.offset,
                    end: o + l.offset + n,
                    l2: (self.cfg.grid_l2 / n as f64) as f32,
                });
            }
        }
        let last = s.last().map(|x| x.end).unwrap_or(0);
        s.push(Segment { start: last, end: self.n_params, l2: 0.0 });
        s
    }

    /// Names and ranges of the parameter tensors (for checkpoints).
    pub fn tensors(&self) -> Vec<(String, usize, usize)> {
        let k = self.num_levels() - 1;
        let mut v = vec![];
        for (i, (g, &o)) in self.grids.iter().zip(&self.grid_off).enumerate() {
            let name = if i == k { "nerf.grid".to_string() } else { format!("proposal{i}.grid") };
            v.push((name, o, o + g.params));
        }
        for (i, (m, &o)) in self.dmlps.iter().zip(&self.dmlp_off).enumerate() {
            let name = if i == k { "nerf.density_mlp".to_string() } else { format!("proposal{i}.density_mlp") };
            v.push((name, o, o + m.params));
        }
        v.push(("nerf.color_mlp".into(), self.cmlp_off, self.cmlp_off + self.cmlp.params));
        v
    }

    /// Parameter memory of the model: parameters, gradients and Adam's two moments, in bytes (f32).
    pub fn training_state_bytes(&self) -> usize {
        self.n_params * 4 * 4
    }

    fn grid_params<'a>(&self, p: &'a [f32], k: usize) -> &'a [f32] {
        &p[self.grid_off[k]..self.grid_off[k] + self.grids[k].params]
    }
    fn dmlp_params<'a>(&self, p: &'a [f32], k: usize) -> &'a [f32] {
        &p[self.dmlp_off[k]..self.dmlp_off[k] + self.dmlps[k].params]
    }
    fn cmlp_params<'a>(&self, p: &'a [f32]) -> &'a [f32] {
        &p[self.cmlp_off..self.cmlp_off + self.cmlp.params]
    }
    /// Offset of the MLP parameters (they follow all grids).
    fn mlp_start(&self) -> usize {
        self.dmlp_off[0]
    }
}

/// The view-direction encoding `[d, sin(2^k d), cos(2^k d)]`, k < freqs.
pub fn dir_encode(d: [f32; 3], freqs: usize, out: &mut [f32]) {
    out[..3].copy_from_slice(&d);
    for k in 0..freqs {
        let f = (1u32 << k) as f32;
        for a in 0..3 {
            out[3 + 6 * k + a] = (f * d[a]).sin();
            out[3 + 6 * k + 3 + a] = (f * d[a]).cos();
        }
    }
}

/// Backward of [`dir_encode`].
pub fn dir_encode_backward(d: [f32; 3], freqs: usize, g: &[f32]) -> [f32; 3] {
    let mut gd = [g[0], g[1], g[2]];
    for k in 0..freqs {
        let f = (1u32 << k) as f32;
        for a in 0..3 {
            gd[a] += g[3 + 6 * k + a] * f * (f * d[a]).cos() - g[3 + 6 * k + 3 + a] * f * (f * d[a]).sin();
        }
    }
    gd
}

/// Rays of a batch, in the normalised scene frame.
#[derive(Clone, Debug, Default)]
pub struct Rays {
    /// Origins.
    pub o: Vec<[f32; 3]>,
    /// Unit directions.
    pub d: Vec<[f32; 3]>,
    /// Pixel-footprint radius per unit distance (ZipNeRF: mean pixel spacing x 2 / sqrt(12)).
    pub radius: Vec<f32>,
    /// Supervisory distance and its standard deviation along the ray (normalised units), NaN = none.
    pub prior: Vec<[f32; 2]>,
}

impl Rays {
    /// A copy of the rays `start..end`.
    pub fn slice(&self, start: usize, end: usize) -> Rays {
        Rays {
            o: self.o[start..end].to_vec(),
            d: self.d[start..end].to_vec(),
            radius: self.radius[start..end].to_vec(),
            prior: self.prior[start..end].to_vec(),
        }
    }
    /// Number of rays.
    pub fn len(&self) -> usize {
        self.o.len()
    }
    /// Whether there are no rays.
    pub fn is_empty(&self) -> bool {
        self.o.is_empty()
    }
}

/// How a forward pass samples.
#[derive(Clone, Copy, Debug)]
pub enum Mode {
    /// Training at fraction `frac` of the schedule, iteration `step` (jitter, random hex rotations).
    Train {
        /// Training fraction in [0, 1] (proposal annealing).
        frac: f64,
        /// Iteration (seeds the jitter).
        step: u64,
    },
    /// Evaluation: midpoints, fixed pattern, no annealing.
    Eval,
    /// Evaluation with the NeRF level's intervals of the previous forward pass kept (for finite-difference
    /// checks of gradients that treat the intervals as constant).
    EvalFrozen,
}

struct LevelChunk {
    feat: Vec<f32>,
    acts_d: Vec<f32>,
    sigma: Vec<f32>,
    gfeat: Vec<f32>,
    gout_d: Vec<f32>,
    g_sigma: Vec<f32>,
    g_w: Vec<f32>,
}

struct Chunk {
    lv: Vec<LevelChunk>,
    xc: Vec<f32>,
    acts_c: Vec<f32>,
    rgb: Vec<f32>,
    g_c: Vec<f32>,
    g_out_c: Vec<f32>,
    g_xc: Vec<f32>,
    scratch: Vec<f32>,
    tmp: Vec<f32>,
    grad_mlp: Vec<f32>,
    losses: [f64; 4],
}

struct LevelBuf {
    n: usize,
    s: Vec<f32>,
    t: Vec<f32>,
    pts: Vec<[f32; 3]>,
    aw: Vec<f32>,
    feat: Vec<f32>,
    gfeat: Vec<f32>,
    w: Vec<f32>,
}

/// Per-ray outputs of a forward pass.
#[derive(Clone, Debug, Default)]
pub struct RayOutputs {
    /// Colour (background included).
    pub rgb: Vec<[f32; 3]>,
    /// Accumulated opacity.
    pub acc: Vec<f32>,
    /// Median distance (normalised units along the unit ray; NaN when the weight never reaches 0.5).
    pub median: Vec<f32>,
    /// Expected distance.
    pub expected: Vec<f32>,
}

/// Loss terms of a training step (means over the batch).
#[derive(Clone, Copy, Debug, Default)]
pub struct StepLosses {
    /// Charbonnier RGB loss.
    pub data: f64,
    /// Mean squared RGB error (for PSNR).
    pub mse: f64,
    /// Distortion loss (unweighted).
    pub distortion: f64,
    /// Interlevel loss (unweighted, summed over proposal levels).
    pub interlevel: f64,
}

/// Buffers for batches of up to `cap` rays, allocated once.
pub struct Workspace {
    cap: usize,
    n_rays: usize,
    lv: Vec<LevelBuf>,
    chunks: Vec<Chunk>,
    bg: Vec<[f32; 3]>,
    /// Outputs of the last forward pass.
    pub out: RayOutputs,
}

fn chunk_seed(seed: u64, step: u64, level: usize, chunk: usize) -> u64 {
    let mut x = seed ^ 0x9E37_79B9_7F4A_7C15u64.wrapping_mul(step.wrapping_add(1));
    x ^= (level as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9) ^ (chunk as u64).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^= x >> 31;
    x.wrapping_mul(0xD6E8_FEB8_6659_FD93)
}

impl Workspace {
    /// Buffers for `cap` rays (rounded up to whole chunks).
    pub fn new(model: &Model, cap: usize) -> Self {
        let cap = cap.div_ceil(RAYS_PER_CHUNK) * RAYS_PER_CHUNK;
        let g = model.group();
        let lv = model
            .grids
            .iter()
            .zip(&model.samples)
            .map(|(grid, &n)| LevelBuf {
                n,
                s: vec![0.0; cap * (n + 1)],
                t: vec![0.0; cap * (n + 1)],
                pts: vec![[0.0; 3]; cap * n * g],
                aw: vec![0.0; cap * n * g * grid.num_levels()],
                feat: vec![0.0; cap * n * grid.out_dim()],
                gfeat: vec![0.0; cap * n * grid.out_dim()],
                w: vec![0.0; cap * n],
            })
            .collect();
        let k = model.num_levels() - 1;
        let nk = model.samples[k];
        let rk = RAYS_PER_CHUNK * nk;
        let maxw = model
            .dmlps
            .iter()
            .chain(std::iter::once(&model.cmlp))
            .flat_map(|m| m.dims.iter().copied())
            .max()
            .unwrap_or(1);
        let max_rows = model.samples.iter().max().copied().unwrap_or(1) * RAYS_PER_CHUNK;
        let max_n = model.samples.iter().max().copied().unwrap_or(1);
        let mlp_params = model.n_params - model.mlp_start();
        let chunks = (0..cap / RAYS_PER_CHUNK)
            .map(|_| Chunk {
                lv: model
                    .grids
                    .iter()
                    .zip(&model.dmlps)
                    .zip(&model.samples)
                    .map(|((grid, m), &n)| {
                        let rows = RAYS_PER_CHUNK * n;
                        LevelChunk {
                            feat: vec![0.0; rows * grid.out_dim()],
                            acts_d: vec![0.0; m.act_len(rows)],
                            sigma: vec![0.0; rows],
                            gfeat: vec![0.0; rows * grid.out_dim()],
                            gout_d: vec![0.0; rows * m.out_dim()],
                            g_sigma: vec![0.0; n],
                            g_w: vec![0.0; rows],
                        }
                    })
                    .collect(),
                xc: vec![0.0; rk * model.cmlp.in_dim()],
                acts_c: vec![0.0; model.cmlp.act_len(rk)],
                rgb: vec![0.0; rk * 3],
                g_c: vec![0.0; rk * 3],
                g_out_c: vec![0.0; rk * 3],
                g_xc: vec![0.0; rk * model.cmlp.in_dim()],
                scratch: vec![0.0; 2 * max_rows * maxw],
                tmp: vec![0.0; 4 * (max_n + 2) + 2 * max_n],
                grad_mlp: vec![0.0; mlp_params],
                losses: [0.0; 4],
            })
            .collect();
        Self { cap, n_rays: 0, lv, chunks, bg: vec![[0.5; 3]; cap], out: RayOutputs::default() }
    }

    /// Capacity in rays.
    pub fn capacity(&self) -> usize {
        self.cap
    }

    /// The NeRF level's interval edges (normalised distances) of ray `i` of the last forward pass.
    pub fn nerf_intervals(&self, i: usize) -> &[f32] {
        let l = &self.lv[self.lv.len() - 1];
        &l.t[i * (l.n + 1)..(i + 1) * (l.n + 1)]
    }

    /// Forward pass over `rays` (at most the capacity; padded internally to whole chunks). `bg` per ray
    /// (`None`: the configuration's evaluation background). Fills [`Workspace::out`].
    pub fn forward(&mut self, model: &Model, params: &[f32], rays: &Rays, bg: Option<&[[f32; 3]]>, mode: Mode) {
        let n_rays = rays.len();
        assert!(n_rays <= self.cap, "batch of {n_rays} rays exceeds the workspace ({})", self.cap);
        self.n_rays = n_rays;
        let padded = n_rays.div_ceil(RAYS_PER_CHUNK) * RAYS_PER_CHUNK;
        let nchunks = padded / RAYS_PER_CHUNK;
        for i in 0..padded {
            self.bg[i] = match bg {
                Some(b) if i < n_rays => b[i],
                _ => model.cfg.eval_background,
            };
        }
        let cfg = &model.cfg;
        let warp = RayWarp::new(cfg.near, cfg.far, cfg.ladder_lambda, cfg.ladder_premult);
        let group = model.group();
        let kn = model.num_levels() - 1;
        let (anneal, step, train) = match mode {
            Mode::Train { frac, step } => {
                let x = frac.clamp(0.0, 1.0);
                ((10.0 * x / (9.0 * x + 1.0)) as f32, step, true)
            }
            Mode::Eval | Mode::EvalFrozen => (1.0, 0, false),
        };
        let frozen_mode = matches!(mode, Mode::EvalFrozen);
        for k in 0..=kn {
            let n = model.samples[k];
            let grid = &model.grids[k];
            let nl = grid.num_levels();
            let res: Vec<f32> = grid.levels.iter().map(|l| l.res as f32).collect();
            let inv_res: Vec<f64> = res.iter().map(|&r| 1.0 / r as f64).collect();
            // (1) intervals and multisample points
            {
                let (prev, cur) = self.lv.split_at_mut(k);
                let prevl = prev.last();
                let cur = &mut cur[0];
                let np = prevl.map(|p| p.n).unwrap_or(1);
                cur.s[..padded * (n + 1)]
                    .par_chunks_mut(RAYS_PER_CHUNK * (n + 1))
                    .zip(cur.t.par_chunks_mut(RAYS_PER_CHUNK * (n + 1)))
                    .zip(cur.pts.par_chunks_mut(RAYS_PER_CHUNK * n * group))
                    .zip(cur.aw.par_chunks_mut(RAYS_PER_CHUNK * n * group * nl))
                    .zip(self.chunks.par_iter_mut())
                    .enumerate()
                    .for_each(|(ci, ((((s, t), pts), aw), ch))| {
                        let mut rng = ChaCha8Rng::seed_from_u64(chunk_seed(cfg.seed, step, k, ci));
                        for r in 0..RAYS_PER_CHUNK {
                            let ray = ci * RAYS_PER_CHUNK + r;
                            let se = &mut s[r * (n + 1)..(r + 1) * (n + 1)];
                            let te = &mut t[r * (n + 1)..(r + 1) * (n + 1)];
                            if ray >= n_rays {
                                for (i, v) in se.iter_mut().enumerate() {
                                    *v = i as f32 / n as f32;
                                }
                                for (a, b) in te.iter_mut().zip(se.iter()) {
                                    *a = warp.t_of_s(*b as f64) as f32;
                                }
                                let base = r * n * group;
                                for p in &mut pts[base..base + n * group] {
                                    *p = [0.5; 3];
                                }
                                for v in &mut aw[base * nl..(base + n * group) * nl] {
                                    *v = 0.0;
                                }
                                continue;
                            }
                            let jitter = if train { rng.random_range(0.0f32..1.0) } else { 0.5 };
                            let prior = rays.prior.get(ray).copied().unwrap_or([f32::NAN; 2]);
                            let guided = k == kn
                                && cfg.depth_guided
                                && prior[0].is_finite()
                                && prior[1] > 0.0
                                && (!train || cfg.guided_share >= 1.0 || rng.random::<f32>() < cfg.guided_share);
                            if frozen_mode && k == kn {
                                // keep se / te from the previous pass
                            } else if guided {
                                let mut e = vec![0.0f64; n + 1];
                                truncated_gaussian_edges(
                                    prior[0] as f64,
                                    prior[1] as f64,
                                    cfg.near.max(1e-6),
                                    cfg.far,
                                    n,
                                    jitter as f64,
                                    &mut e,
                                );
                                for i in 0..=n {
                                    te[i] = e[i] as f32;
                                    se[i] = warp.s_of_t(e[i]) as f32;
                                }
                            } else {
                                match prevl {
                                    None => sample_intervals(&[0.0, 1.0], &[1.0], anneal, n, jitter, se, &mut ch.tmp),
                                    Some(p) => sample_intervals(
                                        &p.s[ray * (np + 1)..(ray + 1) * (np + 1)],
                                        &p.w[ray * np..(ray + 1) * np],
                                        anneal,
                                        n,
                                        jitter,
                                        se,
                                        &mut ch.tmp,
                                    ),
                                }
                                for (a, b) in te.iter_mut().zip(se.iter()) {
                                    *a = warp.t_of_s(*b as f64) as f32;
                                }
                            }
                            let o = rays.o[ray].map(|v| v as f64);
                            let d = rays.d[ray].map(|v| v as f64);
                            let rad = rays.radius[ray] as f64;
                            for i in 0..n {
                                let (t0, t1) = (te[i] as f64, te[i + 1] as f64);
                                let base = (r * n + i) * group;
                                let (rot, rev) = if train {
                                    (rng.random_range(0.0..std::f64::consts::TAU), rng.random_bool(0.5))
                                } else {
                                    eval_pattern(i)
                                };
                                interval_points(
                                    o,
                                    d,
                                    rad,
                                    t0,
                                    t1,
                                    rot,
                                    rev,
                                    group,
                                    (&res, &inv_res),
                                    &mut pts[base..base + group],
                                    &mut aw[base * nl..(base + group) * nl],
                                );
                            }
                        }
                    });
            }
            // (2) encoding, level-major over the whole batch
            let lb = &mut self.lv[k];
            let rows_c = RAYS_PER_CHUNK * n;
            encode_forward_par(
                grid,
                model.grid_params(params, k),
                &lb.pts[..padded * n * group],
                group,
                Some(&lb.aw[..padded * n * group * nl]),
                &mut lb.feat[..padded * n * grid.out_dim()],
                rows_c,
            );
            // (3) MLPs and compositing
            let lf = grid.out_dim();
            let dm = &model.dmlps[k];
            let dp = model.dmlp_params(params, k);
            let cp = model.cmlp_params(params);
            let bgs = &self.bg;
            let outs: Vec<(usize, Composited<f32>)> = self.chunks[..nchunks]
                .par_iter_mut()
                .zip(lb.feat.par_chunks(rows_c * lf))
                .zip(lb.w.par_chunks_mut(RAYS_PER_CHUNK * n))
                .zip(lb.t.par_chunks(RAYS_PER_CHUNK * (n + 1)))
                .enumerate()
                .flat_map_iter(|(ci, (((ch, feat_lm), w), t))| {
                    let lc = &mut ch.lv[k];
                    let nf = grid.features;
                    for l in 0..nl {
                        for i in 0..rows_c {
                            for f in 0..nf {
                                lc.feat[i * lf + l * nf + f] = feat_lm[(l * rows_c + i) * nf + f];
                            }
                        }
                    }
                    let od = mlp_forward(dm, dp, &lc.feat, rows_c, &mut lc.acts_d);
                    let dout = dm.out_dim();
                    for i in 0..rows_c {
                        // clamped at 30 like `min`, but NaN stays NaN (`f32::min` returns 30 for NaN, which hid NaN
                        // parameters as an opaque first sample)
                        let x = lc.acts_d[od + i * dout] - 1.0;
                        lc.sigma[i] = if x > 30.0 { 30.0f32 } else { x }.exp();
                    }
                    let mut res = Vec::new();
                    if k == kn {
                        let de = model.direnc;
                        let cin = model.cmlp.in_dim();
                        let bn = cfg.bottleneck;
                        for r in 0..RAYS_PER_CHUNK {
                            let ray = (ci * RAYS_PER_CHUNK + r).min(n_rays.saturating_sub(1));
                            let mut enc = vec![0.0f32; de];
                            dir_encode(rays.d.get(ray).copied().unwrap_or([0.0, 0.0, 1.0]), cfg.dir_freqs, &mut enc);
                            for j in 0..n {
                                let i = r * n + j;
                                let x = &mut ch.xc[i * cin..(i + 1) * cin];
                                x[..bn].copy_from_slice(&lc.acts_d[od + i * dout + 1..od + i * dout + 1 + bn]);
                                x[bn..].copy_from_slice(&enc);
                            }
                        }
                        let oc = mlp_forward(&model.cmlp, cp, &ch.xc, rows_c, &mut ch.acts_c);
                        for (c, raw) in ch.rgb.iter_mut().zip(&ch.acts_c[oc..oc + rows_c * 3]) {
                            *c = 1.0 / (1.0 + (-raw).exp());
                        }
                    }
                    for r in 0..RAYS_PER_CHUNK {
                        let ray = ci * RAYS_PER_CHUNK + r;
                        let col = if k == kn { Some(&ch.rgb[r * n * 3..(r + 1) * n * 3]) } else { None };
                        let tr = &t[r * (n + 1)..(r + 1) * (n + 1)];
                        let mut o = composite_forward(
                            tr,
                            &lc.sigma[r * n..(r + 1) * n],
                            col,
                            bgs[ray],
                            &mut w[r * n..(r + 1) * n],
                        );
                        o.median = surface_median(o.median, tr, cfg.far as f32);
                        if k == kn && ray < n_rays {
                            res.push((ray, o));
                        }
                    }
                    res.into_iter()
                })
                .collect();
            if k == kn {
                let out = &mut self.out;
                out.rgb.resize(n_rays, [0.0; 3]);
                out.acc.resize(n_rays, 0.0);
                out.median.resize(n_rays, 0.0);
                out.expected.resize(n_rays, 0.0);
                for (ray, o) in outs {
                    out.rgb[ray] = o.rgb;
                    out.acc[ray] = o.acc;
                    out.median[ray] = o.median;
                    out.expected[ray] = o.expected;
                }
            }
        }
    }
}

/// The points of one interval in grid coordinates ([0, 1]^3 after contraction) and their per-level erf weights.
#[allow(clippy::too_many_arguments)]
fn interval_points(
    o: [f64; 3],
    d: [f64; 3],
    radius: f64,
    t0: f64,
    t1: f64,
    rot: f64,
    rev: bool,
    group: usize,
    (res, inv_res): (&[f32], &[f64]),
    pts: &mut [[f32; 3]],
    aw: &mut [f32],
) {
    let nl = res.len();
    let mut p = [[0.0f64; 3]; HEX];
    let mut sc = [0.0f64; HEX];
    if group == HEX {
        hex_points(o, d, radius, t0, t1, rot, rev, &mut p, &mut sc);
    } else {
        let tm = 0.5 * (t0 + t1);
        for a in 0..3 {
            p[0][a] = o[a] + d[a] * tm;
        }
        sc[0] = radius * tm / std::f64::consts::SQRT_2;
    }
    for j in 0..group {
        let (y, iso) = contract(p[j]);
        pts[j] = [((y[0] + 2.0) / 4.0) as f32, ((y[1] + 2.0) / 4.0) as f32, ((y[2] + 2.0) / 4.0) as f32];
        let su = (0.5 * sc[j] * iso / 4.0).max(1e-12);
        erf_weights_f32(su, res, inv_res, &mut aw[j * nl..(j + 1) * nl]);
    }
}
