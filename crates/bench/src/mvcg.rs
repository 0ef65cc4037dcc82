//! `nevstereo bench mvcg`: Mv-CG on the synthetic room with exact GT.

use crate::fixtures::{ExactPhotometric, SynthCaseConfig, evaluate_case, make_case};
use anyhow::{Context, Result};
use nevstereo_pipeline::config::resolve;
use std::path::PathBuf;

/// Options of `nevstereo bench mvcg` (the CLI's `BenchMvcgArgs` documents each).
#[derive(Clone, Debug)]
pub struct Options {
    /// Number of views.
    pub views: usize,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Divide the resolved schedule (the defaults: 500 warm-up, interval 100, 1000 steps) by this.
    pub schedule_div: usize,
    /// The run-configuration preset whose `[mvcg]` table configures Mv-CG (`paper`: Mv-CG's defaults).
    pub preset: String,
    /// A TOML file of overrides (`[mvcg]`, and `[field]` for the field of `field_preset`).
    pub config: Option<PathBuf>,
    /// `stage.key=value` overrides (`mvcg.total_steps=200`, `field.iters=1500`).
    pub sets: Vec<String>,
    /// Also run with the photometric term (through the exact ray tracer unless `field_preset`).
    pub photometric: bool,
    /// With `photometric`: render the photometric term through a radiance field trained with `[field]` of this
    /// preset (resolved with the same `config` and `sets`) on the case's images at the perturbed poses.
    pub field_preset: Option<String>,
    /// With `field_preset`: the trained field's checkpoint folder (loaded when it holds one, else saved there).
    pub field_dir: Option<PathBuf>,
    /// With `photometric`: skip the run with the photometric term off.
    pub coupled_only: bool,
    /// Run the robustness matrix instead (`Some(true)`: its quick cells, [`crate::mvcg_matrix::cells`]).
    pub matrix: Option<bool>,
    /// Run the scaling bench at these view counts instead.
    pub scaling: Option<Vec<usize>>,
    /// Print only the JSON line.
    pub json: bool,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            views: 48,
            width: 160,
            height: 120,
            schedule_div: 1,
            preset: "paper".into(),
            config: None,
            sets: vec![],
            photometric: false,
            field_preset: None,
            field_dir: None,
            coupled_only: false,
            matrix: None,
            scaling: None,
            json: false,
        }
    }
}

/// Mv-CG's configuration: `[mvcg]` of `preset` resolved with `config` and `sets`, its schedule divided by
/// `schedule_div` when that is above 1 ([`nevstereo_mvcg::MvcgConfig::scaled_schedule`]).
pub fn mvcg_config(o: &Options) -> Result<nevstereo_mvcg::MvcgConfig> {
    let mut cfg = resolve(&o.preset, o.config.as_deref(), &o.sets)?.mvcg;
    if o.schedule_div > 1 {
        cfg = cfg.scaled_schedule(o.schedule_div);
    }
    cfg.validate()?;
    Ok(cfg)
}

/// Runs `nevstereo bench mvcg`.
pub fn run(a: &Options) -> Result<()> {
    if let Some(quick) = a.matrix {
        return run_matrix(a, quick);
    }
    if let Some(views) = &a.scaling {
        return run_scaling(a, views);
    }
    // the photometric run needs the images (rendered at the true poses); the depth-only run ignores them
    let sc = SynthCaseConfig {
        num_views: a.views,
        width: a.width,
        height: a.height,
        images: a.photometric,
        ..Default::default()
    };
    let case = make_case(&sc);
    let cfg = mvcg_config(a)?;
    let mut field_info = serde_json::Value::Null;
    let field = match (&a.field_preset, a.photometric) {
        (Some(p), true) => {
            let fcfg = resolve(p, a.config.as_deref(), &a.sets)?.field;
            let views: Vec<nevstereo_field::TrainView> = case
                .views
                .iter()
                .map(|v| nevstereo_field::TrainView {
                    cam: v.camera,
                    pose: v.pose,
                    rgb: v.image.clone().expect("the case has images when photometric"),
                    depth_prior: None,
                })
                .collect();
            if let Some(d) = &a.field_dir
                && d.join("field.json").is_file()
            {
                let f = nevstereo_field::TrainedField::load(d)
                    .with_context(|| format!("loading the cached field {}", d.display()))?;
                if f.config != fcfg {
                    anyhow::bail!("{}: the cached field was trained with another field configuration", d.display());
                }
                field_info = serde_json::json!({"preset": p, "iters": fcfg.iters, "loaded_from": d});
                Some(f)
            } else {
                let t = std::time::Instant::now();
                let f = nevstereo_field::train(
                    &views,
                    &[],
                    &fcfg,
                    nevstereo_field::TrainOptions { progress: !a.json, resume: None },
                    &mut nevstereo_field::NoCallbacks,
                )
                .context("training the field on the perturbed poses")?;
                field_info =
                    serde_json::json!({"preset": p, "iters": fcfg.iters, "train_seconds": t.elapsed().as_secs_f64()});
                if let Some(d) = &a.field_dir {
                    f.save(d).with_context(|| format!("saving the field to {}", d.display()))?;
                }
                Some(f)
            }
        }
        (Some(_), false) => anyhow::bail!("--field-preset needs --photometric"),
        _ => None,
    };
    let mut runs = serde_json::Map::new();
    let modes: &[bool] = match (a.photometric, a.coupled_only) {
        (true, false) => &[false, true],
        (true, true) => &[true],
        (false, false) => &[false],
        (false, true) => anyhow::bail!("--coupled-only needs --photometric"),
    };
    for &photo in modes {
        let exact = ExactPhotometric(&case.scene);
        let rend: Option<&dyn nevstereo_geom::ViewRenderer> = match (photo, &field) {
            (false, _) => None,
            (true, Some(f)) => Some(f),
            (true, None) => Some(&exact),
        };
        let out = nevstereo_mvcg::run(&case.views, None, rend, &cfg).context("Mv-CG")?;
        let f = evaluate_case(&case, &out).context("evaluating")?;
        let key = if photo { "photometric_on" } else { "photometric_off" };
        if !a.json {
            eprintln!("{key}: {}", serde_json::to_string(&f)?);
        }
        runs.insert(
            key.into(),
            serde_json::json!({
                "figures": f,
                "ate_ratio": f.ate_out / f.ate_in,
                "rot_ratio": f.rot_out_deg / f.rot_in_deg,
                "absrel_ratio": f.absrel_out / f.absrel_in,
                "seconds": out.seconds,
                "seconds_per_step": out.seconds_per_step,
                "reverted_intervals": out.reverted_intervals,
                "steps": out.log.len(),
                "photometric": out.photometric,
                "photometric_note": out.photometric_note,
                "couplings": out.log.iter().filter(|l| l.nerf_pixels.is_some()).map(|l| serde_json::json!({
                    "step": l.step,
                    "nerf_pixels": l.nerf_pixels,
                    "views_input_pose_preferred": l.nerf_views_input_preferred,
                    "input_loss_ratio": l.nerf_input_loss_ratio,
                    "guard_rejections": l.guard_rejections,
                    "accepted": l.accepted,
                })).collect::<Vec<_>>(),
            }),
        );
    }
    let j = serde_json::json!({
        "bench": "mvcg",
        "views": a.views,
        "width": a.width,
        "height": a.height,
        "threads": rayon::current_num_threads(),
        "config": cfg,
        "schedule": {"warmup_steps": cfg.warmup_steps, "coupling_interval": cfg.coupling_interval, "total_steps": cfg.total_steps},
        "peer": "none (no Mv-CG peer in PEERS.md)",
        "photometric_renderer": if field.is_some() { "radiance field trained on the perturbed poses" } else if a.photometric { "exact ray tracer" } else { "none" },
        "field": field_info,
        "runs": runs,
    });
    println!("{j}");
    Ok(())
}

