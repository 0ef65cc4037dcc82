//! Stage 3a, refined field: the field trained again at Mv-CG's refined poses, its NeRF-level samples drawn
//! around the supervisory depth d^ (`[field]` with its depth guidance, docs/method.md section 9).

use super::coarse_field::train_field;
use super::{Outcome, StageDef, json};

pub const STAGE: StageDef = StageDef {
    name: "refined_field",
    inputs: &["completion", "mvcg"],
    config: |c| json(&c.field),
    body: |cx, dir, notes| {
        let priors = cx.priors()?;
        train_field(cx.refined_scene()?, &cx.cfg.field, cx.progress, Some(&priors), dir, notes)?;
        Ok(Outcome::Done)
    },
};
