//! transforms.json (instant-ngp / nerfstudio) and Blender synthetic.

mod common;

use common::*;
use nevstereo_geom::{CameraModel, Vector3};
use nevstereo_io::shared::shared_data;
use nevstereo_io::{read_scene, read_scene_report, transforms};

#[test]
fn blender_tiny_lego_focal_and_split() {
    let s = read_scene(&shared_data("formats/blender_lego_tiny")).unwrap();
    assert_eq!(s.format, "blender");
    assert_eq!(s.frames.len(), 2);
    let angle: f64 = 0.6911112070083618;
    let want = 0.5 * 50.0 / (0.5 * angle).tan();
    for f in &s.frames {
        let c = s.camera(f);
        assert_eq!((c.width, c.height), (50, 50));
        assert_eq!(c.model, CameraModel::Pinhole);
        let (fx, fy, cx, cy) = c.focal_principal();
        assert!((fx - want).abs() < 1e-9 && (fy - want).abs() < 1e-9, "focal {fx} {fy} vs {want}");
        assert_eq!((cx, cy), (25.0, 25.0));
        assert!(f.image.is_file());
        // OpenGL -> OpenCV: the camera looks at the object near the origin (its +z axis points towards it)
        let p = f.pose.unwrap();
        let to_origin = (-p.t).normalize();
        assert!(p.forward().dot(&to_origin) > 0.9, "camera does not look at the scene centre");
    }
    // RGBA composited on white: the transparent corner is white, the lego in the middle is not
    let img = nevstereo_io::load_rgb(&s, 0).unwrap();
    assert_eq!(img.channels, 3);
    assert_eq!(img.pixel(0, 0), &[1.0, 1.0, 1.0]);
    assert!(img.pixel(25, 25).iter().sum::<f32>() < 2.9);
    let split = s.split.as_ref().unwrap();
    assert_eq!(split.train, vec!["train/r_0.png".to_string()]);
    assert_eq!(split.val, vec!["val/r_0.png".to_string()]);
    assert_eq!(s.train_indices().len(), 1);
}

fn write_transforms(dir: &std::path::Path, frames: &str) -> std::path::PathBuf {
    let p = dir.join("transforms.json");
    std::fs::write(
        &p,
        format!(r#"{{"fl_x": 40.0, "fl_y": 41.0, "cx": 16.0, "cy": 12.5, "w": 32, "h": 24, "frames": [{frames}]}}"#),
    )
    .unwrap();
    p
}

const EYE: &str = "[[1,0,0,0.5],[0,1,0,0],[0,0,1,2],[0,0,0,1]]";

#[test]
fn missing_frames_are_skipped_and_listed() {
    let tmp = tempfile::tempdir().unwrap();
    write_png(&tmp.path().join("a.png"), 32, 24);
    write_png(&tmp.path().join("c.jpg"), 32, 24);
    let frames = format!(
        r#"{{"file_path": "a.png", "transform_matrix": {EYE}}}, {{"file_path": "./b.png", "transform_matrix": {EYE}}},
           {{"file_path": "c", "transform_matrix": {EYE}}}, {{"file_path": "d", "transform_matrix": {EYE}}}"#
    );
    write_transforms(tmp.path(), &frames);
    let r = read_scene_report(tmp.path()).unwrap();
    assert_eq!(r.scene.format, "transforms");
    let names: Vec<&str> = r.scene.frames.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["a.png", "c.jpg"]);
    assert_eq!(r.missing.len(), 2, "{:?}", r.missing);
    assert!(r.missing[0].ends_with("b.png") && r.missing[1].ends_with("d"));
    // OpenGL identity rotation -> OpenCV flips y and z; translation kept
    let p = r.scene.frames[0].pose.unwrap();
    assert_eq!(p.t, Vector3::new(0.5, 0.0, 2.0));
    assert_eq!(p.forward(), Vector3::new(0.0, 0.0, -1.0));
    let c = &r.scene.cameras[0];
    assert_eq!(c.params, vec![40.0, 41.0, 16.0, 12.5]);
}

