//! One training step written once over the [`Backend`] seam: proposal resampling, encoding, MLPs,
//! compositing, the losses, the backward pass and Adam, on parameters, gradients and Adam moments that live
//! on the backend (one buffer per tensor of [`Model::tensors`]).
//!
//! Every kernel of the trait runs on the backend. What the trait has no kernel for yet runs on the host
//! between kernels, on copies read back and written again ("host glue"): the host-drawn random numbers (the
//! same streams as [`Workspace::forward`]), the ray warp and the multisample points with their erf weights,
//! depth-guided edges, the level-major / row-major transposes, `exp` / sigmoid activations and their
//! derivatives, the colour head's input (bottleneck and direction encoding), and the per-ray background
//! (composited with a zero background by the kernel, added on the host, and folded into the weight
//! gradient in the backward). It is a correctness reference for the GPU port, not yet a fast path.
//!
//! [`Workspace::forward`]: super::Workspace::forward

use super::*;
use crate::backend::cpu::adam::AdamHyper;

mod ray;
use crate::backend::gpu::composite::RAY_OUT;
use crate::backend::seam::Backend;
pub use ray::ray_backward;

/// One parameter tensor on the backend with its gradient, Adam moments and Adam segments (local offsets).
pub struct Tensor<B: Backend> {
    /// Offset of the tensor in the flat parameter vector.
    pub start: usize,
    /// Values.
    pub p: B::Buffer<f32>,
    /// Gradient (accumulated by the backward, zeroed by Adam).
    pub g: B::Buffer<f32>,
    m: B::Buffer<f32>,
    v: B::Buffer<f32>,
    segments: Vec<Segment>,
}

/// The model's training state on a backend: the tensors of [`Model::tensors`] in order (grids, density MLPs,
/// colour head).
pub struct DeviceState<B: Backend> {
    /// The tensors.
    pub tensors: Vec<Tensor<B>>,
}

impl<B: Backend> DeviceState<B> {
    /// Uploads `params` (and Adam's moments, zero when `None`).
    pub fn upload(b: &B, model: &Model, params: &[f32], adam: Option<(&[f32], &[f32])>) -> Result<Self, B::Error> {
        assert_eq!(params.len(), model.n_params);
        let segs = model.segments();
        let mut tensors = vec![];
        for (name, s, e) in model.tensors() {
            let segments = segs
                .iter()
                .filter(|g| g.start < e && g.end > s)
                .map(|g| Segment { start: g.start.max(s) - s, end: g.end.min(e) - s, l2: g.l2 })
                .collect();
            let (m, v) = match adam {
                Some((m, v)) => (b.upload(&format!("{name}.m"), &m[s..e])?, b.upload(&format!("{name}.v"), &v[s..e])?),
                None => (b.zeros(&format!("{name}.m"), e - s)?, b.zeros(&format!("{name}.v"), e - s)?),
            };
            tensors.push(Tensor {
                start: s,
                p: b.upload(&name, &params[s..e])?,
                g: b.zeros(&format!("{name}.grad"), e - s)?,
                m,
                v,
                segments,
            });
        }
        Ok(Self { tensors })
    }

    fn flat(&self, b: &B, n: usize, f: impl Fn(&Tensor<B>) -> &B::Buffer<f32>) -> Result<Vec<f32>, B::Error> {
        let mut out = vec![0.0f32; n];
        for t in &self.tensors {
            let h = b.read(f(t))?;
            out[t.start..t.start + h.len()].copy_from_slice(&h);
        }
        Ok(out)
    }

    /// The flat parameter vector.
    pub fn params(&self, b: &B, model: &Model) -> Result<Vec<f32>, B::Error> {
        self.flat(b, model.n_params, |t| &t.p)
    }
    /// The flat gradient (as left by [`train_backward`]).
    pub fn grad(&self, b: &B, model: &Model) -> Result<Vec<f32>, B::Error> {
        self.flat(b, model.n_params, |t| &t.g)
    }
    /// Adam's flat first and second moments.
    pub fn moments(&self, b: &B, model: &Model) -> Result<(Vec<f32>, Vec<f32>), B::Error> {
        Ok((self.flat(b, model.n_params, |t| &t.m)?, self.flat(b, model.n_params, |t| &t.v)?))
    }

