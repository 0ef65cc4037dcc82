//! The canonical step of [`crate::peer_step`] written over the field's [`Backend`] seam, for `bench field
//! --preset peer` on the GPU: the same work (midpoint samples, the instant-ngp hash grid, density MLP, colour
//! MLP, compositing, MSE, backward, Adam over every parameter) and the same initialisation as
//! [`PeerTrainer`]. The encoding, both MLPs (forward and backward), compositing (forward and backward) and
//! Adam run on the backend; the sample points, the transposes between the level-major encoding and the
//! row-major MLP input, the activations and the MSE gradient run on the host between kernels (as in
//! `nevstereo_field::model::step`). On the `Cpu` backend it is checked against [`PeerTrainer`] in the tests below.

use crate::peer_step::{DIRENC, GEO, PeerConfig, PeerTrainer, dir_enc16};
use nevstereo_field::backend::Backend;
use nevstereo_field::backend::cpu::adam::{AdamHyper, Segment};
use nevstereo_field::backend::cpu::encode::GridLayout;
use nevstereo_field::backend::cpu::mlp::MlpLayout;
use nevstereo_field::backend::gpu::composite::RAY_OUT;

struct Param<B: Backend> {
    p: B::Buffer<f32>,
    g: B::Buffer<f32>,
    m: B::Buffer<f32>,
    v: B::Buffer<f32>,
    len: usize,
}

/// The canonical trainer on a backend's buffers.
pub struct PeerSeam<'a, B: Backend> {
    b: &'a B,
    /// The configuration.
    pub cfg: PeerConfig,
    grid: GridLayout,
    dmlp: MlpLayout,
    cmlp: MlpLayout,
    /// Grid, density MLP, colour MLP.
    tensors: Vec<Param<B>>,
    step: u64,
    pts: B::Buffer<[f32; 3]>,
    feat_lm: B::Buffer<f32>,
    feat: B::Buffer<f32>,
    acts_d: B::Buffer<f32>,
    xc: B::Buffer<f32>,
    acts_c: B::Buffer<f32>,
    t: B::Buffer<f32>,
    sigma: B::Buffer<f32>,
    rgb: B::Buffer<f32>,
    w: B::Buffer<f32>,
    out: B::Buffer<f32>,
    g_rgb: B::Buffer<f32>,
    g_sigma: B::Buffer<f32>,
    g_c: B::Buffer<f32>,
    g_out_c: B::Buffer<f32>,
    g_xc: B::Buffer<f32>,
    g_out_d: B::Buffer<f32>,
    gfeat: B::Buffer<f32>,
    gfeat_lm: B::Buffer<f32>,
    scratch: B::Buffer<f32>,
}

