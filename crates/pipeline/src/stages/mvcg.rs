//! Stage 2c, Mv-CG: consistency voting and the joint pose and depth optimisation on the R1 stereo depth, with
//! the coarse field's photometric term (`[mvcg]`, docs/method.md section 7).

use super::{Outcome, StageCtx, StageDef, json};
use anyhow::Result;
use nevstereo_geom::ViewRenderer;
use std::path::Path;

pub const STAGE: StageDef = StageDef {
    name: "mvcg",
    inputs: &["r1_stereo", "coarse_field"],
    config: |c| json(&c.mvcg),
    body: |cx, dir, notes| body(cx, dir, notes),
};

fn body(cx: &StageCtx, dir: &Path, notes: &mut Vec<String>) -> Result<Outcome> {
    let scene = cx.scene()?;
    let r1_depth = cx.depths("r1_stereo", "")?;
    let coarse = cx.renderer("coarse_field")?;
    let views: Vec<nevstereo_mvcg::ViewInput> = (0..scene.frames.len())
        .map(|i| -> Result<_> {
            Ok(nevstereo_mvcg::ViewInput {
                name: scene.frames[i].name.clone(),
                camera: scene.pinhole(i),
                pose: scene.frames[i].pose.unwrap_or_default(),
                depth: r1_depth[i].clone(),
                image: Some(nevstereo_io::load_rgb(scene, i)?),
            })
        })
        .collect::<Result<_>>()?;
    let o =
        nevstereo_mvcg::run(&views, scene.points.as_ref(), Some(coarse.as_ref() as &dyn ViewRenderer), &cx.cfg.mvcg)?;
    notes.extend(nevstereo_mvcg::write_outputs(dir, scene, &o, &cx.cfg.mvcg)?);
    Ok(Outcome::Done)
}