    /// One Adam step (1-based `step`) on every tensor; the gradients are zeroed.
    pub fn adam(&mut self, b: &B, step: u64, lr: f64, h: &AdamHyper) -> Result<(), B::Error> {
        for t in &mut self.tensors {
            b.adam_step(&mut t.p, &mut t.g, &mut t.m, &mut t.v, step, lr, h, &t.segments)?;
        }
        Ok(())
    }
}

/// Buffers of one level for a batch.
struct Level<B: Backend> {
    n: usize,
    s: B::Buffer<f32>,
    t: B::Buffer<f32>,
    pts: B::Buffer<[f32; 3]>,
    aw: B::Buffer<f32>,
    feat_lm: B::Buffer<f32>,
    feat: B::Buffer<f32>,
    acts: B::Buffer<f32>,
    sigma: B::Buffer<f32>,
    w: B::Buffer<f32>,
    out: B::Buffer<f32>,
    g_w: B::Buffer<f32>,
    g_sigma: B::Buffer<f32>,
    gout: B::Buffer<f32>,
    gfeat: B::Buffer<f32>,
    gfeat_lm: B::Buffer<f32>,
    jitter: B::Buffer<f32>,
    // host copies the glue needs again in the backward
    h_sigma: Vec<f32>,
    h_gout: Vec<f32>,
}

/// Backend buffers for a training batch of exactly `rays` rays.
pub struct StepWorkspace<B: Backend> {
    rays: usize,
    lv: Vec<Level<B>>,
    s0: B::Buffer<f32>,
    w0: B::Buffer<f32>,
    xc: B::Buffer<f32>,
    acts_c: B::Buffer<f32>,
    rgb: B::Buffer<f32>,
    g_c: B::Buffer<f32>,
    g_out_c: B::Buffer<f32>,
    g_xc: B::Buffer<f32>,
    pred: B::Buffer<f32>,
    target: B::Buffer<f32>,
    g_rgb: B::Buffer<f32>,
    no_rgb_grad: B::Buffer<f32>,
    rgb_loss: B::Buffer<f32>,
    ray_loss: B::Buffer<f32>,
    scratch: B::Buffer<f32>,
    h_rgb: Vec<f32>,
    bg: Vec<[f32; 3]>,
}

/// Every buffer a training step allocates (the tensors' values, gradients and Adam moments, and the batch
/// buffers of [`StepWorkspace::new`], which allocates exactly these), as name, elements and element size.
fn buffer_lens(model: &Model, rays: usize) -> Vec<(String, usize, usize)> {
    let f = std::mem::size_of::<f32>();
    let mut v = vec![];
    for (name, s, e) in model.tensors() {
        for suffix in ["", ".grad", ".m", ".v"] {
            v.push((format!("{name}{suffix}"), e - s, f));
        }
    }
    let g = model.group();
    for (k, (grid, &n)) in model.grids.iter().zip(&model.samples).enumerate() {
        let rows = rays * n;
        let (lf, dm) = (grid.out_dim(), &model.dmlps[k]);
        let lens = [
            ("s", rays * (n + 1)),
            ("t", rays * (n + 1)),
            ("aw", rows * g * grid.num_levels()),
            ("feat_lm", rows * lf),
            ("feat", rows * lf),
            ("acts", dm.act_len(rows)),
            ("sigma", rows),
            ("w", rows),
            ("out", rays * RAY_OUT),
            ("g_w", rows),
            ("g_sigma", rows),
            ("gout", rows * dm.out_dim()),
            ("gfeat", rows * lf),
            ("gfeat_lm", rows * lf),
            ("jitter", rays),
        ];
        for (name, len) in lens {
            v.push((format!("level{k}.{name}"), len, f));
        }
        v.push((format!("level{k}.pts"), rows * g, 3 * f));
    }
    let rk = rays * model.samples[model.num_levels() - 1];
    let maxw = model.dmlps.iter().chain(std::iter::once(&model.cmlp)).flat_map(|m| m.dims.iter().copied()).max();
    let max_rows = rays * model.samples.iter().max().copied().unwrap_or(1);
    let lens = [
        ("s0", rays * 2),
        ("w0", rays),
        ("xc", rk * model.cmlp.in_dim()),
        ("acts_c", model.cmlp.act_len(rk)),
        ("rgb", rk * 3),
        ("g_c", rk * 3),
        ("g_out_c", rk * 3),
        ("g_xc", rk * model.cfg.bottleneck.max(1)),
        ("pred", rays * 3),
        ("target", rays * 3),
        ("g_rgb", rays * 3),
        ("no_rgb_grad", rays * 3),
        ("rgb_loss", rays * 2),
        ("ray_loss", rays),
        ("mlp_scratch", 2 * max_rows * maxw.unwrap_or(1)),
    ];
    v.extend(lens.into_iter().map(|(n, l)| (n.to_string(), l, f)));
    v
}

