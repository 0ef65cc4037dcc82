//! Rendering on the GPU backend (`TrainedField::use_backend(Gpu)`: the evaluation forward written over the seam,
//! on the process's adapter, the software Vulkan device included) against the CPU's renderer, on a field trained
//! by the CPU on a small synthetic scene: colour, accumulation and median / expected depth of whole views, with
//! and without a depth prior (the refined field's guided sampling), and a batch that is not a multiple of the
//! device's (the padded last batch).
//!
//! Without an adapter the test skips with a message, unless `CI` or `NEVSTEREO_REQUIRE_GPU=1` is set: then it
//! fails (through `gpu::gpu_for_test`, as the kernel tests).

mod common;

use common::scene::make_view;
use nevstereo_field::backend::gpu;
use nevstereo_field::config::BackendChoice;
use nevstereo_field::{FieldConfig, NoCallbacks, TrainOptions, train};
use nevstereo_geom::{DepthPrior, Image, RenderedView};

/// The largest absolute difference of two images' finite values, and the share of pixels finite in one only.
fn diff(a: &Image<f32>, b: &Image<f32>) -> (f64, f64) {
    let (mut worst, mut odd) = (0.0f64, 0usize);
    for (x, y) in a.data.iter().zip(&b.data) {
        match (x.is_finite(), y.is_finite()) {
            (true, true) => worst = worst.max((x - y).abs() as f64),
            (false, false) => {}
            _ => odd += 1,
        }
    }
    (worst, odd as f64 / a.data.len() as f64)
}

fn compare(what: &str, c: &RenderedView, g: &RenderedView) {
    let (rgb, _) = diff(&c.rgb, &g.rgb);
    let (acc, _) = diff(c.accumulation.as_ref().unwrap(), g.accumulation.as_ref().unwrap());
    let (med, med_odd) = diff(&c.depth, &g.depth);
    let (exp, exp_odd) = diff(c.expected_depth.as_ref().unwrap(), g.expected_depth.as_ref().unwrap());
    let finite = c.depth.data.iter().filter(|v| v.is_finite()).count();
    eprintln!(
        "{what}: max |gpu - cpu| rgb {rgb:.2e}, acc {acc:.2e}, median depth {med:.2e} ({med_odd:.4} of pixels \
         finite in one only; {finite} finite), expected depth {exp:.2e} ({exp_odd:.4})"
    );
    assert!(finite > c.depth.data.len() / 2, "{what}: the CPU's depth is mostly empty: a degenerate check");
    assert!(rgb < 1e-4 && acc < 1e-4, "{what}: colour {rgb:.2e} / accumulation {acc:.2e} apart");
    // depths in scene units (the scene is about 4 units across; measured on lavapipe: at most 5e-5); the median
    // may move more where the cumulative weight is flat around one half, so the worst pixel's bound is looser
    // than the mean's below
    assert!(med < 2e-3 && exp < 2e-3, "{what}: median {med:.2e} / expected {exp:.2e} depth apart");
    assert!(med_odd < 0.01 && exp_odd < 0.01, "{what}: depth finite in one renderer only");
    let n = c.depth.data.len() as f64;
    let mean: f64 = c
        .depth
        .data
        .iter()
        .zip(&g.depth.data)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(a, b)| (a - b).abs() as f64 / a.abs().max(1e-3) as f64)
        .sum::<f64>()
        / n;
    assert!(mean < 1e-4, "{what}: mean relative median-depth difference {mean:.2e}");
}

#[test]
fn renders_on_the_gpu_match_the_cpu_renderer() {
    let Some(g) = gpu::gpu_for_test("renders_on_the_gpu_match_the_cpu_renderer") else { return };
    eprintln!("adapter {} ({:?})", g.info.name, g.info.device_type);
    let n = 12;
    let views: Vec<_> = (0..n).map(|i| make_view(i, n, 40, 30).0).collect();
    let cfg = FieldConfig { iters: 150, batch_rays: 256, backend: BackendChoice::Cpu, ..common::test_preset() };
    let cpu = train(&views, &[], &cfg, TrainOptions::default(), &mut NoCallbacks).unwrap();
    let mut gpu = cpu.clone();
    let what = gpu.use_backend(BackendChoice::Gpu).unwrap();
    eprintln!("renderer: {what}");
    assert!(gpu.renders_on_gpu() && !cpu.renders_on_gpu());
    for i in [1, 7] {
        let v = &views[i];
        compare(&format!("view {i}"), &cpu.render_view(&v.cam, &v.pose), &gpu.render_view(&v.cam, &v.pose));
    }
    // another size: 37 x 23 = 851 rays, not a multiple of the device's batch
    let v = &views[4];
    let mut cam = v.cam;
    (cam.width, cam.height) = (37, 23);
    compare("view 4 at 37x23", &cpu.render_view(&cam, &v.pose), &gpu.render_view(&cam, &v.pose));
    // the refined field's depth-guided sampling: a prior at the CPU's own depth, sigma 5% of it
    let mut guided_cpu = cpu.clone();
    guided_cpu.config.depth_guided = true;
    guided_cpu.model.cfg.depth_guided = true;
    let mut guided_gpu = guided_cpu.clone();
    guided_gpu.use_backend(BackendChoice::Gpu).unwrap();
    let v = &views[9];
    let d = cpu.render_view(&v.cam, &v.pose).depth;
    let sigma = Image { data: d.data.iter().map(|z| 0.05 * z).collect(), ..d.clone() };
    let prior = DepthPrior { depth: d, sigma };
    let c = guided_cpu.render_view_with_prior(&v.cam, &v.pose, Some(&prior)).unwrap();
    let gr = guided_gpu.render_view_with_prior(&v.cam, &v.pose, Some(&prior)).unwrap();
    compare("view 9 with a depth prior", &c, &gr);
    // the guided render differs from the unguided one (the prior reached the device's sampling)
    let (moved, _) = diff(&gr.rgb, &gpu.render_view(&v.cam, &v.pose).rgb);
    assert!(moved > 1e-4, "the depth prior changed nothing on the GPU ({moved:.2e})");
}
