//! The run's products in the output folder's top level (docs/method.md section 0), each of which opens on its
//! own and after the output folder has moved:
//! - `poses/`: a data set of its own: `sparse/0/` (COLMAP text) and `transforms.json` (nerfstudio, every path
//!   relative to `poses/`) with the refined poses, the (undistorted) `images/` they name, `depth/<stem>.png` (the
//!   final depth, 16-bit mm, each frame's `depth_file_path`), `points.ply` (`ply_file_path`) and `split.json`;
//! - `depth/` (EXR in metres, 16-bit PNG in mm, previews), `confidence/`, `mesh.ply`, `points.ply` (the
//!   confident final-depth pixels, coloured, voxel-downsampled, with normals) and `field/`;
//! - `orbit.gif`: the refined field along an orbit fitted to the cameras (`[outputs] orbit_frames`, shown in the
//!   report).

use crate::config::LinkMode;
use crate::stages::StageCtx;
use crate::stages::context::read_depths;
use anyhow::{Context, Result};
use nevstereo_io::{DepthRef, Scene, image_io};
use std::path::Path;

fn copy_dir(src: &Path, dst: &Path) -> Result<()> {
    std::fs::create_dir_all(dst)?;
    for e in std::fs::read_dir(src)?.flatten() {
        let p = e.path();
        let d = dst.join(e.file_name());
        if p.is_dir() {
            copy_dir(&p, &d)?;
        } else {
            nevstereo_io::atomic::copy_atomic(&p, &d).with_context(|| format!("copying {}", p.display()))?;
        }
    }
    Ok(())
}

/// Puts the file `src` at `dst` as `mode` says (a symbolic link is relative, so that it survives moving a folder
/// that holds both); whatever was at `dst` is replaced.
pub fn place(src: &Path, dst: &Path, mode: LinkMode) -> Result<()> {
    if let Some(p) = dst.parent() {
        std::fs::create_dir_all(p).with_context(|| format!("creating {}", p.display()))?;
    }
    match dst.symlink_metadata() {
        // an earlier run's link is replaced itself, never its target; a regular file is replaced; anything else
        // (a folder, FIFO, device) is refused by the same rule as every other output write
        Ok(m) if m.file_type().is_symlink() => {
            std::fs::remove_file(dst).with_context(|| format!("replacing the link {}", dst.display()))?
        }
        Ok(_) => {
            nevstereo_io::atomic::output_target(dst)?;
            std::fs::remove_file(dst).with_context(|| format!("replacing {}", dst.display()))?;
        }
        Err(_) => {}
    }
    let what = match mode {
        LinkMode::Copy => return Ok(nevstereo_io::atomic::copy_atomic(src, dst)?),
        LinkMode::Hardlink => std::fs::hard_link(src, dst),
        LinkMode::Symlink => symlink(src, dst),
    };
    what.with_context(|| format!("placing {} at {} ({mode:?})", src.display(), dst.display()))
}

#[cfg(unix)]
fn symlink(src: &Path, dst: &Path) -> std::io::Result<()> {
    let base = dst.parent().unwrap_or(Path::new("."));
    std::os::unix::fs::symlink(nevstereo_io::transforms::rel_path(src, base), dst)
}

#[cfg(not(unix))]
fn symlink(_src: &Path, _dst: &Path) -> std::io::Result<()> {
    Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "symbolic links are made on Unix only; use copy"))
}

/// Writes `dir` as a data set of its own with `scene`'s poses: `images/` (from each frame's image), `depth/`
/// (from `depth_png/<stem>.png` when given), `points.ply` (when given), `sparse/0/`, `transforms.json`,
/// `split.json`. Files are placed as `mode` says. Returns the scene as written (its paths in `dir`).
pub fn write_dataset(
    scene: &Scene,
    dir: &Path,
    depth_png: Option<&Path>,
    points: Option<&Path>,
    mode: LinkMode,
) -> Result<Scene> {
    let mut s = scene.clone();
    s.root = dir.to_path_buf();
    s.gt_mesh = None;
    for f in s.frames.iter_mut() {
        let dst = dir.join("images").join(&f.name);
        place(&f.image, &dst, mode)?;
        f.image = dst;
        f.depth_gt = match depth_png {
            Some(d) => {
                let stem = f.stem();
                let dst = dir.join("depth").join(format!("{stem}.png"));
                place(&d.join(format!("{stem}.png")), &dst, mode)?;
                Some(DepthRef { path: dst, scale: 1e-3 })
            }
            None => None,
        };
    }
    let ply = match points {
        Some(p) => {
            let dst = dir.join("points.ply");
            place(p, &dst, mode)?;
            Some(dst)
        }
        None => None,
    };
    nevstereo_io::colmap::write_text(&s, &dir.join("sparse/0"))?;
    nevstereo_io::transforms::write_with_points(&s, &dir.join("transforms.json"), ply.as_deref())?;
    if let Some(sp) = &s.split {
        nevstereo_io::write_atomic(&dir.join("split.json"), &serde_json::to_vec_pretty(sp)?)?;
    }
    Ok(s)
}