/// The bytes of every buffer of a training step of `rays` rays (see [`buffer_lens`]), for checks against a
/// device's limits before anything is allocated.
pub fn buffer_plan(model: &Model, rays: usize) -> Vec<(String, u64)> {
    buffer_lens(model, rays).into_iter().map(|(n, l, e)| (n, (l.max(1) * e) as u64)).collect()
}

impl<B: Backend> StepWorkspace<B> {
    /// Buffers for batches of `rays` rays (the batch buffers of [`buffer_plan`]).
    pub fn new(b: &B, model: &Model, rays: usize) -> Result<Self, B::Error> {
        let lens: std::collections::HashMap<String, usize> =
            buffer_lens(model, rays).into_iter().map(|(n, l, _)| (n, l)).collect();
        let len = |name: &str| *lens.get(name).unwrap_or_else(|| panic!("buffer `{name}` is not in the plan"));
        let mut lv = vec![];
        for (k, &n) in model.samples.iter().enumerate() {
            let name = |s: &str| format!("level{k}.{s}");
            let z = |s: &str| b.zeros::<f32>(&name(s), len(&name(s)));
            lv.push(Level {
                n,
                s: z("s")?,
                t: z("t")?,
                pts: b.zeros(&name("pts"), len(&name("pts")))?,
                aw: z("aw")?,
                feat_lm: z("feat_lm")?,
                feat: z("feat")?,
                acts: z("acts")?,
                sigma: z("sigma")?,
                w: z("w")?,
                out: z("out")?,
                g_w: z("g_w")?,
                g_sigma: z("g_sigma")?,
                gout: z("gout")?,
                gfeat: z("gfeat")?,
                gfeat_lm: z("gfeat_lm")?,
                jitter: z("jitter")?,
                h_sigma: vec![0.0; len(&name("sigma"))],
                h_gout: vec![0.0; len(&name("gout"))],
            });
        }
        let z = |s: &str| b.zeros::<f32>(s, len(s));
        let s0: Vec<f32> = (0..rays).flat_map(|_| [0.0f32, 1.0]).collect();
        debug_assert_eq!(s0.len(), len("s0"));
        Ok(Self {
            rays,
            lv,
            s0: b.upload("s0", &s0)?,
            w0: b.upload("w0", &vec![1.0f32; len("w0")])?,
            xc: z("xc")?,
            acts_c: z("acts_c")?,
            rgb: z("rgb")?,
            g_c: z("g_c")?,
            g_out_c: z("g_out_c")?,
            g_xc: z("g_xc")?,
            pred: z("pred")?,
            target: z("target")?,
            g_rgb: z("g_rgb")?,
            no_rgb_grad: z("no_rgb_grad")?,
            rgb_loss: z("rgb_loss")?,
            ray_loss: z("ray_loss")?,
            scratch: z("mlp_scratch")?,
            h_rgb: vec![0.0; len("rgb")],
            bg: vec![[0.0; 3]; rays],
        })
    }

    /// Rays per batch.
    pub fn rays(&self) -> usize {
        self.rays
    }
}

/// The random numbers of one level, drawn on the host in the order of [`Workspace::forward`]'s chunks.
struct Draws {
    jitter: Vec<f32>,
    guided: Vec<bool>,
    rot: Vec<(f64, bool)>,
}

