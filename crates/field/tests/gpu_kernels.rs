//! Every GPU kernel against its CPU twin (the real CPU functions, not a re-implementation) on random inputs.
//! Tolerances (see ../shared/notes/wgpu-on-lavapipe.md): gathers and elementwise kernels within 1e-6 of the
//! sum of the magnitudes of their terms (bit-exact on lavapipe, but a real GPU may contract to FMA); atomic
//! scatter-adds within 1e-5 of the sum of absolute contributions, as their sum order is not reproducible.
//!
//! Without an adapter the tests skip with a message, unless `CI` or `NEVSTEREO_REQUIRE_GPU=1` is set: then
//! they fail (`no_adapter_fails_when_required_and_skips_otherwise` checks both by hiding the Vulkan driver).

use nevstereo_field::backend::cpu::adam::{AdamHyper, Segment, adam_step as cpu_adam};
use nevstereo_field::backend::cpu::composite::{
    composite_backward as cpu_comp_backward, composite_forward as cpu_comp_forward,
};
use nevstereo_field::backend::cpu::encode::{
    EncodeBatch, GridLayout, INSTANT_NGP_PRIMES, ZIPNERF_PRIMES, encode_backward as cpu_backward,
    encode_backward_points as cpu_backward_points, encode_forward as cpu_forward,
};
use nevstereo_field::backend::cpu::mlp::{MlpLayout, mlp_backward as cpu_mlp_backward, mlp_forward as cpu_mlp_forward};
use nevstereo_field::backend::gpu::{self, Gpu, GpuError, encode::Scatter};
use nevstereo_field::backend::{Backend, Cpu};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

fn device(name: &str) -> Option<&'static Gpu> {
    let g = gpu::gpu_for_test(name)?;
    eprintln!("{name}: adapter {} ({:?}, {:?})", g.info.name, g.info.backend, g.info.device_type);
    Some(g)
}

/// The max over elements of |got - want| / (scale * rel + abs): passes when <= 1.
fn worst(got: &[f32], want: &[f32], scale: &[f32], rel: f64, abs: f64) -> (f64, usize) {
    assert_eq!(got.len(), want.len());
    let mut w = (0.0f64, 0usize);
    for i in 0..got.len() {
        let r = (got[i] as f64 - want[i] as f64).abs() / (scale[i].abs() as f64 * rel + abs);
        if r > w.0 || r.is_nan() {
            w = (r, i);
        }
    }
    w
}

struct Case {
    layout: GridLayout,
    table: Vec<f32>,
    pts: Vec<[f32; 3]>,
    aw: Option<Vec<f32>>,
}

/// Dense and hashed levels, points inside the cube plus a few on and outside its faces (clamped).
fn case(features: usize, group: usize, with_aw: bool, seed: u64) -> Case {
    let primes = if seed.is_multiple_of(2) { INSTANT_NGP_PRIMES } else { ZIPNERF_PRIMES };
    let layout = GridLayout::new(6, features, 13, 4.0, 512.0, true, primes);
    assert!(!layout.levels[0].hashed && layout.levels[5].hashed, "the case needs dense and hashed levels");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let table: Vec<f32> = (0..layout.params).map(|_| rng.random_range(-1.0..1.0)).collect();
    let npts = (16_384 / group) * group;
    let pts: Vec<[f32; 3]> = (0..npts)
        .map(|i| match i % 97 {
            0 => [0.0, 1.0, rng.random()],
            1 => [1.3, -0.2, rng.random()],
            _ => [rng.random(), rng.random(), rng.random()],
        })
        .collect();
    let aw = with_aw.then(|| (0..npts * 6).map(|_| rng.random_range(0.1..1.0)).collect());
    Case { layout, table, pts, aw }
}

/// The case's points and weights on the device.
type CaseBuffers = (gpu::DeviceBuffer<[f32; 3]>, Option<gpu::DeviceBuffer<f32>>);

fn upload_case(g: &Gpu, c: &Case) -> Result<CaseBuffers, GpuError> {
    let pts = g.upload("points", &c.pts)?;
    let aw = c.aw.as_ref().map(|a| g.upload("weights", a)).transpose()?;
    Ok((pts, aw))
}

#[test]
fn encode_forward_matches_cpu() {
    let Some(g) = device("encode_forward_matches_cpu") else { return };
    for (features, group, with_aw, seed) in [(2, 1, false, 0), (4, 6, true, 1), (1, 3, true, 2), (8, 1, true, 3)] {
        let c = case(features, group, with_aw, seed);
        let rows = c.pts.len() / group;
        let mut want = vec![0.0f32; rows * c.layout.out_dim()];
        cpu_forward(&c.layout, &c.table, &c.pts, group, c.aw.as_deref(), &mut want);
        // the sum of the magnitudes of every output's terms: the same function on |table|
        let abs_table: Vec<f32> = c.table.iter().map(|v| v.abs()).collect();
        let mut scale = vec![0.0f32; want.len()];
        cpu_forward(&c.layout, &abs_table, &c.pts, group, c.aw.as_deref(), &mut scale);

        let (pts, aw) = upload_case(g, &c).unwrap();
        let table = g.upload("table", &c.table).unwrap();
        let out = g.zeros::<f32>("encoding", want.len()).unwrap();
        let t0 = Instant::now();
        gpu::encode::encode_forward(g, &c.layout, &table, &pts, group, aw.as_ref(), &out).unwrap();
        let dt = t0.elapsed();
        let got = g.read(&out).unwrap();
        let exact = got.iter().zip(&want).filter(|(a, b)| a == b).count();
        let (w, i) = worst(&got, &want, &scale, 1e-6, 1e-30);
        eprintln!(
            "encode forward F={features} group={group} aw={with_aw}: {} points, dispatch {:.1} ms, {exact}/{} bit-exact, worst {w:.3} of the tolerance",
            c.pts.len(),
            dt.as_secs_f64() * 1e3,
            got.len()
        );
        assert!(want.iter().filter(|v| **v != 0.0).count() > want.len() / 2, "the reference is mostly zeros");
        assert!(
            w <= 1.0,
            "F={features} group={group}: output {i}: gpu {} cpu {} (scale {})",
            got[i],
            want[i],
            scale[i]
        );
    }
}

