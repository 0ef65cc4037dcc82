//! Stage 3d, TSDF mesh: the confident pixels of the final depth fused at the refined poses and the mesh
//! extracted (`[mesh]`, docs/method.md section 10); the same pixels back-projected, coloured and
//! voxel-downsampled are the point cloud `points.ply` (`[points]`).

use super::completion::tsdf_config;
use super::context::{cameras_of, poses_of};
use super::{Outcome, StageCtx, StageDef, json};
use anyhow::{Result, bail};
use nevstereo_geom::{DepthMap, Image};
use nevstereo_io::image_io;
use std::path::Path;

pub const STAGE: StageDef = StageDef {
    name: "tsdf_mesh",
    inputs: &["r2_stereo", "mvcg"],
    config: |c| {
        json(&serde_json::json!({
            "mesh": c.mesh, "final_confidence": c.final_confidence, "mvcg": c.mvcg, "points": c.points
        }))
    },
    body: |cx, dir, notes| body(cx, dir, notes),
};

/// The final depth with the pixels below the mesh's confidence set invalid.
fn confident_depth(cx: &StageCtx) -> Result<Vec<DepthMap>> {
    let scene = cx.scene()?;
    let final_depth = cx.depths("r2_stereo", "")?;
    let conf_dir = cx.dir("r2_stereo")?.join("confidence");
    scene
        .frames
        .iter()
        .zip(&final_depth)
        .map(|(f, d)| -> Result<DepthMap> {
            let c = image_io::read_depth(&conf_dir.join(format!("{}.exr", f.stem())), None)?;
            if !c.same_size(d) {
                bail!("{}: confidence map {}x{} but depth {}x{}", f.name, c.width, c.height, d.width, d.height);
            }
            Ok(nevstereo_mvcg::keep_min_votes(d, &c, &cx.cfg.mvcg, &cx.cfg.final_confidence))
        })
        .collect()
}

fn body(cx: &StageCtx, dir: &Path, notes: &mut Vec<String>) -> Result<Outcome> {
    let scene = cx.scene()?;
    let refined = cx.refined_scene()?;
    let depth = confident_depth(cx)?;
    let (mut tsdf, extent) = tsdf_config(&cx.cfg.mesh, refined, &depth)?;
    tsdf.color = true;
    let mut vol = nevstereo_fusion::TsdfVolume::new(tsdf.clone())?;
    let cams = cameras_of(scene);
    let poses = poses_of(refined);
    let rgbs: Vec<Image<f32>> =
        (0..scene.frames.len()).map(|i| nevstereo_io::load_rgb(scene, i)).collect::<Result<_, _>>()?;
    let frames: Vec<nevstereo_fusion::DepthFrame> = (0..scene.frames.len())
        .map(|i| nevstereo_fusion::DepthFrame {
            cam: &cams[i],
            pose: &poses[i],
            depth: &depth[i],
            color: Some(&rgbs[i]),
        })
        .collect();
    vol.check_memory(&frames)?;
    for f in &frames {
        crate::interrupt::check()?;
        vol.integrate(f)?;
    }
    let mesh = nevstereo_fusion::extract_mesh(&vol, &cx.cfg.mesh.mesh);
    if mesh.faces.is_empty() {
        bail!(
            "the TSDF mesh is empty (0 faces, voxel {:.3e} = scene extent {extent:.3} / mesh.voxels_per_extent {}): {} \
             (a lower mesh.voxels_per_extent gives larger voxels); nothing written",
            tsdf.voxel_size,
            cx.cfg.mesh.voxels_per_extent,
            nevstereo_fusion::empty_mesh_reason(&vol, &cx.cfg.mesh.mesh, &frames)
        );
    }
    let pc = &cx.cfg.points;
    let point_voxel = if pc.voxels_per_extent > 0.0 { extent / pc.voxels_per_extent } else { 0.0 };
    let (points, ps) = nevstereo_fusion::depth_points(&frames, point_voxel, pc.normal_max_rel_step);
    notes.push(format!(
        "extent {extent:.3}, voxel {:.4}: {} vertices, {} faces, {} MiB volume",
        tsdf.voxel_size,
        mesh.vertices.len(),
        mesh.faces.len(),
        vol.memory_bytes() >> 20
    ));
    notes.push(format!(
        "points: {} confident pixels in {} voxels of {point_voxel:.4} ({} normals from the view direction)",
        ps.pixels, ps.points, ps.view_normals
    ));
    nevstereo_io::ply::write_mesh(&dir.join("mesh.ply"), &mesh, true)?;
    nevstereo_io::ply::write_points(&dir.join("points.ply"), &points, true)?;
    Ok(Outcome::Done)
}