fn draws(model: &Model, rays: &Rays, k: usize, pass: Pass) -> Draws {
    let cfg = &model.cfg;
    let (n, nr, kn) = (model.samples[k], rays.len(), model.num_levels() - 1);
    let has_prior = |ray: usize| {
        let prior = rays.prior.get(ray).copied().unwrap_or([f32::NAN; 2]);
        k == kn && cfg.depth_guided && prior[0].is_finite() && prior[1] > 0.0
    };
    let Pass::Train { step, .. } = pass else {
        // evaluation, as `Workspace::forward` in `Mode::Eval`: the middle of each stratum, every ray with a prior
        // guided, and the two hexagonal patterns alternating along the ray
        return Draws {
            jitter: vec![0.5; nr],
            guided: (0..nr).map(has_prior).collect(),
            rot: (0..nr).flat_map(|_| (0..n).map(eval_pattern)).collect(),
        };
    };
    let mut d = Draws { jitter: vec![0.0; nr], guided: vec![false; nr], rot: Vec::with_capacity(nr * n) };
    for ci in 0..nr.div_ceil(RAYS_PER_CHUNK) {
        let mut rng = ChaCha8Rng::seed_from_u64(chunk_seed(cfg.seed, step, k, ci));
        for ray in ci * RAYS_PER_CHUNK..((ci + 1) * RAYS_PER_CHUNK).min(nr) {
            d.jitter[ray] = rng.random_range(0.0f32..1.0);
            d.guided[ray] = has_prior(ray) && (cfg.guided_share >= 1.0 || rng.random::<f32>() < cfg.guided_share);
            for _ in 0..n {
                d.rot.push((rng.random_range(0.0..std::f64::consts::TAU), rng.random_bool(0.5)));
            }
        }
    }
    d
}

/// Level-major (`L` x rows x `F`) to row-major (rows x `L F`), or back with `back`.
fn transpose(src: &[f32], rows: usize, nl: usize, nf: usize, back: bool) -> Vec<f32> {
    let mut dst = vec![0.0f32; src.len()];
    let lf = nl * nf;
    for l in 0..nl {
        for i in 0..rows {
            for f in 0..nf {
                let (lm, rm) = ((l * rows + i) * nf + f, i * lf + l * nf + f);
                if back {
                    dst[lm] = src[rm];
                } else {
                    dst[rm] = src[lm];
                }
            }
        }
    }
    dst
}

/// What a forward pass over the seam is for (as [`Mode`] for [`Workspace::forward`]).
#[derive(Clone, Copy, Debug)]
pub enum Pass {
    /// Training at fraction `frac` of the schedule and iteration `step` (random jitter and patterns).
    Train { frac: f64, step: u64 },
    /// Rendering (no randomness; the proposals' weights unannealed).
    Eval,
}

/// Training forward pass over `rays` at fraction `frac` of the schedule and iteration `step` (as
/// [`Workspace::forward`] in [`Mode::Train`]), backgrounds `bg` per ray.
#[allow(clippy::too_many_arguments)]
pub fn train_forward<B: Backend>(
    b: &B,
    model: &Model,
    st: &DeviceState<B>,
    ws: &mut StepWorkspace<B>,
    rays: &Rays,
    bg: &[[f32; 3]],
    frac: f64,
    step: u64,
) -> Result<(), B::Error> {
    forward(b, model, st, ws, rays, bg, Pass::Train { frac, step })
}

