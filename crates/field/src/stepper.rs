//! The training step that [`crate::train()`]'s one loop runs, on the backend `[field] backend` chose
//! (`auto|cpu|gpu`, resolved by [`crate::backend::gpu::select::choose`]):
//!
//! - the CPU backend runs the fused CPU step ([`Workspace::forward`] / [`Workspace::backward`] per chunk of
//!   rays, then [`adam_step`]) on the host parameters in place: it is the reference the seam's step is checked
//!   against (`tests/train_step.rs`), and the fastest CPU path (the seam's step on `Cpu` measured 1.07-1.18x
//!   its time), so the CPU backend's speed is unchanged;
//! - the GPU backend runs [`crate::model::step`], the step written once over the [`Backend`] seam, on the
//!   process's wgpu device, with the parameters, gradients and Adam moments on the device; the host copy is
//!   brought up to date by [`Stepper::sync`] before validation, checkpoints and the end.
//!
//! Both check the step's losses and every gradient before Adam ([`non_finite`]); a diverged step is not applied.

use crate::backend::Backend;
use crate::backend::cpu::adam::{AdamHyper, Segment, adam_step};
use crate::backend::gpu::select::{Chosen, choose};
use crate::backend::gpu::{Gpu, GpuError};
use crate::config::FieldConfig;
use crate::field::FieldError;
use crate::model::step::{DeviceState, StepWorkspace, buffer_plan, train_backward, train_forward};
use crate::model::{Mode, Model, Rays, StepLosses, Workspace};

/// Why a step was not applied.
#[derive(Debug)]
pub enum StepFail {
    /// A non-finite loss term or gradient (named).
    Diverged(String),
    /// The backend failed (device lost, out of memory, a kernel's error), with the step's buffer sizes.
    Backend(String),
}

/// What one step trains on: the rays with their target colours and backgrounds, the schedule's fraction done,
/// the 0-based iteration and the learning rate.
pub struct StepBatch<'a> {
    /// The batch's rays.
    pub rays: &'a Rays,
    /// Target colour per ray.
    pub target: &'a [[f32; 3]],
    /// Background colour per ray.
    pub bg: &'a [[f32; 3]],
    /// Fraction of the schedule done (the proposal anneal).
    pub frac: f64,
    /// 0-based iteration.
    pub it: u64,
    /// Learning rate.
    pub lr: f64,
}

/// One training step on some backend, with the training state it keeps.
pub trait Stepper {
    /// The backend, for logs (the adapter's name for a GPU).
    fn describe(&self) -> String;
    /// Forward, backward, the divergence check, then Adam at 1-based iteration `it + 1` with `lr`. `params` is
    /// the host copy (trained in place by the CPU step; left stale by a device step until [`Stepper::sync`]).
    fn step(&mut self, params: &mut [f32], batch: &StepBatch) -> Result<StepLosses, StepFail>;
    /// Brings `params` up to date with the trained state.
    fn sync(&mut self, params: &mut [f32]) -> Result<(), StepFail>;
    /// Adam's first and second moments (host copies).
    fn moments(&mut self) -> Result<(Vec<f32>, Vec<f32>), StepFail>;
}

/// `None` when the step's loss terms and every gradient are finite, else what is not (the tensor named).
pub fn non_finite(model: &Model, l: &StepLosses, grad: &[f32]) -> Option<String> {
    use rayon::prelude::*;
    let terms = [("data", l.data), ("distortion", l.distortion), ("interlevel", l.interlevel)];
    if let Some((name, v)) = terms.iter().find(|(_, v)| !v.is_finite()) {
        return Some(format!("the {name} loss is {v}"));
    }
    // the exponent bits' maximum per chunk (vectorised, no branch per value): all ones only for inf / NaN; the
    // position is searched only then (rayon's position_first costed ~20% of a cpu-preset step)
    let bad = |c: &[f32]| c.iter().fold(0u32, |a, g| a.max(g.to_bits() & 0x7f80_0000)) == 0x7f80_0000;
    if !grad.par_chunks(1 << 16).any(bad) {
        return None;
    }
    let i = grad.iter().position(|g| !g.is_finite())?;
    let tensor = model.tensors().into_iter().find(|(_, a, b)| i >= *a && i < *b).map(|(n, _, _)| n.clone());
    Some(format!("the gradient of {} (parameter {i}) is {}", tensor.unwrap_or_else(|| "?".into()), grad[i]))
}

