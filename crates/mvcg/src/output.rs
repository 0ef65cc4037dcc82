//! Writing the Mv-CG results as a data set: refined poses (COLMAP text `sparse/0/` and `transforms.json`),
//! the images (copied), filtered depth maps (EXR + 16-bit PNG), confidence maps (EXR + PNG previews), the step log (JSON lines)
//! and a report.

use crate::{MvcgConfig, MvcgOutput};
use nevstereo_io::{IoError, Scene, image_io, write_atomic};
use std::path::Path;

/// Writes everything into `out_dir`. `scene` is the input scene (same frame order as the Mv-CG views);
/// the written scene is it with the refined poses, without depth GT and sparse points (those belong to the input).
pub fn write_outputs(out_dir: &Path, scene: &Scene, out: &MvcgOutput, cfg: &MvcgConfig) -> Result<(), IoError> {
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
    nevstereo_io::transforms::write(&s, &out_dir.join("transforms.json"))?;
    for (i, f) in s.frames.iter().enumerate() {
        let stem = f.stem();
        image_io::write_depth_exr(&out_dir.join("depth").join(format!("{stem}.exr")), &out.depth[i])?;
        image_io::write_depth_png16(&out_dir.join("depth").join(format!("{stem}.png")), &out.depth[i])?;
        image_io::write_exr(&out_dir.join("confidence").join(format!("{stem}.exr")), &out.confidence[i])?;
        image_io::write_preview(
            &out_dir.join("previews").join(format!("confidence_{stem}.png")),
            &out.confidence[i],
            Some(0.0),
            Some(1.0),
        )?;
        image_io::write_preview(
            &out_dir.join("previews").join(format!("depth_{stem}.png")),
            &out.depth[i],
            None,
            None,
        )?;
    }
    let mut log = String::new();
    for l in &out.log {
        log.push_str(&serde_json::to_string(l).map_err(|e| IoError::format(out_dir, e.to_string()))?);
        log.push('\n');
    }
    write_atomic(&out_dir.join("mvcg_log.jsonl"), log.as_bytes())?;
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
    let txt = serde_json::to_string_pretty(&report).map_err(|e| IoError::format(out_dir, e.to_string()))?;
    write_atomic(&out_dir.join("mvcg_report.json"), txt.as_bytes())
}
