//! Diagnostics: Mv-CG on a synthetic case with config overrides from the environment.
//! `MVCG_CASE='{"num_views":24,...}' MVCG_CFG='{"total_steps":100}' cargo run --release -p nevstereo-bench --example mvcg_diag`
use nevstereo_bench::fixtures::{SynthCaseConfig, evaluate_case, make_case};
use nevstereo_mvcg::{MvcgConfig, run};

fn main() {
    let case_cfg: SynthCaseConfig =
        serde_json::from_str(&std::env::var("MVCG_CASE").unwrap_or("{}".into())).expect("MVCG_CASE json");
    let t = std::time::Instant::now();
    let case = make_case(&case_cfg);
    eprintln!("case built in {:.2}s, pose_noise_rel {:.4}", t.elapsed().as_secs_f64(), case.pose_noise_rel);
    let base = serde_json::to_value(MvcgConfig::default()).unwrap();
    let over: serde_json::Value = serde_json::from_str(&std::env::var("MVCG_CFG").unwrap_or("{}".into())).unwrap();
    let mut m = base.as_object().unwrap().clone();
    for (k, v) in over.as_object().unwrap() {
        m.insert(k.clone(), v.clone());
    }
    let cfg: MvcgConfig = serde_json::from_value(serde_json::Value::Object(m)).unwrap();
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
