//! End-to-end checks of the field on a tiny analytic scene (ray-traced in the test): training reaches a
//! PSNR and a depth error that a broken gradient cannot reach; the pose gradient matches finite differences;
//! checkpoints round-trip and reject other versions.

mod common;

use common::scene::make_view;
use nalgebra::Vector6;
use nevstereo_field::model::{Mode, Workspace};
use nevstereo_field::train::psnr;
use nevstereo_field::{FieldConfig, NoCallbacks, TrainOptions, TrainView, TrainedField, train};

#[test]
fn trains_tiny_scene_pose_gradient_and_checkpoint() {
    let (w, h) = (40, 30);
    let n: usize = std::env::var("FIELD_TEST_VIEWS").ok().and_then(|s| s.parse().ok()).unwrap_or(24);
    let mut train_v = vec![];
    let mut val_v = vec![];
    for i in 0..n {
        let (v, d) = make_view(i, n, w, h);
        if i % 8 == 3 { val_v.push((v, d)) } else { train_v.push(v) }
    }
    let cfg = common::test_preset();
    let t0 = std::time::Instant::now();
    struct Log;
    impl nevstereo_field::Callbacks for Log {
        fn on_step(&mut self, i: &nevstereo_field::StepInfo) {
            if std::env::var_os("FIELD_TEST_LOG").is_some() && i.iter.is_multiple_of(20) {
                eprintln!(
                    "{} loss {:.4} psnr {:.2} dist {:.4} il {:.4} lr {:.4}",
                    i.iter, i.loss, i.psnr, i.distortion, i.interlevel, i.lr
                );
            }
        }
    }
    let iters: usize = std::env::var("FIELD_TEST_ITERS").ok().and_then(|s| s.parse().ok()).unwrap_or(cfg.iters);
    let cfg = FieldConfig { iters, ..cfg };
    let field = train(&train_v, &[], &cfg, TrainOptions::default(), &mut Log).unwrap();
    eprintln!("trained {} iters in {:.1} s", cfg.iters, t0.elapsed().as_secs_f64());
    if std::env::var_os("FIELD_TEST_LOG").is_some() {
        let (v, gt) = make_view(0, n, w, h);
        let r = field.render_view(&v.cam, &v.pose);
        let se: f64 = r.rgb.data.iter().zip(&v.rgb.data).map(|(a, b)| ((a - b) as f64).powi(2)).sum();
        let ar: f64 = r
            .depth
            .data
            .iter()
            .zip(&gt.data)
            .map(|(a, b)| if a.is_finite() { ((a - b) / b).abs() as f64 } else { 1.0 })
            .sum();
        eprintln!(
            "train view 0: PSNR {:.2} AbsRel {:.3} acc mean {:.3}",
            psnr(se / r.rgb.data.len() as f64),
            ar / gt.data.len() as f64,
            r.accumulation.as_ref().unwrap().data.iter().sum::<f32>() / gt.data.len() as f32
        );
        for x in [5u32, 20, 35] {
            eprintln!(
                "  px ({x},15): depth {:.3} gt {:.3} exp {:.3}",
                r.depth.get(x, 15, 0),
                gt.get(x, 15, 0),
                r.expected_depth.as_ref().unwrap().get(x, 15, 0)
            );
        }
    }
    // held-out PSNR and median-depth AbsRel
    let mut se = 0.0;
    let mut cnt = 0.0;
    let mut absrel = vec![];
    for (v, gt) in &val_v {
        let r = field.render_view(&v.cam, &v.pose);
        for (a, b) in r.rgb.data.iter().zip(&v.rgb.data) {
            se += ((a - b) as f64).powi(2);
            cnt += 1.0;
        }
        for (a, b) in r.depth.data.iter().zip(&gt.data) {
            if a.is_finite() && *a > 0.0 {
                absrel.push(((a - b) / b).abs() as f64);
            } else {
                absrel.push(1.0);
            }
        }
    }
    let p = psnr(se / cnt);
    absrel.sort_by(|a, b| a.total_cmp(b));
    let med = absrel[absrel.len() / 2];
    let mean = absrel.iter().sum::<f64>() / absrel.len() as f64;
    eprintln!("held-out PSNR {p:.2} dB, depth AbsRel mean {mean:.4} median {med:.4}");
    assert!(p > 19.0, "held-out PSNR {p}");
    assert!(mean < 0.08, "depth AbsRel {mean}");

    // the same field at half its samples per ray (`with_sample_scale`, the extra views of multi-baseline stereo):
    // the same parameters, half the samples, held-out PSNR close to the full render's and far above a blank one
    let half = field.with_sample_scale(0.5).unwrap();
    assert_eq!(half.params, field.params);
    assert_eq!(half.config.nerf_samples, (cfg.nerf_samples as f64 * 0.5).round() as usize);
    assert!(half.config.proposal_samples.iter().zip(&cfg.proposal_samples).all(|(a, b)| 2 * a <= b + 1));
    let (mut se_h, mut cnt_h) = (0.0, 0.0);
    for (v, _) in &val_v {
        let r = half.render_view(&v.cam, &v.pose);
        for (a, b) in r.rgb.data.iter().zip(&v.rgb.data) {
            se_h += ((a - b) as f64).powi(2);
            cnt_h += 1.0;
        }
    }
    let ph = psnr(se_h / cnt_h);
    eprintln!("held-out PSNR at half the samples {ph:.2} dB");
    assert!(ph > p - 2.0 && ph > 17.0, "half-sample PSNR {ph} vs {p}");
    assert_eq!(field.with_sample_scale(1.0).unwrap().config, field.config);
    assert!(field.with_sample_scale(0.0).is_err() && field.with_sample_scale(1.5).is_err());

    // pose gradient vs central differences (intervals frozen at the unperturbed pose)
    let (v, _) = &val_v[0];
    let pixels: Vec<[f64; 2]> = (0..64).map(|i| [3.0 + (i % 8) as f64 * 4.3, 2.0 + (i / 8) as f64 * 3.4]).collect();
    let target: Vec<[f32; 3]> = pixels
        .iter()
        .map(|p| {
            let q = v.rgb.pixel(p[0] as u32, p[1] as u32);
            [q[0] * 0.8 + 0.1, q[1], 1.0 - q[2]]
        })
        .collect();
    let pg = field.pose_gradient(&v.cam, &v.pose, &pixels, &target).unwrap();
    let loss_at = |xi: &Vector6<f64>| -> f64 {
        let mut ws = Workspace::new(&field.model, pixels.len());
        let r0 = field.rays(&v.cam, &v.pose, &pixels);
        ws.forward(&field.model, &field.params, &r0, None, Mode::Eval);
        let pose = v.pose.retract(xi);
        let r = field.rays(&v.cam, &pose, &pixels);
        ws.forward(&field.model, &field.params, &r, None, Mode::EvalFrozen);
        let mut l = 0.0;
        for (a, b) in ws.out.rgb.iter().zip(&target) {
            for c in 0..3 {
                l += ((a[c] - b[c]) as f64).powi(2);
            }
        }
        l / pixels.len() as f64
    };
    assert!((loss_at(&Vector6::zeros()) - pg.loss).abs() < 1e-6 * (1.0 + pg.loss));
    if std::env::var_os("FIELD_TEST_LOG").is_some() {
        for hh in [5e-4, 2e-3, 8e-3] {
            let mut fd = Vector6::zeros();
            for k in 0..6 {
                let mut e = Vector6::zeros();
                e[k] = hh;
                fd[k] = (loss_at(&e) - loss_at(&(-e))) / (2.0 * hh);
            }
            eprintln!("h {hh}: fd {:?}", fd.as_slice());
        }
    }
    // the loss is only locally smooth in the camera position (high-frequency grid levels near the camera)
    let hh = 5e-4;
    let mut fd = Vector6::zeros();
    for k in 0..6 {
        let mut e = Vector6::zeros();
        e[k] = hh;
        fd[k] = (loss_at(&e) - loss_at(&(-e))) / (2.0 * hh);
    }
    eprintln!("pose gradient {:?}\n finite diff {:?}", pg.grad.as_slice(), fd.as_slice());
    let err = (pg.grad - fd).norm() / fd.norm().max(1e-9);
    assert!(fd.norm() > 1e-4 && err < 0.12, "pose gradient relative error {err}");

    // the per-pixel Jacobians (Gauss-Newton photometric term) agree with the loss gradient: 2/n sum J^T r
    let jac = field.pose_jacobians(&v.cam, &v.pose, &pixels).unwrap();
    // the Jacobian-free pixel render gives the same colours and opacities
    let px = nevstereo_geom::ViewRenderer::render_pixels(&field, &v.cam, &v.pose, &pixels).unwrap().unwrap();
    for (a, b) in px.iter().zip(&jac) {
        assert!(a.0 == b.rgb && a.1 == b.acc, "{a:?} vs {:?} {:?}", b.rgb, b.acc);
    }
    let mut gj = Vector6::zeros();
    for (pj, t) in jac.iter().zip(&target) {
        for ((rgb, tc), row) in pj.rgb.iter().zip(t).zip(&pj.jac) {
            let e = rgb - *tc as f64;
            gj += Vector6::from_column_slice(row) * (2.0 * e / pixels.len() as f64);
        }
    }
    let jerr = (gj - pg.grad).norm() / pg.grad.norm().max(1e-12);
    assert!(jerr < 1e-3, "Jacobian-based gradient {:?} vs pose gradient {:?}", gj.as_slice(), pg.grad.as_slice());

    // checkpoint round trip, then a wrong version is refused
    let dir = tempfile::tempdir().unwrap();
    field.save(dir.path()).unwrap();
    let back = TrainedField::load(dir.path()).unwrap();
    assert_eq!(back.params, field.params);
    assert!(
        (back.norm.scale - field.norm.scale).abs() < 1e-12
            && (back.norm.center[0] - field.norm.center[0]).abs() < 1e-12
    );
    let (a, b) = (back.render_view(&v.cam, &v.pose), field.render_view(&v.cam, &v.pose));
    assert!(a.rgb.data.iter().zip(&b.rgb.data).all(|(x, y)| (x - y).abs() < 1e-5));
    assert!(back.adam.is_some());
    let js = dir.path().join("field.json");
    let text = std::fs::read_to_string(&js).unwrap().replace("\"version\": 1", "\"version\": 99");
    std::fs::write(&js, text).unwrap();
    let e = TrainedField::load(dir.path()).unwrap_err().to_string();
    assert!(e.contains("version 99"), "{e}");
    // a checkpoint of a diverged training (NaN parameters) is refused, naming the tensor
    let mut nan = field.clone();
    let (_, a, _) = nan.model.tensors().into_iter().find(|(n, _, _)| n == "nerf.density_mlp").unwrap();
    nan.params[a + 3] = f32::NAN;
    let dir2 = tempfile::tempdir().unwrap();
    nan.save(dir2.path()).unwrap();
    let e = TrainedField::load(dir2.path()).unwrap_err().to_string();
    assert!(e.contains("nerf.density_mlp") && e.contains("diverged"), "{e}");
}