/// Writes the run's products into the output folder's top level: the refined poses as a data set (`poses/`),
/// the final depth (EXR in metres, 16-bit PNG in mm, previews), its confidence, the mesh, the points and the
/// refined field.
pub fn collect_outputs(cx: &StageCtx) -> Result<()> {
    let out = cx.out;
    let refined = cx.refined_scene()?;
    let depth = read_depths(cx.dir("r2_stereo")?, refined)?;
    for (f, d) in refined.frames.iter().zip(&depth) {
        // final depth maps: EXR (metres), 16-bit PNG (mm) and a turbo preview
        let stem = f.stem();
        image_io::write_depth_exr(&out.join("depth").join(format!("{stem}.exr")), d)?;
        image_io::write_depth_png16(&out.join("depth").join(format!("{stem}.png")), d)?;
        image_io::write_preview(&out.join("depth").join("preview").join(format!("{stem}.png")), d, None, None)?;
    }
    copy_dir(&cx.dir("r2_stereo")?.join("confidence"), &out.join("confidence"))?;
    let mesh_dir = cx.dir("tsdf_mesh")?;
    nevstereo_io::atomic::copy_atomic(&mesh_dir.join("mesh.ply"), &out.join("mesh.ply"))?;
    nevstereo_io::atomic::copy_atomic(&mesh_dir.join("points.ply"), &out.join("points.ply"))?;
    let refined_dir = cx.dir("refined_field")?;
    if cx.cfg.backbone.kind == crate::backbone::BackboneKind::Gaussians {
        let ply = crate::backbone::GAUSSIANS_PLY;
        nevstereo_io::atomic::copy_atomic(&refined_dir.join(ply), &out.join(ply))?;
    } else {
        copy_dir(&refined_dir.join("field"), &out.join("field"))?;
    }
    let o = &cx.cfg.outputs;
    let gif = out.join("orbit.gif");
    if o.orbit_frames > 0 {
        let t0 = std::time::Instant::now();
        let renderer = cx.renderer("refined_field")?;
        crate::report::write_orbit_gif(renderer.as_ref(), refined, &gif, o.orbit_frames, o.orbit_width)
            .with_context(|| format!("writing {}", gif.display()))?;
        tracing::info!("orbit.gif: {} frames in {:.1} s", o.orbit_frames, t0.elapsed().as_secs_f64());
    } else if gif.exists() {
        // an earlier run's orbit
        std::fs::remove_file(&gif).with_context(|| format!("removing {}", gif.display()))?;
    }
    let mode = cx.cfg.outputs.images;
    let poses = out.join("poses");
    if poses.exists() {
        // an earlier run's poses/ (its frames may differ)
        std::fs::remove_dir_all(&poses).with_context(|| format!("clearing {}", poses.display()))?;
    }
    write_dataset(refined, &out.join("poses"), Some(&out.join("depth")), Some(&out.join("points.ply")), mode)
        .with_context(|| format!("writing {}", out.join("poses").display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placed_files_read_back_in_every_mode_and_symlinks_are_relative() {
        let tmp = tempfile::tempdir().unwrap();
        let src = tmp.path().join("a/src.txt");
        std::fs::create_dir_all(src.parent().unwrap()).unwrap();
        std::fs::write(&src, b"x1").unwrap();
        for (mode, name) in [(LinkMode::Copy, "c"), (LinkMode::Hardlink, "h"), (LinkMode::Symlink, "s")] {
            let dst = tmp.path().join("b/sub").join(name);
            place(&src, &dst, mode).unwrap();
            // placing again replaces
            place(&src, &dst, mode).unwrap();
            assert_eq!(std::fs::read(&dst).unwrap(), b"x1", "{mode:?}");
            assert_eq!(dst.symlink_metadata().unwrap().file_type().is_symlink(), mode == LinkMode::Symlink);
        }
        assert_eq!(std::fs::read_link(tmp.path().join("b/sub/s")).unwrap(), Path::new("../../a/src.txt"));
        // the whole folder moved: the relative link still reads
        let moved = tmp.path().join("moved");
        std::fs::create_dir(&moved).unwrap();
        std::fs::rename(tmp.path().join("a"), moved.join("a")).unwrap();
        std::fs::rename(tmp.path().join("b"), moved.join("b")).unwrap();
        assert_eq!(std::fs::read(moved.join("b/sub/s")).unwrap(), b"x1");
    }
}
