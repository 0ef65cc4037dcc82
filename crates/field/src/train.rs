//! Training: random ray batches over all pixels of the training views, proposal annealing, Adam with the
//! paper's schedule, progress bar, periodic validation and checkpoints, resumable. The loop is written once;
//! its step runs on the backend `[field] backend` chose ([`crate::stepper`]: the fused CPU reference step, or
//! the seam's step on the GPU).

use crate::config::{FieldConfig, Schedule};
use crate::field::{FieldError, Normalization, TrainedField};
use crate::model::{Model, Rays, StepLosses};
use crate::stepper::{StepBatch, StepFail, Stepper, backend_stepper};
use nevstereo_geom::{Image, Pinhole, Pose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One training (or validation) view.
#[derive(Clone, Debug)]
pub struct TrainView {
    /// Pinhole intrinsics; must match the image size.
    pub cam: Pinhole,
    /// Camera-to-world pose.
    pub pose: Pose,
    /// RGB in [0, 1], 3 channels.
    pub rgb: Image<f32>,
    /// Optional supervisory depth d^ and its standard deviation sigma (1 channel each, metres along the
    /// optical axis; invalid = not finite or <= 0), for depth-guided sampling (docs/method.md section 9).
    pub depth_prior: Option<(Image<f32>, Image<f32>)>,
}

/// One logged training iteration.
#[derive(Clone, Debug, serde::Serialize)]
pub struct StepInfo {
    /// Iteration (1-based).
    pub iter: u64,
    /// Learning rate used.
    pub lr: f64,
    /// Charbonnier data loss.
    pub loss: f64,
    /// Training-batch PSNR.
    pub psnr: f64,
    /// Distortion loss.
    pub distortion: f64,
    /// Interlevel loss.
    pub interlevel: f64,
}

/// Hooks called during training. All have empty defaults.
pub trait Callbacks {
    /// After every iteration.
    fn on_step(&mut self, _info: &StepInfo) {}
    /// After a periodic validation (PSNR on held-out rays).
    fn on_validation(&mut self, _iter: u64, _psnr: f64) {}
    /// Right after [`Callbacks::on_validation`], with the field as it is (e.g. to render and score whole
    /// held-out views for a quality-versus-time curve).
    fn on_validation_field(&mut self, _iter: u64, _field: &TrainedField) {}
    /// At every `checkpoint_every` iterations and at the end; an error stops training.
    fn on_checkpoint(&mut self, _field: &TrainedField) -> Result<(), String> {
        Ok(())
    }
    /// Asked before every iteration: `true` ends training at once with [`FieldError::Stopped`] (a run that
    /// was interrupted).
    fn stop(&mut self) -> bool {
        false
    }
}

/// No callbacks.
pub struct NoCallbacks;
impl Callbacks for NoCallbacks {}

/// Options of [`train`] that are not part of the field configuration.
#[derive(Clone, Debug, Default)]
pub struct TrainOptions {
    /// Show an indicatif progress bar with loss and PSNR.
    pub progress: bool,
    /// Continue from this field (its parameters, normalisation, Adam state and step).
    pub resume: Option<TrainedField>,
}

/// The learning rate at iteration `it` (0-based) of `cfg`.
pub fn learning_rate(cfg: &FieldConfig, it: usize) -> f64 {
    let n = cfg.iters.max(1) as f64;
    match cfg.schedule {
        Schedule::Cosine => {
            if it < cfg.warmup_iters {
                cfg.lr_init * (it + 1) as f64 / cfg.warmup_iters as f64
            } else {
                let p = ((it - cfg.warmup_iters) as f64 / (n - cfg.warmup_iters as f64).max(1.0)).clamp(0.0, 1.0);
                cfg.lr_final + 0.5 * (cfg.lr_init - cfg.lr_final) * (1.0 + (std::f64::consts::PI * p).cos())
            }
        }
        Schedule::LogLinear => {
            let t = (it as f64 / n).clamp(0.0, 1.0);
            let m = 1e-8;
            let delay = if cfg.warmup_iters > 0 {
                m + (1.0 - m)
                    * (0.5 * std::f64::consts::PI * (it as f64 / cfg.warmup_iters as f64).clamp(0.0, 1.0)).sin()
            } else {
                1.0
            };
            delay * ((1.0 - t) * cfg.lr_init.ln() + t * cfg.lr_final.ln()).exp()
        }
    }
}

fn check_views(views: &[TrainView], what: &str) -> Result<(), FieldError> {
    for (i, v) in views.iter().enumerate() {
        if v.rgb.width != v.cam.width || v.rgb.height != v.cam.height {
            return Err(FieldError::Input(format!(
                "{what} view {i}: image is {}x{} but its camera is {}x{}",
                v.rgb.width, v.rgb.height, v.cam.width, v.cam.height
            )));
        }
        if v.rgb.channels != 3 {
            return Err(FieldError::Input(format!("{what} view {i}: image has {} channels, need 3", v.rgb.channels)));
        }
        if !v.pose.is_finite() {
            return Err(FieldError::Input(format!("{what} view {i}: pose is not finite")));
        }
        if let Some((d, s)) = &v.depth_prior
            && (!d.same_size(&v.rgb) || !s.same_size(&v.rgb))
        {
            return Err(FieldError::Input(format!("{what} view {i}: depth prior size differs from the image")));
        }
    }
    Ok(())
}

/// Samples `n` random pixels of `views` into rays, targets and backgrounds.
fn sample_batch(
    field: &TrainedField,
    views: &[TrainView],
    cum: &[usize],
    n: usize,
    rng: &mut ChaCha8Rng,
    random_bg: bool,
) -> (Rays, Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let total = *cum.last().unwrap_or(&0);
    let mut rays = Rays::default();
    let mut target = Vec::with_capacity(n);
    let mut bg = Vec::with_capacity(n);
    let r = field.norm.r();
    for _ in 0..n {
        let k = rng.random_range(0..total);
        let vi = cum.partition_point(|&c| c <= k) - 1;
        let v = &views[vi];
        let pi = k - cum[vi];
        let (x, y) = ((pi as u32) % v.cam.width, (pi as u32) / v.cam.width);
        let (_, d) = v.cam.ray_pixel(&v.pose, x, y);
        let o = field.norm.point(&v.pose.t);
        let dn = r * d;
        rays.o.push([o.x as f32, o.y as f32, o.z as f32]);
        rays.d.push([dn.x as f32, dn.y as f32, dn.z as f32]);
        rays.radius.push((0.5 * (1.0 / v.cam.fx + 1.0 / v.cam.fy) * 2.0 / 12f64.sqrt()) as f32);
        let mut prior = [f32::NAN; 2];
        if let Some((dm, sm)) = &v.depth_prior {
            let (dz, sz) = (dm.get(x, y, 0), sm.get(x, y, 0));
            if dz.is_finite() && dz > 0.0 && sz.is_finite() && sz > 0.0 {
                // depth along the optical axis -> distance along the unit ray, normalised units
                let cz = d.dot(&v.pose.forward()).max(1e-6);
                let s = field.norm.scale as f32;
                prior = [dz / cz as f32 * s, sz / cz as f32 * s];
            }
        }
        rays.prior.push(prior);
        let p = v.rgb.pixel(x, y);
        target.push([p[0], p[1], p[2]]);
        bg.push(if random_bg { [rng.random(), rng.random(), rng.random()] } else { [0.5; 3] });
    }
    (rays, target, bg)
}

/// PSNR of a mean squared error.
pub fn psnr(mse: f64) -> f64 {
    -10.0 * mse.max(1e-12).log10()
}

/// Trains a field on `views` (held-out `val` views, possibly empty, for periodic validation), on the backend
/// `cfg.backend` resolves to ([`backend_stepper`]).
pub fn train(
    views: &[TrainView],
    val: &[TrainView],
    cfg: &FieldConfig,
    opts: TrainOptions,
    cb: &mut dyn Callbacks,
) -> Result<TrainedField, FieldError> {
    train_with(views, val, cfg, opts, cb, &mut |m, p, a| backend_stepper(cfg, m, p, a))
}

/// Builds the step of a training from the model, the initial host parameters and Adam's moments.
pub type MakeStepper<'a> =
    dyn FnMut(&Model, &mut [f32], Option<(Vec<f32>, Vec<f32>)>) -> Result<Box<dyn Stepper>, FieldError> + 'a;

/// [`train()`] with the step that `make_stepper` builds (the loop is the same; tests inject faults here).
pub fn train_with(
    views: &[TrainView],
    val: &[TrainView],
    cfg: &FieldConfig,
    opts: TrainOptions,
    cb: &mut dyn Callbacks,
    make_stepper: &mut MakeStepper<'_>,
) -> Result<TrainedField, FieldError> {
    cfg.validate()?;
    if views.is_empty() {
        return Err(FieldError::Input("no training views".into()));
    }
    check_views(views, "training")?;
    check_views(val, "validation")?;
    let mut field = match opts.resume {
        Some(f) => {
            if f.model.n_params != crate::model::Model::new(cfg).n_params {
                return Err(FieldError::Input("the checkpoint to resume has another network configuration".into()));
            }
            TrainedField { config: cfg.clone(), ..f }
        }
        None => {
            let centers: Vec<_> = views.iter().map(|v| v.pose.t).collect();
            TrainedField::new(cfg, Normalization::from_centers(&centers))?
        }
    };
    let model = field.model.clone();
    let adam = field.adam.take();
    let mut stepper = make_stepper(&model, &mut field.params, adam)?;
    let mut cum = vec![0usize];
    for v in views {
        cum.push(cum.last().unwrap_or(&0) + v.cam.width as usize * v.cam.height as usize);
    }
    let mut vcum = vec![0usize];
    for v in val {
        vcum.push(vcum.last().unwrap_or(&0) + v.cam.width as usize * v.cam.height as usize);
    }
    let bar = if opts.progress {
        let b = indicatif::ProgressBar::new(cfg.iters as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}] {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_position(field.step);
        Some(b)
    } else {
        None
    };
    let mut ema: Option<StepLosses> = None;
    let start = field.step as usize;
    for it in start..cfg.iters {
        if cb.stop() {
            if let Some(b) = &bar {
                b.abandon();
            }
            return Err(FieldError::Stopped { step: it as u64, iters: cfg.iters });
        }
        // one RNG stream per iteration: deterministic and resumable
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xA076_1D64_78BD_642F_u64.wrapping_mul(it as u64 + 1));
        let (rays, target, bg) = sample_batch(&field, views, &cum, cfg.batch_rays, &mut rng, cfg.random_background);
        let frac = it as f64 / cfg.iters.max(1) as f64;
        let lr = learning_rate(cfg, it);
        let l = match stepper
            .step(&mut field.params, &StepBatch { rays: &rays, target: &target, bg: &bg, frac, it: it as u64, lr })
        {
            Ok(l) => l,
            Err(f) => {
                if let Some(b) = &bar {
                    b.abandon();
                }
                return Err(step_error(f, it as u64 + 1));
            }
        };
        field.step = it as u64 + 1;
        let e = ema.get_or_insert(l);
        e.data = 0.9 * e.data + 0.1 * l.data;
        e.mse = 0.9 * e.mse + 0.1 * l.mse;
        let info = StepInfo {
            iter: field.step,
            lr,
            loss: l.data,
            psnr: psnr(l.mse),
            distortion: l.distortion,
            interlevel: l.interlevel,
        };
        cb.on_step(&info);
        if let Some(b) = &bar {
            b.set_position(field.step);
            if it % 10 == 0 {
                b.set_message(format!("loss {:.4} psnr {:.2}", e.data, psnr(e.mse)));
            }
        }
        let last = it + 1 == cfg.iters;
        let val_now = cfg.val_every > 0 && (it + 1) % cfg.val_every == 0 && !last;
        let ckpt_now = cfg.checkpoint_every > 0 && (it + 1) % cfg.checkpoint_every == 0 && !last;
        if val_now || ckpt_now {
            stepper.sync(&mut field.params).map_err(|f| step_error(f, field.step))?;
        }
        if val_now {
            let p = validate(
                &field,
                if val.is_empty() { views } else { val },
                if val.is_empty() { &cum } else { &vcum },
                cfg,
            );
            cb.on_validation(field.step, p);
            cb.on_validation_field(field.step, &field);
            if let Some(b) = &bar {
                b.println(format!("iter {}: validation PSNR {:.2} dB", field.step, p));
            }
        }
        if ckpt_now {
            field.adam = Some(stepper.moments().map_err(|f| step_error(f, field.step))?);
            cb.on_checkpoint(&field).map_err(FieldError::Input)?;
            field.adam = None;
        }
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    stepper.sync(&mut field.params).map_err(|f| step_error(f, field.step))?;
    field.adam = Some(stepper.moments().map_err(|f| step_error(f, field.step))?);
    cb.on_checkpoint(&field).map_err(FieldError::Input)?;
    Ok(field)
}

/// The error of a step that was not applied at 1-based iteration `step`.
pub fn step_error(f: StepFail, step: u64) -> FieldError {
    match f {
        StepFail::Diverged(what) => FieldError::Diverged { step, what },
        StepFail::Backend(msg) => FieldError::Device { step, msg },
    }
}

/// PSNR on `cfg.val_rays` random pixels of `views` (seeded, so the same pixels every time).
fn validate(field: &TrainedField, views: &[TrainView], cum: &[usize], cfg: &FieldConfig) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5EED);
    let n = if cfg.val_rays > 0 { cfg.val_rays } else { 4096 };
    let (rays, target, _) = sample_batch(field, views, cum, n, &mut rng, false);
    let out = field.render_rays(&rays);
    let mut se = 0.0f64;
    for (a, b) in out.rgb.iter().zip(&target) {
        for c in 0..3 {
            se += ((a[c] - b[c]) as f64).powi(2);
        }
    }
    psnr(se / (3 * n) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stepper::non_finite;

    #[test]
    fn a_non_finite_gradient_or_loss_is_named() {
        let cfg = crate::config::test_preset();
        let model = crate::model::Model::new(&cfg);
        let ok = StepLosses { data: 0.1, mse: 0.01, distortion: 0.0, interlevel: 0.0 };
        let mut grad = vec![0.0f32; model.n_params];
        assert_eq!(non_finite(&model, &ok, &grad), None);
        let (_, a, _) = model.tensors().into_iter().find(|(n, _, _)| n == "nerf.grid").unwrap();
        grad[a + 5] = f32::NEG_INFINITY;
        let msg = non_finite(&model, &ok, &grad).unwrap();
        assert!(msg.contains("nerf.grid") && msg.contains("-inf"), "{msg}");
        grad[a + 5] = 0.0;
        assert_eq!(non_finite(&model, &ok, &grad), None);
        let last = grad.len() - 1;
        grad[last] = f32::NAN;
        let msg = non_finite(&model, &ok, &grad).unwrap();
        assert!(msg.contains(&format!("parameter {last}")) && msg.contains("NaN"), "{msg}");
        grad[last] = 0.0;
        let bad = StepLosses { distortion: f64::NAN, ..ok };
        assert!(non_finite(&model, &bad, &grad).unwrap().contains("distortion"));
    }
}