fn transpose(src: &[f32], rows: usize, nl: usize, nf: usize, back: bool) -> Vec<f32> {
    let mut dst = vec![0.0f32; src.len()];
    for l in 0..nl {
        for i in 0..rows {
            for f in 0..nf {
                let (lm, rm) = ((l * rows + i) * nf + f, i * nl * nf + l * nf + f);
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

impl<'a, B: Backend> PeerSeam<'a, B> {
    /// The trainer for `cfg` with [`PeerTrainer::new`]'s initialisation for `seed`.
    pub fn new(b: &'a B, cfg: PeerConfig, seed: u64) -> Result<Self, B::Error> {
        let host = PeerTrainer::new(cfg.clone(), seed);
        let (grid, dmlp, cmlp) = host.layouts();
        let (grid, dmlp, cmlp) = (grid.clone(), dmlp.clone(), cmlp.clone());
        let p = host.params();
        let mut tensors = vec![];
        let mut at = 0;
        for (name, len) in [("peer.grid", grid.params), ("peer.density", dmlp.params), ("peer.color", cmlp.params)] {
            tensors.push(Param {
                p: b.upload(name, &p[at..at + len])?,
                g: b.zeros(&format!("{name}.grad"), len)?,
                m: b.zeros(&format!("{name}.m"), len)?,
                v: b.zeros(&format!("{name}.v"), len)?,
                len,
            });
            at += len;
        }
        let (nr, s) = (cfg.rays, cfg.samples);
        let rows = nr * s;
        let lf = grid.out_dim();
        let delta = 2.0 / s as f32;
        let t: Vec<f32> = (0..nr).flat_map(|_| (0..=s).map(move |k| 0.5 + k as f32 * delta)).collect();
        let z = |name: &str, len: usize| b.zeros::<f32>(name, len);
        Ok(Self {
            b,
            pts: b.zeros("peer.pts", rows)?,
            feat_lm: z("peer.feat_lm", rows * lf)?,
            feat: z("peer.feat", rows * lf)?,
            acts_d: z("peer.acts_d", dmlp.act_len(rows))?,
            xc: z("peer.xc", rows * (GEO + DIRENC))?,
            acts_c: z("peer.acts_c", cmlp.act_len(rows))?,
            t: b.upload("peer.t", &t)?,
            sigma: z("peer.sigma", rows)?,
            rgb: z("peer.rgb", rows * 3)?,
            w: z("peer.w", rows)?,
            out: z("peer.out", nr * RAY_OUT)?,
            g_rgb: z("peer.g_rgb", nr * 3)?,
            g_sigma: z("peer.g_sigma", rows)?,
            g_c: z("peer.g_c", rows * 3)?,
            g_out_c: z("peer.g_out_c", rows * 3)?,
            g_xc: z("peer.g_xc", rows * GEO)?,
            g_out_d: z("peer.g_out_d", rows * (1 + GEO))?,
            gfeat: z("peer.gfeat", rows * lf)?,
            gfeat_lm: z("peer.gfeat_lm", rows * lf)?,
            scratch: z("peer.mlp_scratch", 2 * rows * 64.max(lf))?,
            tensors,
            step: 0,
            grid,
            dmlp,
            cmlp,
            cfg,
        })
    }

    /// Number of parameters.
    pub fn num_params(&self) -> usize {
        self.tensors.iter().map(|t| t.len).sum()
    }

    /// The flat parameters (grid, density MLP, colour MLP).
    pub fn params(&self) -> Result<Vec<f32>, B::Error> {
        let mut v = vec![];
        for t in &self.tensors {
            v.extend(self.b.read(&t.p)?);
        }
        Ok(v)
    }

    /// One training step (as [`PeerTrainer::step`]); returns the MSE loss.
    pub fn step(&mut self, o: &[[f32; 3]], d: &[[f32; 3]], target: &[[f32; 3]]) -> Result<f64, B::Error> {
        let b = self.b;
        let (nr, s) = (self.cfg.rays, self.cfg.samples);
        assert!(o.len() == nr && d.len() == nr && target.len() == nr);
        let rows = nr * s;
        let (nl, nf) = (self.grid.num_levels(), self.grid.features);
        let delta = 2.0 / s as f32;
        let mut pts = vec![[0.0f32; 3]; rows];
        for r in 0..nr {
            for k in 0..s {
                let t = 0.5 + (k as f32 + 0.5) * delta;
                for a in 0..3 {
                    pts[r * s + k][a] = ((o[r][a] + d[r][a] * t) * 0.25 + 0.5).clamp(0.0, 1.0 - 1e-6);
                }
            }
        }
        b.write(&mut self.pts, &pts)?;
        let (gt, rest) = self.tensors.split_at_mut(1);
        let (dt, ct) = rest.split_at_mut(1);
        let (gt, dt, ct) = (&mut gt[0], &mut dt[0], &mut ct[0]);
        b.encode_forward(&self.grid, &gt.p, &self.pts, 1, None, &mut self.feat_lm)?;
        b.write(&mut self.feat, &transpose(&b.read(&self.feat_lm)?, rows, nl, nf, false))?;
        let od = b.mlp_forward(&self.dmlp, &dt.p, &self.feat, rows, &mut self.acts_d)?;
        let acts_d = b.read(&self.acts_d)?;
        let hd = &acts_d[od..od + rows * (1 + GEO)];
        let mut sigma = vec![0.0f32; rows];
        let mut xc = vec![0.0f32; rows * (GEO + DIRENC)];
        for r in 0..nr {
            let mut enc = [0.0f32; DIRENC];
            dir_enc16(d[r], &mut enc);
            for k in 0..s {
                let i = r * s + k;
                sigma[i] = (hd[i * (1 + GEO)] - 1.0).min(40.0).exp();
                let x = &mut xc[i * (GEO + DIRENC)..(i + 1) * (GEO + DIRENC)];
                x[..GEO].copy_from_slice(&hd[i * (1 + GEO) + 1..(i + 1) * (1 + GEO)]);
                x[GEO..].copy_from_slice(&enc);
            }
        }
        b.write(&mut self.sigma, &sigma)?;
        b.write(&mut self.xc, &xc)?;
        let oc = b.mlp_forward(&self.cmlp, &ct.p, &self.xc, rows, &mut self.acts_c)?;
        let rgb: Vec<f32> = b.read(&self.acts_c)?[oc..oc + rows * 3].iter().map(|r| 1.0 / (1.0 + (-r).exp())).collect();
        b.write(&mut self.rgb, &rgb)?;
        b.composite_forward(nr, s, &self.t, &self.sigma, Some(&self.rgb), [0.0; 3], &mut self.w, &mut self.out)?;
        // MSE and its gradient on the host
        let out = b.read(&self.out)?;
        let loss_scale = 1.0 / (3 * nr) as f32;
        let mut loss = 0.0f64;
        let mut g_rgb = vec![0.0f32; nr * 3];
        for r in 0..nr {
            for k in 0..3 {
                let e = out[r * RAY_OUT + k] - target[r][k];
                loss += (e * e) as f64;
                g_rgb[r * 3 + k] = 2.0 * e * loss_scale;
            }
        }
        b.write(&mut self.g_rgb, &g_rgb)?;
        let (t, sg, rg, w) = (&self.t, &self.sigma, Some(&self.rgb), &self.w);
        b.composite_backward(nr, s, t, sg, rg, [0.0; 3], w, &self.g_rgb, None, &mut self.g_sigma, Some(&mut self.g_c))?;
        let g_c = b.read(&self.g_c)?;
        let g_out_c: Vec<f32> = g_c.iter().zip(&rgb).map(|(g, c)| g * c * (1.0 - c)).collect();
        b.write(&mut self.g_out_c, &g_out_c)?;
        let gx = Some((&mut self.g_xc, GEO));
        b.mlp_backward(
            &self.cmlp,
            &ct.p,
            &self.xc,
            rows,
            &self.acts_c,
            &self.g_out_c,
            &mut ct.g,
            gx,
            &mut self.scratch,
        )?;
        let g_sigma = b.read(&self.g_sigma)?;
        let g_xc = b.read(&self.g_xc)?;
        let mut g_out_d = vec![0.0f32; rows * (1 + GEO)];
        for i in 0..rows {
            // density = exp(raw - 1): d/d raw = density (zero where clamped)
            let raw = hd[i * (1 + GEO)] - 1.0;
            g_out_d[i * (1 + GEO)] = if raw < 40.0 { g_sigma[i] * sigma[i] } else { 0.0 };
            g_out_d[i * (1 + GEO) + 1..(i + 1) * (1 + GEO)].copy_from_slice(&g_xc[i * GEO..(i + 1) * GEO]);
        }
        b.write(&mut self.g_out_d, &g_out_d)?;
        let lf = self.grid.out_dim();
        let gx = Some((&mut self.gfeat, lf));
        b.mlp_backward(
            &self.dmlp,
            &dt.p,
            &self.feat,
            rows,
            &self.acts_d,
            &self.g_out_d,
            &mut dt.g,
            gx,
            &mut self.scratch,
        )?;
        b.write(&mut self.gfeat_lm, &transpose(&b.read(&self.gfeat)?, rows, nl, nf, true))?;
        b.encode_backward(&self.grid, &self.pts, 1, None, &self.gfeat_lm, &mut gt.g)?;
        self.step += 1;
        let h = AdamHyper { beta1: 0.9, beta2: 0.99, eps: 1e-15 };
        for t in &mut self.tensors {
            let seg = [Segment { start: 0, end: t.len, l2: 0.0 }];
            b.adam_step(&mut t.p, &mut t.g, &mut t.m, &mut t.v, self.step, self.cfg.lr, &h, &seg)?;
        }
        Ok(loss / (3 * nr) as f64)
    }
}

/// [`crate::field_step::bench_peer`] on a backend: the canonical step timed over `steps` steps after one warm-up
/// step, a new random batch per step (not timed); `backend` names the device in the result.
pub fn bench_peer_seam<B: Backend>(
    b: &B,
    cfg: &PeerConfig,
    steps: usize,
    backend: String,
) -> Result<crate::field_step::StepBench, B::Error> {
    use rand::SeedableRng;
    let host = PeerTrainer::new(cfg.clone(), 0);
    let mut t = PeerSeam::new(b, cfg.clone(), 0)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let (o, d, tg) = host.random_batch(&mut rng);
    let mut loss = t.step(&o, &d, &tg)?;
    let mut times = Vec::with_capacity(steps);
    for _ in 0..steps.max(1) {
        let (o, d, tg) = host.random_batch(&mut rng);
        let t0 = std::time::Instant::now();
        loss = t.step(&o, &d, &tg)?;
        times.push(t0.elapsed().as_secs_f64());
    }
    times.sort_by(|a, b| a.total_cmp(b));
    let med = times[times.len() / 2];
    Ok(crate::field_step::peer_step_bench(format!("peer on {backend}"), cfg, steps, med, loss, t.num_params()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nevstereo_field::backend::Cpu;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_seam_step_on_the_cpu_backend_matches_the_canonical_step() {
        let cfg = PeerConfig::tiny();
        let mut host = PeerTrainer::new(cfg.clone(), 0);
        let mut seam = PeerSeam::new(&Cpu, cfg, 0).unwrap();
        assert_eq!(seam.num_params(), host.num_params());
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (mut first, mut last) = (None, 0.0);
        for _ in 0..20 {
            let (o, d, tg) = host.random_batch(&mut rng);
            let a = host.step(&o, &d, &tg);
            let b = seam.step(&o, &d, &tg).unwrap();
            assert!((a - b).abs() <= 1e-5 * a.abs().max(1e-3), "loss {a} vs {b}");
            first.get_or_insert(a);
            last = a;
        }
        let (p, q) = (host.params(), seam.params().unwrap());
        let err = p.iter().zip(&q).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        // Adam moves each parameter by about lr per step: 20 steps of 1e-2, agreement far below that
        assert!(err < 1e-3, "largest parameter difference {err}");
        let moved = p.iter().zip(PeerTrainer::new(seam.cfg.clone(), 0).params()).any(|(a, b)| (a - b).abs() > 1e-3);
        assert!(moved, "the parameters did not move");
        assert!(last < first.unwrap(), "loss {first:?} -> {last}");
    }
}
