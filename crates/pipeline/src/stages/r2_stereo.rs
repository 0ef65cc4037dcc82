//! Stage 3c, R2 stereo: the matcher on every R2 pair gives the R2 stereo depth (`stereo/`), Mv-CG's voting with
//! the refined poses its multi-view confidence (`[matcher]`, `[final_confidence]`, the neighbours of `[mvcg]`),
//! and the rule of `[final_depth]` the final depth from it and the refined field's own depth.

use super::context::{cameras_of, poses_of, read_depths, write_depth_set};
use super::final_rule::final_depth;
use super::r1_stereo::match_pairs;
use super::{Outcome, StageCtx, StageDef, json};
use crate::config::FinalDepthRule;
use anyhow::Result;
use nevstereo_geom::DepthMap;
use nevstereo_io::image_io;
use std::path::Path;

pub const STAGE: StageDef = StageDef {
    name: "r2_stereo",
    inputs: &["r2_pairs", "refined_field"],
    config: |c| {
        json(&serde_json::json!({"matcher": c.matcher, "final_confidence": c.final_confidence, "mvcg": c.mvcg,
            "final_depth": c.final_depth}))
    },
    body: |cx, dir, notes| body(cx, dir, notes),
};

fn body(cx: &StageCtx, dir: &Path, notes: &mut Vec<String>) -> Result<Outcome> {
    let refined = cx.refined_scene()?;
    let scene = cx.scene()?;
    let stereo_dir = dir.join("stereo");
    match_pairs(refined, cx.dir("r2_pairs")?, &cx.cfg.matcher, &stereo_dir, notes)?;
    let depth = read_depths(&stereo_dir, scene)?;
    let field_depth = match cx.cfg.final_depth.rule {
        FinalDepthRule::Stereo => None,
        FinalDepthRule::ConfidentStereo => Some(cx.depths("refined_field", "depth")?),
    };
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
    let (mut kept, mut valid, mut from_field, mut total) = (0usize, 0usize, 0usize, 0usize);
    for (i, ((f, c), d)) in scene.frames.iter().zip(&conf).zip(&depth).enumerate() {
        let stem = f.stem();
        let mask = nevstereo_mvcg::min_votes_mask(c, &cx.cfg.mvcg, fc);
        let fin = match &field_depth {
            None => d.clone(),
            Some(fd) => final_depth(d, &fd[i], c, cx.cfg.mvcg.num_neighbors, fc, &cx.cfg.final_depth)?,
        };
        if let Some(fd) = &field_depth {
            from_field +=
                fin.data.iter().zip(&fd[i].data).filter(|(z, f)| DepthMap::valid_depth(**z) && z == f).count();
        }
        total += fin.data.len();
        write_depth_set(dir, &stem, &fin, true)?;
        image_io::write_exr(&dir.join("confidence").join(format!("{stem}.exr")), c)?;
        image_io::write_preview(&dir.join("confidence").join(format!("{stem}.png")), c, Some(0.0), Some(1.0))?;
        valid += d.data.iter().filter(|&&z| DepthMap::valid_depth(z)).count();
        kept += d.data.iter().zip(&mask).filter(|(z, m)| DepthMap::valid_depth(**z) && **m).count();
    }
    if field_depth.is_some() {
        let fdc = &cx.cfg.final_depth;
        let agree = fdc.max_rel_diff.map(|t| format!(" and agrees with the field within {:.0}%", 100.0 * t));
        notes.push(format!(
            "final depth: {} x R2 stereo + {} x refined field where the stereo has >= {} votes{}, the refined \
             field's depth elsewhere ({:.1}% of pixels)",
            fdc.stereo_weight,
            1.0 - fdc.stereo_weight,
            fc.min_votes,
            agree.unwrap_or_default(),
            100.0 * from_field as f64 / total.max(1) as f64
        ));
    }
    notes.push(format!(
        "multi-view confidence: {:.1}% of the depth pixels have >= {} votes (fused into the mesh)",
        100.0 * kept as f64 / valid.max(1) as f64,
        fc.min_votes
    ));
    Ok(Outcome::Done)
}
