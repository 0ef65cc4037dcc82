//! `nevstereo info DATA [--json]`: what a data set holds.

use anyhow::Context;
use clap::Args;
use std::path::PathBuf;

/// Arguments of `nevstereo info`.
#[derive(Args)]
pub struct InfoArgs {
    /// The data set: a folder (COLMAP, transforms.json, Blender, Redwood, TUM, HOPE, ScanNet++, MobileBrick,
    /// Bundler, synth, a folder of images) or a file (transforms.json, bundle.out, a .log).
    pub data: PathBuf,
    /// Print one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs `nevstereo info`.
pub fn run(args: &InfoArgs) -> anyhow::Result<()> {
    let r = nevstereo_io::read_scene_report(&args.data)
        .with_context(|| format!("reading the data set {}", args.data.display()))?;
    let s = &r.scene;
    let mut sizes: Vec<(u32, u32)> = s.cameras.iter().map(|c| (c.width, c.height)).collect();
    sizes.sort();
    sizes.dedup();
    let (width, height) = s.cameras.first().map(|c| (c.width, c.height)).unwrap_or((0, 0));
    let mut models: Vec<&str> = s.cameras.iter().map(|c| c.model.name()).collect();
    models.sort();
    models.dedup();
    let with_depth = s.frames.iter().filter(|f| f.depth_gt.is_some()).count();
    let with_pose = s.frames.iter().filter(|f| f.pose.is_some()).count();
    let points = s.points.as_ref().map(|p| p.points.len()).unwrap_or(0);
    let missing: Vec<String> = r.missing.iter().map(|p| p.display().to_string()).collect();
    let out = serde_json::json!({
        "format": s.format,
        "root": s.root.display().to_string(),
        "frames": s.frames.len(),
        "cameras": s.cameras.len(),
        "camera_models": models,
        "width": width,
        "height": height,
        "sizes": sizes.iter().map(|(w, h)| [w, h]).collect::<Vec<_>>(),
        "has_poses": s.has_poses(),
        "frames_with_pose": with_pose,
        "has_depth": s.has_depth(),
        "frames_with_depth": with_depth,
        "has_mesh": s.gt_mesh.as_ref().is_some_and(|m| m.is_file()),
        "gt_mesh": s.gt_mesh.as_ref().map(|m| m.display().to_string()),
        "points": points,
        "has_split": s.split.is_some(),
        "train": s.train_indices().len(),
        "val": s.val_indices().len(),
        "missing": missing,
    });
    if args.json {
        println!("{out}");
        return Ok(());
    }
    println!("data set   {}", args.data.display());
    println!("format     {}", s.format);
    println!("frames     {} ({with_pose} with a pose, {with_depth} with GT depth)", s.frames.len());
    let size_list: Vec<String> = sizes.iter().map(|(w, h)| format!("{w}x{h}")).collect();
    println!("cameras    {} ({}; {})", s.cameras.len(), models.join(", "), size_list.join(", "));
    println!("points     {points}");
    match &s.gt_mesh {
        Some(m) => println!("GT mesh    {}", m.display()),
        None => println!("GT mesh    none"),
    }
    if s.split.is_some() {
        println!("split      {} train, {} val", s.train_indices().len(), s.val_indices().len());
    }
    if !s.has_poses() {
        println!("poses      missing: structure from motion is needed");
    }
    if missing.is_empty() {
        println!("missing    none");
    } else {
        println!("missing    {} files:", missing.len());
        for m in &missing {
            println!("  {m}");
        }
    }
    Ok(())
}
