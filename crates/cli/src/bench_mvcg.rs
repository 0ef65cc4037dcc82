//! `nevstereo bench mvcg`: Mv-CG on the synthetic room with exact GT.

use anyhow::{Context, Result};
use clap::Args;
use nevstereo_mvcg::MvcgConfig;
use nevstereo_mvcg::synthetic::{SynthCaseConfig, evaluate_case, make_case};

/// Arguments of `nevstereo bench mvcg`.
#[derive(Args, Debug)]
pub struct BenchMvcgArgs {
    /// Number of views.
    #[arg(long, default_value_t = 48)]
    pub views: usize,
    /// Image width.
    #[arg(long, default_value_t = 160)]
    pub width: u32,
    /// Image height.
    #[arg(long, default_value_t = 120)]
    pub height: u32,
    /// Divide the default schedule (500 warm-up, interval 100, 1000 steps) by this.
    #[arg(long, default_value_t = 1)]
    pub schedule_div: usize,
    /// Also run with the photometric term through the synthetic renderer (exact geometry, finite-difference
    /// pose gradients).
    #[arg(long)]
    pub photometric: bool,
    /// With `--photometric`: the photometric term renders through a radiance field trained with this preset
    /// (`cpu`, `test`, ...) on the case's images at the perturbed input poses, as in the pipeline, instead of the
    /// exact ray tracer.
    #[arg(long)]
    pub field_preset: Option<String>,
    /// Override one value of the field preset, `--field-set iters=1500` (repeatable).
    #[arg(long = "field-set")]
    pub field_sets: Vec<String>,
    /// With `--field-preset`: a folder for the trained field's checkpoint: loaded when it holds one (trained by
    /// an earlier run of the same case and preset, which the JSON's `field` records), else trained and saved
    /// there.
    #[arg(long)]
    pub field_dir: Option<std::path::PathBuf>,
    /// With `--photometric`: skip the run with the photometric term off (for exploring the coupled run; the
    /// comparison needs both).
    #[arg(long)]
    pub coupled_only: bool,
    /// Mv-CG configuration overrides as a JSON object of `MvcgConfig` fields (applied after the schedule).
    #[arg(long)]
    pub mvcg_json: Option<String>,
    /// Print only the JSON line.
    #[arg(long)]
    pub json: bool,
}

/// Runs `nevstereo bench mvcg`.
pub fn run(a: BenchMvcgArgs) -> Result<()> {
    // the photometric run needs the images (rendered at the true poses); the depth-only run ignores them
    let sc = SynthCaseConfig {
        num_views: a.views,
        width: a.width,
        height: a.height,
        images: a.photometric,
        ..Default::default()
    };
    let case = make_case(&sc);
    let mut cfg = MvcgConfig::default().scaled_schedule(a.schedule_div);
    if let Some(j) = &a.mvcg_json {
        let mut v = serde_json::to_value(&cfg)?;
        let o: serde_json::Map<String, serde_json::Value> =
            serde_json::from_str(j).context("--mvcg-json is not a JSON object")?;
        for (k, x) in o {
            v[k] = x;
        }
        cfg = serde_json::from_value(v).context("--mvcg-json: not MvcgConfig fields")?;
        cfg.validate()?;
    }
    let mut field_info = serde_json::Value::Null;
    let field = match (&a.field_preset, a.photometric) {
        (Some(p), true) => {
            let sets: Vec<String> = a.field_sets.iter().map(|s| format!("field.{s}")).collect();
            let fcfg = nevstereo_pipeline::resolve(p, None, &sets)?.field;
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
        let exact = nevstereo_mvcg::synthetic::ExactPhotometric(&case.scene);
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
