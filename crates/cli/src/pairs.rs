//! `nevstereo pairs CKPT --data DATA --out DIR`: a rectified stereo pair at every camera, rendered by a field.

use anyhow::{Context, Result};
use clap::Args;
use nevstereo_stereo::rig::PairConfig;
use std::path::PathBuf;

/// Arguments of `nevstereo pairs`.
#[derive(Args, Debug)]
pub struct PairsArgs {
    /// Field checkpoint folder (from `nevstereo train`).
    pub ckpt: PathBuf,
    /// The posed data set whose cameras get pairs.
    #[arg(long)]
    pub data: PathBuf,
    /// Output folder: `<stem>_left.png`, `<stem>_right.png`, `field_depth/`, `pairs.json` (intrinsics, baseline,
    /// direction and disparity range per view), and with `[pairs] views = K > 1` the second images of the other
    /// virtual views, `<stem>_v<k>_right.png` (k = 1 .. K - 1, listed in `pairs.json`'s `extra`).
    #[arg(long)]
    pub out: PathBuf,
    /// The configuration: `pairs` reads `[pairs]` (e.g. `--set pairs.disparity_frac=0.15`).
    #[command(flatten)]
    pub cfg: crate::config_args::ConfigArgs,
    #[command(flatten)]
    pub backend: crate::backend_args::BackendArgs,
    /// Print one JSON object (`{"pairs": N, "out": DIR}`) on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs `nevstereo pairs`.
pub fn run(a: PairsArgs) -> Result<()> {
    let mut field = nevstereo_field::TrainedField::load(&a.ckpt)?;
    let scene = nevstereo_io::read_scene(&a.data).with_context(|| format!("reading {}", a.data.display()))?;
    anyhow::ensure!(scene.has_poses(), "{}: the data set has frames without poses", a.data.display());
    let run_cfg = a.cfg.resolve_with(None, &a.backend.sets())?.config;
    field.use_backend(run_cfg.field.backend).context("pairs: choosing where the field renders")?;
    let cfg: PairConfig = run_cfg.pairs;
    let mut notes = vec![];
    let extra = nevstereo_pipeline::stages::extra_field(&field, &cfg)?;
    let extra = extra.as_ref().map(|f| f as &dyn nevstereo_geom::ViewRenderer);
    nevstereo_pipeline::stages::render_pairs(&scene, &field, extra, &cfg, None, &a.out, &mut notes)?;
    for n in notes {
        eprintln!("{n}");
    }
    if a.json {
        println!("{}", serde_json::json!({"pairs": scene.frames.len(), "out": a.out.display().to_string()}));
    } else {
        println!("{} stereo pairs in {}", scene.frames.len(), a.out.display());
    }
    Ok(())
}
