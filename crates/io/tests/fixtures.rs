//! Readers of formats without files in ../shared/data, on tiny fixtures written in the real layouts, with
//! hand-checked poses; the synth layout; bad images and depth maps.

mod common;

use common::*;
use nevstereo_geom::{DepthMap, Vector3};
use nevstereo_io::{Mesh, colmap, image_io, load_depth_gt, load_rgb, ply, read_scene, read_scene_report};
use std::path::Path;

fn write_jpg(path: &Path, w: u32, h: u32) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let img = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x % 256) as u8, (y % 256) as u8, 50]));
    image::DynamicImage::ImageRgb8(img).save_with_format(path, image::ImageFormat::Jpeg).unwrap();
}

fn close(a: Vector3<f64>, b: Vector3<f64>) -> bool {
    (a - b).norm() < 1e-12
}

#[test]
fn hope_video_scene() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("0003");
    for n in ["0000", "0001"] {
        write_jpg(&d.join(format!("{n}_rgb.jpg")), 64, 48);
        write_depth16(&d.join(format!("{n}_depth.png")), 64, 48, 1500);
    }
    // extrinsics: world-to-camera, a 90 degree turn about z and a translation in metres
    let cam = r#"{"camera": {"intrinsics": [[60.0, 0.0, 31.5], [0.0, 61.0, 23.5], [0.0, 0.0, 1.0]],
        "extrinsics": [[0, -1, 0, 0.1], [1, 0, 0, 0.2], [0, 0, 1, 0.5], [0, 0, 0, 1]]}, "objects": []}"#;
    std::fs::write(d.join("0000.json"), cam).unwrap();
    std::fs::write(d.join("0001.json"), cam.replace("0.5]", "0.75]")).unwrap();
    ply::write_mesh(
        &d.join("scene.ply"),
        &Mesh { vertices: vec![Vector3::new(0.0, 0.0, 1.0)], ..Default::default() },
        true,
    )
    .unwrap();
    let s = read_scene(&d).unwrap();
    assert_eq!(s.format, "hope");
    assert_eq!(s.frames.len(), 2);
    assert_eq!(s.cameras.len(), 1);
    assert_eq!(s.cameras[0].params, vec![60.0, 61.0, 32.0, 24.0]);
    // camera centre C = -R^T t = -(0.2, -0.1, 0.5)
    let p = s.frames[0].pose.unwrap();
    assert!(close(p.t, Vector3::new(-0.2, 0.1, -0.5)), "{:?}", p.t);
    assert!(close(p.r * Vector3::x(), Vector3::new(0.0, -1.0, 0.0)));
    assert!(close(s.frames[1].pose.unwrap().t, Vector3::new(-0.2, 0.1, -0.75)));
    let depth = load_depth_gt(&s, 0).unwrap().unwrap();
    assert!((depth.get(3, 3, 0) - 1.5).abs() < 1e-6, "mm -> m");
    assert!(s.gt_mesh.as_ref().unwrap().ends_with("scene.ply"));
}

#[test]
fn tum_rgbd_sequence_associates_by_time() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("rgbd_dataset_freiburg1_xyz");
    for t in ["1.000000", "1.100000", "1.200000"] {
        write_png(&d.join(format!("rgb/{t}.png")), 64, 48);
    }
    for t in ["1.005000", "1.110000", "1.300000"] {
        write_depth16(&d.join(format!("depth/{t}.png")), 64, 48, 5000);
    }
    std::fs::write(d.join("rgb.txt"), "# color images\n# file: x\n# timestamp filename\n1.000000 rgb/1.000000.png\n1.100000 rgb/1.100000.png\n1.200000 rgb/1.200000.png\n").unwrap();
    std::fs::write(
        d.join("depth.txt"),
        "# depth\n1.005000 depth/1.005000.png\n1.110000 depth/1.110000.png\n1.300000 depth/1.300000.png\n",
    )
    .unwrap();
    // camera-to-world: 90 degrees about z, centre (1, 2, 3); the frame at 1.2 s has no pose within 0.02 s
    let h = std::f64::consts::FRAC_1_SQRT_2;
    std::fs::write(
        d.join("groundtruth.txt"),
        format!(
            "# timestamp tx ty tz qx qy qz qw\n1.001 1 2 3 0 0 {h} {h}\n1.099 1 2 3.5 0 0 {h} {h}\n1.5 0 0 0 0 0 0 1\n"
        ),
    )
    .unwrap();
    let s = read_scene(&d).unwrap();
    assert_eq!(s.format, "tum");
    assert_eq!(s.frames.len(), 2);
    let p = s.frames[0].pose.unwrap();
    assert!(close(p.t, Vector3::new(1.0, 2.0, 3.0)));
    assert!(close(p.r * Vector3::x(), Vector3::y()));
    assert_eq!(s.frames[1].pose.unwrap().t.z, 3.5);
    assert!(s.frames[0].depth_gt.as_ref().unwrap().path.ends_with("depth/1.005000.png"));
    assert!(s.frames[1].depth_gt.as_ref().unwrap().path.ends_with("depth/1.110000.png"));
    assert!((load_depth_gt(&s, 0).unwrap().unwrap().get(0, 0, 0) - 1.0).abs() < 1e-6, "depth / 5000");
    // freiburg1 calibration, +0.5 for pixel centres
    assert_eq!(s.cameras[0].params, vec![517.3, 516.5, 319.1, 255.8]);
}