#[test]
fn malformed_matrix_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    write_png(&tmp.path().join("a.png"), 32, 24);
    for (m, what) in [
        ("[[1,0,0,0],[0,1,0,0],[0,0,1]]", "row 2 has 3 entries"),
        ("[[1,0,0,0],[0,1,0,0]]", "2 rows"),
        (r#"[[1,0,0,0],[0,1,"x",0],[0,0,1,0],[0,0,0,1]]"#, "entry (1, 2)"),
        ("[[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]", "not a rotation"),
        ("17", "not an array"),
    ] {
        let p = write_transforms(tmp.path(), &format!(r#"{{"file_path": "a.png", "transform_matrix": {m}}}"#));
        let msg = read_scene(tmp.path()).unwrap_err().to_string();
        assert!(
            msg.contains(&p.display().to_string()) && msg.contains("transform_matrix") && msg.contains(what),
            "{msg}"
        );
    }
    std::fs::write(tmp.path().join("transforms.json"), "{\"frames\": [").unwrap();
    let msg = read_scene(tmp.path()).unwrap_err().to_string();
    assert!(msg.contains("transforms.json") && msg.contains("invalid JSON"), "{msg}");
}

#[test]
fn distortion_models_and_per_frame_intrinsics_round_trip() {
    let tmp = tempfile::tempdir().unwrap();
    let mut s = small_scene(tmp.path());
    s.cameras.push(
        nevstereo_geom::Camera::new(
            CameraModel::OpencvFisheye,
            64,
            48,
            vec![30.0, 30.5, 32.0, 24.0, 0.1, -0.01, 0.002, 0.0003],
        )
        .unwrap(),
    );
    s.cameras
        .push(nevstereo_geom::Camera::new(CameraModel::SimpleRadial, 64, 48, vec![30.0, 32.0, 24.0, 0.02]).unwrap());
    s.frames[0].camera = 2;
    s.frames[2].camera = 3;
    for f in &s.frames {
        let c = &s.cameras[f.camera];
        write_png(&f.image, c.width, c.height);
    }
    s.split = Some(nevstereo_io::Split {
        train: vec!["img_0000.png".into(), "img_0001.png".into()],
        val: vec!["img_0002.png".into()],
    });
    let json = tmp.path().join("transforms.json");
    transforms::write(&s, &json).unwrap();
    let t = transforms::read(&json).unwrap();
    assert_same_poses_and_cameras(&s, &t, 1e-12);
    assert_eq!(t.split, s.split);
    // the file is nerfstudio-readable: file paths relative, OpenGL matrices, camera_model per frame
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["frames"][0]["file_path"], "images/img_0000.png");
    assert_eq!(v["frames"][0]["camera_model"], "OPENCV_FISHEYE");
}

#[test]
fn paths_beside_or_above_the_file_are_relative_and_the_points_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let s = small_scene(tmp.path());
    for f in &s.frames {
        write_png(&f.image, s.cameras[f.camera].width, s.cameras[f.camera].height);
    }
    let ply = tmp.path().join("points.ply");
    std::fs::write(&ply, b"ply").unwrap();
    // the file one folder below the images: every path goes up with ..
    let json = tmp.path().join("sub/transforms.json");
    transforms::write_with_points(&s, &json, Some(&ply)).unwrap();
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["frames"][0]["file_path"], "../images/img_0000.png");
    assert_eq!(v["ply_file_path"], "../points.ply");
    // the whole folder moved: it still reads
    let moved =
        tmp.path().parent().unwrap().join(format!("{}-moved", tmp.path().file_name().unwrap().to_string_lossy()));
    std::fs::rename(tmp.path(), &moved).unwrap();
    let t = transforms::read(&moved.join("sub/transforms.json")).unwrap();
    std::fs::rename(&moved, tmp.path()).unwrap();
    assert_eq!(t.frames.len(), s.frames.len());
    assert_same_poses_and_cameras(&s, &t, 1e-12);
    assert_eq!(
        transforms::rel_path(std::path::Path::new("/a/b/c.png"), std::path::Path::new("/a/x/y")),
        "../../b/c.png"
    );
    assert_eq!(transforms::rel_path(std::path::Path::new("/a/./b/../c.png"), std::path::Path::new("/a")), "c.png");
}