/// The backward to the points and weights, a gather with signed terms: within 1e-5 of each value's magnitude
/// plus 1e-5 of the mean magnitude (a value that cancels to near zero has no scale of its own).
#[test]
fn encode_backward_points_matches_cpu() {
    let Some(g) = device("encode_backward_points_matches_cpu") else { return };
    for (features, group, with_aw, seed) in [(2, 1, false, 8), (4, 6, true, 9), (1, 6, true, 10)] {
        let c = case(features, group, with_aw, seed);
        let (rows, np, nl) = (c.pts.len() / group, c.pts.len(), c.layout.num_levels());
        let mut rng = ChaCha8Rng::seed_from_u64(seed + 200);
        let gout: Vec<f32> = (0..rows * c.layout.out_dim()).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut want_p = vec![[0.0f32; 3]; np];
        let mut want_a = vec![0.0f32; np * nl];
        let wa = with_aw.then_some(want_a.as_mut_slice());
        cpu_backward_points(&c.layout, &c.table, &c.pts, group, c.aw.as_deref(), &gout, &mut want_p, wa);

        let (pts, aw) = upload_case(g, &c).unwrap();
        let table = g.upload("table", &c.table).unwrap();
        let gout_buf = g.upload("output gradient", &gout).unwrap();
        let gpts = g.upload("point gradient", &vec![[9.0f32; 3]; np]).unwrap();
        let gaw = with_aw.then(|| g.upload("weight gradient", &vec![9.0f32; np * nl]).unwrap());
        gpu::encode::encode_backward_points(
            g,
            &c.layout,
            &table,
            &pts,
            group,
            aw.as_ref(),
            &gout_buf,
            &gpts,
            gaw.as_ref(),
        )
        .unwrap();
        let mut pairs = vec![("points", want_p.concat(), g.read(&gpts).unwrap().concat())];
        if let Some(b) = &gaw {
            pairs.push(("weights", want_a.clone(), g.read(b).unwrap()));
        }
        for (what, want, got) in pairs {
            let mean = want.iter().map(|v| v.abs() as f64).sum::<f64>() / want.len() as f64;
            let scale: Vec<f32> = want.iter().map(|v| v.abs()).collect();
            let (w, i) = worst(&got, &want, &scale, 1e-5, 1e-5 * mean);
            let nonzero = want.iter().filter(|v| **v != 0.0).count();
            eprintln!(
                "encode backward to the {what} F={features} group={group}: {nonzero}/{} non-zero, worst {w:.4} of the tolerance",
                want.len()
            );
            assert!(nonzero > want.len() / 2, "{what}: the reference is mostly zeros");
            assert!(w <= 1.0, "{what} {i}: gpu {} cpu {}", got[i], want[i]);
        }
    }
}

#[test]
fn encode_backward_matches_cpu_native_and_cas() {
    let Some(g) = device("encode_backward_matches_cpu_native_and_cas") else { return };
    let mut modes = vec![Scatter::Cas];
    if g.has_float_atomics() {
        modes.push(Scatter::Native);
    } else if gpu::gpu_required() {
        eprintln!("adapter {} offers no SHADER_FLOAT32_ATOMIC: only the CAS form is tested", g.info.name);
    }
    assert_eq!(Scatter::auto(g), if g.has_float_atomics() { Scatter::Native } else { Scatter::Cas });
    for (features, group, with_aw, seed) in [(2, 1, false, 4), (4, 6, true, 5), (8, 3, true, 7)] {
        let c = case(features, group, with_aw, seed);
        let rows = c.pts.len() / group;
        let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
        // signed output gradients with some exact zeros (skipped rows), and a non-zero starting gradient (+=)
        let gout: Vec<f32> = (0..rows * c.layout.out_dim())
            .map(|i| if i % 11 == 0 { 0.0 } else { rng.random_range(-1.0..1.0) })
            .collect();
        let init: Vec<f32> = (0..c.layout.params).map(|_| rng.random_range(-0.01..0.01)).collect();
        let mut want = init.clone();
        let batch = EncodeBatch { pts: &c.pts, group, aw: c.aw.as_deref(), gout: &gout };
        cpu_backward(&c.layout, &[batch], &mut want);
        // the sum of absolute contributions per slot: the same function on |gout| (every weight is >= 0)
        let abs_gout: Vec<f32> = gout.iter().map(|v| v.abs()).collect();
        let mut scale: Vec<f32> = init.iter().map(|v| v.abs()).collect();
        cpu_backward(&c.layout, &[EncodeBatch { gout: &abs_gout, ..batch }], &mut scale);
        let touched = scale.iter().zip(&init).filter(|(s, i)| **s > i.abs()).count();
        assert!(touched > c.layout.params / 20, "only {touched} of {} slots receive gradient", c.layout.params);

        let (pts, aw) = upload_case(g, &c).unwrap();
        let gout_buf = g.upload("output gradient", &gout).unwrap();
        for &mode in &modes {
            let grad = g.upload("table gradient", &init).unwrap();
            let t0 = Instant::now();
            gpu::encode::encode_backward(g, &c.layout, &pts, group, aw.as_ref(), &gout_buf, &grad, mode).unwrap();
            let dt = t0.elapsed();
            let got = g.read(&grad).unwrap();
            let (w, i) = worst(&got, &want, &scale, 1e-5, 1e-7);
            eprintln!(
                "encode backward {mode:?} F={features} group={group} aw={with_aw}: {} points, dispatch {:.1} ms, worst {w:.4} of the tolerance",
                c.pts.len(),
                dt.as_secs_f64() * 1e3
            );
            assert!(
                w <= 1.0,
                "{mode:?} F={features}: slot {i}: gpu {} cpu {} (sum |contrib| {})",
                got[i],
                want[i],
                scale[i]
            );
        }
    }
}