#[test]
fn redwood_scene_with_log_and_no_camera_json() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("loft");
    let mut log = String::new();
    for k in 0..3 {
        write_jpg(&d.join(format!("rgb/{k:06}.jpg")), 640, 480);
        write_depth16(&d.join(format!("depth/{k:06}.png")), 640, 480, 2000);
        log += &format!("{k} {k} {}\n1 0 0 {k}\n0 0 -1 0.5\n0 1 0 0\n0 0 0 1\n", k + 1);
    }
    std::fs::write(d.join("loft.log"), log).unwrap();
    let s = read_scene(&d).unwrap();
    assert_eq!(s.format, "redwood");
    assert_eq!(s.frames.len(), 3);
    assert_eq!(s.cameras[0].params, vec![525.0, 525.0, 320.0, 240.0]);
    for (k, f) in s.frames.iter().enumerate() {
        let p = f.pose.unwrap();
        assert!(close(p.t, Vector3::new(k as f64, 0.5, 0.0)), "camera-to-world translation");
        assert!(close(p.forward(), Vector3::new(0.0, -1.0, 0.0)));
        assert_eq!(f.depth_gt.as_ref().unwrap().scale, 1e-3);
    }
    // a broken .log names the file and the line
    std::fs::write(d.join("loft.log"), "0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 x\n0 0 0 1\n").unwrap();
    let msg = read_scene(&d).unwrap_err().to_string();
    assert!(msg.contains("loft.log") && msg.contains("line 4"), "{msg}");
}

fn scannetpp_scene(root: &Path, colmap_only: bool) -> std::path::PathBuf {
    let scene = root.join("0a5c013435");
    let dslr = scene.join("dslr");
    for n in ["DSC0001.JPG", "DSC0002.JPG"] {
        write_jpg(&dslr.join("resized_images").join(n), 48, 32);
        write_jpg(&dslr.join("resized_undistorted_images").join(n), 48, 32);
    }
    if colmap_only {
        std::fs::create_dir_all(dslr.join("colmap")).unwrap();
        std::fs::write(
            dslr.join("colmap/cameras.txt"),
            "1 OPENCV_FISHEYE 48 32 30 30.5 24 16 0.01 0.002 0.0003 0.00004\n",
        )
        .unwrap();
        // world-to-camera identity rotation, t = (0, 0, 2): camera centre (0, 0, -2)
        std::fs::write(
            dslr.join("colmap/images.txt"),
            "1 1 0 0 0 0 0 2 1 DSC0001.JPG\n\n2 -1 0 0 0 0 0 2 1 DSC0002.JPG\n\n",
        )
        .unwrap();
        std::fs::write(dslr.join("colmap/points3D.txt"), "").unwrap();
    } else {
        std::fs::create_dir_all(dslr.join("nerfstudio")).unwrap();
        let fr = |n: &str, x: f64| {
            format!(
                r#"{{"file_path": "{n}", "transform_matrix": [[1,0,0,{x}],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "is_bad": false}}"#
            )
        };
        let json = format!(
            r#"{{"camera_model": "PINHOLE", "fl_x": 30, "fl_y": 30.5, "cx": 24, "cy": 16, "w": 48, "h": 32,
                "frames": [{}], "test_frames": [{}]}}"#,
            fr("DSC0001.JPG", 1.0),
            fr("DSC0002.JPG", 2.0)
        );
        std::fs::write(dslr.join("nerfstudio/transforms_undistorted.json"), json).unwrap();
    }
    std::fs::write(dslr.join("train_test_lists.json"), r#"{"train": ["DSC0001.JPG"], "test": ["DSC0002.JPG"]}"#)
        .unwrap();
    ply::write_mesh(
        &scene.join("scans/mesh_aligned_0.05.ply"),
        &Mesh { vertices: vec![Vector3::zeros(); 3], faces: vec![[0, 1, 2]], ..Default::default() },
        true,
    )
    .unwrap();
    scene
}

