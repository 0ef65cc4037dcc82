//! Diagnostics: Mv-CG on a synthetic case with config overrides from the environment.
//! `MVCG_CASE='{"num_views":24,...}' MVCG_CFG='{"total_steps":100}' cargo run --release -p nevstereo-bench --example mvcg_diag`
//! (`MVCG_START_TRUE=1`: start at the true poses; `MVCG_LOG=k`: every k-th step's log line).
use nevstereo_bench::fixtures::{SynthCaseConfig, evaluate_case, make_case};
use nevstereo_mvcg::{MvcgConfig, run};

fn main() {
    if let Ok(m) = std::env::var("MVCG_MATRIX") {
        // the robustness matrix (`quick` or `full`) with the MVCG_CFG overrides on the schedule divided by MVCG_DIV
        let div = std::env::var("MVCG_DIV").ok().and_then(|s| s.parse().ok()).unwrap_or(10);
        let cfg = config(MvcgConfig::default().scaled_schedule(div));
        let r = nevstereo_bench::mvcg_matrix::run_matrix(m == "quick", &cfg, true).unwrap();
        println!("{}", nevstereo_bench::mvcg_matrix::table(&r));
        return;
    }
    if let Ok(v) = std::env::var("MVCG_SCALING") {
        // `bench mvcg --scaling` (e.g. MVCG_SCALING=50,100,300 MVCG_DIV=100 MVCG_CFG='{"warmup_steps":0}')
        let views: Vec<usize> = v.split(',').map(|x| x.trim().parse().expect("MVCG_SCALING: view counts")).collect();
        let div = std::env::var("MVCG_DIV").ok().and_then(|s| s.parse().ok()).unwrap_or(100);
        let cfg = config(MvcgConfig::default().scaled_schedule(div));
        for r in nevstereo_bench::mvcg_matrix::run_scaling(&views, &cfg).unwrap() {
            println!("{}", serde_json::to_string(&r).unwrap());
        }
        return;
    }
    let case_cfg: SynthCaseConfig =
        serde_json::from_str(&std::env::var("MVCG_CASE").unwrap_or("{}".into())).expect("MVCG_CASE json");
    let t = std::time::Instant::now();
    let mut case = make_case(&case_cfg);
    if std::env::var("MVCG_START_TRUE").is_ok_and(|v| v == "1") {
        // start at the true poses: the run must stay there (the objective's minimum is unbiased)
        for (v, p) in case.views.iter_mut().zip(&case.gt_poses) {
            v.pose = *p;
        }
    }
    eprintln!("case built in {:.2}s, pose_noise_rel {:.4}", t.elapsed().as_secs_f64(), case.pose_noise_rel);
    let div = std::env::var("MVCG_DIV").ok().and_then(|s| s.parse().ok()).unwrap_or(1);
    let cfg = config(MvcgConfig::default().scaled_schedule(div));
    let out = run(&case.views, None, None, &cfg).unwrap();
    let every = std::env::var("MVCG_LOG").ok().and_then(|s| s.parse::<usize>().ok()).unwrap_or(0);
    if every > 0 {
        for l in out.log.iter().step_by(every) {
            eprintln!(
                "step {:4} free {} rev {} chk {:?} L {:.3e} Lc {:.3e} acc {} lam {:.2e} ng {} kept {:.3} rot {:.4} tr {:.5}",
                l.step,
                l.poses_free,
                l.interval_reverted,
                l.kept_fraction_interval_start.zip(l.kept_fraction_checked),
                l.loss,
                l.loss_candidate,
                l.accepted,
                l.lm_lambda,
                l.num_geo,
                l.kept_fraction,
                l.mean_rot_update_deg,
                l.mean_trans_update
            );
        }
    }
    if std::env::var("MVCG_PERVIEW").is_ok_and(|v| v == "1") {
        per_view(&case, &out);
    }
    let f = evaluate_case(&case, &out).unwrap();
    println!(
        "ate {:.4}->{:.4} ({:.3}x) rot {:.3}->{:.3} ({:.3}x) relrot {:.3}->{:.3} absrel {:.4}->{:.4} ({:.3}x) kept_good {:.3} kept_bad {:.3} {:.3}s/step",
        f.ate_in,
        f.ate_out,
        f.ate_out / f.ate_in,
        f.rot_in_deg,
        f.rot_out_deg,
        f.rot_out_deg / f.rot_in_deg,
        f.rel_rot_in_deg,
        f.rel_rot_out_deg,
        f.absrel_in,
        f.absrel_out,
        f.absrel_out / f.absrel_in,
        f.kept_non_outlier,
        f.kept_outlier,
        out.seconds_per_step
    );
    println!("reverted intervals {}", out.reverted_intervals);
}

/// `base` with the MVCG_CFG overrides (a JSON object).
fn config(base: MvcgConfig) -> MvcgConfig {
    let base = serde_json::to_value(base).unwrap();
    let over: serde_json::Value = serde_json::from_str(&std::env::var("MVCG_CFG").unwrap_or("{}".into())).unwrap();
    let mut m = base.as_object().unwrap().clone();
    for (k, v) in over.as_object().unwrap() {
        m.insert(k.clone(), v.clone());
    }
    serde_json::from_value(serde_json::Value::Object(m)).unwrap()
}

/// Per view: the centre error after the Sim(3) alignment of the refined poses (and of the input), the rotation error,
/// the kept fraction, the neighbours and the correction.
fn per_view(case: &nevstereo_bench::fixtures::SynthCase, out: &nevstereo_mvcg::MvcgOutput) {
    let gtc: Vec<_> = case.gt_poses.iter().map(|p| p.center()).collect();
    let align = |poses: &[nevstereo_geom::Pose]| {
        let c: Vec<_> = poses.iter().map(|p| p.center()).collect();
        nevstereo_geom::umeyama(&c, &gtc, true).unwrap()
    };
    let input: Vec<_> = case.views.iter().map(|v| v.pose).collect();
    let (si, so) = (align(&input), align(&out.poses));
    eprintln!("Sim3 scale in {:.4} out {:.4}", si.s, so.s);
    for (i, r) in out.views.iter().enumerate() {
        let g = &case.gt_poses[i];
        let ein = (si.transform_point(&input[i].center()) - gtc[i]).norm();
        let eout = (so.transform_point(&out.poses[i].center()) - gtc[i]).norm();
        let rin = g.rotation_angle_to(&si.transform_pose(&input[i])).to_degrees();
        let rout = g.rotation_angle_to(&so.transform_pose(&out.poses[i])).to_degrees();
        eprintln!(
            "view {i:2} gauge {} c {ein:.4}->{eout:.4} rot {rin:.3}->{rout:.3} kept {:.3} a {:.4} b {:.4} nbrs {:?}",
            r.gauge as u8, r.kept_fraction, r.correction.a, r.correction.b, r.neighbours
        );
    }
}
