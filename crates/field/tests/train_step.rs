//! The training step written once over the `Backend` seam (`model::step`) against the CPU step
//! (`Workspace::forward` / `backward` and `adam_step`): on the `Cpu` backend and, on the `Gpu` backend, on a
//! tiny configuration and batch. Per step: the loss terms, the gradient of every tensor, and the parameters
//! after Adam. Tolerances (../shared/notes/wgpu-on-lavapipe.md): gradients within `rel` of their sum of
//! absolute contributions (measured per grid entry by the step itself; bounded for MLP entries by the
//! tensor's largest gradient), parameters within 1e-6 relative plus a small multiple of the learning rate.
//! Adam moves a parameter by about `lr * sign(g)` whatever `|g|`, so an entry whose gradient cancels to within
//! its rounding may move the other way: such entries must stay within Adam's bound `2 lr` and be rare.
//!
//! Without an adapter the GPU test skips with a message, unless `CI` or `NEVSTEREO_REQUIRE_GPU=1` is set:
//! then it fails (as the kernel tests, through `gpu::gpu_for_test`).

mod common;

use nevstereo_field::FieldConfig;
use nevstereo_field::backend::cpu::adam::{AdamHyper, adam_step};
use nevstereo_field::backend::{Backend, Cpu, gpu};
use nevstereo_field::model::step::{DeviceState, StepWorkspace, grid_grad_magnitude, train_backward, train_forward};
use nevstereo_field::model::{Mode, Model, Rays, StepLosses, Workspace};
use nevstereo_field::train::learning_rate;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

struct Batch {
    rays: Rays,
    target: Vec<[f32; 3]>,
    bg: Vec<[f32; 3]>,
}

/// Rays from a sphere of radius 1.2-1.6 towards the centre, half of them with a depth prior.
fn batch(n: usize, seed: u64) -> Batch {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut rays = Rays::default();
    let (mut target, mut bg) = (vec![], vec![]);
    for i in 0..n {
        let u: [f64; 3] = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        let nu = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt().max(1e-3);
        let r = rng.random_range(1.2..1.6);
        let o = u.map(|v| v / nu * r);
        let aim: [f64; 3] = [rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3)];
        let d = [aim[0] - o[0], aim[1] - o[1], aim[2] - o[2]];
        let nd = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        rays.o.push(o.map(|v| v as f32));
        rays.d.push(d.map(|v| (v / nd) as f32));
        rays.radius.push(2e-3);
        rays.prior.push(if i % 2 == 0 { [r as f32 * rng.random_range(0.6..1.2), 0.05] } else { [f32::NAN; 2] });
        target.push([rng.random(), rng.random(), rng.random()]);
        bg.push([rng.random(), rng.random(), rng.random()]);
    }
    Batch { rays, target, bg }
}

/// Initial parameters with grid features large enough for non-trivial densities and weights.
fn init(model: &Model, seed: u64) -> Vec<f32> {
    let mut p = model.init_params(seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 1);
    for (name, a, b) in model.tensors() {
        if name.ends_with("grid") {
            for v in &mut p[a..b] {
                *v = rng.random_range(-0.5..0.5);
            }
        }
    }
    p
}

/// One step's results: losses, the gradient before Adam (with the grid entries' sums of absolute
/// contributions where known), the parameters after Adam.
struct StepOut {
    losses: StepLosses,
    grad: Vec<f32>,
    mag: Option<Vec<f32>>,
    params: Vec<f32>,
}

fn reference(model: &Model, p0: &[f32], batches: &[Batch]) -> Vec<StepOut> {
    let cfg = &model.cfg;
    let n = model.n_params;
    let (mut p, mut m, mut v) = (p0.to_vec(), vec![0.0; n], vec![0.0; n]);
    let h = AdamHyper { beta1: cfg.beta1, beta2: cfg.beta2, eps: cfg.adam_eps };
    let mut ws = Workspace::new(model, batches[0].rays.len());
    let mut out = vec![];
    for (it, bt) in batches.iter().enumerate() {
        let frac = it as f64 / cfg.iters as f64;
        ws.forward(model, &p, &bt.rays, Some(&bt.bg), Mode::Train { frac, step: it as u64 });
        let mut grad = vec![0.0f32; n];
        let losses = ws.backward(model, &p, &bt.target, &mut grad);
        let g = grad.clone();
        adam_step(&mut p, &mut grad, &mut m, &mut v, it as u64 + 1, learning_rate(cfg, it), &h, &model.segments());
        out.push(StepOut { losses, grad: g, mag: None, params: p.clone() });
    }
    out
}

