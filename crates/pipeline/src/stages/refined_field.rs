//! Stage 3a, refined field: the field trained again at Mv-CG's refined poses, its NeRF-level samples drawn
//! around the supervisory depth d^ (`[field]` with its depth guidance, docs/method.md section 9); with
//! `[backbone] kind = "3dgs"` the Gaussians with the depth loss on d^ weighted by its sigma.

use super::coarse_field::train_field;
use super::{Outcome, StageDef};

pub const STAGE: StageDef = StageDef {
    name: "refined_field",
    inputs: &["completion", "mvcg"],
    config: crate::backbone::refined_stage_config,
    body: |cx, dir, notes| {
        let priors = cx.priors()?;
        let b = &cx.cfg.backbone;
        if b.kind == crate::backbone::BackboneKind::Gaussians {
            crate::backbone::train_gaussians(cx.refined_scene()?, &b.gs, cx.progress, Some(&priors), dir, notes)?;
            return Ok(Outcome::Done);
        }
        let field = crate::backbone::field_of(cx.cfg);
        train_field(cx.refined_scene()?, &field, cx.progress, Some(&priors), dir, notes)?;
        Ok(Outcome::Done)
    },
};