#[test]
fn scannetpp_dslr_nerfstudio_and_colmap() {
    let tmp = tempfile::tempdir().unwrap();
    let s = read_scene(&scannetpp_scene(&tmp.path().join("ns"), false)).unwrap();
    assert_eq!(s.format, "scannetpp");
    assert_eq!(s.frames.len(), 2, "frames and test_frames");
    assert!(s.frames[0].image.ends_with("resized_undistorted_images/DSC0001.JPG"));
    assert_eq!(s.cameras[0].params, vec![30.0, 30.5, 24.0, 16.0]);
    let p = s.frames[1].pose.unwrap();
    assert!(close(p.t, Vector3::new(2.0, 0.0, 0.0)) && close(p.forward(), -Vector3::z()), "OpenGL -> OpenCV");
    assert_eq!(s.val_indices(), vec![1]);
    assert!(s.gt_mesh.is_some());

    let s = read_scene(&scannetpp_scene(&tmp.path().join("cm"), true).join("dslr")).unwrap();
    assert_eq!(s.format, "scannetpp");
    assert_eq!(s.frames.len(), 2);
    assert_eq!(s.cameras[0].model, nevstereo_geom::CameraModel::OpencvFisheye);
    assert!(s.frames[0].image.ends_with("resized_images/DSC0001.JPG") && s.frames[0].image.is_file());
    assert!(close(s.frames[0].pose.unwrap().t, Vector3::new(0.0, 0.0, -2.0)));
    // quaternion (-1, 0, 0, 0) is the identity as well
    assert!(close(s.frames[1].pose.unwrap().t, Vector3::new(0.0, 0.0, -2.0)));
    assert_eq!(s.train_indices(), vec![0]);
}

#[test]
fn synth_layout_prefers_exr_depth_and_reads_split_mesh_points() {
    let tmp = tempfile::tempdir().unwrap();
    for root in [tmp.path().to_path_buf(), tmp.path().join("noisy")] {
        let mut s = small_scene(&root);
        colmap::write_text(&s, &root.join("sparse/0")).unwrap();
        for f in &mut s.frames {
            let c = &s.cameras[f.camera];
            write_png(&f.image, c.width, c.height);
            let d = DepthMap::filled(c.width, c.height, 1, 2.5);
            image_io::write_depth_png16(&root.join("depth").join(format!("{}.png", f.stem())), &d).unwrap();
            image_io::write_depth_exr(&root.join("depth").join(format!("{}.exr", f.stem())), &d).unwrap();
        }
        transforms_write(&s, &root);
        ply::write_mesh(
            &root.join("gt_mesh.ply"),
            &Mesh { vertices: vec![Vector3::zeros()], ..Default::default() },
            false,
        )
        .unwrap();
        std::fs::write(
            root.join("split.json"),
            r#"{"train": ["img_0000.png", "img_0002.png"], "val": ["img_0001.png"]}"#,
        )
        .unwrap();
    }
    for root in [tmp.path().to_path_buf(), tmp.path().join("noisy")] {
        let r = read_scene_report(&root).unwrap();
        assert!(r.missing.is_empty(), "{:?}", r.missing);
        let s = r.scene;
        assert_eq!(s.format, "synth");
        assert_eq!(s.frames.len(), 3);
        assert!(s.has_poses() && s.has_depth());
        for f in &s.frames {
            let d = f.depth_gt.as_ref().unwrap();
            assert!(d.path.extension().unwrap() == "exr" && d.scale == 1.0);
        }
        assert!((load_depth_gt(&s, 1).unwrap().unwrap().get(2, 2, 0) - 2.5).abs() < 1e-6);
        assert_eq!(s.train_indices(), vec![0, 2]);
        assert_eq!(s.val_indices(), vec![1]);
        assert!(s.gt_mesh.is_some());
        assert_eq!(s.points.as_ref().unwrap().points.len(), 4);
        assert_same_poses_and_cameras(&small_scene(&root), &s, 1e-12);
    }
}

fn transforms_write(s: &nevstereo_io::Scene, root: &Path) {
    nevstereo_io::transforms::write(s, &root.join("transforms.json")).unwrap();
}