#[test]
fn adam_matches_cpu() {
    let Some(g) = device("adam_matches_cpu") else { return };
    let n = 50_003;
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut params: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut m: Vec<f32> = (0..n).map(|_| rng.random_range(-0.1..0.1)).collect();
    let mut v: Vec<f32> = (0..n).map(|_| rng.random_range(0.0..0.01)).collect();
    let segments = [Segment { start: 0, end: 20_000, l2: 0.1 }, Segment { start: 20_000, end: n, l2: 0.0 }];
    let h = AdamHyper { beta1: 0.9, beta2: 0.99, eps: 1e-15 };
    let (pb, mb, vb) = (g.upload("params", &params).unwrap(), g.upload("m", &m).unwrap(), g.upload("v", &v).unwrap());
    let gb = g.zeros::<f32>("grad", n).unwrap();
    for step in 1..=3u64 {
        let mut grad: Vec<f32> = (0..n)
            .map(|i| if i % 13 == 0 { 0.0 } else { rng.random_range(-1.0..1.0) * 10f32.powi(-((i % 4) as i32)) })
            .collect();
        g.write(&gb, &grad).unwrap();
        let before = params.clone();
        cpu_adam(&mut params, &mut grad, &mut m, &mut v, step, 1e-2, &h, &segments);
        gpu::adam::adam_step(g, &pb, &gb, &mb, &vb, step, 1e-2, &h, &segments).unwrap();
        let (gp, gm, gv, gg) = (g.read(&pb).unwrap(), g.read(&mb).unwrap(), g.read(&vb).unwrap(), g.read(&gb).unwrap());
        // params: relative to |p| + |update|; m and v: to their own magnitude
        let pscale: Vec<f32> = params.iter().zip(&before).map(|(a, b)| a.abs() + (a - b).abs()).collect();
        let (wp, ip) = worst(&gp, &params, &pscale, 1e-6, 1e-30);
        let (wm, im) = worst(&gm, &m, &m, 1e-6, 1e-30);
        let (wv, iv) = worst(&gv, &v, &v, 1e-6, 1e-30);
        let exact = gp.iter().zip(&params).filter(|(a, b)| a == b).count();
        eprintln!(
            "adam step {step}: {n} params, {exact} bit-exact, worst p {wp:.3} m {wm:.3} v {wv:.3} of the tolerance"
        );
        assert!(wp <= 1.0, "step {step}: param {ip}: gpu {} cpu {}", gp[ip], params[ip]);
        assert!(wm <= 1.0, "step {step}: m {im}: gpu {} cpu {}", gm[im], m[im]);
        assert!(wv <= 1.0, "step {step}: v {iv}: gpu {} cpu {}", gv[iv], v[iv]);
        assert!(gg.iter().all(|x| *x == 0.0) && grad.iter().all(|x| *x == 0.0), "the gradient is zeroed");
    }
}

#[test]
fn oversized_buffers_are_refused_before_allocating() {
    let Some(g) = device("oversized_buffers_are_refused_before_allocating") else { return };
    let limit = g.limits.max_storage_buffer_binding_size.min(g.limits.max_buffer_size);
    let len = (limit / 4 + 1) as usize;
    let err = g.zeros::<f32>("hash table gradient", len).err().expect("a buffer over the limit is refused");
    let msg = err.to_string();
    assert!(msg.starts_with(&format!("GPU buffer `hash table gradient`: {} bytes", len * 4)), "{msg}");
    assert!(msg.contains(&format!("of {limit} bytes")) && msg.contains(&g.info.name), "{msg}");
}

#[test]
fn shader_errors_are_returned_not_panics() {
    let Some(g) = device("shader_errors_are_returned_not_panics") else { return };
    let err = g.pipeline("broken", "@compute @workgroup_size(1) fn main() { let x: u32 = 1.5; }", "main").unwrap_err();
    let msg = err.to_string();
    assert!(msg.starts_with("GPU compiling shader broken: "), "{msg}");
    assert!(msg.contains("Error: line 1:"), "the compiler's message with its line: {msg}");
    let err = g.pipeline("wrong entry", "@compute @workgroup_size(1) fn main() {}", "absent").unwrap_err();
    assert!(err.to_string().starts_with("GPU creating pipeline wrong entry: "), "{err}");
}