/// The forward pass over `rays` (exactly the workspace's batch) for `pass`, backgrounds `bg` per ray; the last
/// level's per-ray outputs are left on the backend ([`StepWorkspace::composited`] reads them).
pub fn forward<B: Backend>(
    b: &B,
    model: &Model,
    st: &DeviceState<B>,
    ws: &mut StepWorkspace<B>,
    rays: &Rays,
    bg: &[[f32; 3]],
    pass: Pass,
) -> Result<(), B::Error> {
    let nr = rays.len();
    assert!(nr == ws.rays && bg.len() == nr, "a batch of {nr} rays for a workspace of {}", ws.rays);
    ws.bg.copy_from_slice(bg);
    let cfg = &model.cfg;
    let warp = RayWarp::new(cfg.near, cfg.far, cfg.ladder_lambda, cfg.ladder_premult);
    let (group, kn) = (model.group(), model.num_levels() - 1);
    let anneal = match pass {
        Pass::Train { frac, .. } => {
            let x = frac.clamp(0.0, 1.0);
            (10.0 * x / (9.0 * x + 1.0)) as f32
        }
        Pass::Eval => 1.0,
    };
    for k in 0..=kn {
        let grid = &model.grids[k];
        let (n, nl, nf) = (model.samples[k], grid.num_levels(), grid.features);
        let rows = nr * n;
        let dr = draws(model, rays, k, pass);
        let (prev, cur) = ws.lv.split_at_mut(k);
        let lb = &mut cur[0];
        // (1) intervals on the backend; edges to distances, depth-guided rays, multisample points on the host
        b.write(&mut lb.jitter, &dr.jitter)?;
        match prev.last() {
            None => b.sample_intervals(nr, 1, n, &ws.s0, &ws.w0, anneal, &lb.jitter, &mut lb.s)?,
            Some(p) => b.sample_intervals(nr, p.n, n, &p.s, &p.w, anneal, &lb.jitter, &mut lb.s)?,
        }
        let mut s = b.read(&lb.s)?;
        let mut t = vec![0.0f32; nr * (n + 1)];
        let res: Vec<f32> = grid.levels.iter().map(|l| l.res as f32).collect();
        let inv_res: Vec<f64> = res.iter().map(|&r| 1.0 / r as f64).collect();
        let mut pts = vec![[0.0f32; 3]; rows * group];
        let mut aw = vec![0.0f32; rows * group * nl];
        let per_ray = s
            .par_chunks_mut(n + 1)
            .zip(t.par_chunks_mut(n + 1))
            .zip(pts.par_chunks_mut(n * group))
            .zip(aw.par_chunks_mut(n * group * nl));
        per_ray.enumerate().for_each(|(ray, (((se, te), pr), ar))| {
            if dr.guided[ray] {
                let prior = rays.prior[ray];
                let mut e = vec![0.0f64; n + 1];
                let (mu, sd, jit) = (prior[0] as f64, prior[1] as f64, dr.jitter[ray] as f64);
                truncated_gaussian_edges(mu, sd, cfg.near.max(1e-6), cfg.far, n, jit, &mut e);
                for i in 0..=n {
                    te[i] = e[i] as f32;
                    se[i] = warp.s_of_t(e[i]) as f32;
                }
            } else {
                for (a, v) in te.iter_mut().zip(se.iter()) {
                    *a = warp.t_of_s(*v as f64) as f32;
                }
            }
            let (o, d) = (rays.o[ray].map(|v| v as f64), rays.d[ray].map(|v| v as f64));
            for i in 0..n {
                let (rot, rev) = dr.rot[ray * n + i];
                let (t0, t1) = (te[i] as f64, te[i + 1] as f64);
                let (p, a) = (&mut pr[i * group..(i + 1) * group], &mut ar[i * group * nl..(i + 1) * group * nl]);
                interval_points(o, d, rays.radius[ray] as f64, t0, t1, rot, rev, group, (&res, &inv_res), p, a);
            }
        });
        if dr.guided.iter().any(|g| *g) {
            b.write(&mut lb.s, &s)?;
        }
        b.write(&mut lb.t, &t)?;
        b.write(&mut lb.pts, &pts)?;
        b.write(&mut lb.aw, &aw)?;
        // (2) encoding, level-major over the batch, then row-major for the MLP
        b.encode_forward(grid, &st.tensors[k].p, &lb.pts, group, Some(&lb.aw), &mut lb.feat_lm)?;
        let feat = transpose(&b.read(&lb.feat_lm)?, rows, nl, nf, false);
        b.write(&mut lb.feat, &feat)?;
        // (3) density MLP, colour head, compositing
        let dm = &model.dmlps[k];
        let od = b.mlp_forward(dm, &st.tensors[kn + 1 + k].p, &lb.feat, rows, &mut lb.acts)?;
        let acts = b.read(&lb.acts)?;
        let dout = dm.out_dim();
        for i in 0..rows {
            // as Workspace::forward: clamped at 30, NaN stays NaN
            let x = acts[od + i * dout] - 1.0;
            lb.h_sigma[i] = if x > 30.0 { 30.0f32 } else { x }.exp();
        }
        b.write(&mut lb.sigma, &lb.h_sigma)?;
        let rgb = if k == kn {
            let (de, cin, bn) = (model.direnc, model.cmlp.in_dim(), cfg.bottleneck);
            let mut xc = vec![0.0f32; rows * cin];
            let mut enc = vec![0.0f32; de];
            for ray in 0..nr {
                dir_encode(rays.d[ray], cfg.dir_freqs, &mut enc);
                for j in 0..n {
                    let i = ray * n + j;
                    let x = &mut xc[i * cin..(i + 1) * cin];
                    x[..bn].copy_from_slice(&acts[od + i * dout + 1..od + i * dout + 1 + bn]);
                    x[bn..].copy_from_slice(&enc);
                }
            }
            b.write(&mut ws.xc, &xc)?;
            let oc = b.mlp_forward(&model.cmlp, &st.tensors[2 * kn + 2].p, &ws.xc, rows, &mut ws.acts_c)?;
            let ac = b.read(&ws.acts_c)?;
            for (c, raw) in ws.h_rgb.iter_mut().zip(&ac[oc..oc + rows * 3]) {
                *c = 1.0 / (1.0 + (-raw).exp());
            }
            b.write(&mut ws.rgb, &ws.h_rgb)?;
            Some(&ws.rgb)
        } else {
            None
        };
        b.composite_forward(nr, n, &lb.t, &lb.sigma, rgb, [0.0; 3], &mut lb.w, &mut lb.out)?;
    }
    Ok(())
}

