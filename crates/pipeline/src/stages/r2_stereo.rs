//! Stage 3c, R2 stereo: the matcher on every R2 pair gives the R2 stereo depth (`stereo/`), Mv-CG's voting with
//! the refined poses its multi-view confidence (`[matcher]`, `[final_confidence]`, the neighbours of `[mvcg]`),
//! and the rule of `[final_depth]` the final depth from it and the refined field's own depth.

use super::context::{cameras_of, poses_of, read_depths, write_depth_set};
use super::r1_stereo::match_pairs;
use super::{Outcome, StageCtx, StageDef, json};
use crate::config::FinalDepthRule;
use anyhow::{Result, bail};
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
            Some(fd) => final_depth(d, &fd[i], &mask, cx.cfg.final_depth.stereo_weight)?,
        };
        from_field += fin.data.iter().zip(&mask).filter(|(z, m)| !**m && DepthMap::valid_depth(**z)).count();
        total += fin.data.len();
        write_depth_set(dir, &stem, &fin, true)?;
        image_io::write_exr(&dir.join("confidence").join(format!("{stem}.exr")), c)?;
        image_io::write_preview(&dir.join("confidence").join(format!("{stem}.png")), c, Some(0.0), Some(1.0))?;
        valid += d.data.iter().filter(|&&z| DepthMap::valid_depth(z)).count();
        kept += d.data.iter().zip(&mask).filter(|(z, m)| DepthMap::valid_depth(**z) && **m).count();
    }
    if field_depth.is_some() {
        notes.push(format!(
            "final depth: {} x R2 stereo + {} x refined field where the stereo has >= {} votes, the refined field's \
             depth elsewhere ({:.1}% of pixels)",
            cx.cfg.final_depth.stereo_weight,
            1.0 - cx.cfg.final_depth.stereo_weight,
            fc.min_votes,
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

/// The `confident_stereo` rule of `[final_depth]` on one view: `w stereo + (1 - w) field` where `confident` (the
/// multi-view confidence's `min_votes` mask) and the stereo depth is valid (the stereo depth alone where the
/// field has none), the field's depth elsewhere (0 where neither has one).
pub fn final_depth(stereo: &DepthMap, field: &DepthMap, confident: &[bool], w: f64) -> Result<DepthMap> {
    if !stereo.same_size(field) || confident.len() != stereo.data.len() {
        bail!(
            "final depth: the stereo depth is {}x{}, the field's {}x{}, the confidence mask has {} pixels",
            stereo.width,
            stereo.height,
            field.width,
            field.height,
            confident.len()
        );
    }
    let data = stereo
        .data
        .iter()
        .zip(&field.data)
        .zip(confident)
        .map(|((&s, &f), &c)| {
            if c && DepthMap::valid_depth(s) {
                if DepthMap::valid_depth(f) { (w * s as f64 + (1.0 - w) * f as f64) as f32 } else { s }
            } else if DepthMap::valid_depth(f) {
                f
            } else {
                0.0
            }
        })
        .collect();
    Ok(DepthMap { data, ..stereo.clone() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confident_stereo_else_field() {
        let s = DepthMap::from_vec(4, 1, 1, vec![1.0, 2.0, 0.0, 4.0]).unwrap();
        let f = DepthMap::from_vec(4, 1, 1, vec![1.5, 2.5, 3.5, f32::NAN]).unwrap();
        let d = final_depth(&s, &f, &[true, false, true, false], 1.0).unwrap();
        assert_eq!(d.data, vec![1.0, 2.5, 3.5, 0.0]);
        // the blend where confident; stereo alone where the field has no depth
        let d = final_depth(&s, &f, &[true, false, true, true], 0.5).unwrap();
        assert_eq!(d.data, vec![1.25, 2.5, 3.5, 4.0]);
        let e = final_depth(&s, &DepthMap::new(3, 1, 1), &[true; 4], 0.5).unwrap_err().to_string();
        assert!(e.contains("4x1") && e.contains("3x1"), "{e}");
    }
}
