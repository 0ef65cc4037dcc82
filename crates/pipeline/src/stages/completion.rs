//! Stage 2d, completion: TSDF of Mv-CG's filtered depth, ray cast into every view, aligned with the dense R1
//! depth, giving the supervisory depth d^ and its sigma (`[completion]`, `[completion_depth]`, docs/method.md
//! section 8).

use super::context::{cameras_of, poses_of, write_depth_set};
use super::{Outcome, StageCtx, StageDef, json};
use crate::config::FusionStageConfig;
use anyhow::{Context, Result};
use nevstereo_geom::DepthMap;
use nevstereo_io::{Scene, image_io};
use std::path::Path;

pub const STAGE: StageDef = StageDef {
    name: "completion",
    inputs: &["mvcg", "r1_stereo"],
    config: |c| json(&serde_json::json!({"completion": c.completion, "completion_depth": c.completion_depth})),
    body: |cx, dir, notes| body(cx, dir, notes),
};

fn body(cx: &StageCtx, dir: &Path, notes: &mut Vec<String>) -> Result<Outcome> {
    let scene = cx.scene()?;
    let refined = cx.refined_scene()?;
    let filtered = cx.depths("mvcg", "depth")?;
    let r1_depth = cx.depths("r1_stereo", "")?;
    let (tsdf, extent) = tsdf_config(&cx.cfg.completion, refined, &filtered)?;
    let cams = cameras_of(scene);
    let poses = poses_of(refined);
    let views: Vec<nevstereo_fusion::CompletionView> = (0..scene.frames.len())
        .map(|i| nevstereo_fusion::CompletionView {
            cam: &cams[i],
            pose: &poses[i],
            filtered: &filtered[i],
            dense: &r1_depth[i],
        })
        .collect();
    let (done, vol) = nevstereo_fusion::complete_views(&views, &tsdf, &cx.cfg.completion_depth)?;
    notes.push(format!("extent {extent:.3}, voxel {:.4}, {} MiB", tsdf.voxel_size, vol.memory_bytes() >> 20));
    let refused = done.iter().filter(|c| c.alignment.is_none()).count();
    if refused > 0 {
        notes.push(format!("warning: affine alignment refused for {refused} views (dense depth used as is)"));
    }
    for (f, c) in scene.frames.iter().zip(&done) {
        let stem = f.stem();
        write_depth_set(&dir.join("depth"), &stem, &c.depth, true)?;
        image_io::write_exr(&dir.join("sigma").join(format!("{stem}.exr")), &c.sigma)?;
        image_io::write_png8(&dir.join("source").join(format!("{stem}.png")), &c.source)?;
    }
    Ok(Outcome::Done)
}

/// Robust scene extent: diagonal of the 2-98 percentile box of back-projected depth points (subsampled).
fn depth_extent(scene: &Scene, depths: &[DepthMap]) -> Option<(f64, f64, f64)> {
    let mut xs = [vec![], vec![], vec![]];
    let mut zs = vec![];
    for (i, d) in depths.iter().enumerate() {
        let c = scene.pinhole(i);
        let pose = scene.frames[i].pose.unwrap_or_default();
        for y in (0..d.height).step_by(4) {
            for x in (0..d.width).step_by(4) {
                let z = d.get(x, y, 0);
                if DepthMap::valid_depth(z) {
                    let p = pose.transform_point(&c.unproject_pixel(x, y, z as f64));
                    for k in 0..3 {
                        xs[k].push(p[k]);
                    }
                    zs.push(z as f64);
                }
            }
        }
    }
    if zs.len() < 10 {
        return None;
    }
    let pct = |v: &mut Vec<f64>, p: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * p) as usize]
    };
    let mut diag = 0.0;
    for v in xs.iter_mut() {
        let (a, b) = (pct(v, 0.02), pct(v, 0.98));
        diag += (b - a) * (b - a);
    }
    let zmax = pct(&mut zs, 0.999);
    let zmin = pct(&mut zs, 0.0);
    Some((diag.sqrt(), zmin, zmax))
}

/// The TSDF settings of a fusion stage for these depth maps: the voxel size from the scene's extent.
pub fn tsdf_config(
    stage: &FusionStageConfig,
    scene: &Scene,
    depths: &[DepthMap],
) -> Result<(nevstereo_fusion::TsdfConfig, f64)> {
    let (extent, zmin, zmax) = depth_extent(scene, depths).context(
        "no valid depth to fuse: the depth maps are (almost) empty; if Mv-CG rejected nearly every pixel, the coarse \
         field's stereo pairs are too poor (more views, larger images or more field iterations help)",
    )?;
    let mut t = stage.tsdf.clone();
    t.voxel_size = extent / stage.voxels_per_extent;
    t.min_depth = (zmin * 0.5).max(1e-6);
    t.max_depth = zmax * 1.05;
    Ok((t, extent))
}
