//! Stage 3c, R2 stereo: the matcher on every R2 pair gives the final depth, and Mv-CG's voting with the
//! refined poses its multi-view confidence (`[matcher]`, `[final_confidence]`, the neighbours of `[mvcg]`).

use super::context::{cameras_of, poses_of, read_depths};
use super::r1_stereo::match_pairs;
use super::{Outcome, StageCtx, StageDef, json};
use crate::config::FinalConfidenceConfig;
use anyhow::Result;
use nevstereo_geom::{DepthMap, Image};
use nevstereo_io::{Scene, image_io};
use std::path::Path;

pub const STAGE: StageDef = StageDef {
    name: "r2_stereo",
    inputs: &["r2_pairs"],
    config: |c| {
        json(&serde_json::json!({"matcher": c.matcher, "final_confidence": c.final_confidence, "mvcg": c.mvcg}))
    },
    body: |cx, dir, notes| body(cx, dir, notes),
};

/// The confidence a pixel needs to be fused into the mesh (`min_votes` of the `num_neighbors` votes).
pub fn min_confidence(cfg: &crate::config::RunConfig) -> f32 {
    cfg.final_confidence.min_votes as f32 / cfg.mvcg.num_neighbors.max(1) as f32 - 1e-4
}

fn body(cx: &StageCtx, dir: &Path, notes: &mut Vec<String>) -> Result<Outcome> {
    let refined = cx.refined_scene()?;
    let scene = cx.scene()?;
    match_pairs(refined, cx.dir("r2_pairs")?, &cx.cfg.matcher, dir, notes)?;
    let depth = read_depths(dir, scene)?;
    let conf = final_confidence(refined, &depth, &cx.cfg.mvcg, &cx.cfg.final_confidence);
    let min_conf = min_confidence(cx.cfg);
    let (mut kept, mut valid) = (0usize, 0usize);
    for ((f, c), d) in scene.frames.iter().zip(&conf).zip(&depth) {
        let stem = f.stem();
        image_io::write_exr(&dir.join("confidence").join(format!("{stem}.exr")), c)?;
        image_io::write_preview(&dir.join("confidence").join(format!("{stem}.png")), c, Some(0.0), Some(1.0))?;
        valid += d.data.iter().filter(|&&z| DepthMap::valid_depth(z)).count();
        kept += d.data.iter().zip(&c.data).filter(|(z, c)| DepthMap::valid_depth(**z) && **c >= min_conf).count();
    }
    notes.push(format!(
        "multi-view confidence: {:.1}% of the depth pixels have >= {} votes (fused into the mesh)",
        100.0 * kept as f64 / valid.max(1) as f64,
        cx.cfg.final_confidence.min_votes
    ));
    Ok(Outcome::Done)
}

/// Multi-view confidence of the final depth maps (the voting of Mv-CG, docs/method.md section 7, with the
/// refined poses and the thresholds of `fc`): `votes / N` per pixel.
fn final_confidence(
    scene: &Scene,
    depths: &[DepthMap],
    cfg: &nevstereo_mvcg::MvcgConfig,
    fc: &FinalConfidenceConfig,
) -> Vec<Image<f32>> {
    let cams = cameras_of(scene);
    let poses = poses_of(scene);
    let usable: Vec<bool> = depths.iter().map(|d| d.data.iter().any(|&z| DepthMap::valid_depth(z))).collect();
    let (nb, _) = nevstereo_mvcg::neighbours::select_neighbours(
        &poses,
        &usable,
        scene.points.as_ref(),
        cfg.num_neighbors,
        cfg.max_axis_angle_deg,
        cfg.min_shared_points,
    );
    let views: Vec<nevstereo_mvcg::vote::VoteView> = (0..depths.len())
        .map(|i| nevstereo_mvcg::vote::VoteView { cam: &cams[i], pose: &poses[i], depth: &depths[i] })
        .collect();
    let votes = nevstereo_mvcg::vote::vote_all(&views, &nb, fc.tau_depth, fc.tau_reproj);
    votes
        .iter()
        .zip(depths)
        .map(|(v, d)| nevstereo_mvcg::vote::confidence_map(v, d.width, d.height, cfg.num_neighbors))
        .collect()
}
