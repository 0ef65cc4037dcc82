//! `nevstereo bench backbones`: the NVS-stereo depth of each backbone against the SfM depth on a good-SfM and a
//! noisy-SfM synthetic tabletop (`nevstereo_bench::backbones`, the paper's Tables 9/10).

use anyhow::{Result, bail};
use clap::Args;
use nevstereo_pipeline::backbone::BackboneKind;
use std::path::PathBuf;

/// Arguments of `nevstereo bench backbones`.
#[derive(Args, Debug)]
pub struct BenchBackbonesArgs {
    /// Backbones, comma-separated: zipnerf, nerfacto, 3dgs.
    #[arg(long, value_delimiter = ',', default_value = "zipnerf,nerfacto,3dgs")]
    pub backbones: Vec<String>,
    /// Views of the synthetic tabletop (every 8th held out).
    #[arg(long, default_value_t = 24)]
    pub views: usize,
    #[arg(long, default_value_t = 96)]
    pub width: u32,
    #[arg(long, default_value_t = 72)]
    pub height: u32,
    /// Seed of the scene and of the SfM noise.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// The configuration of every run (default preset: test); `backbone.kind` is set per run.
    #[command(flatten)]
    pub cfg: crate::config_args::ConfigArgs,
    /// Output folder: data/, runs/, backbones.md, backbones.json, hist_*.svg; finished stages are reused.
    #[arg(long)]
    pub out: PathBuf,
    /// Print only the JSON line.
    #[arg(long)]
    pub json: bool,
}

fn kind(s: &str) -> Result<BackboneKind> {
    match BackboneKind::from_name(s.trim()) {
        Some(k) => Ok(k),
        None => bail!("--backbones: '{}' is none of zipnerf, nerfacto, 3dgs", s.trim()),
    }
}

/// Runs `nevstereo bench backbones`.
pub fn run(a: BenchBackbonesArgs, quiet: bool) -> Result<()> {
    let cfg = a.cfg.resolve(Some("test"))?;
    let o = nevstereo_bench::backbones::Options {
        views: a.views,
        width: a.width,
        height: a.height,
        seed: a.seed,
        backbones: a.backbones.iter().map(|s| kind(s)).collect::<Result<_>>()?,
        out: a.out,
        progress: !quiet && !a.json,
    };
    nevstereo_bench::backbones::run(&cfg, &o, a.json)
}

/// Arguments of `nevstereo bench gs-render`.
#[derive(Args, Debug)]
pub struct BenchGsRenderArgs {
    /// The data set whose cameras are rendered.
    pub data: PathBuf,
    /// Trained Gaussians (a 3DGS PLY, e.g. `gs-train`'s point_cloud.ply).
    #[arg(long)]
    pub ply: PathBuf,
    /// Views to time (the first N posed frames).
    #[arg(long, default_value_t = 8)]
    pub views: usize,
    /// The field's configuration: `[field]` of the preset (default: cpu).
    #[command(flatten)]
    pub cfg: crate::config_args::ConfigArgs,
}

/// Runs `nevstereo bench gs-render`.
pub fn run_gs_render(a: BenchGsRenderArgs) -> Result<()> {
    let cfg = a.cfg.resolve(Some("cpu"))?;
    nevstereo_bench::gs_render::run(&a.ply, &a.data, &cfg.field, a.views)
}
