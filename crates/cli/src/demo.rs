//! `nevstereo demo`: the built-in synthetic scene (with perturbed poses), the whole pipeline, and its
//! evaluation against the exact ground truth.

use anyhow::{Context, Result};
use nevstereo_pipeline::report::Report;
use nevstereo_synth::dataset::{DatasetConfig, write_dataset};
use nevstereo_synth::{SceneKind, Trajectory};
use std::path::Path;

/// RMS rotation noise of the demo's input poses (degrees) [defined here: 0.3, about one pixel at 160 px and 60
/// degrees field of view, the order of an SfM reconstruction's error; the Mv-CG benchmark uses 1 degree].
pub const DEMO_POSE_NOISE_DEG: f64 = 0.3;
/// RMS translation noise of the demo's input poses, as a fraction of the spread of the camera centres
/// [defined here: 0.003].
pub const DEMO_POSE_NOISE_REL: f64 = 0.003;

/// The demo scene of a preset: tabletop, orbit, every 8th view held out, poses perturbed by
/// `(degrees, fraction of the camera spread)` RMS.
pub fn demo_dataset(preset: &str, (noise_deg, noise_rel): (f64, f64)) -> DatasetConfig {
    let (views, width, height) = match preset {
        "test" => (24, 64, 48),
        _ => (32, 160, 120),
    };
    DatasetConfig {
        scene: SceneKind::Tabletop,
        views,
        width,
        height,
        trajectory: Trajectory::Orbit,
        seed: 7,
        pose_noise_deg: noise_deg,
        pose_noise_rel: noise_rel,
        ..Default::default()
    }
}

/// Generates the demo data set into `out/data` (unless it is there already), runs the pipeline on its
/// perturbed copy `out/data/noisy` into `out/run`, and evaluates it against `out/data`.
pub fn demo(
    out: &Path,
    cfg: &nevstereo_pipeline::RunConfig,
    opts: &nevstereo_pipeline::RunOptions,
    pose_noise: (f64, f64),
) -> Result<Report> {
    let run_dir = out.join("run");
    // the configuration's memory, before the scene is generated (the run checks it again with the images)
    let budget = nevstereo_pipeline::validate::MemoryBudget::resolve(opts.memory_gib)?;
    nevstereo_pipeline::validate::check_config_memory(cfg, &budget)?;
    // taken before the scene is (re)generated, so a second demo on the same folder cannot clear its data
    let lock = nevstereo_pipeline::lock_out(&run_dir)?;
    let data = out.join("data");
    let dcfg = demo_dataset(&cfg.preset, pose_noise);
    let marker = data.join("demo_dataset.json");
    let same = std::fs::read(&marker).ok().and_then(|b| serde_json::from_slice::<DatasetConfig>(&b).ok())
        == Some(dcfg.clone());
    if !same {
        tracing::info!(
            "generating the demo scene ({} views of a tabletop at {}x{})",
            dcfg.views,
            dcfg.width,
            dcfg.height
        );
        if data.exists() {
            std::fs::remove_dir_all(&data).with_context(|| format!("clearing {}", data.display()))?;
        }
        write_dataset(&dcfg, &data, &|_| {})?;
        nevstereo_io::write_atomic(&marker, &serde_json::to_vec_pretty(&dcfg)?)?;
    }
    let mut report = nevstereo_pipeline::run_locked(&data.join("noisy"), &run_dir, cfg, opts, &lock)?;
    let (metrics, figures) = nevstereo_pipeline::evaluate::evaluate_run(&run_dir, &data)?;
    report.metrics = metrics;
    report.figures.extend(figures);
    report.gt = Some(data.display().to_string());
    report.claims = summary(&report)
        .into_iter()
        .map(|(claim, measured, holds)| nevstereo_pipeline::report::Claim { claim, measured, holds })
        .collect();
    report.write(&run_dir)?;
    drop(lock);
    Ok(report)
}

/// `demo --check`: an error naming every claim that does not hold (and an error when none could be evaluated,
/// which means the run's metrics are missing).
pub fn check_claims(rows: &[(String, String, bool)]) -> Result<()> {
    if rows.is_empty() {
        anyhow::bail!("--check: no claim could be evaluated (the run's report has no metrics)");
    }
    let failed: Vec<String> = rows.iter().filter(|r| !r.2).map(|(n, v, _)| format!("{n} ({v})")).collect();
    if !failed.is_empty() {
        anyhow::bail!("--check: {} of {} claims do not hold: {}", failed.len(), rows.len(), failed.join("; "));
    }
    Ok(())
}

/// The demo's summary: the paper's claims checked on the demo scene.
pub fn summary(report: &Report) -> Vec<(String, String, bool)> {
    let g = |p: &str, k: &str| report.metrics.get(p).and_then(|v| v.get(k)).and_then(|v| v.as_f64());
    let mut rows = vec![];
    if let (Some(c), Some(f)) = (g("coarse_depth", "absrel"), g("final_depth", "absrel")) {
        rows.push((
            "final depth AbsRel vs coarse field's".into(),
            format!("{f:.4} vs {c:.4} ({:+.0}%)", 100.0 * (f / c - 1.0)),
            f <= 0.7 * c,
        ));
    }
    if let (Some(a), Some(b)) = (g("input_poses", "ate_sim3"), g("refined_poses", "ate_sim3")) {
        rows.push(("pose ATE (Sim3) refined vs input".into(), format!("{b:.5} vs {a:.5}"), b < a));
    }
    if let (Some(a), Some(b)) = (g("coarse_nvs", "psnr"), g("refined_nvs", "psnr")) {
        rows.push(("held-out PSNR refined vs coarse field".into(), format!("{b:.2} vs {a:.2} dB"), b >= a));
    }
    if let Some(f) = g("mesh", "f1_at_1pct") {
        rows.push(("mesh F1 at 1% of the scene extent".into(), format!("{f:.3}"), f >= 0.9));
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(name: &str, ok: bool) -> (String, String, bool) {
        (name.to_string(), "1 vs 2".to_string(), ok)
    }

    #[test]
    fn check_fails_when_a_claim_does_not_hold_or_none_was_evaluated() {
        assert!(check_claims(&[row("a", true), row("b", true)]).is_ok());
        let e = check_claims(&[row("a", true), row("pose ATE", false)]).unwrap_err().to_string();
        assert_eq!(e, "--check: 1 of 2 claims do not hold: pose ATE (1 vs 2)");
        let e = check_claims(&[]).unwrap_err().to_string();
        assert!(e.contains("no claim could be evaluated"), "{e}");
    }

    #[test]
    fn claims_come_from_the_report_metrics() {
        let mut r = Report::default();
        r.metrics.insert("input_poses".into(), serde_json::json!({"ate_sim3": 0.02}));
        r.metrics.insert("refined_poses".into(), serde_json::json!({"ate_sim3": 0.03}));
        r.metrics.insert("mesh".into(), serde_json::json!({"f1_at_1pct": 0.95}));
        let rows = summary(&r);
        assert_eq!(rows.len(), 2);
        assert!(!rows[0].2, "refined ATE above the input's does not hold");
        assert!(rows[1].2);
        assert!(check_claims(&rows).is_err());
    }
}
