//! [`FieldConfig`]: every size, weight and schedule of the field. Defaults are the paper's (Table 7) and
//! ZipNeRF's where the paper is silent; presets (`presets/*.toml`) override them.

pub use crate::backend::gpu::select::BackendChoice;
use serde::{Deserialize, Serialize};

/// One multi-resolution grid.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GridConfig {
    /// Number of levels.
    pub levels: usize,
    /// Features per level (1, 2, 4 or 8).
    pub features: usize,
    /// log2 of the hash table size T.
    pub log2_table: u32,
    /// Coarsest resolution.
    pub min_res: f64,
    /// Finest resolution (geometric in between).
    pub max_res: f64,
}

/// Hash primes.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum HashPrimes {
    /// ZipNeRF's (1, 19349663, 83492791).
    #[default]
    Zipnerf,
    /// instant-ngp's (1, 2654435761, 805459861).
    InstantNgp,
}

/// Learning-rate schedule.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    /// The paper's cosine decay from `lr_init` to `lr_final` after a linear warm-up.
    #[default]
    Cosine,
    /// ZipNeRF's log-linear decay with a sinusoidal warm-up (`lr_delay_mult` 1e-8).
    LogLinear,
}

/// The whole field: grids, networks, sampling, losses, optimiser and training loop.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct FieldConfig {
    /// The NeRF level's grid (paper: 10 levels, 4 features, 2^19, 16 -> 8192).
    pub nerf_grid: GridConfig,
    /// The proposal grids, one per proposal level (ZipNeRF: F 1, 16 -> 512 (6 levels) and 16 -> 2048 (8)).
    pub proposal_grids: Vec<GridConfig>,
    /// Samples (intervals) per ray of each proposal level (paper: 64, 64).
    pub proposal_samples: Vec<usize>,
    /// Samples per ray of the NeRF level (paper: 32).
    pub nerf_samples: usize,
    /// Levels with (N+1)^3 <= T are dense grids (ZipNeRF); otherwise every level is hashed.
    pub dense_coarse_levels: bool,
    /// Hash primes.
    pub primes: HashPrimes,
    /// Hidden width of the density MLPs (64).
    pub density_hidden: usize,
    /// Bottleneck width fed to the colour head (256).
    pub bottleneck: usize,
    /// Hidden width of the colour head (256).
    pub color_hidden: usize,
    /// Hidden layers of the colour head (3).
    pub color_layers: usize,
    /// Frequencies of the view-direction encoding `[d, sin(2^k d), cos(2^k d)]` (4).
    pub dir_freqs: usize,
    /// Biases in the dense layers.
    pub mlp_bias: bool,
    /// ZipNeRF's hexagonal multisampling (6 points per interval with erf level down-weighting); off = one
    /// point at the interval midpoint with the same down-weighting.
    pub multisample: bool,
    /// Near distance in normalised scene units.
    pub near: f64,
    /// Far distance in normalised scene units.
    pub far: f64,
    /// Power-ladder exponent of the ray spacing (-1.5).
    pub ladder_lambda: f64,
    /// Power-ladder pre-multiplier (2).
    pub ladder_premult: f64,
    /// Charbonnier epsilon (1e-3: `sqrt(r^2 + 1e-6)`).
    pub charbonnier_eps: f64,
    /// Distortion loss weight (0.005).
    pub distortion_weight: f64,
    /// Spline interlevel loss weight (0.01).
    pub interlevel_weight: f64,
    /// Blur half-width (in s) of the interlevel loss per proposal level (0.03, 0.003).
    pub interlevel_blurs: Vec<f64>,
    /// Grid-feature L2 weight: loss `weight * 0.5 * mean(V^2)` per level (ZipNeRF 0.1).
    pub grid_l2: f64,
    /// Training iterations (25000).
    pub iters: usize,
    /// Rays per batch (65536); a multiple of 16.
    pub batch_rays: usize,
    /// Initial learning rate (8e-3).
    pub lr_init: f64,
    /// Final learning rate (1e-3).
    pub lr_final: f64,
    /// Warm-up iterations (linear for the cosine schedule, sinusoidal for log-linear).
    pub warmup_iters: usize,
    /// Learning-rate schedule.
    pub schedule: Schedule,
    /// Adam beta1 (0.9).
    pub beta1: f64,
    /// Adam beta2 (0.99).
    pub beta2: f64,
    /// Adam epsilon (1e-15).
    pub adam_eps: f64,
    /// Random background colour per ray in training (ZipNeRF); otherwise `eval_background`.
    pub random_background: bool,
    /// Background colour in evaluation and rendering.
    pub eval_background: [f32; 3],
    /// Seed of every random choice (initialisation, rays, jitter).
    pub seed: u64,
    /// Validate (held-out PSNR) every this many iterations (0 = only at the end).
    pub val_every: usize,
    /// Rays used per validation (a random subset of held-out pixels; 0 = full images).
    pub val_rays: usize,
    /// Write a checkpoint every this many iterations (0 = only at the end).
    pub checkpoint_every: usize,
    /// NeRF-level samples drawn around a supervisory depth, when one is given (docs/method.md section 9).
    pub depth_guided: bool,
    /// Share of the training rays with a supervisory depth whose NeRF-level samples are drawn around it; the
    /// other rays sample the proposals as in the coarse training **[defined here]**. With 1.0 the NeRF network
    /// never sees a sample in the free space in front of d^ (only d^ +- 3 sigma), its density there is
    /// unconstrained, and renders without a prior (novel views) show floaters. Rendering with a prior always
    /// samples around it. The default 0.25 was chosen against 1.0 and 0.5 by the refined field's held-out PSNR
    /// and median-depth AbsRel (BENCHMARKS.md, History, Pipeline).
    pub guided_share: f32,
    /// Where training runs: `auto` (a hardware GPU adapter when there is one, else the CPU, logged), `cpu`
    /// (the fused CPU reference step), `gpu` (any adapter, Mesa's software Vulkan device included; an error
    /// without one). Not part of a stage's cache key: both backends train the same field (within the
    /// tolerances of `tests/train_gpu.rs`).
    pub backend: BackendChoice,
}