#[test]
fn bad_input_is_refused() {
    let (mut v, _) = make_view(0, 4, 8, 6);
    v.cam.width = 9;
    let cfg = common::test_preset();
    let e = train(&[v], &[], &cfg, TrainOptions::default(), &mut NoCallbacks).unwrap_err().to_string();
    assert!(e.contains("8x6") && e.contains("9x6"), "{e}");
}

/// Whole training step: the analytic gradient of (data + distortion) loss with respect to NeRF-level
/// parameters matches central differences (interlevel off: its NeRF side is stop-gradient by design).
#[test]
fn whole_step_gradient_matches_finite_differences() {
    use nevstereo_field::model::Model;
    let (v, _) = make_view(1, 4, 16, 12);
    let cfg = FieldConfig { interlevel_weight: 0.0, distortion_weight: 0.05, ..common::test_preset() };
    let mut field =
        TrainedField::new(&cfg, nevstereo_field::Normalization::from_centers(&[v.pose.t, -v.pose.t])).unwrap();
    // make densities non-trivial
    for p in field.params.iter_mut() {
        *p *= 1.0;
    }
    let model: &Model = &field.model;
    let pixels: Vec<[f64; 2]> = (0..32).map(|i| [0.5 + (i % 8) as f64 * 2.0, 0.5 + (i / 8) as f64 * 3.0]).collect();
    let rays = field.rays(&v.cam, &v.pose, &pixels);
    let target: Vec<[f32; 3]> = pixels
        .iter()
        .map(|p| {
            let q = v.rgb.pixel(p[0] as u32, p[1] as u32);
            [q[0], q[1], q[2]]
        })
        .collect();
    let bg = vec![[0.3f32, 0.6, 0.2]; pixels.len()];
    let mode = Mode::Train { frac: 0.5, step: 3 };
    let loss = |params: &[f32]| -> f64 {
        let mut ws = Workspace::new(model, pixels.len());
        ws.forward(model, params, &rays, Some(&bg), mode);
        let mut g = vec![0.0f32; model.n_params];
        let l = ws.backward(model, params, &target, &mut g);
        l.data + cfg.distortion_weight * l.distortion
    };
    let mut ws = Workspace::new(model, pixels.len());
    ws.forward(model, &field.params, &rays, Some(&bg), mode);
    let mut grad = vec![0.0f32; model.n_params];
    ws.backward(model, &field.params, &target, &mut grad);
    let tensors = model.tensors();
    let mut checked = 0;
    for (name, a, b) in &tensors {
        if !name.starts_with("nerf") {
            continue;
        }
        // the largest-gradient entries of each tensor
        let mut idx: Vec<usize> = (*a..*b).collect();
        idx.sort_by(|&i, &j| grad[j].abs().total_cmp(&grad[i].abs()));
        for &i in idx.iter().take(4) {
            let h: f64 = if name.ends_with("grid") { 1e-4 } else { 1e-2 * (field.params[i].abs() as f64).max(0.05) };
            let mut p = field.params.clone();
            p[i] += h as f32;
            let lp = loss(&p);
            p[i] -= 2.0 * h as f32;
            let lm = loss(&p);
            let fd = (lp - lm) / (2.0 * h);
            let an = grad[i] as f64;
            eprintln!("{name}[{i}] analytic {an:.4e} fd {fd:.4e}");
            // f32 pipeline: grid entries are strongly non-linear at the step sizes f32 allows
            let tol = if name.ends_with("grid") { 0.25 } else { 0.05 };
            assert!((fd - an).abs() < tol * an.abs().max(fd.abs()) + 1e-7, "{name}[{i}]: analytic {an} fd {fd}");
            checked += 1;
        }
    }
    assert!(checked >= 8);
    let _ = field.params.len();
    let _ = &mut field;
}

