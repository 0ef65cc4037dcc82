//! Stage 3c, R2 stereo: the matcher on every R2 pair gives the final depth, and Mv-CG's voting with the
//! refined poses its multi-view confidence (`[matcher]`, `[final_confidence]`, the neighbours of `[mvcg]`).

use super::context::{cameras_of, poses_of, read_depths};
use super::r1_stereo::match_pairs;
use super::{Outcome, StageCtx, StageDef, json};
use anyhow::Result;
use nevstereo_geom::DepthMap;
use nevstereo_io::image_io;
use std::path::Path;

pub const STAGE: StageDef = StageDef {
    name: "r2_stereo",
    inputs: &["r2_pairs"],
    config: |c| {
        json(&serde_json::json!({"matcher": c.matcher, "final_confidence": c.final_confidence, "mvcg": c.mvcg}))
    },
    body: |cx, dir, notes| body(cx, dir, notes),
};

fn body(cx: &StageCtx, dir: &Path, notes: &mut Vec<String>) -> Result<Outcome> {
    let refined = cx.refined_scene()?;
    let scene = cx.scene()?;
    match_pairs(refined, cx.dir("r2_pairs")?, &cx.cfg.matcher, dir, notes)?;
    let depth = read_depths(dir, scene)?;
    // the voting of Mv-CG with the refined poses and the thresholds of [final_confidence]; the TSDF mesh fuses the
    // pixels with at least `min_votes` votes [defined here]: the dense maps stay complete, the mesh is not built
    // from the outliers a matcher leaves on textureless or occluded pixels
    let fc = &cx.cfg.final_confidence;
    let cams = cameras_of(refined);
    let poses = poses_of(refined);
    let views: Vec<nevstereo_mvcg::VoteView> = (0..depth.len())
        .map(|i| nevstereo_mvcg::VoteView { cam: &cams[i], pose: &poses[i], depth: &depth[i] })
        .collect();
    let conf = nevstereo_mvcg::confidence(&views, refined.points.as_ref(), &cx.cfg.mvcg, fc);
    let (mut kept, mut valid) = (0usize, 0usize);
    for ((f, c), d) in scene.frames.iter().zip(&conf).zip(&depth) {
        let stem = f.stem();
        image_io::write_exr(&dir.join("confidence").join(format!("{stem}.exr")), c)?;
        image_io::write_preview(&dir.join("confidence").join(format!("{stem}.png")), c, Some(0.0), Some(1.0))?;
        valid += d.data.iter().filter(|&&z| DepthMap::valid_depth(z)).count();
        let mask = nevstereo_mvcg::min_votes_mask(c, &cx.cfg.mvcg, fc);
        kept += d.data.iter().zip(&mask).filter(|(z, m)| DepthMap::valid_depth(**z) && **m).count();
    }
    notes.push(format!(
        "multi-view confidence: {:.1}% of the depth pixels have >= {} votes (fused into the mesh)",
        100.0 * kept as f64 / valid.max(1) as f64,
        fc.min_votes
    ));
    Ok(Outcome::Done)
}
