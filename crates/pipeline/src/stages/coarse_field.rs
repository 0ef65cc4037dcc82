//! Stage 1b, coarse field: the radiance field trained on the images at the input poses (`[field]`), its
//! held-out renders and its own depth of every view; with `[backbone] kind = "3dgs"` the Gaussians instead
//! (`crate::backbone`).

use super::context::write_depth_set;
use super::{Outcome, StageDef};
use anyhow::{Context, Result};
use nevstereo_field::{FieldConfig, TrainOptions, TrainView, TrainedField};
use nevstereo_geom::{DepthMap, Image, ViewRenderer};
use nevstereo_io::{Scene, image_io};
use rayon::prelude::*;
use std::path::Path;

pub const STAGE: StageDef = StageDef {
    name: "coarse_field",
    inputs: &["sfm", "ingest"],
    config: crate::backbone::coarse_stage_config,
    body: |cx, dir, notes| {
        let b = &cx.cfg.backbone;
        if b.kind == crate::backbone::BackboneKind::Gaussians {
            let gs = crate::backbone::coarse_gs(&b.gs);
            crate::backbone::train_gaussians(cx.scene()?, &gs, cx.progress, None, dir, notes)?;
        } else {
            let field = coarse_config(&crate::backbone::field_of(cx.cfg));
            train_field(cx.scene()?, &field, cx.progress, None, dir, notes)?;
        }
        Ok(Outcome::Done)
    },
};

/// The configuration the coarse field trains with: the `[field]` table without the depth guidance, which
/// only a field with a supervisory depth (the refined field) uses.
pub fn coarse_config(field: &FieldConfig) -> FieldConfig {
    FieldConfig { depth_guided: false, guided_share: 0.0, ..field.clone() }
}

/// The training views of a scene (RGB from disk), with optional depth priors.
fn train_views(scene: &Scene, idx: &[usize], priors: Option<&[(DepthMap, Image<f32>)]>) -> Result<Vec<TrainView>> {
    idx.par_iter()
        .map(|&i| {
            let rgb = nevstereo_io::load_rgb(scene, i)?;
            let cam = scene.pinhole(i);
            Ok(TrainView {
                cam,
                pose: scene.frames[i].pose.unwrap_or_default(),
                rgb,
                depth_prior: priors.map(|p| p[i].clone()),
            })
        })
        .collect()
}

/// Trains a field on the scene's training views (with the supervisory depth `priors` when given), saves it
/// into `dir/field`, and writes its depth of every view (`dir/depth`) and its renders of the held-out views
/// (`dir/val`).
pub fn train_field(
    scene: &Scene,
    cfg: &FieldConfig,
    progress: bool,
    priors: Option<&[(DepthMap, Image<f32>)]>,
    dir: &Path,
    notes: &mut Vec<String>,
) -> Result<TrainedField> {
    let train_idx = scene.train_indices();
    let val_idx = scene.val_indices();
    let views = train_views(scene, &train_idx, priors)?;
    let val = train_views(scene, &val_idx, None)?;
    let mut field = nevstereo_field::train(
        &views,
        &val,
        cfg,
        TrainOptions { progress, resume: None },
        &mut crate::interrupt::StopOnInterrupt,
    )?;
    field.save(&dir.join("field"))?;
    notes.push(format!("{} training views, {} held out, {} iterations", views.len(), val.len(), cfg.iters));
    let on = field.use_backend(cfg.backend).context("choosing where the field renders")?;
    notes.push(format!("renders on {on}"));
    write_view_products(scene, &field, dir)?;
    Ok(field)
}

/// A field stage's products of a trained backbone (the field or the Gaussians): its median depth of every view
/// (`dir/depth`, the later stages' prior) and its renders of the held-out views (`dir/val`, the NVS metrics).
pub fn write_view_products(scene: &Scene, renderer: &dyn ViewRenderer, dir: &Path) -> Result<()> {
    let val_idx = scene.val_indices();
    let renders: Vec<_> = (0..scene.frames.len())
        .into_par_iter()
        .map(|i| -> Result<_> {
            crate::interrupt::check()?;
            let f = &scene.frames[i];
            let v = renderer
                .render(&scene.pinhole(i), &f.pose.unwrap_or_default())
                .map_err(|e| anyhow::anyhow!("rendering {}: {e}", f.name))?;
            Ok((i, v))
        })
        .collect::<Result<_>>()?;
    for (i, r) in renders {
        let f = &scene.frames[i];
        write_depth_set(&dir.join("depth"), &f.stem(), &r.depth, false)?;
        if val_idx.contains(&i) {
            image_io::write_rgb_png(&dir.join("val").join(format!("{}.png", f.stem())), &r.rgb)?;
        }
    }
    Ok(())
}