/// Training backward after [`train_forward`]: the losses against `target`, every parameter's gradient added
/// into the state's gradients (as [`Workspace::backward`]). Returns the batch-mean loss terms.
pub fn train_backward<B: Backend>(
    b: &B,
    model: &Model,
    st: &mut DeviceState<B>,
    ws: &mut StepWorkspace<B>,
    target: &[[f32; 3]],
) -> Result<StepLosses, B::Error> {
    let nr = ws.rays;
    assert_eq!(target.len(), nr);
    let cfg = &model.cfg;
    let (kn, group) = (model.num_levels() - 1, model.group());
    let bf = nr as f32;
    let nk = model.samples[kn];
    // losses per ray; partial sums per chunk of RAYS_PER_CHUNK rays, then over chunks (the CPU step's order)
    let out = b.read(&ws.lv[kn].out)?;
    let mut pred = vec![0.0f32; nr * 3];
    for ray in 0..nr {
        let acc = out[ray * RAY_OUT + 3];
        for c in 0..3 {
            pred[ray * 3 + c] = out[ray * RAY_OUT + c] + (1.0 - acc) * ws.bg[ray][c];
        }
    }
    b.write(&mut ws.pred, &pred)?;
    let tflat: Vec<f32> = target.iter().flatten().copied().collect();
    b.write(&mut ws.target, &tflat)?;
    let eps = cfg.charbonnier_eps as f32;
    b.rgb_losses(nr, &ws.pred, &ws.target, eps, 1.0 / (3.0 * bf), &mut ws.g_rgb, &mut ws.rgb_loss)?;
    let lrgb = b.read(&ws.rgb_loss)?;
    let zeros = |len: usize| vec![0.0f32; len];
    {
        let l = &mut ws.lv[kn];
        b.write(&mut l.g_w, &zeros(nr * nk))?;
        b.distortion(nr, nk, &l.s, &l.w, cfg.distortion_weight as f32 / bf, &mut l.g_w, &mut ws.ray_loss)?;
    }
    let ldist = b.read(&ws.ray_loss)?;
    let mut linter = vec![vec![0.0f32; nr]; kn];
    let (nerf, props) = ws.lv.split_last_mut().expect("levels");
    for (k, l) in props.iter_mut().enumerate() {
        let n = l.n;
        b.write(&mut l.g_w, &zeros(nr * n))?;
        let (radius, scale) = (cfg.interlevel_blurs[k] as f32, cfg.interlevel_weight as f32 / (bf * n as f32));
        b.interlevel(
            nr,
            nk,
            n,
            &nerf.s,
            &nerf.w,
            &l.s,
            &l.w,
            radius,
            f32::EPSILON,
            scale,
            &mut l.g_w,
            &mut ws.ray_loss,
        )?;
        linter[k] = b.read(&ws.ray_loss)?;
        b.composite_backward(
            nr,
            n,
            &l.t,
            &l.sigma,
            None,
            [0.0; 3],
            &l.w,
            &ws.no_rgb_grad,
            Some(&l.g_w),
            &mut l.g_sigma,
            None,
        )?;
        sigma_to_raw(b, l, 1)?;
        b.write(&mut l.gout, &l.h_gout)?;
    }
    let mut total = [0.0f64; 4];
    for ci in 0..nr.div_ceil(RAYS_PER_CHUNK) {
        let mut part = [0.0f64; 4];
        for ray in ci * RAYS_PER_CHUNK..((ci + 1) * RAYS_PER_CHUNK).min(nr) {
            part[0] += lrgb[ray * 2] as f64 / 3.0;
            for c in 0..3 {
                let e = (pred[ray * 3 + c] - target[ray][c]) as f64;
                part[1] += e * e / 3.0;
            }
            part[2] += ldist[ray] as f64;
            for (k, li) in linter.iter().enumerate() {
                part[3] += li[ray] as f64 / model.samples[k] as f64;
            }
        }
        for i in 0..4 {
            total[i] += part[i];
        }
    }
    // the NeRF level: the per-ray background folded into the weight gradient (d rgb / d w_i = c_i - bg)
    let g_rgb = b.read(&ws.g_rgb)?;
    let mut gw = b.read(&nerf.g_w)?;
    for ray in 0..nr {
        let gb: f32 = (0..3).map(|c| g_rgb[ray * 3 + c] * ws.bg[ray][c]).sum();
        for v in &mut gw[ray * nk..(ray + 1) * nk] {
            *v -= gb;
        }
    }
    b.write(&mut nerf.g_w, &gw)?;
    nerf_head_backward(b, model, st, ws, None)?;
    let (dst, _) = st.tensors.split_at_mut(2 * kn + 2);
    // density MLPs and grids of every level
    let (grids, dmlps) = dst.split_at_mut(kn + 1);
    for (k, l) in ws.lv.iter_mut().enumerate() {
        let (grid, dm, rows) = (&model.grids[k], &model.dmlps[k], nr * l.n);
        let gx = Some((&mut l.gfeat, grid.out_dim()));
        let d = &mut dmlps[k];
        b.mlp_backward(dm, &d.p, &l.feat, rows, &l.acts, &l.gout, &mut d.g, gx, &mut ws.scratch)?;
        let glm = transpose(&b.read(&l.gfeat)?, rows, grid.num_levels(), grid.features, true);
        b.write(&mut l.gfeat_lm, &glm)?;
        b.encode_backward(grid, &l.pts, group, Some(&l.aw), &l.gfeat_lm, &mut grids[k].g)?;
    }
    let nb = nr.max(1) as f64;
    Ok(StepLosses { data: total[0] / nb, mse: total[1] / nb, distortion: total[2] / nb, interlevel: total[3] / nb })
}

