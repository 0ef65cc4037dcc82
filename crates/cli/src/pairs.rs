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
    /// direction and disparity range per view).
    #[arg(long)]
    pub out: PathBuf,
    /// Disparity at the reference depth as a fraction of the image width.
    #[arg(long, default_value_t = 0.1)]
    pub disparity_frac: f64,
}

/// Runs `nevstereo pairs`.
pub fn run(a: PairsArgs) -> Result<()> {
    let field = nevstereo_field::TrainedField::load(&a.ckpt)?;
    let scene = nevstereo_io::read_scene(&a.data).with_context(|| format!("reading {}", a.data.display()))?;
    anyhow::ensure!(scene.has_poses(), "{}: the data set has frames without poses", a.data.display());
    let cfg = PairConfig { disparity_frac: a.disparity_frac, ..Default::default() };
    let mut notes = vec![];
    nevstereo_pipeline::run::render_pairs(&scene, &field, &cfg, None, &a.out, &mut notes)?;
    for n in notes {
        eprintln!("{n}");
    }
    println!("{}", serde_json::json!({"pairs": scene.frames.len(), "out": a.out.display().to_string()}));
    Ok(())
}