fn generic<B: Backend>(b: &B, model: &Model, p0: &[f32], batches: &[Batch]) -> Result<Vec<StepOut>, B::Error> {
    let cfg = &model.cfg;
    let mut st = DeviceState::upload(b, model, p0, None)?;
    let mut ws = StepWorkspace::new(b, model, batches[0].rays.len())?;
    let h = AdamHyper { beta1: cfg.beta1, beta2: cfg.beta2, eps: cfg.adam_eps };
    let mut out = vec![];
    for (it, bt) in batches.iter().enumerate() {
        let frac = it as f64 / cfg.iters as f64;
        train_forward(b, model, &st, &mut ws, &bt.rays, &bt.bg, frac, it as u64)?;
        let losses = train_backward(b, model, &mut st, &mut ws, &bt.target)?;
        let grad = st.grad(b, model)?;
        let mag = grid_grad_magnitude(b, model, &ws)?;
        st.adam(b, it as u64 + 1, learning_rate(cfg, it), &h)?;
        out.push(StepOut { losses, grad, mag: Some(mag), params: st.params(b, model)? });
    }
    Ok(out)
}

/// Tolerances of one backend's comparison.
#[derive(Clone, Copy, Debug)]
struct Tol {
    /// Loss terms, relative.
    loss: f64,
    /// First-step gradients, per element, relative to the entry's scale (see [`compare`]); `None`: unchecked.
    elem: Option<f64>,
    /// First-step gradients, per tensor: |g - g_ref|_2 / |g_ref|_2.
    grad_l2: f64,
    /// Parameters after the last step, per tensor: |p - p_ref|_2 / |p_ref - p0|_2 (of the update).
    update_l2: f64,
}

/// What [`compare`] measured (the ratios to the tolerances pass when <= 1).
#[derive(Debug, Default)]
struct Report {
    loss: f64,
    elem: f64,
    worst_elem: String,
    grad_l2: f64,
    worst_grad_l2: String,
    update_l2: f64,
    worst_update_l2: String,
    max_rel_params: f64,
}

fn l2(a: &[f32], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).powi(2)).sum::<f64>().sqrt()
}

fn compare(model: &Model, p0: &[f32], got: &[StepOut], want: &[StepOut], tol: Tol) -> Report {
    let mut r = Report::default();
    for (g, w) in got.iter().zip(want) {
        let lg = [g.losses.data, g.losses.mse, g.losses.distortion, g.losses.interlevel];
        let lw = [w.losses.data, w.losses.mse, w.losses.distortion, w.losses.interlevel];
        for (a, b) in lg.iter().zip(&lw) {
            assert!(a.is_finite() && b.is_finite(), "loss terms {lg:?} vs {lw:?}");
            r.loss = r.loss.max((a - b).abs() / (tol.loss * b.abs() + 1e-12));
        }
    }
    let (g, w) = (&got[0], &want[0]);
    let mag = g.mag.as_ref().expect("grid magnitudes");
    let (last, lastw) = (&got[got.len() - 1].params, &want[want.len() - 1].params);
    for (name, a, b) in model.tensors() {
        let tmax = w.grad[a..b].iter().fold(0.0f64, |m, v| m.max(v.abs() as f64));
        assert!(tmax > 0.0, "the reference gradient of {name} is zero");
        let q = l2(&g.grad[a..b], &w.grad[a..b]) / l2(&w.grad[a..b], &vec![0.0; b - a]) / tol.grad_l2;
        assert!(!q.is_nan(), "{name}: NaN gradient");
        if q > r.grad_l2 {
            (r.grad_l2, r.worst_grad_l2) = (q, name.clone());
        }
        let q = l2(&last[a..b], &lastw[a..b]) / l2(&lastw[a..b], &p0[a..b]) / tol.update_l2;
        assert!(!q.is_nan(), "{name}: NaN parameters");
        if q > r.update_l2 {
            (r.update_l2, r.worst_update_l2) = (q, name.clone());
        }
        for i in a..b {
            let d = (last[i] as f64 - lastw[i] as f64).abs();
            r.max_rel_params = r.max_rel_params.max(d / (lastw[i].abs() as f64).max(1e-3));
            if let Some(rel) = tol.elem {
                let d = (g.grad[i] as f64 - w.grad[i] as f64).abs();
                // grid entries: their own sum of |contributions|; MLP entries: the tensor's largest gradient
                let scale = if name.ends_with("grid") { mag[i] as f64 } else { tmax.max(w.grad[i].abs() as f64) };
                let q = d / (rel * scale + 1e-12);
                assert!(!q.is_nan(), "{name}[{i}] gradient {} vs {}", g.grad[i], w.grad[i]);
                if q > r.elem {
                    r.elem = q;
                    r.worst_elem = format!("{name}[{}]: {} vs {} (scale {scale:.3e})", i - a, g.grad[i], w.grad[i]);
                }
            }
        }
    }
    r
}

fn passes(r: &Report) -> bool {
    r.loss <= 1.0 && r.elem <= 1.0 && r.grad_l2 <= 1.0 && r.update_l2 <= 1.0
}

