//! Throughput benchmarks of the field's training step: the canonical peer step ([`bench_peer`]) and a preset's full
//! step ([`bench_preset`]), used by [`crate::field`] (`nevstereo bench field`).

use crate::peer_step::{PeerConfig, PeerTrainer};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::time::Instant;

/// Result of a training-throughput benchmark.
#[derive(Clone, Debug, Serialize)]
pub struct StepBench {
    /// What was measured.
    pub workload: String,
    /// Rays per step.
    pub rays: usize,
    /// Samples per step (every level counted; multisamples not counted separately).
    pub samples_per_step: usize,
    /// Timed steps (after one warm-up step).
    pub steps: usize,
    /// Median step time in seconds.
    pub median_step_s: f64,
    /// Rays per second.
    pub rays_per_s: f64,
    /// Samples per second.
    pub samples_per_s: f64,
    /// Loss after the last step.
    pub final_loss: f64,
    /// Parameter count.
    pub params: usize,
    /// Worker threads.
    pub threads: usize,
    /// Median seconds per phase (workload-specific, see `phase_names`).
    pub phase_s: Vec<f64>,
    /// Names of the phases.
    pub phase_names: Vec<String>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// The canonical step of `peers/nerf_jax.py`, timed over `steps` steps after one warm-up step, with a new
/// random batch per step (batch generation not timed, as in the peer).
pub fn bench_peer(cfg: &PeerConfig, steps: usize) -> StepBench {
    let mut t = PeerTrainer::new(cfg.clone(), 0);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let (o, d, tg) = t.random_batch(&mut rng);
    let mut loss = t.step(&o, &d, &tg);
    let mut times = Vec::with_capacity(steps);
    let mut phases: Vec<Vec<f64>> = vec![vec![]; 4];
    for _ in 0..steps.max(1) {
        let (o, d, tg) = t.random_batch(&mut rng);
        let t0 = Instant::now();
        loss = t.step(&o, &d, &tg);
        times.push(t0.elapsed().as_secs_f64());
        for (p, v) in phases.iter_mut().zip(t.phase_s) {
            p.push(v);
        }
    }
    let mut b = peer_step_bench("peer".into(), cfg, steps, median(times), loss, t.num_params());
    b.phase_s = phases.into_iter().map(median).collect();
    b.phase_names =
        ["rays_fwd_bwd", "mlp_grad_reduce", "grid_backward", "adam"].iter().map(|s| s.to_string()).collect();
    b
}

/// The figures of the canonical step (`cfg`) timed over `steps` steps at `med` seconds per step, without phases.
pub fn peer_step_bench(
    workload: String,
    cfg: &PeerConfig,
    steps: usize,
    med: f64,
    final_loss: f64,
    params: usize,
) -> StepBench {
    let samples = cfg.rays * cfg.samples;
    StepBench {
        workload,
        rays: cfg.rays,
        samples_per_step: samples,
        steps: steps.max(1),
        median_step_s: med,
        rays_per_s: cfg.rays as f64 / med,
        samples_per_s: samples as f64 / med,
        final_loss,
        params,
        threads: rayon::current_num_threads(),
        phase_s: vec![],
        phase_names: vec![],
    }
}

/// Result of a preset benchmark: the full training step (all levels, multisampling included) and rendering.
#[derive(Clone, Debug, Serialize)]
pub struct PresetBench {
    /// Preset name.
    pub preset: String,
    /// The backend the step ran on (the adapter's name and type for a GPU; on a software device the figures
    /// are a correctness run, not a speed figure).
    pub backend: String,
    /// Training-step figures (samples = rays x all levels' samples).
    pub step: StepBench,
    /// Grid-lookup points per step (samples x multisamples).
    pub points_per_step: usize,
    /// Rendering (evaluation forward) rays per second, on the CPU whatever the backend.
    pub render_rays_per_s: f64,
    /// Parameters + gradients + Adam moments in bytes (f32), for the preset's full configuration.
    pub training_state_bytes: usize,
    /// Whether `training_state_bytes` fits in 2 GiB.
    pub fits_2gib: bool,
    /// Batch size actually timed (may be below the preset's, see `batch_note`).
    pub timed_batch_rays: usize,
    /// Why the timed batch differs from the preset's, if it does.
    pub batch_note: Option<String>,
}

/// Times the full training step of a preset on random rays through a unit-scale scene (`max_batch` caps the
/// timed batch so the paper preset fits in memory; throughput is per ray and per sample), on the backend
/// `cfg.backend` resolves to: the training loop's own step ([`nevstereo_field::stepper`]: the fused CPU step,
/// or the seam's step on the GPU). Rendering is timed on the CPU (there is no GPU renderer yet).
pub fn bench_preset(
    name: &str,
    cfg: &nevstereo_field::FieldConfig,
    steps: usize,
    max_batch: usize,
) -> Result<PresetBench, nevstereo_field::FieldError> {
    use nevstereo_field::FieldError;
    use nevstereo_field::backend::gpu::select::choose;
    use nevstereo_field::model::{Mode, Model, Rays, Workspace};
    use nevstereo_field::stepper::{StepBatch, StepFail, backend_stepper};
    use rand::Rng;
    cfg.validate()?;
    let model = Model::new(cfg);
    let batch = cfg.batch_rays.min(max_batch);
    let mut params = model.init_params(cfg.seed);
    let n = model.n_params;
    let backend = match choose(cfg.backend) {
        Ok(c) => c.describe(),
        Err(e) => return Err(FieldError::Backend(e.to_string())),
    };
    // the step's buffers for the timed batch (the preset's may be capped by `max_batch`)
    let timed = nevstereo_field::FieldConfig { batch_rays: batch, ..cfg.clone() };
    let mut stepper = backend_stepper(&timed, &model, &mut params, None)?;
    let fail = |f: StepFail, it: usize| match f {
        StepFail::Diverged(what) => FieldError::Diverged { step: it as u64 + 1, what },
        StepFail::Backend(msg) => FieldError::Device { step: it as u64 + 1, msg },
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let make = |rng: &mut ChaCha8Rng| {
        let mut r = Rays::default();
        let mut tg = vec![];
        let mut bg = vec![];
        for _ in 0..batch {
            let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let o = [a.cos() as f32, a.sin() as f32, rng.random_range(-0.2..0.2)];
            let t = [rng.random_range(-0.2f32..0.2), rng.random_range(-0.2f32..0.2), rng.random_range(-0.2f32..0.2)];
            let mut d = [t[0] - o[0], t[1] - o[1], t[2] - o[2]];
            let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            d.iter_mut().for_each(|x| *x /= l);
            r.o.push(o);
            r.d.push(d);
            r.radius.push(0.002);
            r.prior.push([f32::NAN; 2]);
            tg.push([rng.random(), rng.random(), rng.random()]);
            bg.push([rng.random(), rng.random(), rng.random()]);
        }
        (r, tg, bg)
    };
    let mut times = vec![];
    let mut loss = 0.0;
    for it in 0..=steps.max(1) {
        let (r, tg, bg) = make(&mut rng);
        let t0 = Instant::now();
        let l = stepper
            .step(&mut params, &StepBatch { rays: &r, target: &tg, bg: &bg, frac: 0.5, it: it as u64, lr: 1e-3 })
            .map_err(|f| fail(f, it))?;
        if it > 0 {
            times.push(t0.elapsed().as_secs_f64());
        }
        loss = l.data;
    }
    stepper.sync(&mut params).map_err(|f| fail(f, steps))?;
    drop(stepper);
    let med = median(times);
    let spr = cfg.samples_per_ray();
    let mut ws = Workspace::new(&model, batch);
    let (r, _, _) = make(&mut rng);
    let t0 = Instant::now();
    ws.forward(&model, &params, &r, None, Mode::Eval);
    let render_s = t0.elapsed().as_secs_f64();
    let bytes = model.training_state_bytes();
    Ok(PresetBench {
        preset: name.into(),
        backend,
        step: StepBench {
            workload: name.into(),
            rays: batch,
            samples_per_step: batch * spr,
            steps: steps.max(1),
            median_step_s: med,
            rays_per_s: batch as f64 / med,
            samples_per_s: (batch * spr) as f64 / med,
            final_loss: loss,
            params: n,
            threads: rayon::current_num_threads(),
            phase_s: vec![],
            phase_names: vec![],
        },
        points_per_step: batch * spr * model.group(),
        render_rays_per_s: batch as f64 / render_s,
        training_state_bytes: bytes,
        fits_2gib: bytes <= 2 << 30,
        timed_batch_rays: batch,
        batch_note: (batch < cfg.batch_rays).then(|| {
            format!(
                "preset batch {} rays capped at {} for this machine's memory; figures are per ray / sample",
                cfg.batch_rays, batch
            )
        }),
    })
}