/// The fused CPU step (the reference).
pub struct CpuStepper {
    model: Model,
    ws: Workspace,
    grad: Vec<f32>,
    m: Vec<f32>,
    v: Vec<f32>,
    segments: Vec<Segment>,
    hyper: AdamHyper,
}

impl CpuStepper {
    /// The step for batches of `batch` rays; Adam's moments from `adam` (zero when `None`).
    pub fn new(model: &Model, batch: usize, adam: Option<(Vec<f32>, Vec<f32>)>) -> Self {
        let n = model.n_params;
        let mut grad = vec![0.0f32; n];
        let (mut m, mut v) = adam.unwrap_or_else(|| (vec![0.0; n], vec![0.0; n]));
        // a hint (values unchanged): 2 MiB pages for the randomly accessed tables and their state
        for buf in [&mut grad, &mut m, &mut v] {
            crate::backend::cpu::pages::advise_huge(buf);
        }
        let cfg = &model.cfg;
        Self {
            model: model.clone(),
            ws: Workspace::new(model, batch),
            grad,
            m,
            v,
            segments: model.segments(),
            hyper: AdamHyper { beta1: cfg.beta1, beta2: cfg.beta2, eps: cfg.adam_eps },
        }
    }
}

impl Stepper for CpuStepper {
    fn describe(&self) -> String {
        "cpu (the fused reference step)".into()
    }
    fn step(&mut self, params: &mut [f32], batch: &StepBatch) -> Result<StepLosses, StepFail> {
        let (model, &StepBatch { rays, target, bg, frac, it, lr }) = (&self.model, batch);
        self.ws.forward(model, params, rays, Some(bg), Mode::Train { frac, step: it });
        let l = self.ws.backward(model, params, target, &mut self.grad);
        if let Some(what) = non_finite(model, &l, &self.grad) {
            return Err(StepFail::Diverged(what));
        }
        adam_step(params, &mut self.grad, &mut self.m, &mut self.v, it + 1, lr, &self.hyper, &self.segments);
        Ok(l)
    }
    fn sync(&mut self, _params: &mut [f32]) -> Result<(), StepFail> {
        Ok(())
    }
    fn moments(&mut self) -> Result<(Vec<f32>, Vec<f32>), StepFail> {
        Ok((self.m.clone(), self.v.clone()))
    }
}

/// The seam's step ([`crate::model::step`]) on a backend's own buffers.
pub struct DeviceStepper<'a, B: Backend> {
    b: &'a B,
    model: Model,
    st: DeviceState<B>,
    ws: StepWorkspace<B>,
    hyper: AdamHyper,
    sizes: String,
}

/// A summary of a step's buffers for error messages: the total and the largest ones.
pub fn plan_summary(plan: &[(String, u64)]) -> String {
    let total: u64 = plan.iter().map(|(_, b)| b).sum();
    let mut big: Vec<&(String, u64)> = plan.iter().collect();
    big.sort_by_key(|x| std::cmp::Reverse(x.1));
    let mib = |b: u64| b as f64 / 1048576.0;
    let top: Vec<String> = big.iter().take(3).map(|(n, b)| format!("`{n}` {:.1} MiB", mib(*b))).collect();
    format!("{} buffers, {:.1} MiB in all; largest {}", plan.len(), mib(total), top.join(", "))
}

impl<'a, B: Backend> DeviceStepper<'a, B> {
    /// Uploads `params` (and Adam's moments) and allocates the buffers for batches of `batch` rays.
    pub fn new(
        b: &'a B,
        model: &Model,
        params: &[f32],
        adam: Option<(&[f32], &[f32])>,
        batch: usize,
    ) -> Result<Self, B::Error> {
        let cfg = &model.cfg;
        let sizes = plan_summary(&buffer_plan(model, batch));
        Ok(Self {
            b,
            model: model.clone(),
            st: DeviceState::upload(b, model, params, adam)?,
            ws: StepWorkspace::new(b, model, batch)?,
            hyper: AdamHyper { beta1: cfg.beta1, beta2: cfg.beta2, eps: cfg.adam_eps },
            sizes,
        })
    }

