//! `nevstereo export OUT --to nerfstudio|colmap|open3d|ply --dest DIR`: a finished run's products in the layout
//! another tool opens (`nevstereo_pipeline::export`).

use anyhow::Result;
use clap::{Args, ValueEnum};
use nevstereo_pipeline::config::LinkMode;
use nevstereo_pipeline::export::{ExportFormat, export};
use std::path::PathBuf;

/// The layouts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum To {
    /// `images/`, `depth/` (16-bit mm), `points.ply`, `transforms.json`: `ns-train nerfacto --data DIR`.
    Nerfstudio,
    /// `images/` and `sparse/0/` (COLMAP text): `colmap gui --import_path DIR/sparse/0 --image_path DIR/images`.
    Colmap,
    /// `color/`, `depth/` (16-bit mm), `camera_intrinsic.json`, `trajectory.json`, `trajectory.log`, `mesh.ply`,
    /// `points.ply`.
    Open3d,
    /// `mesh.ply` and `points.ply`.
    Ply,
}

/// How the files get to DIR.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Place {
    Copy,
    Hardlink,
    Symlink,
}

/// Arguments of `nevstereo export`.
#[derive(Args, Debug)]
pub struct ExportArgs {
    /// The output folder of a finished `nevstereo run`.
    pub out: PathBuf,
    /// The layout to write.
    #[arg(long, value_enum)]
    pub to: To,
    /// The destination folder (new or empty).
    #[arg(long)]
    pub dest: PathBuf,
    /// Copies (a folder that stands alone) or links to the run's files.
    #[arg(long, value_enum, default_value = "copy")]
    pub files: Place,
    /// Print one JSON object (`{"to", "frames", "files", "dest"}`) on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs `nevstereo export`.
pub fn run(a: &ExportArgs) -> Result<()> {
    let to = match a.to {
        To::Nerfstudio => ExportFormat::Nerfstudio,
        To::Colmap => ExportFormat::Colmap,
        To::Open3d => ExportFormat::Open3d,
        To::Ply => ExportFormat::Ply,
    };
    let mode = match a.files {
        Place::Copy => LinkMode::Copy,
        Place::Hardlink => LinkMode::Hardlink,
        Place::Symlink => LinkMode::Symlink,
    };
    let e = export(&a.out, to, &a.dest, mode)?;
    let name = a.to.to_possible_value().map(|v| v.get_name().to_string()).unwrap_or_default();
    if a.json {
        println!(
            "{}",
            serde_json::json!({"to": name, "frames": e.frames, "files": e.files.len(), "dest": a.dest.display().to_string()})
        );
    } else {
        println!("{name}: {} frames, {} files in {}", e.frames, e.files.len(), a.dest.display());
    }
    Ok(())
}
