//! Stage 0, ingest: the input data set copied into the run folder at the working size (`[ingest]`), with the
//! held-out split when the data set has none.

use super::{Outcome, StageCtx, StageDef, json};
use anyhow::Result;
use std::path::Path;

pub const STAGE: StageDef = StageDef {
    name: "ingest",
    inputs: &["input"],
    config: |c| json(&c.ingest),
    body: |cx, dir, notes| body(cx, dir, notes),
};

fn body(cx: &StageCtx, dir: &Path, notes: &mut Vec<String>) -> Result<Outcome> {
    let cfg = &cx.cfg.ingest;
    let (mut scene, n) = crate::data::ingest_scene(cx.input, dir, cfg.max_width)?;
    notes.extend(n);
    if scene.split.is_none() && cfg.holdout > 0 && scene.frames.len() >= 2 * cfg.holdout {
        scene.split = Some(scene.split_every(cfg.holdout));
        crate::data::write_layout(&scene, dir)?;
    }
    Ok(Outcome::Done)
}
