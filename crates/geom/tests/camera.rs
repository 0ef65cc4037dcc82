//! Camera models: project(unproject(p)) = p over the image, hand-checked projections, undistortion.

use nalgebra::{Vector2, Vector3};
use nevstereo_geom::undistort::{
    UndistortConfig, UndistortMap, undistort_image, undistort_image_with, undistorted_pinhole,
};
use nevstereo_geom::{Camera, CameraModel, Image};

fn cameras() -> Vec<Camera> {
    let (w, h) = (640, 480);
    vec![
        Camera::new(CameraModel::SimplePinhole, w, h, vec![500.0, 320.5, 239.5]).unwrap(),
        Camera::new(CameraModel::Pinhole, w, h, vec![500.0, 510.0, 321.0, 238.0]).unwrap(),
        Camera::new(CameraModel::SimpleRadial, w, h, vec![500.0, 320.0, 240.0, -0.12]).unwrap(),
        Camera::new(CameraModel::Radial, w, h, vec![500.0, 320.0, 240.0, -0.15, 0.03]).unwrap(),
        Camera::new(CameraModel::Opencv, w, h, vec![500.0, 505.0, 322.0, 241.0, -0.2, 0.05, 0.001, -0.0015]).unwrap(),
        Camera::new(CameraModel::OpencvFisheye, w, h, vec![300.0, 300.0, 320.0, 240.0, 0.05, -0.01, 0.002, -0.0005])
            .unwrap(),
    ]
}

#[test]
fn project_unproject_round_trip_over_the_image() {
    for cam in cameras() {
        let mut worst: f64 = 0.0;
        for yi in 0..=48 {
            for xi in 0..=64 {
                let p = Vector2::new(xi as f64 * 10.0, yi as f64 * 10.0);
                let ray = cam.unproject(&p);
                assert_eq!(ray.z, 1.0);
                for depth in [0.5, 7.0] {
                    let q = cam.project(&(ray * depth)).unwrap();
                    worst = worst.max((q - p).norm());
                }
            }
        }
        assert!(worst < 1e-9, "{:?}: worst round-trip error {worst:e} px", cam.model);
        assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    }
}

#[test]
fn projections_match_hand_computed_values() {
    // x/z = 0.2, y/z = -0.1, r^2 = 0.05
    let x = Vector3::new(0.4, -0.2, 2.0);
    let c = Camera::new(CameraModel::SimpleRadial, 100, 100, vec![100.0, 50.0, 50.0, 0.1]).unwrap();
    let f = 1.0 + 0.1 * 0.05;
    let p = c.project(&x).unwrap();
    assert!((p - Vector2::new(50.0 + 100.0 * 0.2 * f, 50.0 - 100.0 * 0.1 * f)).norm() < 1e-12);
    // OPENCV tangential terms: du = 2 p1 u v + p2 (r^2 + 2 u^2)
    let c = Camera::new(CameraModel::Opencv, 100, 100, vec![100.0, 100.0, 50.0, 50.0, 0.0, 0.0, 0.01, 0.02]).unwrap();
    let (u, v, r2) = (0.2, -0.1, 0.05);
    let du = 2.0 * 0.01 * u * v + 0.02 * (r2 + 2.0 * u * u);
    let dv = 2.0 * 0.02 * u * v + 0.01 * (r2 + 2.0 * v * v);
    let p = c.project(&x).unwrap();
    assert!((p - Vector2::new(50.0 + 100.0 * (u + du), 50.0 + 100.0 * (v + dv))).norm() < 1e-12);
    // fisheye: r_d = theta (1 + k1 theta^2) along the same direction
    let c =
        Camera::new(CameraModel::OpencvFisheye, 100, 100, vec![100.0, 100.0, 50.0, 50.0, 0.1, 0.0, 0.0, 0.0]).unwrap();
    let r = r2.sqrt();
    let th = r.atan();
    let s = th * (1.0 + 0.1 * th * th) / r;
    let p = c.project(&x).unwrap();
    assert!((p - Vector2::new(50.0 + 100.0 * u * s, 50.0 + 100.0 * v * s)).norm() < 1e-12);
}

