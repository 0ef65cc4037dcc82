//! Faults of the training loop's step: a backend that fails mid-training (device lost, out of memory) ends
//! training with an error naming the iteration and the step's buffer sizes, the last periodic checkpoint is
//! kept and training resumes from it; a step whose buffers exceed the adapter's limits is refused before
//! anything is allocated, with the estimate.

mod common;

use common::scene::make_view;
use nevstereo_field::backend::gpu;
use nevstereo_field::config::BackendChoice;
use nevstereo_field::model::step::buffer_plan;
use nevstereo_field::model::{Model, StepLosses};
use nevstereo_field::stepper::{CpuStepper, StepBatch, StepFail, Stepper, check_plan, plan_summary};
use nevstereo_field::train::train_with;
use nevstereo_field::{Callbacks, FieldConfig, FieldError, TrainOptions, TrainView, TrainedField, train};
use std::path::PathBuf;

/// The CPU step, failing as a lost device would from 1-based iteration `fail_at` on.
struct Failing {
    inner: CpuStepper,
    fail_at: u64,
    sizes: String,
}

impl Stepper for Failing {
    fn describe(&self) -> String {
        "failing".into()
    }
    fn step(&mut self, params: &mut [f32], batch: &StepBatch) -> Result<StepLosses, StepFail> {
        if batch.it + 1 >= self.fail_at {
            return Err(StepFail::Backend(format!(
                "GPU dispatching encode_backward: Device lost (the step's buffers: {})",
                self.sizes
            )));
        }
        self.inner.step(params, batch)
    }
    fn sync(&mut self, p: &mut [f32]) -> Result<(), StepFail> {
        self.inner.sync(p)
    }
    fn moments(&mut self) -> Result<(Vec<f32>, Vec<f32>), StepFail> {
        self.inner.moments()
    }
}

/// Writes every checkpoint into `dir`, as `nevstereo train` does.
struct Save(PathBuf, Vec<u64>);
impl Callbacks for Save {
    fn on_checkpoint(&mut self, f: &TrainedField) -> Result<(), String> {
        self.1.push(f.step);
        f.save(&self.0).map_err(|e| e.to_string())
    }
}

fn views(n: usize) -> Vec<TrainView> {
    (0..n).map(|i| make_view(i, n, 16, 12).0).collect()
}

#[test]
fn a_backend_failure_mid_training_names_the_buffers_and_keeps_the_last_checkpoint() {
    let cfg = FieldConfig {
        iters: 12,
        batch_rays: 64,
        checkpoint_every: 4,
        backend: BackendChoice::Cpu,
        ..common::test_preset()
    };
    let v = views(4);
    let dir = tempfile::tempdir().unwrap();
    let mut save = Save(dir.path().to_path_buf(), vec![]);
    let mut make = |m: &Model, _p: &mut [f32], a: Option<(Vec<f32>, Vec<f32>)>| {
        let sizes = plan_summary(&buffer_plan(m, cfg.batch_rays));
        Ok(Box::new(Failing { inner: CpuStepper::new(m, cfg.batch_rays, a), fail_at: 10, sizes }) as Box<dyn Stepper>)
    };
    let e = train_with(&v, &[], &cfg, TrainOptions::default(), &mut save, &mut make).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, FieldError::Device { step: 10, .. }), "{e:?}");
    for want in ["iteration 10", "Device lost", "MiB in all", "nerf.grid", "last periodic checkpoint"] {
        assert!(msg.contains(want), "`{want}` missing from: {msg}");
    }
    // checkpoints at 4 and 8, none after the failure; the one on disk is step 8 with Adam's state
    assert_eq!(save.1, vec![4, 8]);
    let kept = TrainedField::load(dir.path()).unwrap();
    assert_eq!(kept.step, 8);
    assert!(kept.adam.is_some());
    // resuming from it finishes the training, and equals an uninterrupted one (the same random streams)
    let opts = TrainOptions { progress: false, resume: Some(kept) };
    let resumed = train(&v, &[], &cfg, opts, &mut nevstereo_field::NoCallbacks).unwrap();
    assert_eq!(resumed.step, 12);
    let whole = train(&v, &[], &cfg, TrainOptions::default(), &mut nevstereo_field::NoCallbacks).unwrap();
    assert_eq!(resumed.params, whole.params, "resumed training differs from an uninterrupted one");
}

#[test]
fn a_step_beyond_the_adapters_limits_is_refused_before_allocating() {
    let Some(g) = gpu::gpu_for_test("a_step_beyond_the_adapters_limits_is_refused_before_allocating") else { return };
    let limit = g.limits.max_storage_buffer_binding_size.min(g.limits.max_buffer_size);
    let small = FieldConfig { batch_rays: 256, ..common::test_preset() };
    let m = Model::new(&small);
    check_plan(g, &m, 256).unwrap();
    // the largest per-batch buffer grows with the batch: the smallest multiple of 16 rays past the limit
    let per_ray = buffer_plan(&m, 256).iter().map(|(_, b)| *b).max().unwrap() / 256;
    let rays = ((limit / per_ray + 1) as usize).next_multiple_of(16);
    let cfg = FieldConfig { batch_rays: rays, backend: BackendChoice::Gpu, ..small };
    let e = check_plan(g, &Model::new(&cfg), rays).unwrap_err().to_string();
    for want in ["exceeds the adapter's", "refused before allocating", "MiB in all", &g.info.name] {
        assert!(e.contains(want), "`{want}` missing from: {e}");
    }
    // train() refuses it the same way, before uploading anything (no buffer of the plan is created)
    let t0 = std::time::Instant::now();
    let e = train(&views(2), &[], &cfg, TrainOptions::default(), &mut nevstereo_field::NoCallbacks).unwrap_err();
    assert!(matches!(e, FieldError::Backend(_)), "{e:?}");
    assert!(e.to_string().contains("refused before allocating"), "{e}");
    eprintln!("{rays} rays refused in {:.2} s: {e}", t0.elapsed().as_secs_f64());
}