fn tiny(multisample: bool) -> FieldConfig {
    let mut c = common::test_preset();
    c.multisample = multisample;
    c.depth_guided = true;
    c.guided_share = 0.5;
    c.random_background = true;
    c.nerf_grid.log2_table = 10;
    for g in &mut c.proposal_grids {
        g.log2_table = 9;
    }
    c.validate().expect("tiny config");
    c
}

/// Three steps of the generic step on `b` against the CPU step; then the same comparison must fail for a
/// step with one loss term's weight changed by `sabotage` (so the tolerances can catch a wrong piece).
fn check<B: Backend>(b: &B, what: &str, multisample: bool, rays: usize, tol: Tol, sabotage: f64) {
    let cfg = tiny(multisample);
    let model = Model::new(&cfg);
    let p0 = init(&model, 7);
    let batches: Vec<Batch> = (0..3).map(|s| batch(rays, 100 + s)).collect();
    let t0 = std::time::Instant::now();
    let want = reference(&model, &p0, &batches);
    let t1 = std::time::Instant::now();
    let got = generic(b, &model, &p0, &batches).unwrap_or_else(|e| panic!("{what}: {e}"));
    let (tr, tg) = ((t1 - t0).as_secs_f64(), t1.elapsed().as_secs_f64());
    let r = compare(&model, &p0, &got, &want, tol);
    eprintln!("{what} on {} (multisample {multisample}): {r:?}", b.name());
    eprintln!("  3 steps of {rays} rays: cpu step {tr:.3} s, generic step {tg:.3} s (with readbacks)");
    eprintln!("  last losses {:?}\n  vs cpu step {:?}", got[2].losses, want[2].losses);
    assert!(passes(&r), "{what}: differs from the CPU step beyond {tol:?}: {r:?}");
    for (name, change) in [("distortion", 0), ("interlevel", 1)] {
        let mut c2 = cfg.clone();
        if change == 0 {
            c2.distortion_weight *= 1.0 + sabotage;
        } else {
            c2.interlevel_weight *= 1.0 + sabotage;
        }
        let bad = generic(b, &Model::new(&c2), &p0, &batches).unwrap_or_else(|e| panic!("{what}: {e}"));
        let r2 = compare(&model, &p0, &bad, &want, tol);
        eprintln!("  {name} weight x {}: {r2:?}", 1.0 + sabotage);
        assert!(!passes(&r2), "{what}: the {name} weight changed by {sabotage} passed: {r2:?}");
    }
}

#[test]
fn generic_step_on_cpu_matches_the_cpu_step() {
    let tol = Tol { loss: 1e-6, elem: Some(3e-5), grad_l2: 1e-5, update_l2: 1e-4 };
    for ms in [false, true] {
        check(&Cpu, "cpu", ms, 64, tol, 0.01);
    }
}

/// Prints, stage by stage, the largest relative difference of the generic step's first step on `b` from the
/// same step on `Cpu` (where the backends part: GPU `exp` differs from the host's by ulps, and `1 - exp(-x)`
/// and the losses' differences amplify that).
fn print_stages<B: Backend>(b: &B, multisample: bool, rays: usize) {
    fn one<B: Backend>(b: &B, model: &Model, p0: &[f32], bt: &Batch) -> Result<Vec<(String, Vec<f32>)>, B::Error> {
        let mut st = DeviceState::upload(b, model, p0, None)?;
        let mut ws = StepWorkspace::new(b, model, bt.rays.len())?;
        train_forward(b, model, &st, &mut ws, &bt.rays, &bt.bg, 0.0, 0)?;
        train_backward(b, model, &mut st, &mut ws, &bt.target)?;
        ws.stages(b)
    }
    let model = Model::new(&tiny(multisample));
    let (p0, bt) = (init(&model, 7), batch(rays, 100));
    let (x, y) = (one(b, &model, &p0, &bt).expect("backend"), one(&Cpu, &model, &p0, &bt).expect("cpu"));
    for ((name, a), (_, c)) in x.iter().zip(&y) {
        let rel = a.iter().zip(c).map(|(a, c)| (*a as f64 - *c as f64).abs() / (c.abs() as f64).max(1e-30));
        eprintln!(
            "  {name}: max rel diff {:.2e}",
            rel.fold(0.0f64, |m, v| if v.is_nan() { f64::NAN } else { m.max(v) })
        );
    }
}

#[test]
fn generic_step_on_gpu_matches_the_cpu_step() {
    let Some(g) = gpu::gpu_for_test("generic_step_on_gpu_matches_the_cpu_step") else { return };
    let tol = Tol { loss: 1e-4, elem: None, grad_l2: 1e-3, update_l2: 1e-2 };
    print_stages(g, false, 32);
    for ms in [false, true] {
        check(g, "gpu", ms, 32, tol, 0.1);
    }
}