/// Same seed, same thread count: bit-identical parameters; another seed: different.
#[test]
fn training_is_deterministic_for_a_seed() {
    let views: Vec<TrainView> = (0..4).map(|i| make_view(i, 4, 16, 12).0).collect();
    let cfg = FieldConfig { iters: 4, batch_rays: 256, ..common::test_preset() };
    let a = train(&views, &[], &cfg, TrainOptions::default(), &mut NoCallbacks).unwrap();
    let b = train(&views, &[], &cfg, TrainOptions::default(), &mut NoCallbacks).unwrap();
    assert!(a.params == b.params);
    let c = train(&views, &[], &FieldConfig { seed: 7, ..cfg }, TrainOptions::default(), &mut NoCallbacks).unwrap();
    assert!(a.params != c.params);
}

/// Depth-guided sampling (docs/method.md section 9): with a supervisory depth, the NeRF level's intervals lie in
/// the truncated Gaussian's support; without one they follow the proposals.
#[test]
fn depth_guided_samples_follow_the_prior() {
    use nevstereo_field::model::{Model, Rays};
    let cfg = FieldConfig { guided_share: 1.0, ..common::test_preset() };
    let model = Model::new(&cfg);
    let params = model.init_params(0);
    let mut rays = Rays::default();
    for i in 0..32 {
        rays.o.push([0.0, 0.0, -1.0]);
        rays.d.push([0.0, 0.0, 1.0]);
        rays.radius.push(0.01);
        rays.prior.push(if i % 2 == 0 { [0.8, 0.02] } else { [f32::NAN; 2] });
    }
    let mut ws = Workspace::new(&model, 32);
    ws.forward(&model, &params, &rays, None, Mode::Train { frac: 0.3, step: 1 });
    let t = ws.nerf_intervals(0);
    assert!(t.first().unwrap() >= &(0.8 - 0.06 - 1e-4) && t.last().unwrap() <= &(0.8 + 0.06 + 1e-4), "{t:?}");
    let t1 = ws.nerf_intervals(1);
    assert!(t1.last().unwrap() - t1.first().unwrap() > 0.5, "{t1:?}");
}

