//! `nevstereo export OUT --to nerfstudio|colmap|open3d|ply --dest DIR`: a finished run's products in the layout
//! another tool reads, in a folder of their own (the files copied, or linked as `[outputs] images` says):
//! - `nerfstudio`: `images/`, `depth/<stem>.png` (16-bit mm, `depth_unit_scale_factor` 0.001), `points.ply`,
//!   `transforms.json` (`ns-train nerfacto --data DIR`; also `sparse/0/`);
//! - `colmap`: `images/` and `sparse/0/` (COLMAP text: `colmap gui --import_path DIR/sparse/0 --image_path
//!   DIR/images`);
//! - `open3d`: `color/`, `depth/` (16-bit mm), `camera_intrinsic.json`, `trajectory.json`
//!   (`PinholeCameraTrajectory`), `trajectory.log`, `mesh.ply`, `points.ply` (the Redwood RGB-D layout);
//! - `ply`: `mesh.ply` and `points.ply`.
//!
//! The run is read from its `poses/` (the refined poses and images), `depth/`, `mesh.ply` and `points.ply`.

use crate::config::LinkMode;
use crate::outputs::{place, write_dataset};
use anyhow::{Context, Result, bail};
use nevstereo_io::Scene;
use std::path::{Path, PathBuf};

/// The layouts `export` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExportFormat {
    Nerfstudio,
    Colmap,
    Open3d,
    Ply,
}

/// What `export` wrote.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Exported {
    /// Frames written (0 for `ply`).
    pub frames: usize,
    /// The files written, relative to the destination, sorted.
    pub files: Vec<String>,
}

/// The refined poses of a finished run (`OUT/poses/sparse/0`, images in `OUT/poses/images`, the held-out split
/// from `OUT/poses/split.json`), every image checked.
pub fn read_run_poses(out: &Path) -> Result<Scene> {
    let model = out.join("poses/sparse/0");
    if !model.is_dir() {
        bail!("{}: no poses/sparse/0 (is this the output folder of a finished `nevstereo run`?)", out.display());
    }
    let mut scene = nevstereo_io::colmap::read(&model).with_context(|| format!("reading {}", model.display()))?;
    // the held-out split travels with the poses (COLMAP's model has no place for it)
    scene.split = nevstereo_io::formats::read_split(&out.join("poses"))?;
    let missing: Vec<String> =
        scene.frames.iter().filter(|f| !f.image.is_file()).map(|f| f.image.display().to_string()).collect();
    if !missing.is_empty() {
        bail!("{}: {} images of the poses are missing: {}", out.display(), missing.len(), missing.join(", "));
    }
    Ok(scene)
}

fn need(p: PathBuf) -> Result<PathBuf> {
    if p.is_file() { Ok(p) } else { bail!("{}: missing (the run did not finish?)", p.display()) }
}

fn list_files(dir: &Path, base: &Path, out: &mut Vec<String>) -> Result<()> {
    for e in std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))?.flatten() {
        let p = e.path();
        if p.is_dir() {
            list_files(&p, base, out)?;
        } else {
            out.push(nevstereo_io::transforms::rel_path(&p, base));
        }
    }
    Ok(())
}

/// Exports the finished run in `out` to `dest` (which must not exist or be empty).
pub fn export(out: &Path, to: ExportFormat, dest: &Path, mode: LinkMode) -> Result<Exported> {
    if dest.is_dir() && std::fs::read_dir(dest)?.next().is_some() {
        bail!("{}: the destination is not empty (export writes into a new or empty folder)", dest.display());
    }
    std::fs::create_dir_all(dest).with_context(|| format!("creating {}", dest.display()))?;
    let (mesh, points) = (out.join("mesh.ply"), out.join("points.ply"));
    let depth = out.join("depth");
    let frames = match to {
        ExportFormat::Ply => 0,
        _ => {
            let scene = read_run_poses(out)?;
            for f in &scene.frames {
                need(depth.join(format!("{}.png", f.stem())))?;
            }
            match to {
                ExportFormat::Nerfstudio => {
                    write_dataset(&scene, dest, Some(&depth), Some(&need(points.clone())?), mode)?;
                }
                ExportFormat::Colmap => {
                    let mut s = scene.clone();
                    for f in s.frames.iter_mut() {
                        let dst = dest.join("images").join(&f.name);
                        place(&f.image, &dst, mode)?;
                        f.image = dst;
                    }
                    nevstereo_io::colmap::write_text(&s, &dest.join("sparse/0"))?;
                }
                ExportFormat::Open3d => {
                    for f in &scene.frames {
                        place(&f.image, &dest.join("color").join(&f.name), mode)?;
                        let d = format!("{}.png", f.stem());
                        place(&depth.join(&d), &dest.join("depth").join(&d), mode)?;
                    }
                    if scene.cameras.len() > 1 {
                        tracing::warn!(
                            "{} cameras: camera_intrinsic.json holds the first; trajectory.json has each frame's",
                            scene.cameras.len()
                        );
                    }
                    nevstereo_io::open3d::write_intrinsic(&scene, 0, &dest.join("camera_intrinsic.json"))?;
                    nevstereo_io::open3d::write_trajectory_json(&scene, &dest.join("trajectory.json"))?;
                    nevstereo_io::open3d::write_log(&scene, &dest.join("trajectory.log"))?;
                }
                ExportFormat::Ply => unreachable!("handled above"),
            }
            scene.frames.len()
        }
    };
    if matches!(to, ExportFormat::Open3d | ExportFormat::Ply) {
        place(&need(mesh)?, &dest.join("mesh.ply"), mode)?;
        place(&need(points)?, &dest.join("points.ply"), mode)?;
    }
    let mut files = vec![];
    list_files(dest, dest, &mut files)?;
    files.sort();
    Ok(Exported { frames, files })
}