/// The NeRF level's backward from the colour gradient on the backend (`g_rgb`) and the weight gradient (`g_w`,
/// the background folded in) through the compositing and the colour head, into the level's output gradient
/// (`gout`: the density column and the bottleneck); the colour head's input gradient goes into `full` (all its
/// input columns, for the rays' backward) or else the workspace's bottleneck-wide `g_xc`, and is returned.
fn nerf_head_backward<B: Backend>(
    b: &B,
    model: &Model,
    st: &mut DeviceState<B>,
    ws: &mut StepWorkspace<B>,
    full: Option<&mut B::Buffer<f32>>,
) -> Result<Vec<f32>, B::Error> {
    let kn = model.num_levels() - 1;
    let StepWorkspace { rays, lv, xc, acts_c, rgb, g_c, g_out_c, g_xc, g_rgb, scratch, h_rgb, .. } = ws;
    let nerf = lv.last_mut().expect("levels");
    let (nr, nk) = (*rays, nerf.n);
    b.composite_backward(
        nr,
        nk,
        &nerf.t,
        &nerf.sigma,
        Some(rgb),
        [0.0; 3],
        &nerf.w,
        g_rgb,
        Some(&nerf.g_w),
        &mut nerf.g_sigma,
        Some(g_c),
    )?;
    let dout = model.dmlps[kn].out_dim();
    sigma_to_raw(b, nerf, dout)?;
    let gc = b.read(g_c)?;
    let goc: Vec<f32> = gc.iter().zip(h_rgb.iter()).map(|(g, c)| g * c * (1.0 - c)).collect();
    b.write(g_out_c, &goc)?;
    let (rows, bn) = (nr * nk, model.cfg.bottleneck);
    let (gx, cols) = match full {
        Some(g) => (g, model.cmlp.in_dim()),
        None => (g_xc, bn),
    };
    let ct = &mut st.tensors[2 * kn + 2];
    b.mlp_backward(&model.cmlp, &ct.p, xc, rows, acts_c, g_out_c, &mut ct.g, Some((&mut *gx, cols)), scratch)?;
    let host = b.read(gx)?;
    for i in 0..rows {
        nerf.h_gout[i * dout + 1..(i + 1) * dout].copy_from_slice(&host[i * cols..i * cols + bn]);
    }
    b.write(&mut nerf.gout, &nerf.h_gout)?;
    Ok(host)
}

/// The density column of the level's output gradient from `g_sigma` (as the CPU step's `sigma_to_raw`):
/// sigma = exp(raw - 1), so d / d raw = sigma (zero where the forward clamped).
fn sigma_to_raw<B: Backend>(b: &B, l: &mut Level<B>, dout: usize) -> Result<(), B::Error> {
    let gs = b.read(&l.g_sigma)?;
    for (i, (g, s)) in gs.iter().zip(&l.h_sigma).enumerate() {
        l.h_gout[i * dout] = g * s * (*s < 1.0e13) as u8 as f32;
    }
    Ok(())
}

