//! Throughput benchmarks of the field (used by `nevstereo bench field`).

use crate::peer::{PeerConfig, PeerTrainer};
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
    let med = median(times);
    let samples = cfg.rays * cfg.samples;
    StepBench {
        workload: "peer".into(),
        rays: cfg.rays,
        samples_per_step: samples,
        steps: steps.max(1),
        median_step_s: med,
        rays_per_s: cfg.rays as f64 / med,
        samples_per_s: samples as f64 / med,
        final_loss: loss,
        params: t.num_params(),
        threads: rayon::current_num_threads(),
        phase_s: phases.into_iter().map(median).collect(),
        phase_names: ["rays_fwd_bwd", "mlp_grad_reduce", "grid_backward", "adam"].iter().map(|s| s.to_string()).collect(),
    }
}
