//! Stage 3b, R2 pairs: the refined field renders a pair at every refined camera, the left views sampled around
//! their d^, the right views around d^ forward-warped from the left (`[pairs]`, docs/method.md section 9).

use super::r1_pairs::{extra_renderer, render_pairs};
use super::{Outcome, StageDef, json};

pub const STAGE: StageDef = StageDef {
    name: "r2_pairs",
    inputs: &["refined_field", "completion"],
    config: |c| json(&c.pairs),
    body: |cx, dir, notes| {
        let field = cx.renderer("refined_field")?;
        let priors = cx.priors()?;
        notes.push("depth-guided: left views use d^, right views d^ forward-warped from the left".into());
        let extra = extra_renderer(cx, "refined_field")?;
        let scene = cx.refined_scene()?;
        render_pairs(scene, field.as_ref(), extra.as_deref(), &cx.cfg.pairs, Some(&priors), dir, notes)?;
        Ok(Outcome::Done)
    },
};
