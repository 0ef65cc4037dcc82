//! Stage 2a, R1 pairs: a rectified stereo pair rendered by the coarse field at every camera (`[pairs]`,
//! docs/method.md section 5).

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
        let field = cx.field("coarse_field")?;
        render_pairs(cx.scene()?, &field, &cx.cfg.pairs, None, dir, notes)?;
        Ok(Outcome::Done)
    },
};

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
}

/// Renders a rectified pair at every camera of `scene` into `dir` (`<stem>_left.png`, `<stem>_right.png`,
/// `field_depth/<stem>.exr`, `pairs.json`).
pub fn render_pairs(
    scene: &Scene,
    renderer: &dyn ViewRenderer,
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
            let pair = nevstereo_stereo::rig::synthesize_pair_with_prior(
                renderer,
                &scene.pinhole(i),
                &poses[i],
                &others,
                pts,
                prior.as_ref(),
                cfg,
            )
            .with_context(|| format!("rendering the stereo pair of {}", f.name))?;
            let stem = f.stem();
            image_io::write_rgb_png(&dir.join(format!("{stem}_left.png")), &pair.left.rgb)?;
            image_io::write_rgb_png(&dir.join(format!("{stem}_right.png")), &pair.right)?;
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
            })
        })
        .collect::<Result<_>>()?;
    let rotated = infos.iter().filter(|p| p.rotation != Rotation::R0).count();
    notes.push(format!("{} pairs ({} with a rotated shift direction)", infos.len(), rotated));
    write_json(&dir.join("pairs.json"), &infos)
}