#[test]
fn kernel_arguments_are_checked() {
    let Some(g) = device("kernel_arguments_are_checked") else { return };
    let c = case(2, 1, false, 0);
    let (pts, _) = upload_case(g, &c).unwrap();
    let table = g.zeros::<f32>("table", c.layout.params - 1).unwrap();
    let out = g.zeros::<f32>("encoding", 1).unwrap();
    let err = gpu::encode::encode_forward(g, &c.layout, &table, &pts, 1, None, &out).unwrap_err();
    let want = format!(
        "GPU kernel encode_forward: table `table` holds {} values, the layout {}",
        c.layout.params - 1,
        c.layout.params
    );
    assert_eq!(err.to_string(), want);
}

/// Hides the Vulkan driver from a child run of one test: it must fail when CI is set and skip without it.
#[test]
fn no_adapter_fails_when_required_and_skips_otherwise() {
    if std::env::var_os("NEVSTEREO_GPU_TEST_CHILD").is_some() {
        return;
    }
    let run = |required: bool| {
        let mut cmd = std::process::Command::new(std::env::current_exe().unwrap());
        cmd.args(["adam_matches_cpu", "--exact", "--nocapture", "--test-threads=1"])
            .env("NEVSTEREO_GPU_TEST_CHILD", "1")
            .env("VK_ICD_FILENAMES", "/nonexistent.json")
            .env("VK_DRIVER_FILES", "/nonexistent.json")
            .env_remove("NEVSTEREO_REQUIRE_GPU")
            .env_remove("CI");
        if required {
            cmd.env("CI", "true");
        }
        let out = cmd.output().unwrap();
        (out.status.success(), String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout))
    };
    let (ok, text) = run(true);
    assert!(!ok, "with CI set and no driver the test must fail:\n{text}");
    assert!(
        text.contains(
            "adam_matches_cpu: a GPU adapter is required (CI or NEVSTEREO_REQUIRE_GPU=1): no GPU adapter found"
        ),
        "{text}"
    );
    let (ok, text) = run(false);
    assert!(ok, "without CI the test skips:\n{text}");
    assert!(text.contains("adam_matches_cpu: skipped: no GPU adapter found"), "{text}");
}

/// Three rounds of encode forward, an L2 loss on the host, encode backward and Adam, written once over the
/// [`Backend`] seam. Returns the final table and the loss of every round.
fn grid_rounds<B: Backend>(b: &B, c: &Case, target: &[f32]) -> Result<(Vec<f32>, Vec<f64>), B::Error> {
    let n = c.layout.params;
    let group = c.pts.len() / (target.len() / c.layout.out_dim());
    let mut table = b.upload("table", &c.table)?;
    let pts = b.upload("points", &c.pts)?;
    let aw = c.aw.as_ref().map(|a| b.upload("weights", a)).transpose()?;
    let mut out = b.zeros::<f32>("encoding", target.len())?;
    let mut gout = b.zeros::<f32>("output gradient", target.len())?;
    let (mut grad, mut m, mut v) = (b.zeros::<f32>("grad", n)?, b.zeros::<f32>("m", n)?, b.zeros::<f32>("v", n)?);
    let h = AdamHyper { beta1: 0.9, beta2: 0.99, eps: 1e-15 };
    let segments = [Segment { start: 0, end: n, l2: 1e-3 }];
    let mut losses = vec![];
    for step in 1..=3 {
        b.encode_forward(&c.layout, &table, &pts, group, aw.as_ref(), &mut out)?;
        let o = b.read(&out)?;
        let inv = 1.0 / o.len() as f32;
        losses.push(o.iter().zip(target).map(|(a, t)| ((a - t) as f64).powi(2)).sum::<f64>() / o.len() as f64);
        let g: Vec<f32> = o.iter().zip(target).map(|(a, t)| 2.0 * (a - t) * inv).collect();
        b.write(&mut gout, &g)?;
        b.encode_backward(&c.layout, &pts, group, aw.as_ref(), &gout, &mut grad)?;
        b.adam_step(&mut table, &mut grad, &mut m, &mut v, step, 1e-2, &h, &segments)?;
    }
    Ok((b.read(&table)?, losses))
}

#[test]
fn backend_seam_runs_the_same_rounds_on_cpu_and_gpu() {
    let Some(g) = device("backend_seam_runs_the_same_rounds_on_cpu_and_gpu") else { return };
    let c = case(2, 6, true, 11);
    // a target below every output: every contribution to the table gradient is positive (no cancellation),
    // so Adam's normalised steps are well conditioned and both backends must agree closely
    let rows = c.pts.len() / 6;
    let target = vec![-3.0f32; rows * c.layout.out_dim()];
    let (cpu_table, cpu_loss) = grid_rounds(&Cpu, &c, &target).unwrap();
    let (gpu_table, gpu_loss) = grid_rounds(g, &c, &target).unwrap();
    eprintln!("seam: {} vs {}: losses cpu {cpu_loss:?} gpu {gpu_loss:?}", Backend::name(&Cpu), Backend::name(g));
    assert!(cpu_loss[1] < cpu_loss[0] && cpu_loss[2] < cpu_loss[1] * 0.9995, "the rounds lower the loss: {cpu_loss:?}");
    for (a, b) in cpu_loss.iter().zip(&gpu_loss) {
        assert!((a - b).abs() <= 1e-6 * a, "losses cpu {cpu_loss:?} gpu {gpu_loss:?}");
    }
    // each parameter moved by at most 3 steps of lr 1e-2; the two must agree to 1e-5 of |p| + 0.03
    let scale: Vec<f32> = c.table.iter().map(|p| p.abs() + 0.03).collect();
    let (w, i) = worst(&gpu_table, &cpu_table, &scale, 1e-5, 1e-30);
    let moved = cpu_table.iter().zip(&c.table).filter(|(a, b)| a != b).count();
    eprintln!("seam: {moved} of {} parameters moved, worst {w:.3} of the tolerance", c.table.len());
    assert!(moved > c.table.len() / 20, "only {moved} parameters moved");
    assert!(w <= 1.0, "param {i}: gpu {} cpu {} (start {})", gpu_table[i], cpu_table[i], c.table[i]);
}

