//! Training (Kerbl et al. 2023 with gsplat's defaults): one random training view per step (a shuffled
//! order per epoch), L1 + D-SSIM, Adam with per-group learning rates and the position learning rate decayed
//! exponentially to 1% over the run, SH degree raised by one every `sh_degree_interval` steps, and
//! densification ([`crate::densify`]).

use crate::adam::Adam;
use crate::backward::{PixelGrads, backward};
use crate::data::{Dataset, ImageView};
use crate::densify::{self, DensifyConfig, DensifyState};
use crate::depth_loss::{DepthTarget, depth_loss};
use crate::loss;
use crate::model::Gaussians;
use crate::render::forward;
use crate::{GsError, Result, init};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// Training settings (gsplat / Inria defaults).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub iters: usize,
    pub sh_degree: usize,
    pub sh_degree_interval: usize,
    pub ssim_lambda: f64,
    /// Position learning rate (times the scene scale), decayed to `lr_means_final` at the last step.
    pub lr_means: f64,
    pub lr_means_final: f64,
    pub lr_scales: f64,
    pub lr_quats: f64,
    pub lr_opacities: f64,
    pub lr_sh0: f64,
    pub lr_shn: f64,
    pub densify: DensifyConfig,
    /// Random initialisation (no SfM points): this many points in a cube of half-side
    /// `init_extent x scene scale` around the centroid of the camera centres.
    pub init_random_points: usize,
    pub init_extent: f64,
    pub background: [f64; 3],
    pub seed: u64,
    /// Weight of the depth loss on a supervisory depth ([`crate::depth_loss`]), when one is given.
    pub depth_weight: f64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            iters: 30_000,
            sh_degree: 3,
            sh_degree_interval: 1000,
            ssim_lambda: 0.2,
            lr_means: 1.6e-4,
            lr_means_final: 1.6e-6,
            lr_scales: 5e-3,
            lr_quats: 1e-3,
            lr_opacities: 5e-2,
            lr_sh0: 2.5e-3,
            lr_shn: 2.5e-3 / 20.0,
            densify: DensifyConfig::default(),
            init_random_points: 100_000,
            init_extent: 3.0,
            background: [0.0; 3],
            seed: 0,
            depth_weight: 0.1,
        }
    }
}

impl TrainConfig {
    /// The defaults for a run of `iters` steps: densification stops at half of the run (as the default
    /// 15k of 30k) when the run is shorter than the default.
    pub fn with_iters(iters: usize) -> Self {
        let mut c = TrainConfig { iters, ..Default::default() };
        c.densify.refine_stop_iter = c.densify.refine_stop_iter.min(iters / 2);
        c
    }
    /// The learning rates of step `step` (in the order of [`crate::model::GROUPS`]).
    pub fn learning_rates(&self, step: usize, scene_scale: f64) -> [f64; 6] {
        let t = step as f64 / self.iters.max(1) as f64;
        let means = (self.lr_means.ln() * (1.0 - t) + self.lr_means_final.ln() * t).exp() * scene_scale;
        [means, self.lr_scales, self.lr_quats, self.lr_opacities, self.lr_sh0, self.lr_shn]
    }
}

/// The scene scale of gsplat: 1.1 x the largest distance of a camera centre from their centroid.
pub fn scene_scale(views: &[ImageView]) -> (f64, Vector3<f64>) {
    let c: Vector3<f64> = views.iter().map(|v| v.view.pose.t).sum::<Vector3<f64>>() / views.len() as f64;
    let r = views.iter().map(|v| (v.view.pose.t - c).norm()).fold(0.0, f64::max);
    (1.1 * r.max(1e-6), c)
}

/// Progress reported every `report_every` steps.
#[derive(Clone, Debug)]
pub struct Progress {
    pub step: usize,
    pub loss: f64,
    pub gaussians: usize,
    pub seconds: f64,
}

/// The outcome of [`train`].
#[derive(Clone, Debug)]
pub struct Trained {
    pub gaussians: Gaussians,
    pub seconds: f64,
    pub scene_scale: f64,
    /// Where the initial Gaussians came from ("sfm" or "random").
    pub init: &'static str,
}

/// The initial Gaussians of `data` (SfM points when it has them, else random).
pub fn initial(data: &Dataset, cfg: &TrainConfig) -> (Gaussians, &'static str) {
    let (scale, centre) = scene_scale(&data.train);
    match &data.points {
        Some(p) => (init::from_sparse(p, cfg.sh_degree), "sfm"),
        None => {
            tracing::info!("no SfM points: {} random initial Gaussians", cfg.init_random_points);
            let h = Vector3::repeat(cfg.init_extent * scale);
            (init::random(cfg.init_random_points, centre - h, centre + h, cfg.sh_degree, cfg.seed), "random")
        }
    }
}

/// Trains Gaussians on `data.train` from [`initial`]; `on_progress` is called every `report_every` steps
/// (0: never).
pub fn train(
    data: &Dataset,
    cfg: &TrainConfig,
    report_every: usize,
    on_progress: impl FnMut(&Progress),
) -> Result<Trained> {
    let (g, init) = initial(data, cfg);
    train_from(data, cfg, g, init, report_every, on_progress)
}