impl Default for FieldConfig {
    fn default() -> Self {
        Self {
            nerf_grid: GridConfig { levels: 10, features: 4, log2_table: 19, min_res: 16.0, max_res: 8192.0 },
            proposal_grids: vec![
                GridConfig { levels: 6, features: 1, log2_table: 19, min_res: 16.0, max_res: 512.0 },
                GridConfig { levels: 8, features: 1, log2_table: 19, min_res: 16.0, max_res: 2048.0 },
            ],
            proposal_samples: vec![64, 64],
            nerf_samples: 32,
            dense_coarse_levels: true,
            primes: HashPrimes::Zipnerf,
            density_hidden: 64,
            bottleneck: 256,
            color_hidden: 256,
            color_layers: 3,
            dir_freqs: 4,
            mlp_bias: true,
            multisample: true,
            near: 0.0,
            far: 1e6,
            ladder_lambda: -1.5,
            ladder_premult: 2.0,
            charbonnier_eps: 1e-3,
            distortion_weight: 0.005,
            interlevel_weight: 0.01,
            interlevel_blurs: vec![0.03, 0.003],
            grid_l2: 0.1,
            iters: 25_000,
            batch_rays: 65_536,
            lr_init: 8e-3,
            lr_final: 1e-3,
            warmup_iters: 500,
            schedule: Schedule::Cosine,
            beta1: 0.9,
            beta2: 0.99,
            adam_eps: 1e-15,
            random_background: true,
            eval_background: [0.5, 0.5, 0.5],
            seed: 0,
            val_every: 0,
            val_rays: 0,
            checkpoint_every: 0,
            depth_guided: true,
            guided_share: 0.25,
            backend: BackendChoice::Auto,
        }
    }
}

/// A configuration error.
#[derive(Debug, thiserror::Error)]
#[error("invalid field configuration: {0}")]
pub struct ConfigError(pub String);

impl FieldConfig {
    /// Checks sizes and weights; every later stage relies on this.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let e = |m: String| Err(ConfigError(m));
        for (i, g) in std::iter::once(&self.nerf_grid).chain(&self.proposal_grids).enumerate() {
            if !matches!(g.features, 1 | 2 | 4 | 8) {
                return e(format!("grid {i}: features must be 1, 2, 4 or 8, got {}", g.features));
            }
            if g.levels == 0 || g.log2_table < 4 || g.log2_table > 26 || g.min_res < 1.0 || g.max_res < g.min_res {
                return e(format!("grid {i}: bad sizes {g:?}"));
            }
        }
        if self.proposal_grids.len() != self.proposal_samples.len() || self.proposal_grids.is_empty() {
            return e("proposal_grids and proposal_samples need the same, non-zero length".into());
        }
        if self.interlevel_blurs.len() != self.proposal_grids.len() {
            return e("interlevel_blurs needs one value per proposal level".into());
        }
        if self.proposal_samples.iter().any(|&n| n < 2) || self.nerf_samples < 2 {
            return e("every level needs at least 2 samples".into());
        }
        if self.batch_rays == 0 || !self.batch_rays.is_multiple_of(16) {
            return e(format!("batch_rays must be a positive multiple of 16, got {}", self.batch_rays));
        }
        if self.density_hidden == 0 || self.bottleneck == 0 || self.color_hidden == 0 {
            return e("MLP widths must be positive".into());
        }
        if !(self.near >= 0.0 && self.far > self.near) {
            return e(format!("need 0 <= near < far, got {} and {}", self.near, self.far));
        }
        if !(self.lr_init > 0.0 && self.lr_final > 0.0) {
            return e("learning rates must be positive".into());
        }
        if !(0.0..=1.0).contains(&self.guided_share) {
            return e(format!("guided_share must be in [0, 1], got {}", self.guided_share));
        }
        Ok(())
    }

    /// Samples per ray over every level.
    pub fn samples_per_ray(&self) -> usize {
        self.proposal_samples.iter().sum::<usize>() + self.nerf_samples
    }
}

/// The `test` preset's field configuration, for the crate's unit tests.
#[cfg(test)]
pub(crate) fn test_preset() -> FieldConfig {
    let t: toml::Table = toml::from_str(include_str!("../../../presets/test.toml")).expect("presets/test.toml");
    t["field"].clone().try_into().expect("the test preset's [field] table")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_validates_and_bad_sizes_are_refused() {
        FieldConfig::default().validate().unwrap();
        assert!(FieldConfig { batch_rays: 10, ..Default::default() }.validate().is_err());
        assert!(FieldConfig { guided_share: 1.5, ..Default::default() }.validate().is_err());
        assert!(FieldConfig { proposal_samples: vec![64], ..Default::default() }.validate().is_err());
    }
}
