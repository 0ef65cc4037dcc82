//! `nevstereo complete`: depth completion (supervisory depth d^ and sigma, docs/method.md section 8).

use anyhow::{Context, Result, bail};
use nevstereo_fusion::{CompletionView, complete_views};
use nevstereo_geom::{DepthMap, Image};
use nevstereo_io::image_io;
use serde_json::json;
use std::path::PathBuf;

/// Arguments of `complete`.
#[derive(clap::Args)]
pub struct CompleteArgs {
    /// The data set with (refined) poses.
    data: PathBuf,
    /// Folder of filtered (Mv-CG) depth maps named by image stem; invalid = rejected.
    #[arg(long)]
    filtered: PathBuf,
    /// Folder of dense stereo depth maps named by image stem.
    #[arg(long)]
    dense: PathBuf,
    /// Output folder: <stem>.pfm / .png (d^), <stem>_sigma.pfm, <stem>_source.png, completion.json.
    #[arg(long)]
    out: PathBuf,
    /// Voxel size of the TSDF in metres.
    #[arg(long)]
    voxel: Option<f64>,
    /// Depths beyond this (metres) are ignored by the TSDF.
    #[arg(long)]
    max_depth: Option<f64>,
    /// Print one JSON object on the last line.
    #[arg(long)]
    json: bool,
    /// The configuration: `complete` reads `[completion]` (its `tsdf`) and `[completion_depth]`.
    #[command(flatten)]
    cfg: crate::config_args::ConfigArgs,
}

/// Runs `complete`.
pub fn run(a: CompleteArgs) -> Result<()> {
    let filtered = crate::fuse::load_views(&a.data, &a.filtered.to_string_lossy(), false)
        .with_context(|| format!("filtered depth from {}", a.filtered.display()))?;
    let mut dense = Vec::with_capacity(filtered.len());
    for v in &filtered {
        let Some(p) = image_io::find_depth(&a.dense, &v.stem) else {
            bail!("no dense depth for frame {} in {}", v.stem, a.dense.display());
        };
        let d = image_io::read_depth(&p, None).with_context(|| format!("reading {}", p.display()))?;
        if d.width != v.cam.width || d.height != v.cam.height {
            bail!("{}: {}x{} but the camera is {}x{}", p.display(), d.width, d.height, v.cam.width, v.cam.height);
        }
        dense.push(d);
    }
    // as in the pipeline's completion stage: an all-empty filtered depth is an error, not an empty result
    let valid_filtered: usize =
        filtered.iter().map(|v| v.depth.data.iter().filter(|&&z| DepthMap::valid_depth(z)).count()).sum();
    if valid_filtered == 0 {
        bail!(
            "no valid depth to complete: all {} filtered depth maps in {} are empty (every pixel invalid); the \
             completion fuses them into a TSDF and needs valid depth",
            filtered.len(),
            a.filtered.display()
        );
    }
    let run_cfg = a.cfg.resolve(None)?;
    let mut tsdf = run_cfg.completion.tsdf.clone();
    if let Some(v) = a.voxel {
        tsdf.voxel_size = v;
    }
    if let Some(m) = a.max_depth {
        tsdf.max_depth = m;
    }
    let views: Vec<CompletionView> = filtered
        .iter()
        .zip(&dense)
        .map(|(v, d)| CompletionView { cam: &v.cam, pose: &v.pose, filtered: &v.depth, dense: d })
        .collect();
    let (out, vol) = complete_views(&views, &tsdf, &run_cfg.completion_depth)?;
    let valid: u64 = out.iter().map(|c| c.counts[1] + c.counts[2] + c.counts[3]).sum();
    if valid == 0 {
        bail!(
            "the completion gave no pixel a supervisory depth ({} views, {valid_filtered} valid filtered pixels, TSDF \
             voxel {} m): check --voxel, --max-depth and the poses; nothing written",
            out.len(),
            tsdf.voxel_size
        );
    }
    let mut per_view = Vec::new();
    let mut refused = 0;
    for (v, c) in filtered.iter().zip(&out) {
        crate::fuse::write_depth_pair(&a.out, &v.stem, &c.depth)?;
        image_io::write_pfm(&a.out.join(format!("{}_sigma.pfm", v.stem)), &c.sigma)?;
        // Source mask: 0 none, 1 TSDF, 2 aligned dense, 3 filled; scaled by 80 in the PNG for viewing.
        let mask = Image::<u8> { data: c.source.data.iter().map(|s| s * 80).collect(), ..c.source.clone() };
        image_io::write_png8(&a.out.join(format!("{}_source.png", v.stem)), &mask)?;
        if c.alignment_refused.is_some() {
            refused += 1;
        }
        per_view.push(json!({
            "frame": v.stem, "alignment": c.alignment, "alignment_refused": c.alignment_refused,
            "pixels_none": c.counts[0], "pixels_tsdf": c.counts[1], "pixels_dense": c.counts[2], "pixels_filled": c.counts[3],
        }));
    }
    let summary = json!({
        "command": "complete", "views": out.len(), "blocks": vol.num_blocks(), "volume_bytes": vol.memory_bytes(),
        "alignments_refused": refused, "source_png_scale": 80, "views_detail": per_view,
    });
    nevstereo_io::write_atomic(&a.out.join("completion.json"), serde_json::to_string_pretty(&summary)?.as_bytes())?;
    let total: u64 = out.iter().map(|c| c.depth.num_pixels() as u64).sum();
    let line = json!({
        "command": "complete", "views": out.len(), "alignments_refused": refused,
        "valid_fraction": valid as f64 / total.max(1) as f64, "out": a.out,
    });
    if !a.json {
        println!(
            "completed {} views ({} alignments refused), {:.1}% of pixels with a supervisory depth -> {}",
            out.len(),
            refused,
            100.0 * valid as f64 / total.max(1) as f64,
            a.out.display()
        );
    }
    if refused > 0 {
        tracing::warn!("{refused} views used their dense depth without alignment (see completion.json)");
    }
    println!("{line}");
    Ok(())
}