    fn fail(&self, e: B::Error) -> StepFail {
        StepFail::Backend(format!("{e} (the step's buffers: {})", self.sizes))
    }
}

impl<B: Backend> Stepper for DeviceStepper<'_, B> {
    fn describe(&self) -> String {
        self.b.name()
    }
    fn step(&mut self, _params: &mut [f32], batch: &StepBatch) -> Result<StepLosses, StepFail> {
        let (b, model, &StepBatch { rays, target, bg, frac, it, lr }) = (self.b, &self.model, batch);
        train_forward(b, model, &self.st, &mut self.ws, rays, bg, frac, it).map_err(|e| self.fail(e))?;
        let l = train_backward(b, model, &mut self.st, &mut self.ws, target).map_err(|e| self.fail(e))?;
        let grad = self.st.grad(b, model).map_err(|e| self.fail(e))?;
        if let Some(what) = non_finite(model, &l, &grad) {
            return Err(StepFail::Diverged(what));
        }
        self.st.adam(b, it + 1, lr, &self.hyper).map_err(|e| self.fail(e))?;
        Ok(l)
    }
    fn sync(&mut self, params: &mut [f32]) -> Result<(), StepFail> {
        let p = self.st.params(self.b, &self.model).map_err(|e| self.fail(e))?;
        params.copy_from_slice(&p);
        Ok(())
    }
    fn moments(&mut self) -> Result<(Vec<f32>, Vec<f32>), StepFail> {
        self.st.moments(self.b, &self.model).map_err(|e| self.fail(e))
    }
}

/// Refuses a step whose buffers the adapter cannot hold, before anything is allocated: every buffer of
/// [`buffer_plan`] against the adapter's limits; the error names the buffer, the limit and the whole estimate.
pub fn check_plan(g: &Gpu, model: &Model, batch: usize) -> Result<(), GpuError> {
    let plan = buffer_plan(model, batch);
    for (name, bytes) in &plan {
        if let Err(e) = g.check_size(name, *bytes) {
            return Err(GpuError::Args {
                kernel: "training step",
                msg: format!("{e}; refused before allocating (estimate: {})", plan_summary(&plan)),
            });
        }
    }
    Ok(())
}

/// The step of `cfg.backend`: the choice resolved ([`choose`], which logs what `auto` decided), the step's
/// buffers checked against the adapter's limits before anything is allocated ([`check_plan`]), the state
/// uploaded. `params` are the initial parameters (the CPU step trains them in place); the backend goes to the
/// log.
pub fn backend_stepper(
    cfg: &FieldConfig,
    model: &Model,
    params: &mut [f32],
    adam: Option<(Vec<f32>, Vec<f32>)>,
) -> Result<Box<dyn Stepper>, FieldError> {
    let chosen =
        choose(cfg.backend).map_err(|e| FieldError::Backend(format!("[field] backend = {}: {e}", cfg.backend)))?;
    match chosen {
        Chosen::Cpu(why) => {
            // a hint (values unchanged): 2 MiB pages for the randomly accessed tables
            crate::backend::cpu::pages::advise_huge(params);
            tracing::info!("field training backend: cpu ({why})");
            Ok(Box::new(CpuStepper::new(model, cfg.batch_rays, adam)))
        }
        Chosen::Gpu(g) => {
            check_plan(g, model, cfg.batch_rays).map_err(|e| FieldError::Backend(e.to_string()))?;
            let a = adam.as_ref().map(|(m, v)| (m.as_slice(), v.as_slice()));
            let s = DeviceStepper::new(g, model, params, a, cfg.batch_rays)
                .map_err(|e| FieldError::Backend(format!("setting up the training step on {}: {e}", g.info.name)))?;
            tracing::info!("field training backend: {}", Chosen::Gpu(g).describe());
            Ok(Box::new(s))
        }
    }
}
