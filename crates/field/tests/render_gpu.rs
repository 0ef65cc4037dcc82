//! Rendering on the GPU backend (`TrainedField::use_backend(Gpu)`: the evaluation forward written over the seam,
//! on the process's adapter, the software Vulkan device included) against the CPU's renderer, on a field trained
//! by the CPU on a small synthetic scene: colour, accumulation and median / expected depth of whole views, with
//! and without a depth prior (the refined field's guided sampling), and a batch that is not a multiple of the
//! device's (the padded last batch); and Mv-CG's photometric pose gradient and per-pixel colour Jacobians (the
//! backward to the rays over the seam, its encoding backward to the points included).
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
    // the photometric pose gradient and the per-pixel Jacobians, at a pose off the view's by a little
    let v = &views[5];
    let pose = v.pose.retract(&nalgebra::Vector6::new(0.01, -0.005, 0.004, 0.01, 0.004, -0.006));
    let pixels: Vec<[f64; 2]> = (0..300).map(|k| [0.5 + (k * 7 % 40) as f64, 0.5 + (k * 3 % 30) as f64]).collect();
    let target: Vec<[f32; 3]> = pixels
        .iter()
        .map(|p| {
            let q = v.rgb.pixel(p[0] as u32, p[1] as u32);
            [q[0], q[1], q[2]]
        })
        .collect();
    let (a, b) = (
        cpu.pose_gradient(&v.cam, &pose, &pixels, &target).unwrap(),
        gpu.pose_gradient(&v.cam, &pose, &pixels, &target).unwrap(),
    );
    let rel = (a.grad - b.grad).norm() / a.grad.norm();
    eprintln!(
        "pose gradient: loss cpu {:.6e} gpu {:.6e}; |gpu - cpu| / |cpu| = {rel:.2e} (|cpu| {:.3e})",
        a.loss,
        b.loss,
        a.grad.norm()
    );
    assert!(a.grad.norm() > 1e-4, "a flat pose gradient: a degenerate check");
    assert!(((a.loss - b.loss) / a.loss).abs() < 1e-5 && rel < 1e-4, "pose gradients apart: {rel:.2e}");
    let (ja, jb) =
        (cpu.pose_jacobians(&v.cam, &pose, &pixels).unwrap(), gpu.pose_jacobians(&v.cam, &pose, &pixels).unwrap());
    let big = ja.iter().flat_map(|p| p.jac.iter().flatten()).fold(0.0f64, |m, x| m.max(x.abs()));
    let worst = ja
        .iter()
        .zip(&jb)
        .flat_map(|(p, q)| p.jac.iter().flatten().zip(q.jac.iter().flatten()).map(|(x, y)| (x - y).abs()))
        .fold(0.0f64, f64::max);
    let rgb =
        ja.iter().zip(&jb).flat_map(|(p, q)| (0..3).map(move |c| (p.rgb[c] - q.rgb[c]).abs())).fold(0.0, f64::max);
    eprintln!("pose Jacobians: max |gpu - cpu| {worst:.2e} of max |J| {big:.3e}; colour {rgb:.2e}");
    assert!(
        big > 1e-3 && worst < 1e-4 * big && rgb < 1e-4,
        "Jacobians apart: {worst:.2e} of {big:.3e}, colour {rgb:.2e}"
    );
}

/// The seam's backward to the rays on the `Cpu` backend (the same code the GPU runs, with the CPU kernels)
/// against the CPU renderer's own `Workspace::backward_rays`: the two implementations of the ray backward agree
/// (this one needs no adapter).
#[test]
fn the_seams_ray_backward_on_the_cpu_backend_is_the_workspaces() {
    use nevstereo_field::backend::Cpu;
    use nevstereo_field::model::step::{DeviceState, Pass, StepWorkspace, forward, ray_backward};
    use nevstereo_field::model::{Mode, Workspace};
    let n = 12;
    let views: Vec<_> = (0..n).map(|i| make_view(i, n, 40, 30).0).collect();
    let cfg = FieldConfig { iters: 150, batch_rays: 256, backend: BackendChoice::Cpu, ..common::test_preset() };
    let f = train(&views, &[], &cfg, TrainOptions::default(), &mut NoCallbacks).unwrap();
    let v = &views[2];
    let pixels: Vec<[f64; 2]> = (0..200).map(|k| [0.5 + (k * 7 % 40) as f64, 0.5 + (k * 3 % 30) as f64]).collect();
    let rays = f.rays(&v.cam, &v.pose, &pixels);
    let g: Vec<[f32; 3]> = (0..rays.len()).map(|i| [1.0, -0.5 + (i % 3) as f32 * 0.5, 0.25]).collect();
    let mut ws = Workspace::new(&f.model, rays.len());
    ws.forward(&f.model, &f.params, &rays, None, Mode::Eval);
    let want = ws.backward_rays(&f.model, &f.params, &rays, &g);
    let b = Cpu;
    let mut st = DeviceState::upload(&b, &f.model, &f.params, None).unwrap();
    let mut sw = StepWorkspace::new(&b, &f.model, rays.len()).unwrap();
    let bg = vec![f.model.cfg.eval_background; rays.len()];
    forward(&b, &f.model, &st, &mut sw, &rays, &bg, Pass::Eval).unwrap();
    let got = ray_backward(&b, &f.model, &mut st, &mut sw, &rays, &g).unwrap();
    let flat =
        |v: &[([f64; 3], [f64; 3])]| v.iter().flat_map(|(o, d)| o.iter().chain(d).copied()).collect::<Vec<f64>>();
    let (w, h) = (flat(&want), flat(&got));
    let big = w.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let worst = w.iter().zip(&h).map(|(a, b)| (a - b).abs()).fold(0.0f64, f64::max);
    eprintln!("ray backward, seam on Cpu vs Workspace: max difference {worst:.2e} of max {big:.3e}");
    assert!(big > 1e-3 && worst < 1e-5 * big, "{worst:.2e} of {big:.3e}");
}
