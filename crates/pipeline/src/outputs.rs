//! The run's products in the output folder's top level (docs/method.md section 0).

use crate::stages::StageCtx;
use crate::stages::context::read_depths;
use anyhow::{Context, Result};
use nevstereo_io::image_io;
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

/// Writes the run's products into the output folder's top level: the refined poses, the final depth (EXR in
/// metres, 16-bit PNG in mm, previews), its confidence, the mesh, the points and the refined field.
pub fn collect_outputs(cx: &StageCtx) -> Result<()> {
    let out = cx.out;
    let refined = cx.refined_scene()?;
    crate::data::write_layout(refined, &out.join("poses"))?;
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
    copy_dir(&cx.dir("refined_field")?.join("field"), &out.join("field"))?;
    Ok(())
}