/// Trains the Gaussians `g` (their SH coefficients up to `cfg.sh_degree` are optimised) on `data.train`.
pub fn train_from(
    data: &Dataset,
    cfg: &TrainConfig,
    g: Gaussians,
    init: &'static str,
    report_every: usize,
    on_progress: impl FnMut(&Progress),
) -> Result<Trained> {
    train_guided(data, cfg, g, init, None, report_every, on_progress)
}

/// [`train_from`] with a supervisory depth per training view (`priors[i]` for `data.train[i]`, `None`: no
/// prior for that view), weighted by `cfg.depth_weight` ([`crate::depth_loss`]).
pub fn train_guided(
    data: &Dataset,
    cfg: &TrainConfig,
    mut g: Gaussians,
    init: &'static str,
    priors: Option<&[Option<DepthTarget>]>,
    report_every: usize,
    mut on_progress: impl FnMut(&Progress),
) -> Result<Trained> {
    if let Some(p) = priors
        && p.len() != data.train.len()
    {
        return Err(GsError::Input(format!("{} depth priors for {} training views", p.len(), data.train.len())));
    }
    if data.train.is_empty() {
        return Err(GsError::Input("no training views".into()));
    }
    if cfg.sh_degree > 3 {
        return Err(GsError::Input(format!("sh_degree {} is above 3", cfg.sh_degree)));
    }
    let t0 = Instant::now();
    let (scale, _) = scene_scale(&data.train);
    g.check().map_err(|e| GsError::Input(format!("initial Gaussians: {e}")))?;
    let mut adam = Adam::new(&g);
    let mut st = DensifyState::default();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut order: Vec<usize> = vec![];
    let dc = &cfg.densify;
    for step in 0..cfg.iters {
        if order.is_empty() {
            order = (0..data.train.len()).collect();
            order.shuffle(&mut rng);
        }
        let vi = order.pop().expect("non-empty");
        let v = &data.train[vi];
        g.sh_degree = cfg.sh_degree.min(step / cfg.sh_degree_interval.max(1));
        let fwd = forward(&g, &v.view, cfg.background);
        let (w, h) = (v.view.cam.width, v.view.cam.height);
        if v.rgb.len() != (w * h) as usize {
            return Err(GsError::Input(format!("view {}: image size differs from its camera", v.name)));
        }
        let (mut l, gimg) = loss::loss(&fwd.blended.color, &v.rgb, w as usize, h as usize, cfg.ssim_lambda);
        let mut pg = PixelGrads { color: gimg, depth: vec![], alpha: vec![] };
        if let Some(t) = priors.and_then(|p| p[vi].as_ref())
            && cfg.depth_weight > 0.0
        {
            if t.depth.len() != v.rgb.len() || t.sigma.len() != v.rgb.len() {
                return Err(GsError::Input(format!("view {}: depth prior size differs from its image", v.name)));
            }
            let (ld, gs, ga) = depth_loss(&fwd.blended.depth, &fwd.blended.final_t, t, cfg.depth_weight);
            l += ld;
            pg.depth = gs;
            pg.alpha = ga;
        }
        let mut grad = g.zeros_like();
        let g2d = backward(&g, &v.view, &fwd, &pg, &mut grad);
        if step < dc.refine_stop_iter {
            st.accumulate(&g2d, fwd.splats.iter().map(|s| s.radius > 0), w, h);
        }
        adam.step(&mut g, &grad, cfg.learning_rates(step, scale));
        if step < dc.refine_stop_iter {
            if step > dc.refine_start_iter && step % dc.refine_every == 0 {
                let c = densify::refine(&mut g, &mut adam, &mut st, dc, scale, step, &mut rng);
                tracing::debug!(
                    "step {step}: cloned {} split {} pruned {} -> {}",
                    c.cloned,
                    c.split,
                    c.pruned,
                    g.len()
                );
            }
            if dc.reset_every > 0 && step > 0 && step % dc.reset_every == 0 {
                densify::reset_opacity(&mut g, dc);
                adam.m.opacities.iter_mut().for_each(|v| *v = 0.0);
                adam.v.opacities.iter_mut().for_each(|v| *v = 0.0);
            }
        }
        if report_every > 0 && (step % report_every == 0 || step + 1 == cfg.iters) {
            on_progress(&Progress { step, loss: l, gaussians: g.len(), seconds: t0.elapsed().as_secs_f64() });
        }
    }
    g.sh_degree = cfg.sh_degree.min(cfg.iters.saturating_sub(1) / cfg.sh_degree_interval.max(1));
    g.check().map_err(|e| GsError::Input(format!("trained Gaussians: {e} (training diverged)")))?;
    Ok(Trained { gaussians: g, seconds: t0.elapsed().as_secs_f64(), scene_scale: scale, init })
}

/// Mean PSNR and SSIM of `g` over `views`.
pub fn evaluate(g: &Gaussians, views: &[ImageView], bg: [f64; 3]) -> (f64, f64) {
    if views.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mut p = 0.0;
    let mut s = 0.0;
    for v in views {
        let f = forward(g, &v.view, bg);
        let (w, h) = (v.view.cam.width as usize, v.view.cam.height as usize);
        p += loss::psnr(&f.blended.color, &v.rgb);
        let clamped: Vec<[f64; 3]> = f.blended.color.iter().map(|c| c.map(|x| x.clamp(0.0, 1.0))).collect();
        s += loss::ssim(&clamped, &v.rgb, w, h);
    }
    (p / views.len() as f64, s / views.len() as f64)
}
