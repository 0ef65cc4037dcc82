//! Stage 1a, SfM: COLMAP on the ingested images (`[sfm]`), skipped when the data set has poses.

use super::context::write_json;
use super::{Outcome, StageCtx, StageDef, json};
use anyhow::{Context, Result};
use std::path::Path;

pub const STAGE: StageDef = StageDef {
    name: "sfm",
    inputs: &["ingest"],
    config: |c| json(&c.sfm),
    body: |cx, dir, notes| body(cx, dir, notes),
};

fn body(cx: &StageCtx, dir: &Path, notes: &mut Vec<String>) -> Result<Outcome> {
    let ingest_dir = cx.dir("ingest")?;
    let ingested = nevstereo_io::read_scene(ingest_dir).with_context(|| format!("reading {}", ingest_dir.display()))?;
    if ingested.has_poses() {
        notes.push("the data set has poses: SfM not needed".into());
        return Ok(Outcome::NotNeeded);
    }
    let r = crate::sfm::run_sfm(&ingest_dir.join("images"), dir, &cx.cfg.sfm)?;
    notes.push(format!("COLMAP registered {} of {} images, {} points", r.registered, r.images, r.points));
    if !r.unregistered.is_empty() {
        notes.push(format!("warning: not registered: {}", r.unregistered.join(", ")));
    }
    // keep the held-out split for the registered images
    let mut s = nevstereo_io::read_scene(dir)?;
    if let Some(sp) = &ingested.split {
        let have = |n: &String| s.frame_index(n).is_some();
        s.split = Some(nevstereo_io::Split {
            train: sp.train.iter().filter(|n| have(n)).cloned().collect(),
            val: sp.val.iter().filter(|n| have(n)).cloned().collect(),
        });
        crate::data::write_layout(&s, dir)?;
    }
    write_json(&dir.join("sfm_report.json"), &r)?;
    Ok(Outcome::Done)
}
