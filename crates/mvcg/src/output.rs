//! Writing the Mv-CG results as a data set, the one writer of them (the `nevstereo mvcg` command and the
//! pipeline's `mvcg` stage):
//! - `sparse/0/` (COLMAP text) and `transforms.json` with the refined poses, the image paths relative to the
//!   folder (the images are copied to `images/`) and each frame's `depth_file_path` (`depth/<stem>.png`, mm);
//! - `depth/<stem>.exr` (filtered, corrected depth in metres, 0 where rejected), `depth/<stem>.png` (16-bit, mm)
//!   and `depth/preview/<stem>.png`;
//! - `confidence/<stem>.exr` (`votes / N`) and `confidence/<stem>.png` (preview over 0..1);
//! - `mvcg_log.jsonl` (one [`StepLog`](crate::StepLog) a line), `views.json` (the [`ViewReport`](crate::ViewReport)s)
//!   and `mvcg_report.json` (the summary with the configuration).

use crate::{MvcgConfig, MvcgOutput};
use nevstereo_io::{IoError, Scene, image_io, write_atomic};
use std::path::Path;

/// Writes everything into `out_dir` and returns the run's [`notes`]. `scene` is the input scene (same frame order as
/// the Mv-CG views); the written scene is it with the refined poses, without depth GT and sparse points (those
/// belong to the input).
pub fn write_outputs(
    out_dir: &Path,
    scene: &Scene,
    out: &MvcgOutput,
    cfg: &MvcgConfig,
) -> Result<Vec<String>, IoError> {
    let json_err = |e: serde_json::Error| IoError::format(out_dir, e.to_string());
    let mut s = scene.clone();
    for (f, p) in s.frames.iter_mut().zip(&out.poses) {
        f.pose = Some(*p);
        f.depth_gt = None;
    }
    s.points = None;
    s.root = out_dir.to_path_buf();
    // the images travel with the data set (COLMAP text stores names only, relative to `images/`)
    for f in s.frames.iter_mut() {
        if f.image.is_file() {
            let dst = out_dir.join("images").join(&f.name);
            let bytes = std::fs::read(&f.image).map_err(|e| IoError::io(&f.image, e))?;
            write_atomic(&dst, &bytes)?;
            f.image = dst;
        } else {
            tracing::warn!("frame '{}': image {} not found; not copied", f.name, f.image.display());
        }
    }
    nevstereo_io::colmap::write_text(&s, &out_dir.join("sparse").join("0"))?;
    let (depth_dir, conf_dir) = (out_dir.join("depth"), out_dir.join("confidence"));
    // transforms.json names each frame's depth (16-bit PNG in mm, nerfstudio's `depth_file_path` convention)
    for f in s.frames.iter_mut() {
        f.depth_gt = Some(nevstereo_io::DepthRef { path: depth_dir.join(format!("{}.png", f.stem())), scale: 1e-3 });
    }
    nevstereo_io::transforms::write(&s, &out_dir.join("transforms.json"))?;
    for (i, f) in s.frames.iter().enumerate() {
        let stem = f.stem();
        image_io::write_depth_exr(&depth_dir.join(format!("{stem}.exr")), &out.depth[i])?;
        image_io::write_depth_png16(&depth_dir.join(format!("{stem}.png")), &out.depth[i])?;
        image_io::write_preview(&depth_dir.join("preview").join(format!("{stem}.png")), &out.depth[i], None, None)?;
        image_io::write_exr(&conf_dir.join(format!("{stem}.exr")), &out.confidence[i])?;
        image_io::write_preview(&conf_dir.join(format!("{stem}.png")), &out.confidence[i], Some(0.0), Some(1.0))?;
    }
    let mut log = String::new();
    for l in &out.log {
        log.push_str(&serde_json::to_string(l).map_err(json_err)?);
        log.push('\n');
    }
    write_atomic(&out_dir.join("mvcg_log.jsonl"), log.as_bytes())?;
    write_atomic(&out_dir.join("views.json"), &serde_json::to_vec_pretty(&out.views).map_err(json_err)?)?;
    let report = serde_json::json!({
        "photometric": out.photometric,
        "photometric_note": out.photometric_note,
        "kept_fraction": out.kept_fraction,
        "seconds": out.seconds,
        "seconds_per_step": out.seconds_per_step,
        "reverted_intervals": out.reverted_intervals,
        "config": cfg,
        "views": out.views,
    });
    write_atomic(&out_dir.join("mvcg_report.json"), &serde_json::to_vec_pretty(&report).map_err(json_err)?)?;
    Ok(notes(out))
}

/// The notes of a run (for a stage manifest or a terminal): the kept fraction with the photometric note, and one
/// `warning: view NAME: flags` line per flagged view.
pub fn notes(out: &MvcgOutput) -> Vec<String> {
    let mut n = vec![format!("kept {:.1}% of the stereo pixels; {}", 100.0 * out.kept_fraction, out.photometric_note)];
    for v in out.views.iter().filter(|v| !v.flags.is_empty()) {
        n.push(format!("warning: view {}: {}", v.name, v.flags.join(", ")));
    }
    n
}