/// `--matrix` / `--matrix-quick`: the table on stderr (stdout without `--json`), the JSON object on stdout.
fn run_matrix(a: &Options, quick: bool) -> Result<()> {
    let cfg = mvcg_config(a)?;
    let t = std::time::Instant::now();
    let res = crate::mvcg_matrix::run_matrix(quick, &cfg, !a.json)?;
    let table = crate::mvcg_matrix::table(&res);
    let (we, wn) = crate::mvcg_matrix::worst(&res);
    if a.json {
        let j = serde_json::json!({
            "bench": "mvcg_matrix",
            "quick": quick,
            "threads": rayon::current_num_threads(),
            "seconds": t.elapsed().as_secs_f64(),
            "schedule": {"warmup_steps": cfg.warmup_steps, "coupling_interval": cfg.coupling_interval, "total_steps": cfg.total_steps},
            "cells": res,
            "worst_exact": we,
            "worst_noisy": wn,
            "all_meet_bounds": res.iter().all(|r| r.meets_bounds()),
        });
        println!("{j}");
    } else {
        print!("{table}");
        println!(
            "{} of {} cells meet the bounds; {:.0} s",
            res.iter().filter(|r| r.meets_bounds()).count(),
            res.len(),
            t.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// `--scaling`: time per step and peak memory per view count.
fn run_scaling(a: &Options, views: &[usize]) -> Result<()> {
    let cfg = mvcg_config(a)?;
    let rows = crate::mvcg_matrix::run_scaling(views, &cfg)?;
    if !a.json {
        eprintln!("views  steps  s/step   ms/step/view  peak RSS (MiB)");
        for r in &rows {
            eprintln!(
                "{:>5}  {:>5}  {:.4}  {:.3}         {}",
                r.views,
                r.steps,
                r.seconds_per_step,
                r.ms_per_step_per_view,
                r.peak_rss_bytes.map_or("?".into(), |b| format!("{:.0}", b as f64 / (1 << 20) as f64))
            );
        }
    }
    let j = serde_json::json!({
        "bench": "mvcg_scaling",
        "width": 96,
        "height": 72,
        "threads": rayon::current_num_threads(),
        "schedule": {"warmup_steps": cfg.warmup_steps, "coupling_interval": cfg.coupling_interval, "total_steps": cfg.total_steps},
        "rows": rows,
    });
    println!("{j}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default preset's `[mvcg]` is Mv-CG's defaults, so `bench mvcg`'s default figures are the same as
    /// before it read the run configuration.
    #[test]
    fn the_default_preset_is_mvcg_defaults() {
        let o = Options { schedule_div: 4, ..Default::default() };
        let got = serde_json::to_value(mvcg_config(&o).unwrap()).unwrap();
        let want = serde_json::to_value(nevstereo_mvcg::MvcgConfig::default().scaled_schedule(4)).unwrap();
        assert_eq!(got, want);
        let o = Options { sets: vec!["mvcg.total_steps=300".into()], ..Default::default() };
        assert_eq!(mvcg_config(&o).unwrap().total_steps, 300);
    }
}