/// The CPU MLP forward and backward: (acts, grad, gx) for `params`, `x`, `gout`, starting from `grad0`.
fn cpu_mlp(
    mlp: &MlpLayout,
    params: &[f32],
    x: &[f32],
    gout: &[f32],
    grad0: &[f32],
    rows: usize,
    cols: usize,
) -> [Vec<f32>; 3] {
    let maxw = *mlp.dims.iter().max().unwrap();
    let mut acts = vec![0.0f32; mlp.act_len(rows)];
    cpu_mlp_forward(mlp, params, x, rows, &mut acts);
    let mut grad = grad0.to_vec();
    let mut gx = vec![0.0f32; rows * cols];
    let mut scratch = vec![0.0f32; 2 * rows * maxw];
    cpu_mlp_backward(mlp, params, x, rows, &acts, gout, &mut grad, Some((&mut gx, cols)), &mut scratch);
    [acts, grad, gx]
}

#[test]
fn mlp_forward_backward_match_cpu() {
    let Some(g) = device("mlp_forward_backward_match_cpu") else { return };
    for (dims, bias, rows, cols) in
        [(vec![32usize, 64, 16], false, 512usize, 32usize), (vec![24, 64, 64, 7], true, 300, 5)]
    {
        let mlp = MlpLayout::new(&dims, bias);
        let mut rng = ChaCha8Rng::seed_from_u64(dims.len() as u64);
        let mut params = vec![0.0f32; mlp.params];
        mlp.init(&mut params, &mut rng);
        for p in params.iter_mut() {
            *p += rng.random_range(-0.05..0.05);
        }
        let x: Vec<f32> = (0..rows * mlp.in_dim()).map(|_| rng.random_range(-1.0..1.0)).collect();
        let gout: Vec<f32> = (0..rows * mlp.out_dim()).map(|_| rng.random_range(-1.0..1.0)).collect();
        let grad0: Vec<f32> = (0..mlp.params).map(|_| rng.random_range(-0.01..0.01)).collect();
        let want = cpu_mlp(&mlp, &params, &x, &gout, &grad0, rows, cols);
        // the sums of absolute terms: the same functions on |params|, |x|, |gout| (every product and partial sum
        // then positive, and the ReLU masks a superset of the real ones)
        let abs = |v: &[f32]| v.iter().map(|a| a.abs()).collect::<Vec<f32>>();
        let scale = cpu_mlp(&mlp, &abs(&params), &abs(&x), &abs(&gout), &abs(&grad0), rows, cols);

        let maxw = *dims.iter().max().unwrap();
        let pb = g.upload("mlp params", &params).unwrap();
        let xb = g.upload("mlp input", &x).unwrap();
        let acts = g.zeros::<f32>("activations", mlp.act_len(rows)).unwrap();
        let t0 = Instant::now();
        let off = gpu::mlp::mlp_forward(g, &mlp, &pb, &xb, rows, &acts).unwrap();
        let t_fwd = t0.elapsed();
        assert_eq!(off, mlp.act_len(rows) - rows * mlp.out_dim());
        let gb = g.upload("output gradient", &gout).unwrap();
        let grad = g.upload("mlp gradient", &grad0).unwrap();
        let gx = g.zeros::<f32>("input gradient", rows * cols).unwrap();
        let scratch = g.zeros::<f32>("mlp scratch", 2 * rows * maxw).unwrap();
        let t0 = Instant::now();
        gpu::mlp::mlp_backward(g, &mlp, &pb, &xb, rows, &acts, &gb, &grad, Some((&gx, cols)), &scratch).unwrap();
        let t_bwd = t0.elapsed();
        let got = [g.read(&acts).unwrap(), g.read(&grad).unwrap(), g.read(&gx).unwrap()];
        // reductions over up to 512 terms in another order (and FMA on the CPU's sgemm): 1e-5 of the sum of
        // absolute terms, about 2x the typical f32 error of such sums here
        for (name, k) in [("activations", 0), ("parameter gradient", 1), ("input gradient", 2)] {
            let (w, i) = worst(&got[k], &want[k], &scale[k], 1e-5, 1e-30);
            eprintln!(
                "mlp {dims:?} bias={bias} rows={rows}: {name}: worst {w:.4} of the tolerance (forward {:.1} ms, backward {:.1} ms)",
                t_fwd.as_secs_f64() * 1e3,
                t_bwd.as_secs_f64() * 1e3
            );
            assert!(want[k].iter().filter(|v| **v != 0.0).count() > want[k].len() / 4, "{name}: mostly zeros");
            assert!(w <= 1.0, "{dims:?} {name} {i}: gpu {} cpu {} (scale {})", got[k][i], want[k][i], scale[k][i]);
        }
    }
}