/// One whole training step (forward, backward, Adam at 1-based iteration `step + 1` with `lr`).
#[allow(clippy::too_many_arguments)]
pub fn train_step<B: Backend>(
    b: &B,
    model: &Model,
    st: &mut DeviceState<B>,
    ws: &mut StepWorkspace<B>,
    rays: &Rays,
    target: &[[f32; 3]],
    bg: &[[f32; 3]],
    frac: f64,
    step: u64,
    lr: f64,
) -> Result<StepLosses, B::Error> {
    train_forward(b, model, st, ws, rays, bg, frac, step)?;
    let l = train_backward(b, model, st, ws, target)?;
    let cfg = &model.cfg;
    let h = AdamHyper { beta1: cfg.beta1, beta2: cfg.beta2, eps: cfg.adam_eps };
    st.adam(b, step + 1, lr, &h)?;
    Ok(l)
}

/// Per grid entry, the sum of the absolute values of its gradient's contributions in the last
/// [`train_backward`] (the encoding backward of `|d loss / d features|`; its weights are non-negative), as the
/// scale of a tolerance on gradients summed in another order (atomics); zero for MLP entries. Flat layout.
pub fn grid_grad_magnitude<B: Backend>(b: &B, model: &Model, ws: &StepWorkspace<B>) -> Result<Vec<f32>, B::Error> {
    let mut out = vec![0.0f32; model.n_params];
    for (k, (grid, l)) in model.grids.iter().zip(&ws.lv).enumerate() {
        let g: Vec<f32> = b.read(&l.gfeat_lm)?.iter().map(|v| v.abs()).collect();
        let gb = b.upload("abs_gfeat", &g)?;
        let mut acc = b.zeros::<f32>("abs_grad", grid.params)?;
        b.encode_backward(grid, &l.pts, model.group(), Some(&l.aw), &gb, &mut acc)?;
        let o = model.grid_off[k];
        out[o..o + grid.params].copy_from_slice(&b.read(&acc)?);
    }
    Ok(out)
}

impl<B: Backend> StepWorkspace<B> {
    /// The last level's result per ray after [`forward`], as [`Workspace::forward`] leaves it: the colour over
    /// the batch's backgrounds, and the median distance `NaN` where it lies in the last interval and that ends
    /// at `far` (see [`surface_median`]).
    pub fn composited(&self, b: &B, model: &Model) -> Result<Vec<Composited<f32>>, B::Error> {
        let l = self.lv.last().expect("levels");
        let (out, t, n) = (b.read(&l.out)?, b.read(&l.t)?, l.n);
        let far = model.cfg.far as f32;
        Ok((0..self.rays)
            .map(|ray| {
                let mut o = crate::backend::gpu::composite::ray_output(&out, ray);
                for c in 0..3 {
                    o.rgb[c] += (1.0 - o.acc) * self.bg[ray][c];
                }
                o.median = surface_median(o.median, &t[ray * (n + 1)..(ray + 1) * (n + 1)], far);
                o
            })
            .collect())
    }

    /// Host copies of the named intermediate buffers of the last step, in pipeline order (for tests that
    /// compare two backends stage by stage).
    pub fn stages(&self, b: &B) -> Result<Vec<(String, Vec<f32>)>, B::Error> {
        let mut v = vec![];
        for (k, l) in self.lv.iter().enumerate() {
            for (name, buf) in [("s", &l.s), ("t", &l.t), ("aw", &l.aw), ("feat", &l.feat), ("sigma", &l.sigma)] {
                v.push((format!("level{k}.{name}"), b.read(buf)?));
            }
            v.push((format!("level{k}.w"), b.read(&l.w)?));
        }
        v.push(("rgb".into(), b.read(&self.rgb)?));
        v.push(("g_rgb".into(), b.read(&self.g_rgb)?));
        for (k, l) in self.lv.iter().enumerate() {
            for (name, buf) in [("g_w", &l.g_w), ("g_sigma", &l.g_sigma), ("gout", &l.gout), ("gfeat", &l.gfeat)] {
                v.push((format!("level{k}.{name}"), b.read(buf)?));
            }
        }
        Ok(v)
    }
}
