//! Open3D's camera files, written for `nevstereo export --to open3d`: the intrinsic JSON
//! (`PinholeCameraIntrinsic`: `width`, `height`, `intrinsic_matrix` column-major), the camera trajectory JSON
//! (`PinholeCameraTrajectory`: per frame an `extrinsic` world-to-camera matrix, column-major, and its intrinsic)
//! and the Redwood `.log` trajectory (per frame a metadata line `i i i+1` and the camera-to-world matrix), as
//! `o3d.io.read_pinhole_camera_intrinsic` / `read_pinhole_camera_trajectory` read them. Open3D puts pixel centres
//! at integer coordinates, nevstereo at +0.5: the principal point is written 0.5 px less (and
//! [`crate::formats::read_open3d_camera`] adds it back).

use crate::{IoError, Result, Scene, write_atomic};
use nevstereo_geom::Camera;
use serde_json::{Value, json};
use std::path::Path;

/// The `PinholeCameraIntrinsic` JSON of a camera (its pinhole part).
pub fn intrinsic_json(c: &Camera) -> Value {
    let (fx, fy, cx, cy) = c.focal_principal();
    json!({
        "width": c.width,
        "height": c.height,
        "intrinsic_matrix": [fx, 0.0, 0.0, 0.0, fy, 0.0, cx - 0.5, cy - 0.5, 1.0],
    })
}

fn posed(scene: &Scene, path: &Path) -> Result<()> {
    match scene.frames.iter().find(|f| f.pose.is_none()) {
        Some(f) => Err(IoError::format(path, format!("frame '{}' has no pose", f.name))),
        None => Ok(()),
    }
}

/// Writes the intrinsic JSON of camera `k` of the scene.
pub fn write_intrinsic(scene: &Scene, k: usize, path: &Path) -> Result<()> {
    let c = scene.cameras.get(k).ok_or_else(|| IoError::format(path, format!("no camera {k}")))?;
    write_atomic(path, serde_json::to_string_pretty(&intrinsic_json(c)).unwrap_or_default().as_bytes())
}

/// Writes the `PinholeCameraTrajectory` JSON of every frame (in the scene's order).
pub fn write_trajectory_json(scene: &Scene, path: &Path) -> Result<()> {
    posed(scene, path)?;
    let params: Vec<Value> = scene
        .frames
        .iter()
        .map(|f| {
            let w2c = f.pose.unwrap_or_default().inverse().to_matrix();
            json!({
                "class_name": "PinholeCameraParameters",
                "extrinsic": w2c.as_slice(),
                "intrinsic": intrinsic_json(&scene.cameras[f.camera]),
                "version_major": 1,
                "version_minor": 0,
            })
        })
        .collect();
    let v =
        json!({"class_name": "PinholeCameraTrajectory", "parameters": params, "version_major": 1, "version_minor": 0});
    write_atomic(path, serde_json::to_string_pretty(&v).unwrap_or_default().as_bytes())
}

/// Writes the Redwood `.log` trajectory (camera-to-world) of every frame (in the scene's order).
pub fn write_log(scene: &Scene, path: &Path) -> Result<()> {
    posed(scene, path)?;
    let mut s = String::new();
    for (i, f) in scene.frames.iter().enumerate() {
        s.push_str(&format!("{i} {i} {}\n", i + 1));
        let m = f.pose.unwrap_or_default().to_matrix();
        for r in 0..4 {
            s.push_str(&format!("{:.12e} {:.12e} {:.12e} {:.12e}\n", m[(r, 0)], m[(r, 1)], m[(r, 2)], m[(r, 3)]));
        }
    }
    write_atomic(path, s.as_bytes())
}
