//! Stage 2a, R1 pairs: a rectified stereo pair rendered by the coarse field at every camera (`[pairs]`,
//! docs/method.md section 5); with `[pairs] views = K > 1`, K - 1 more second images at other baselines and
//! sides (`nevstereo_stereo::multi`).

use super::context::{poses_of, write_depth_set, write_json};
use super::{Outcome, StageDef, json};
use anyhow::{Context, Result};
use nalgebra::Vector3;
use nevstereo_geom::{DepthMap, DepthPrior, Image, Pinhole, Pose, ViewRenderer};
use nevstereo_io::{Scene, image_io};
use nevstereo_stereo::rig::Rotation;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const STAGE: StageDef = StageDef {
    name: "r1_pairs",
    inputs: &["coarse_field"],
    config: |c| json(&c.pairs),
    body: |cx, dir, notes| {
        let field = cx.renderer("coarse_field")?;
        let extra = extra_renderer(cx, "coarse_field")?;
        render_pairs(cx.scene()?, field.as_ref(), extra.as_deref(), &cx.cfg.pairs, None, dir, notes)?;
        Ok(Outcome::Done)
    },
};

/// The renderer of the extra views' second images (`[pairs] extra_sample_scale`): `field` at that share of its
/// samples per ray; `None` (the field itself) at 1 or with one view per camera.
pub fn extra_field(
    field: &nevstereo_field::TrainedField,
    cfg: &nevstereo_stereo::rig::PairConfig,
) -> Result<Option<nevstereo_field::TrainedField>> {
    if cfg.views <= 1 || cfg.extra_sample_scale == 1.0 {
        return Ok(None);
    }
    let f = field.with_sample_scale(cfg.extra_sample_scale).context("[pairs] extra_sample_scale")?;
    Ok(Some(f))
}

/// [`extra_field`] of a field stage's trained backbone; the 3dgs backbone has no samples per ray to scale, so a
/// scale other than 1 is refused with it.
pub(super) fn extra_renderer(cx: &super::context::StageCtx, stage: &str) -> Result<Option<Box<dyn ViewRenderer>>> {
    let cfg = &cx.cfg.pairs;
    if cfg.views <= 1 || cfg.extra_sample_scale == 1.0 {
        return Ok(None);
    }
    if cx.cfg.backbone.kind == crate::backbone::BackboneKind::Gaussians {
        anyhow::bail!(
            "[pairs] extra_sample_scale = {} applies to a radiance field's samples per ray; the 3dgs backbone \
             has none (set it to 1)",
            cfg.extra_sample_scale
        );
    }
    let extra = extra_field(&cx.field(stage)?, cfg)?;
    Ok(extra.map(|f| Box::new(f) as Box<dyn ViewRenderer>))
}

/// Per-view facts of a stereo pair, kept in `pairs.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PairInfo {
    pub name: String,
    pub camera: Pinhole,
    pub view_camera: Pinhole,
    pub rotation: Rotation,
    pub baseline: f64,
    pub z_ref: f64,
    pub z_ref_source: String,
    pub max_disp: u32,
    /// The other virtual views of the camera (`[pairs] views > 1`), in order; the first pair is the one above.
    #[serde(default)]
    pub extra: Vec<ExtraView>,
}

/// One more virtual view of a camera: its second image `<stem>_v<k>_right.png` (k = 1, 2, ...) pairs with the
/// reference image `<stem>_left.png` rotated to `rotation`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ExtraView {
    pub rotation: Rotation,
    pub camera: Pinhole,
    pub baseline: f64,
    pub max_disp: u32,
}

impl PairInfo {
    /// The geometry of the first pair (`k = 0`) or of extra view `k`.
    pub fn geometry(&self, k: usize) -> nevstereo_stereo::multi::PairGeometry {
        let (rotation, camera, baseline, max_disp) = match k {
            0 => (self.rotation, self.camera, self.baseline, self.max_disp),
            _ => {
                let e = &self.extra[k - 1];
                (e.rotation, e.camera, e.baseline, e.max_disp)
            }
        };
        nevstereo_stereo::multi::PairGeometry { view_camera: self.view_camera, camera, rotation, baseline, max_disp }
    }
}