#[test]
fn undecodable_image_and_wrong_size_depth_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let mut s = small_scene(tmp.path());
    std::fs::create_dir_all(tmp.path().join("images")).unwrap();
    std::fs::write(&s.frames[0].image, b"\x89PNG\r\n\x1a\nnot really a png").unwrap();
    let msg = load_rgb(&s, 0).unwrap_err().to_string();
    assert!(msg.contains("img_0000.png") && msg.contains("decode"), "{msg}");
    // an image of another size than its camera
    write_png(&s.frames[1].image, 10, 10);
    let msg = load_rgb(&s, 1).unwrap_err().to_string();
    assert!(msg.contains("img_0001.png") && msg.contains("10x10") && msg.contains("80x60"), "{msg}");
    // a depth map of the wrong size
    let dp = tmp.path().join("depth/img_0002.png");
    image_io::write_depth_png16(&dp, &DepthMap::filled(20, 10, 1, 1.0)).unwrap();
    s.frames[2].depth_gt = Some(nevstereo_io::DepthRef { path: dp, scale: 1e-3 });
    let msg = load_depth_gt(&s, 2).unwrap_err().to_string();
    assert!(msg.contains("img_0002.png") && msg.contains("20x10") && msg.contains("64x48"), "{msg}");
    // a folder of images with one that does not decode: read_scene names it
    let d = tmp.path().join("folder");
    write_png(&d.join("a.png"), 8, 8);
    std::fs::write(d.join("b.jpg"), b"garbage").unwrap();
    let msg = read_scene(&d).unwrap_err().to_string();
    assert!(msg.contains("b.jpg"), "{msg}");
}

/// Every truncation of the text formats is read without a panic, and the errors name the file.
#[test]
fn truncated_text_formats_never_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let s = small_scene(tmp.path());
    for f in &s.frames {
        let c = &s.cameras[f.camera];
        write_png(&f.image, c.width, c.height);
    }
    nevstereo_io::transforms::write(&s, &tmp.path().join("transforms.json")).unwrap();
    let text = std::fs::read(tmp.path().join("transforms.json")).unwrap();
    let bundle =
        std::fs::read(nevstereo_io::shared::shared_data("multiview/kermit/results.example/bundle.out")).unwrap();
    let bdir = tmp.path().join("kermit");
    for img in formats_list("multiview/kermit") {
        std::fs::create_dir_all(&bdir).unwrap();
        std::fs::copy(&img, bdir.join(img.file_name().unwrap())).unwrap();
    }
    for n in (0..text.len()).step_by(7) {
        std::fs::write(tmp.path().join("transforms.json"), &text[..n]).unwrap();
        if let Err(e) = read_scene(&tmp.path().join("transforms.json")) {
            assert!(e.to_string().contains("transforms.json"), "{e}");
        }
    }
    for n in (0..bundle.len()).step_by(997) {
        std::fs::write(bdir.join("bundle.out"), &bundle[..n]).unwrap();
        if let Err(e) = read_scene(&bdir) {
            assert!(e.to_string().contains("bundle.out"), "{e}");
        }
    }
}

fn formats_list(rel: &str) -> Vec<std::path::PathBuf> {
    nevstereo_io::formats::list_images(&nevstereo_io::shared::shared_data(rel)).unwrap()
}

#[test]
fn image_folder_with_depth_folder() {
    let tmp = tempfile::tempdir().unwrap();
    for n in ["a", "b"] {
        write_png(&tmp.path().join(format!("images/{n}.png")), 16, 12);
    }
    image_io::write_depth_exr(&tmp.path().join("depth/b.exr"), &DepthMap::filled(16, 12, 1, 3.0)).unwrap();
    let s = read_scene(tmp.path()).unwrap();
    assert_eq!(s.format, "images");
    assert_eq!(s.frames.len(), 2);
    assert!(s.frames[0].depth_gt.is_none());
    let d = s.frames[1].depth_gt.as_ref().unwrap();
    assert_eq!(d.scale, 1.0);
    assert_eq!(load_depth_gt(&s, 1).unwrap().unwrap().get(0, 0, 0), 3.0);
    assert!(!s.has_poses());
}

#[test]
fn photo_folder_reads_its_held_out_split() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    for n in ["a.jpg", "b.jpg", "c.jpg"] {
        write_jpg(&root.join("images").join(n), 32, 24);
    }
    let s = read_scene(root).unwrap();
    assert_eq!(s.format, "images");
    assert!(s.split.is_none());
    std::fs::write(root.join("split.json"), r#"{"train": ["a.jpg", "c.jpg"], "val": ["b.jpg"]}"#).unwrap();
    let s = read_scene(root).unwrap();
    let sp = s.split.expect("split.json of a photo folder is read");
    assert_eq!(sp.val, vec!["b.jpg".to_string()]);
    assert_eq!(sp.train.len(), 2);
    std::fs::write(root.join("split.json"), "{not json").unwrap();
    let e = read_scene(root).unwrap_err().to_string();
    assert!(e.contains("split.json") && e.contains("invalid split"), "{e}");
}