/// A smooth pattern on the normalised (undistorted) image plane.
fn pattern(u: f64, v: f64) -> f32 {
    (0.5 + 0.4 * (3.0 * u).sin() * (2.0 * v).cos()) as f32
}

/// The image a distorted camera sees of [`pattern`].
fn render(cam: &Camera) -> Image<f32> {
    let (fx, fy, cx, cy) = cam.focal_principal();
    let mut img = Image::new(cam.width, cam.height, 2);
    for y in 0..cam.height {
        for x in 0..cam.width {
            let (u, v) = cam.undistort((x as f64 + 0.5 - cx) / fx, (y as f64 + 0.5 - cy) / fy);
            img.set(x, y, 0, pattern(u, v));
            img.set(x, y, 1, 1.0);
        }
    }
    img
}

#[test]
fn undistortion_resamples_to_the_pinhole_camera() {
    for cam in cameras().into_iter().skip(2) {
        let cam = cam.scaled(160, 120);
        let img = render(&cam);
        let (out, pin) = undistort_image(&cam, &img);
        assert_eq!((out.width, out.height, out.channels), (160, 120, 2));
        let map = UndistortMap::new(&cam);
        assert_eq!(map.blank_count(), 0, "{:?}: blank pixels with blank_pixels = 0", cam.model);
        let mut worst: f32 = 0.0;
        for y in 2..pin.height - 2 {
            for x in 2..pin.width - 2 {
                let u = (x as f64 + 0.5 - pin.cx) / pin.fx;
                let v = (y as f64 + 0.5 - pin.cy) / pin.fy;
                worst = worst.max((out.get(x, y, 0) - pattern(u, v)).abs());
                assert_eq!(out.get(x, y, 1), 1.0);
            }
        }
        assert!(worst < 0.01, "{:?}: worst resampling error {worst}", cam.model);
        // the precomputed map gives the same image
        let (again, pin2) = undistort_image_with(&map, &img).unwrap();
        assert_eq!(pin, pin2);
        assert_eq!(again, out);
        // blank_pixels = 1 keeps every input border point inside the output
        let outer = undistorted_pinhole(&cam, &UndistortConfig { blank_pixels: 1.0 });
        let (fx, fy, cx, cy) = cam.focal_principal();
        for (x, y) in [(0.0, 0.0), (160.0, 0.0), (0.0, 120.0), (160.0, 120.0), (80.0, 0.0), (0.0, 60.0)] {
            let (u, v) = cam.undistort((x - cx) / fx, (y - cy) / fy);
            let q = outer.project(&Vector3::new(u, v, 1.0)).unwrap();
            assert!(q.x > -1e-6 && q.y > -1e-6 && q.x < 160.0 + 1e-6 && q.y < 120.0 + 1e-6, "{:?}: {q:?}", cam.model);
        }
        assert!(UndistortMap::with_config(&cam, &UndistortConfig { blank_pixels: 1.0 }).blank_count() > 0);
        // a wrong-size image is an error for the map
        assert!(map.apply(&Image::new(10, 10, 1)).is_err());
    }
    // a fisheye camera with zero coefficients is still a fisheye (equidistant), and is undistorted
    let fe =
        Camera::new(CameraModel::OpencvFisheye, 160, 120, vec![80.0, 80.0, 80.0, 60.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
    assert!(!fe.is_pinhole());
    let (out, pin) = undistort_image(&fe, &render(&fe));
    assert_ne!(pin, fe.pinhole());
    let (x, y) = (20u32, 100u32);
    let u = (x as f64 + 0.5 - pin.cx) / pin.fx;
    let v = (y as f64 + 0.5 - pin.cy) / pin.fy;
    assert!((out.get(x, y, 0) - pattern(u, v)).abs() < 0.01);
    assert!(
        Camera::new(CameraModel::Opencv, 10, 10, vec![5.0, 5.0, 5.0, 5.0, 0.0, 0.0, 0.0, 0.0]).unwrap().is_pinhole()
    );
    // no distortion: unchanged
    let cam = cameras()[1].scaled(64, 48);
    let img = render(&cam);
    let (out, pin) = undistort_image(&cam, &img);
    assert_eq!(out, img);
    assert_eq!(pin, cam.pinhole());
}