/// |got - want| <= rel |want| + abs elementwise, NaN where the CPU has NaN; returns the worst ratio and index.
fn worst_nan(got: &[f32], want: &[f32], rel: f64, abs: f64) -> (f64, usize) {
    let mut w = (0.0f64, 0usize);
    for i in 0..got.len() {
        let r = if want[i].is_nan() || got[i].is_nan() {
            if want[i].is_nan() && got[i].is_nan() { 0.0 } else { f64::INFINITY }
        } else {
            (got[i] as f64 - want[i] as f64).abs() / (want[i].abs() as f64 * rel + abs)
        };
        if r > w.0 || r.is_nan() {
            w = (r, i);
        }
    }
    w
}

#[test]
fn composite_forward_backward_match_cpu() {
    let Some(g) = device("composite_forward_backward_match_cpu") else { return };
    let (rays, n) = (2048usize, 32usize);
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut t = Vec::with_capacity(rays * (n + 1));
    for _ in 0..rays {
        let mut x = rng.random_range(0.1f32..1.0);
        for _ in 0..=n {
            t.push(x);
            x += rng.random_range(0.01..0.3);
        }
    }
    // empty rays (no accumulation: NaN expected and median), thin ones (below the median threshold), dense ones
    let sigma: Vec<f32> = (0..rays * n)
        .map(|i| match (i / n) % 16 {
            0 => 0.0,
            1 => 1e-5,
            2 => rng.random_range(0.0..60.0),
            _ => {
                if rng.random_range(0.0..1.0) < 0.3 {
                    0.0
                } else {
                    rng.random_range(0.0..4.0)
                }
            }
        })
        .collect();
    let rgb: Vec<f32> = (0..rays * n * 3).map(|_| rng.random_range(0.0..1.0)).collect();
    let g_rgb: Vec<f32> = (0..rays * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
    let g_w: Vec<f32> = (0..rays * n).map(|_| rng.random_range(-0.5..0.5)).collect();
    let bg = [0.2f32, 0.5, 0.9];
    let tb = g.upload("t", &t).unwrap();
    let sb = g.upload("sigma", &sigma).unwrap();
    let cb = g.upload("rgb", &rgb).unwrap();
    let grb = g.upload("g_rgb", &g_rgb).unwrap();
    let gwb = g.upload("g_w", &g_w).unwrap();
    for with_rgb in [true, false] {
        let mut w_want = vec![0.0f32; rays * n];
        let mut out_want = vec![0.0f32; rays * 6];
        let (mut gs_want, mut gc_want) = (vec![0.0f32; rays * n], vec![0.0f32; rays * n * 3]);
        let mut gs_scale = vec![0.0f32; rays * n];
        for r in 0..rays {
            let (tr, sr, cr) =
                (&t[r * (n + 1)..(r + 1) * (n + 1)], &sigma[r * n..(r + 1) * n], &rgb[r * n * 3..(r + 1) * n * 3]);
            let c = with_rgb.then_some(cr);
            let o = cpu_comp_forward(tr, sr, c, bg, &mut w_want[r * n..(r + 1) * n]);
            out_want[r * 6..r * 6 + 6].copy_from_slice(&[o.rgb[0], o.rgb[1], o.rgb[2], o.acc, o.expected, o.median]);
            let gr = [g_rgb[r * 3], g_rgb[r * 3 + 1], g_rgb[r * 3 + 2]];
            let wr = &w_want[r * n..(r + 1) * n];
            let gc = with_rgb.then_some(&mut gc_want[r * n * 3..(r + 1) * n * 3]);
            cpu_comp_backward(
                tr,
                sr,
                c,
                bg,
                wr,
                gr,
                Some(&g_w[r * n..(r + 1) * n]),
                &mut gs_want[r * n..(r + 1) * n],
                gc,
            );
            // a bound on the magnitude of each g_sigma's terms: delta (|g_k| T_k+1 + sum_{i>k} |g_i| w_i)
            let gabs = |i: usize| -> f64 {
                let col: f64 = (0..3)
                    .map(|k| (gr[k] as f64).abs() * (c.map_or(0.0, |c| c[i * 3 + k] as f64) + bg[k] as f64))
                    .sum();
                (g_w[r * n + i] as f64).abs() + col
            };
            let mut suffix = 0.0f64;
            let od: Vec<f64> = sr
                .iter()
                .enumerate()
                .scan(0.0, |a, (k, s)| {
                    *a += *s as f64 * (tr[k + 1] - tr[k]) as f64;
                    Some(*a)
                })
                .collect();
            for k in (0..n).rev() {
                gs_scale[r * n + k] = ((tr[k + 1] - tr[k]) as f64 * (gabs(k) * (-od[k]).exp() + suffix)) as f32;
                suffix += gabs(k) * wr[k] as f64;
            }
        }
        let w = g.zeros::<f32>("weights", rays * n).unwrap();
        let out = g.zeros::<f32>("ray outputs", rays * gpu::composite::RAY_OUT).unwrap();
        let c = with_rgb.then_some(&cb);
        let t0 = Instant::now();
        gpu::composite::composite_forward(g, rays, n, &tb, &sb, c, bg, &w, &out).unwrap();
        let t_fwd = t0.elapsed();
        let gs = g.zeros::<f32>("g_sigma", rays * n).unwrap();
        let gc = g.zeros::<f32>("g_c", rays * n * 3).unwrap();
        let t0 = Instant::now();
        gpu::composite::composite_backward(
            g,
            rays,
            n,
            &tb,
            &sb,
            c,
            bg,
            &w,
            &grb,
            Some(&gwb),
            &gs,
            with_rgb.then_some(&gc),
        )
        .unwrap();
        let t_bwd = t0.elapsed();
        let (w_got, out_raw) = (g.read(&w).unwrap(), g.read(&out).unwrap());
        let out_got: Vec<f32> = (0..rays)
            .flat_map(|r| {
                let o = gpu::composite::ray_output(&out_raw, r);
                [o.rgb[0], o.rgb[1], o.rgb[2], o.acc, o.expected, o.median]
            })
            .collect();
        let nan_rays = out_want.chunks(6).filter(|o| o[5].is_nan()).count();
        assert!(nan_rays >= rays / 16 && nan_rays < rays / 2, "{nan_rays} rays without a median");
        // exp differs by an ulp or so between the CPU's libm and the device, and 1 - exp(-od) turns that into an
        // absolute error of about ulp(1) = 1.2e-7 per weight (on both: the CPU kernel's formula). Tolerances:
        // 1e-5 relative plus e_w = 4 ulp(1) per weight; n e_w for the sums (acc, colours); for the distances
        // (expected, median) n e_w t_far / acc, as they divide by the accumulation.
        let e_w = 4.0 * f32::EPSILON as f64;
        let (ww, wi) = worst_nan(&w_got, &w_want, 1e-5, e_w);
        let mut wo = (0.0f64, 0usize);
        for r in 0..rays {
            let acc = out_want[r * 6 + 3] as f64;
            let t_far = t[r * (n + 1) + n] as f64;
            for k in 0..6 {
                let abs = if k < 4 { n as f64 * e_w } else { n as f64 * e_w * t_far / acc.max(1e-30) };
                let i = r * 6 + k;
                let (v, _) = worst_nan(&out_got[i..i + 1], &out_want[i..i + 1], 1e-5, abs);
                if v > wo.0 || v.is_nan() {
                    wo = (v, i);
                }
            }
        }
        let (wo, oi) = wo;
        let (wg, gi) = worst(&g.read(&gs).unwrap(), &gs_want, &gs_scale, 1e-5, 1e-7);
        eprintln!(
            "composite rgb={with_rgb} {rays} rays x {n}: worst w {ww:.3}, outputs {wo:.3}, g_sigma {wg:.3} of the tolerance (forward {:.1} ms, backward {:.1} ms)",
            t_fwd.as_secs_f64() * 1e3,
            t_bwd.as_secs_f64() * 1e3
        );
        assert!(ww <= 1.0, "w {wi}: gpu {} cpu {}", w_got[wi], w_want[wi]);
        assert!(wo <= 1.0, "ray {} output {}: gpu {} cpu {}", oi / 6, oi % 6, out_got[oi], out_want[oi]);
        assert!(wg <= 1.0, "g_sigma {gi}: cpu {} (scale {})", gs_want[gi], gs_scale[gi]);
        if with_rgb {
            let gc_got = g.read(&gc).unwrap();
            let (wc, ci) = worst_nan(&gc_got, &gc_want, 1e-5, 1e-6);
            assert!(wc <= 1.0, "g_c {ci}: gpu {} cpu {}", gc_got[ci], gc_want[ci]);
        }
    }
}

/// A tiny field step written once over the seam: an MLP maps per-sample inputs to (density, colour), the
/// samples are composited per ray, an L2 colour loss is taken on the host, and the gradient flows back through
/// compositing and the MLP. Returns the loss and the MLP's parameter gradient.
fn mlp_composite_step<B: Backend>(
    b: &B,
    mlp: &MlpLayout,
    params: &[f32],
    x: &[f32],
    t: &[f32],
    rays: usize,
    n: usize,
) -> Result<(f64, Vec<f32>), B::Error> {
    let rows = rays * n;
    let bg = [0.1f32, 0.2, 0.3];
    let maxw = *mlp.dims.iter().max().unwrap();
    let pb = b.upload("params", params)?;
    let xb = b.upload("x", x)?;
    let mut acts = b.zeros::<f32>("acts", mlp.act_len(rows))?;
    let off = b.mlp_forward(mlp, &pb, &xb, rows, &mut acts)?;
    let raw = b.read(&acts)?[off..off + rows * 4].to_vec();
    // density raw^2, colour as is (host activations, so both backends share them exactly)
    let sigma: Vec<f32> = (0..rows).map(|i| raw[i * 4] * raw[i * 4]).collect();
    let rgb: Vec<f32> = (0..rows).flat_map(|i| [raw[i * 4 + 1], raw[i * 4 + 2], raw[i * 4 + 3]]).collect();
    let (tb, sb, cb) = (b.upload("t", t)?, b.upload("sigma", &sigma)?, b.upload("rgb", &rgb)?);
    let (mut w, mut out) = (b.zeros::<f32>("w", rows)?, b.zeros::<f32>("out", rays * gpu::composite::RAY_OUT)?);
    b.composite_forward(rays, n, &tb, &sb, Some(&cb), bg, &mut w, &mut out)?;
    let o = b.read(&out)?;
    let (mut loss, mut g_rgb) = (0.0f64, vec![0.0f32; rays * 3]);
    for r in 0..rays {
        for k in 0..3 {
            let d = o[r * gpu::composite::RAY_OUT + k] - 0.5;
            loss += (d * d) as f64;
            g_rgb[r * 3 + k] = 2.0 * d;
        }
    }
    let grb = b.upload("g_rgb", &g_rgb)?;
    let (mut gs, mut gc) = (b.zeros::<f32>("g_sigma", rows)?, b.zeros::<f32>("g_c", rows * 3)?);
    b.composite_backward(rays, n, &tb, &sb, Some(&cb), bg, &w, &grb, None, &mut gs, Some(&mut gc))?;
    let (gs, gc) = (b.read(&gs)?, b.read(&gc)?);
    let graw: Vec<f32> =
        (0..rows).flat_map(|i| [gs[i] * 2.0 * raw[i * 4], gc[i * 3], gc[i * 3 + 1], gc[i * 3 + 2]]).collect();
    let gout = b.upload("g_raw", &graw)?;
    let mut grad = b.zeros::<f32>("grad", mlp.params)?;
    let mut scratch = b.zeros::<f32>("scratch", 2 * rows * maxw)?;
    b.mlp_backward(mlp, &pb, &xb, rows, &acts, &gout, &mut grad, None, &mut scratch)?;
    Ok((loss, b.read(&grad)?))
}

#[test]
fn backend_seam_mlp_and_composite_agree_on_cpu_and_gpu() {
    let Some(g) = device("backend_seam_mlp_and_composite_agree_on_cpu_and_gpu") else { return };
    let (rays, n) = (256usize, 16usize);
    let mlp = MlpLayout::new(&[8, 32, 4], true);
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let mut params = vec![0.0f32; mlp.params];
    mlp.init(&mut params, &mut rng);
    let x: Vec<f32> = (0..rays * n * 8).map(|_| rng.random_range(-1.0..1.0)).collect();
    let t: Vec<f32> = (0..rays).flat_map(|_| (0..=n).map(|i| 0.5 + 0.1 * i as f32)).collect();
    let (cl, cg) = mlp_composite_step(&Cpu, &mlp, &params, &x, &t, rays, n).unwrap();
    let (gl, gg) = mlp_composite_step(g, &mlp, &params, &x, &t, rays, n).unwrap();
    let gmax = cg.iter().fold(0.0f32, |a, v| a.max(v.abs()));
    let diff = cg.iter().zip(&gg).fold(0.0f32, |a, (x, y)| a.max((x - y).abs()));
    eprintln!("seam mlp+composite: loss cpu {cl} gpu {gl}; gradient max |diff| {diff:e} of max |g| {gmax:e}");
    assert!(gmax > 1e-3, "the step has a gradient ({gmax})");
    assert!((cl - gl).abs() <= 1e-5 * cl, "loss cpu {cl} gpu {gl}");
    // a chain of reductions and exps: normwise, 1e-4 of the largest gradient
    assert!(diff <= 1e-4 * gmax, "gradient max |diff| {diff} against max |g| {gmax}");
}

/// Past 65535 workgroups the dispatch goes two-dimensional; every element must still be visited exactly once.
#[test]
fn two_dimensional_grids_cover_every_element() {
    let Some(g) = device("two_dimensional_grids_cover_every_element") else { return };
    let maxd = g.limits.max_compute_workgroups_per_dimension as usize;
    let wg = gpu::WORKGROUP as usize;
    assert_eq!(g.grid(maxd * wg).unwrap(), (maxd as u32, 1));
    assert_eq!(g.grid(maxd * wg + 1).unwrap(), (maxd as u32, 2));
    let n = maxd * wg + 1000;
    if (n * 4) as u64 > g.limits.max_storage_buffer_binding_size {
        eprintln!("{n} floats exceed {}'s binding limit: the dispatch part is not run", g.info.name);
        return;
    }
    // Adam step 1 from m = v = 0 with the same gradient everywhere gives the same value everywhere; an element
    // visited twice would be stepped twice, one never visited would keep its gradient
    let h = AdamHyper { beta1: 0.9, beta2: 0.99, eps: 1e-15 };
    let segments = [Segment { start: 0, end: n, l2: 0.0 }];
    let (mut p1, mut g1, mut m1, mut v1) = (vec![1.0f32], vec![0.5f32], vec![0.0f32], vec![0.0f32]);
    cpu_adam(&mut p1, &mut g1, &mut m1, &mut v1, 1, 1e-2, &h, &[Segment { start: 0, end: 1, l2: 0.0 }]);
    let pb = g.upload("params", &vec![1.0f32; n]).unwrap();
    let gb = g.upload("grad", &vec![0.5f32; n]).unwrap();
    let (mb, vb) = (g.zeros::<f32>("m", n).unwrap(), g.zeros::<f32>("v", n).unwrap());
    gpu::adam::adam_step(g, &pb, &gb, &mb, &vb, 1, 1e-2, &h, &segments).unwrap();
    let (p, gr) = (g.read(&pb).unwrap(), g.read(&gb).unwrap());
    let bad = p.iter().position(|x| (x - p1[0]).abs() > 1e-6 * p1[0].abs());
    assert!(bad.is_none(), "element {bad:?} of {n}: {} against {}", p[bad.unwrap_or(0)], p1[0]);
    assert!(gr.iter().all(|x| *x == 0.0), "every gradient element consumed");
}
