//! The `test` preset trained by the one training loop on the GPU backend (`backend = "gpu"`: the seam's step
//! on the process's adapter, the software Vulkan device included) against the CPU backend on the same small
//! synthetic scene (`common::scene`): held-out PSNR within 0.5 dB of the CPU's, and both far above what a
//! field that did not learn renders (a broken shader or a step that is not applied fails the floor).
//!
//! Without an adapter the test skips with a message, unless `CI` or `NEVSTEREO_REQUIRE_GPU=1` is set: then it
//! fails (through `gpu::gpu_for_test`, as the kernel tests).
//!
//! Sizes: 12 views of 40x30 (10 trained, 2 held out), the `test` preset at 120 iterations of 256 rays
//! (`FIELD_GPU_ITERS`, `FIELD_GPU_BATCH` override), so that both trainings fit in about 95 s on lavapipe (2
//! loaded cores: 91 s for the GPU's 120 steps, 2 s for the CPU's). Measured there: 11.71 dB untrained, 14.99 dB
//! on both backends (the floor below is 2.5 dB over the untrained field).

mod common;

use common::scene::make_view;
use nevstereo_field::backend::gpu;
use nevstereo_field::config::BackendChoice;
use nevstereo_field::train::psnr;
use nevstereo_field::{FieldConfig, NoCallbacks, TrainOptions, TrainView, TrainedField, train};

fn held_out_psnr(field: &TrainedField, val: &[TrainView]) -> f64 {
    let (mut se, mut cnt) = (0.0, 0.0);
    for v in val {
        let r = field.render_view(&v.cam, &v.pose);
        for (a, b) in r.rgb.data.iter().zip(&v.rgb.data) {
            se += ((a - b) as f64).powi(2);
            cnt += 1.0;
        }
    }
    psnr(se / cnt)
}

#[test]
fn the_test_preset_trained_on_the_gpu_matches_the_cpu_backend() {
    let Some(g) = gpu::gpu_for_test("the_test_preset_trained_on_the_gpu_matches_the_cpu_backend") else { return };
    eprintln!("adapter {} ({:?})", g.info.name, g.info.device_type);
    let n = 12;
    let (mut views, mut val) = (vec![], vec![]);
    for i in 0..n {
        let (v, _) = make_view(i, n, 40, 30);
        if i % 6 == 3 { val.push(v) } else { views.push(v) }
    }
    let iters = std::env::var("FIELD_GPU_ITERS").ok().and_then(|s| s.parse().ok()).unwrap_or(120);
    let batch_rays = std::env::var("FIELD_GPU_BATCH").ok().and_then(|s| s.parse().ok()).unwrap_or(256);
    let base = FieldConfig { iters, batch_rays, ..common::test_preset() };
    // the blank field's figure: what a step that never applies would leave
    let blank = TrainedField::new(
        &base,
        nevstereo_field::Normalization::from_centers(&views.iter().map(|v| v.pose.t).collect::<Vec<_>>()),
    )
    .unwrap();
    let p0 = held_out_psnr(&blank, &val);
    let mut got = vec![];
    for backend in [BackendChoice::Cpu, BackendChoice::Gpu] {
        let cfg = FieldConfig { backend, ..base.clone() };
        let t0 = std::time::Instant::now();
        let field = train(&views, &[], &cfg, TrainOptions::default(), &mut NoCallbacks).unwrap();
        let p = held_out_psnr(&field, &val);
        eprintln!("{backend}: {iters} iterations in {:.1} s, held-out PSNR {p:.2} dB", t0.elapsed().as_secs_f64());
        assert_eq!(field.step, iters as u64);
        assert!(field.adam.is_some());
        got.push((p, field));
    }
    let (pc, pg) = (got[0].0, got[1].0);
    eprintln!("untrained field: {p0:.2} dB; cpu {pc:.2} dB, gpu {pg:.2} dB");
    assert!(pc > p0 + 2.5 && pg > p0 + 2.5, "training did not learn: untrained {p0:.2}, cpu {pc:.2}, gpu {pg:.2}");
    assert!((pg - pc).abs() <= 0.5, "held-out PSNR gpu {pg:.2} dB vs cpu {pc:.2} dB: more than 0.5 dB apart");
    // the two backends trained the same field: parameters close in the mean, not merely the same PSNR
    let (a, b) = (&got[0].1.params, &got[1].1.params);
    let d = a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum::<f64>().sqrt();
    let s = a.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    eprintln!("parameters: |gpu - cpu| / |cpu| = {:.3e}", d / s);
    assert!(d < 0.5 * s, "the GPU-trained parameters are far from the CPU's: {:.3e} relative", d / s);
}
