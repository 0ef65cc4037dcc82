//! Stage 2c, Mv-CG: consistency voting and the joint pose and depth optimisation on the R1 stereo depth, with
//! the coarse field's photometric term (`[mvcg]`, docs/method.md section 7).

use super::context::{write_depth_set, write_json};
use super::{Outcome, StageCtx, StageDef, json};
use anyhow::Result;
use nevstereo_geom::ViewRenderer;
use nevstereo_io::image_io;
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
    let coarse = cx.field("coarse_field")?;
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
    let o = nevstereo_mvcg::run(&views, scene.points.as_ref(), Some(&coarse as &dyn ViewRenderer), &cx.cfg.mvcg)?;
    notes.push(format!("kept {:.1}% of the stereo pixels; {}", 100.0 * o.kept_fraction, o.photometric_note));
    let mut refined = scene.clone();
    for (f, p) in refined.frames.iter_mut().zip(&o.poses) {
        f.pose = Some(*p);
    }
    crate::data::write_layout(&refined, dir)?;
    for (i, f) in scene.frames.iter().enumerate() {
        write_depth_set(&dir.join("depth"), &f.name, &o.depth[i], true)?;
        let stem = f.stem();
        image_io::write_exr(&dir.join("confidence").join(format!("{stem}.exr")), &o.confidence[i])?;
        image_io::write_preview(
            &dir.join("confidence").join(format!("{stem}.png")),
            &o.confidence[i],
            Some(0.0),
            Some(1.0),
        )?;
    }
    for v in o.views.iter().filter(|v| !v.flags.is_empty()) {
        notes.push(format!("warning: view {}: {}", v.name, v.flags.join(", ")));
    }
    let log: Vec<String> = o.log.iter().filter_map(|l| serde_json::to_string(l).ok()).collect();
    nevstereo_io::write_atomic(&dir.join("log.jsonl"), log.join("\n").as_bytes())?;
    write_json(&dir.join("views.json"), &o.views)?;
    Ok(Outcome::Done)
}
