//! `nevstereo gs-train`: 3D Gaussian Splatting (the `nevstereo-gaussians` CPU reference) on a posed data
//! set; writes the Gaussians as a standard 3DGS PLY and the held-out metrics.

use anyhow::{Context, Result};
use nevstereo_gaussians::train::{TrainConfig, evaluate, train};
use nevstereo_gaussians::{data, ply};
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `gs-train`.
#[derive(clap::Args)]
pub struct GsTrainArgs {
    /// The data set (any format `read_scene` detects) with poses and pinhole cameras.
    data: PathBuf,
    /// Output folder: point_cloud.ply (the 3DGS PLY) and metrics.json.
    #[arg(long)]
    out: PathBuf,
    /// Training steps (one view each); densification stops at half of them.
    #[arg(long, default_value_t = 30_000)]
    iters: usize,
    /// Hold out every N-th frame when the data set has no split of its own (0: none).
    #[arg(long, default_value_t = 8)]
    holdout: usize,
    /// Stop growing beyond this many Gaussians (0: no limit).
    #[arg(long, default_value_t = 0)]
    max_gaussians: usize,
    /// Reset every opacity to at most 2 x the pruning threshold every N steps while densifying (0: never; default:
    /// gsplat's 3000).
    #[arg(long)]
    opacity_reset_every: Option<usize>,
    /// Seed of the view order, the splits and the random initialisation.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print one JSON object on the last line.
    #[arg(long)]
    json: bool,
}

pub fn run(a: GsTrainArgs, quiet: bool) -> Result<()> {
    let t0 = Instant::now();
    let ds = data::load(&a.data, a.holdout).with_context(|| format!("reading {}", a.data.display()))?;
    let mut cfg = TrainConfig::with_iters(a.iters);
    cfg.densify.max_gaussians = a.max_gaussians;
    if let Some(n) = a.opacity_reset_every {
        cfg.densify.reset_every = n;
    }
    cfg.seed = a.seed;
    let every = if quiet { 0 } else { (a.iters / 20).max(1) };
    let t = train(&ds, &cfg, every, |p| {
        tracing::info!("step {} loss {:.4} gaussians {} {:.1} s", p.step, p.loss, p.gaussians, p.seconds)
    })?;
    let (psnr, ssim) = evaluate(&t.gaussians, &ds.val, cfg.background);
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let ply_path = a.out.join("point_cloud.ply");
    ply::write(&ply_path, &t.gaussians)?;
    let m = json!({
        "data": a.data,
        "iters": a.iters,
        "train_views": ds.train.len(),
        "val_views": ds.val.len(),
        "init": t.init,
        "gaussians": t.gaussians.len(),
        "train_seconds": t.seconds,
        "total_seconds": t0.elapsed().as_secs_f64(),
        "val_psnr": psnr,
        "val_ssim": ssim,
        "threads": rayon::current_num_threads(),
        "ply": ply_path,
    });
    std::fs::write(a.out.join("metrics.json"), serde_json::to_string_pretty(&m)? + "\n")
        .with_context(|| format!("writing {}", a.out.join("metrics.json").display()))?;
    if a.json {
        println!("{m}");
    } else {
        println!(
            "{} Gaussians ({} init), held-out PSNR {psnr:.2} dB, SSIM {ssim:.3}, trained in {:.1} s -> {}",
            t.gaussians.len(),
            t.init,
            t.seconds,
            ply_path.display()
        );
    }
    Ok(())
}
