//! Rendering a trained field on the GPU backend: the evaluation forward pass written over the [`crate::backend::Backend`] seam
//! ([`crate::model::step::forward`] with [`Pass::Eval`], the same code as the training step's forward) on the
//! process's wgpu device, batch by batch, and the backward to the rays
//! ([`crate::model::step::ray_backward`]) for Mv-CG's photometric pose gradients and Jacobians. [`crate::TrainedField`] renders through it once
//! [`crate::TrainedField::use_backend`] chose a GPU; the CPU's [`crate::model::Workspace::forward`] is the
//! reference it is tested against (`tests/render_gpu.rs`).

use crate::backend::cpu::composite::Composited;
use crate::backend::gpu::Gpu;
use crate::backend::gpu::select::{Chosen, choose};
use crate::config::BackendChoice;
use crate::field::{FieldError, RayRender};
use crate::model::step::{DeviceState, Pass, StepWorkspace, buffer_plan, forward, ray_backward};
use crate::model::{Model, Rays};
use crate::stepper::{check_plan, plan_summary};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

/// Rays per batch at most (the CPU renderer's batch).
const MAX_BATCH: usize = crate::memory::RENDER_BATCH as usize;
/// The smallest batch tried when the adapter's limits refuse larger ones.
const MIN_BATCH: usize = 64;

/// The field's parameters and a batch's buffers on a GPU.
pub struct DeviceRenderer {
    g: &'static Gpu,
    model: Model,
    /// The parameters (their gradient buffers take the MLP kernels' unused parameter gradients of
    /// [`DeviceRenderer::backward_batches`]) and a batch's buffers.
    state: Mutex<(DeviceState<Gpu>, StepWorkspace<Gpu>)>,
    sizes: String,
    failed: AtomicBool,
}

impl std::fmt::Debug for DeviceRenderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "DeviceRenderer({}, {})", self.g.info.name, self.sizes)
    }
}

impl DeviceRenderer {
    /// Uploads `params` to `g` with buffers for the largest batch (from `MAX_BATCH` rays, halved down to
    /// `MIN_BATCH`) that the adapter's limits allow, checked before anything is allocated.
    pub fn new(g: &'static Gpu, model: &Model, params: &[f32]) -> Result<Self, FieldError> {
        let mut batch = MAX_BATCH;
        while let Err(e) = check_plan(g, model, batch) {
            if batch / 2 < MIN_BATCH {
                return Err(FieldError::Backend(format!("rendering on {}: {e}", g.info.name)));
            }
            batch /= 2;
        }
        let sizes = format!("{batch} rays per batch; {}", plan_summary(&buffer_plan(model, batch)));
        let fail = |e| FieldError::Backend(format!("setting up rendering on {} ({sizes}): {e}", g.info.name));
        let st = DeviceState::upload(g, model, params, None).map_err(fail)?;
        let ws = StepWorkspace::new(g, model, batch).map_err(fail)?;
        Ok(Self { g, model: model.clone(), state: Mutex::new((st, ws)), sizes, failed: AtomicBool::new(false) })
    }

    /// The same device for another model of the same parameters (other sample counts).
    pub fn with_model(&self, model: &Model, params: &[f32]) -> Result<Self, FieldError> {
        Self::new(self.g, model, params)
    }

    /// The adapter, for logs.
    pub fn describe(&self) -> String {
        format!("{} ({:?}, {:?}; {})", self.g.info.name, self.g.info.device_type, self.g.info.backend, self.sizes)
    }

    /// Renders normalised rays (distances in normalised units), as [`crate::model::Workspace::forward`] in
    /// evaluation mode; a short last batch is padded with copies of its last ray, whose results are dropped.
    pub fn render_rays(&self, rays: &Rays) -> Result<RayRender, FieldError> {
        let mut out = RayRender::default();
        self.backward_batches(rays, |_, outs| {
            for o in outs {
                out.rgb.push(o.rgb);
                out.acc.push(o.acc);
                out.median.push(o.median);
                out.expected.push(o.expected);
            }
            vec![]
        })?;
        Ok(out)
    }

    /// Renders `rays` batch by batch and runs, per batch, one backward to the rays for each colour gradient that
    /// `grads(start, outputs)` returns (one `[f32; 3]` per ray of the batch, which starts at ray `start`): per
    /// ray its result and, per gradient, d / d origin and d / d direction (normalised units), as
    /// [`crate::model::Workspace::backward_rays`] (the intervals held fixed).
    pub fn backward_batches(
        &self,
        rays: &Rays,
        mut grads: impl FnMut(usize, &[Composited<f32>]) -> Vec<Vec<[f32; 3]>>,
    ) -> Result<Vec<Vec<([f64; 3], [f64; 3])>>, FieldError> {
        let mut guard = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let (st, ws) = &mut *guard;
        let batch = ws.rays();
        let bg = vec![self.model.cfg.eval_background; batch];
        let fail = |e| FieldError::Backend(format!("rendering on {} ({}): {e}", self.g.info.name, self.sizes));
        let mut out = Vec::with_capacity(rays.len());
        for start in (0..rays.len()).step_by(batch) {
            let end = (start + batch).min(rays.len());
            let len = end - start;
            let mut sub = rays.slice(start, end);
            for _ in len..batch {
                sub.o.push(sub.o[len - 1]);
                sub.d.push(sub.d[len - 1]);
                sub.radius.push(sub.radius[len - 1]);
                sub.prior.push(sub.prior[len - 1]);
            }
            forward(self.g, &self.model, st, ws, &sub, &bg, Pass::Eval).map_err(fail)?;
            let outs = ws.composited(self.g, &self.model).map_err(fail)?;
            let sets = grads(start, &outs[..len]);
            let mut per_ray = vec![Vec::with_capacity(sets.len()); len];
            for g in sets {
                assert_eq!(g.len(), len, "one colour gradient per ray of the batch");
                let mut padded = g;
                padded.resize(batch, [0.0; 3]);
                let r = ray_backward(self.g, &self.model, st, ws, &sub, &padded).map_err(fail)?;
                for (slot, v) in per_ray.iter_mut().zip(r) {
                    slot.push(v);
                }
            }
            out.extend(per_ray);
        }
        Ok(out)
    }

    /// `f(self)`, or `None` once the device has failed: the error is logged the first time, saying that the
    /// CPU renders from then on (the caller's fallback).
    pub fn or_log<T>(&self, f: impl FnOnce(&Self) -> Result<T, FieldError>) -> Option<T> {
        if self.failed.load(Ordering::Relaxed) {
            return None;
        }
        match f(self) {
            Ok(r) => Some(r),
            Err(e) => {
                if !self.failed.swap(true, Ordering::Relaxed) {
                    tracing::error!("{e}; the CPU renders from now on");
                }
                None
            }
        }
    }
}

/// The renderer of `choice` for a field: `None` for the CPU (with why: asked for, or why `auto` took no GPU),
/// else the field uploaded to the GPU. What was chosen goes to the log.
pub fn device_renderer(
    choice: BackendChoice,
    model: &Model,
    params: &[f32],
) -> Result<(Option<DeviceRenderer>, String), FieldError> {
    let chosen = choose(choice).map_err(|e| FieldError::Backend(format!("backend {choice}: {e}")))?;
    match chosen {
        Chosen::Cpu(why) => Ok((None, format!("cpu ({why})"))),
        Chosen::Gpu(g) => {
            let r = DeviceRenderer::new(g, model, params)?;
            let what = format!("gpu: {}", r.describe());
            Ok((Some(r), what))
        }
    }
}