/// With `guided_share` < 1, that share of the training rays with a supervisory depth samples around it and the
/// others follow the proposals (free space in front of d^ is trained too); rendering with a prior always
/// samples around it.
#[test]
fn guided_share_splits_the_training_rays_and_rendering_stays_guided() {
    use nevstereo_field::model::{Model, Rays};
    let cfg = FieldConfig { guided_share: 0.5, ..common::test_preset() };
    let model = Model::new(&cfg);
    let params = model.init_params(0);
    let n = 512;
    let mut rays = Rays::default();
    for _ in 0..n {
        rays.o.push([0.0, 0.0, -1.0]);
        rays.d.push([0.0, 0.0, 1.0]);
        rays.radius.push(0.01);
        rays.prior.push([0.8, 0.02]);
    }
    let in_support =
        |t: &[f32]| t.first().unwrap() >= &(0.8 - 0.06 - 1e-4) && t.last().unwrap() <= &(0.8 + 0.06 + 1e-4);
    let mut ws = Workspace::new(&model, n);
    ws.forward(&model, &params, &rays, None, Mode::Train { frac: 0.3, step: 1 });
    let guided = (0..n).filter(|&r| in_support(ws.nerf_intervals(r))).count();
    let share = guided as f64 / n as f64;
    assert!((0.4..=0.6).contains(&share), "guided share {share}");
    ws.forward(&model, &params, &rays, None, Mode::Eval);
    assert!((0..n).all(|r| in_support(ws.nerf_intervals(r))));
}

/// A callback's `stop` ends training before the next iteration, saying where.
#[test]
fn a_stop_request_ends_training_at_once() {
    struct StopAfter(u64, u64);
    impl nevstereo_field::Callbacks for StopAfter {
        fn on_step(&mut self, info: &nevstereo_field::StepInfo) {
            self.1 = info.iter;
        }
        fn stop(&mut self) -> bool {
            self.1 >= self.0
        }
    }
    let views: Vec<TrainView> = (0..2).map(|i| make_view(i, 4, 16, 12).0).collect();
    let cfg = FieldConfig { iters: 50, batch_rays: 64, ..common::test_preset() };
    let mut cb = StopAfter(3, 0);
    let e = train(&views, &[], &cfg, TrainOptions::default(), &mut cb).unwrap_err();
    assert!(matches!(e, nevstereo_field::FieldError::Stopped { step: 3, iters: 50 }), "{e}");
    assert_eq!(e.to_string(), "field training stopped at iteration 3 of 50: interrupted");
    assert_eq!(cb.1, 3);
}
