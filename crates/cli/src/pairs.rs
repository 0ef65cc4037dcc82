//! `nevstereo pairs --synth KIND --out DIR`: renders the rectified stereo pair of every view (SPEC.md section 5)
//! and writes the images, intrinsics, poses, baseline, direction and disparity range per view.
//!
//! The pair synthesis runs on any `ViewRenderer`; this command drives it with the synthetic ray tracer.
//! The trained-field variant (`nevstereo pairs CKPT --data DATA`) is [`write_pairs`] over the field crate's
//! checkpoint (`TrainedField::load`), wired when the field branch is merged.

use anyhow::{Context, Result};
use clap::Args;
use nevstereo_geom::{Pinhole, Pose, ViewRenderer};
use nevstereo_io::image_io;
use nevstereo_stereo::{PairConfig, rig};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Arguments of `nevstereo pairs`.
#[derive(Args, Debug)]
pub struct PairsArgs {
    /// Synthetic scene rendered by the ray tracer: tabletop, room or textureless-wall.
    #[arg(long)]
    pub synth: String,
    /// Number of views on an orbit around the scene.
    #[arg(long, default_value_t = 8)]
    pub views: usize,
    /// Image width (height = 3/4 of it).
    #[arg(long, default_value_t = 320)]
    pub width: u32,
    /// Disparity at the reference depth as a fraction of the width.
    #[arg(long, default_value_t = 0.1)]
    pub disparity_frac: f64,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Print a JSON summary on the last line.
    #[arg(long)]
    pub json: bool,
}

fn cam_json(c: &Pinhole) -> Value {
    json!({"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, "width": c.width, "height": c.height})
}

fn pose_json(p: &Pose) -> Value {
    let m = p.to_matrix();
    json!((0..4).map(|r| (0..4).map(|c| m[(r, c)]).collect::<Vec<f64>>()).collect::<Vec<_>>())
}

/// Renders and writes the pairs of `scene`'s frames: `<stem>_left.png`, `<stem>_right.png` (the pair's rotated
/// frame, second camera to the right) and `pairs.json` (per view: cameras, camera-to-world poses, baseline,
/// shift direction in the view, rotation, Z_ref and its source, disparity range). Returns the JSON.
pub fn write_pairs(
    renderer: &dyn ViewRenderer,
    scene: &nevstereo_io::Scene,
    out: &Path,
    cfg: &PairConfig,
) -> Result<Value> {
    let idx: Vec<usize> = (0..scene.frames.len()).collect();
    let pairs = rig::synthesize_scene_pairs(renderer, scene, &idx, cfg).context("synthesizing the stereo pairs")?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut views = Vec::new();
    for (i, p) in idx.iter().zip(&pairs) {
        let stem = scene.frames[*i].stem();
        let (l, r) = (out.join(format!("{stem}_left.png")), out.join(format!("{stem}_right.png")));
        image_io::write_rgb_png(&l, &p.left.rgb).with_context(|| format!("writing {}", l.display()))?;
        image_io::write_rgb_png(&r, &p.right).with_context(|| format!("writing {}", r.display()))?;
        views.push(json!({
            "name": scene.frames[*i].name, "left": l, "right": r,
            "camera": cam_json(&p.camera), "view_camera": cam_json(&p.view_camera),
            "left_pose": pose_json(&p.left_pose), "right_pose": pose_json(&p.right_pose),
            "view_pose": pose_json(&p.view_pose),
            "baseline": p.baseline, "direction": p.rotation.name(), "rotation": p.rotation,
            "z_ref": p.z_ref, "z_ref_source": p.z_ref_source, "max_disp": p.max_disp,
        }));
    }
    let j = json!({"pairs": views, "config": cfg});
    let path = out.join("pairs.json");
    nevstereo_io::write_atomic(&path, serde_json::to_string_pretty(&j)?.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(j)
}

/// Runs the command.
pub fn run(a: PairsArgs) -> Result<()> {
    let kind: nevstereo_synth::SceneKind = a.synth.parse()?;
    let synth = nevstereo_synth::SynthScene::new(kind, 0);
    let cam = nevstereo_synth::SynthScene::default_camera(a.width, (a.width * 3 / 4).max(1));
    let poses = synth.trajectory(nevstereo_synth::Trajectory::Orbit, a.views.max(2), 0);
    let sparse = synth.sparse_points(&poses, &cam, 4000);
    let scene = nevstereo_io::Scene {
        format: "synth".into(),
        cameras: vec![nevstereo_geom::Camera::from_pinhole(&cam)],
        frames: poses
            .iter()
            .enumerate()
            .map(|(i, p)| nevstereo_io::Frame {
                name: format!("view_{i:03}.png"),
                image: PathBuf::new(),
                camera: 0,
                pose: Some(*p),
                depth_gt: None,
            })
            .collect(),
        points: Some(sparse),
        ..Default::default()
    };
    let cfg = PairConfig { disparity_frac: a.disparity_frac, ..Default::default() };
    let j = write_pairs(&synth, &scene, &a.out, &cfg)?;
    let n = j["pairs"].as_array().map(|v| v.len()).unwrap_or(0);
    if a.json {
        println!("{}", json!({"pairs": n, "out": a.out, "index": a.out.join("pairs.json")}));
    } else {
        println!("{n} stereo pairs -> {}", a.out.display());
    }
    Ok(())
}
