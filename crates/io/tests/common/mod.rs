//! Helpers shared by the integration tests of nevstereo-io.
#![allow(dead_code)]

use nalgebra::Vector3;
use nevstereo_geom::{Camera, CameraModel, Pose};
use nevstereo_io::{Frame, Scene, SparsePoint, SparsePoints};
use std::path::Path;

/// A small scene with two cameras (one distorted), three posed frames and four points with tracks.
pub fn small_scene(root: &Path) -> Scene {
    let cams = vec![
        Camera::new(CameraModel::Pinhole, 64, 48, vec![50.5, 51.25, 32.1, 23.9]).unwrap(),
        Camera::new(CameraModel::Opencv, 80, 60, vec![70.0, 71.0, 40.2, 29.8, -0.05, 0.01, 0.001, -0.002]).unwrap(),
    ];
    let mut frames = Vec::new();
    for k in 0..3 {
        let a = k as f64 * 0.3;
        let xi = nalgebra::Vector6::new(0.1 * k as f64, -0.2, 0.3 + a, 0.05, a, -0.1 * a);
        frames.push(Frame {
            name: format!("img_{k:04}.png"),
            image: root.join("images").join(format!("img_{k:04}.png")),
            camera: k % 2,
            pose: Some(Pose::exp(&xi)),
            depth_gt: None,
        });
    }
    let points = (0..4)
        .map(|i| SparsePoint {
            xyz: Vector3::new(i as f64 * 0.25, -0.5 + i as f64 * 0.1, 3.0 + i as f64),
            rgb: [10 * i as u8, 200, 30],
            error: 0.125 * i as f64,
            track: (0..3).filter(|k| (k + i) % 3 != 0).map(|k| (k, [10.5 + i as f64, 20.25 + k as f64])).collect(),
        })
        .collect();
    Scene {
        format: "test".into(),
        root: root.to_path_buf(),
        cameras: cams,
        frames,
        points: Some(SparsePoints { points }),
        gt_mesh: None,
        split: None,
    }
}

/// Largest absolute difference of the 3x4 matrices of two poses.
pub fn pose_diff(a: &Pose, b: &Pose) -> f64 {
    (a.r - b.r).abs().max().max((a.t - b.t).abs().max())
}

/// Asserts that two scenes have the same frames (by name), poses to `tol`, and identical cameras.
pub fn assert_same_poses_and_cameras(a: &Scene, b: &Scene, tol: f64) {
    assert_eq!(a.frames.len(), b.frames.len());
    for fa in &a.frames {
        let j = b.frame_index(&fa.name).unwrap_or_else(|| panic!("frame {} lost", fa.name));
        let fb = &b.frames[j];
        let d = pose_diff(fa.pose.as_ref().unwrap(), fb.pose.as_ref().unwrap());
        assert!(d < tol, "{}: pose differs by {d}", fa.name);
        assert_eq!(a.cameras[fa.camera], b.cameras[fb.camera], "{}: camera differs", fa.name);
    }
}

/// Writes a small RGB PNG.
pub fn write_png(path: &Path, w: u32, h: u32) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x * 7) as u8, (y * 5) as u8, 99])).save(path).unwrap();
}

/// Writes a 16-bit depth PNG with a constant value.
pub fn write_depth16(path: &Path, w: u32, h: u32, v: u16) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(w, h, image::Luma([v])).save(path).unwrap();
}