/// The file of the second image of view `k` of a camera (0: the first pair's).
pub fn right_file(stem: &str, k: usize) -> String {
    if k == 0 { format!("{stem}_right.png") } else { format!("{stem}_v{k}_right.png") }
}

/// Renders a rectified pair at every camera of `scene` into `dir` (`<stem>_left.png`, `<stem>_right.png`,
/// `field_depth/<stem>.exr`, `pairs.json`), and the second images of the other views (`<stem>_v<k>_right.png`)
/// when `cfg.views > 1` (by `extra` when given, else by `renderer`).
pub fn render_pairs(
    scene: &Scene,
    renderer: &dyn ViewRenderer,
    extra: Option<&dyn ViewRenderer>,
    cfg: &nevstereo_stereo::rig::PairConfig,
    priors: Option<&[(DepthMap, Image<f32>)]>,
    dir: &Path,
    notes: &mut Vec<String>,
) -> Result<()> {
    let poses = poses_of(scene);
    // sparse points seen in each view (their tracks)
    let mut seen: Vec<Vec<Vector3<f64>>> = vec![vec![]; scene.frames.len()];
    if let Some(pts) = &scene.points {
        for p in &pts.points {
            for (fi, _) in &p.track {
                if *fi < seen.len() {
                    seen[*fi].push(p.xyz);
                }
            }
        }
    }
    let infos: Vec<PairInfo> = (0..scene.frames.len())
        .into_par_iter()
        .map(|i| -> Result<PairInfo> {
            crate::interrupt::check()?;
            let f = &scene.frames[i];
            let others: Vec<Pose> = poses.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, p)| *p).collect();
            let pts = (!seen[i].is_empty()).then_some(seen[i].as_slice());
            let prior = priors.map(|p| DepthPrior { depth: p[i].0.clone(), sigma: p[i].1.clone() });
            let views = nevstereo_stereo::multi::synthesize_views_with(
                renderer,
                extra.unwrap_or(renderer),
                &scene.pinhole(i),
                &poses[i],
                &others,
                pts,
                prior.as_ref(),
                cfg,
            )
            .with_context(|| format!("rendering the stereo pairs of {}", f.name))?;
            let stem = f.stem();
            let mut extra = vec![];
            for (k, v) in views.iter().enumerate().skip(1) {
                image_io::write_rgb_png(&dir.join(right_file(&stem, k)), &v.right)?;
                extra.push(ExtraView {
                    rotation: v.rotation,
                    camera: v.camera,
                    baseline: v.baseline,
                    max_disp: v.max_disp,
                });
            }
            let pair = views.into_iter().next().context("no pair rendered")?;
            image_io::write_rgb_png(&dir.join(format!("{stem}_left.png")), &pair.left.rgb)?;
            image_io::write_rgb_png(&dir.join(right_file(&stem, 0)), &pair.right)?;
            write_depth_set(&dir.join("field_depth"), &stem, &pair.to_view(&pair.left.depth), false)?;
            Ok(PairInfo {
                name: f.name.clone(),
                camera: pair.camera,
                view_camera: pair.view_camera,
                rotation: pair.rotation,
                baseline: pair.baseline,
                z_ref: pair.z_ref,
                z_ref_source: pair.z_ref_source,
                max_disp: pair.max_disp,
                extra,
            })
        })
        .collect::<Result<_>>()?;
    let rotated = infos.iter().filter(|p| p.rotation != Rotation::R0).count();
    notes.push(format!("{} pairs ({} with a rotated shift direction)", infos.len(), rotated));
    if cfg.views > 1 {
        let n: usize = infos.iter().map(|p| p.extra.len()).sum();
        notes.push(format!(
            "multi-baseline: {n} more virtual views ({} per camera; their second images at {} of the field's \
             samples per ray)",
            cfg.views - 1,
            cfg.extra_sample_scale
        ));
    }
    write_json(&dir.join("pairs.json"), &infos)
}
