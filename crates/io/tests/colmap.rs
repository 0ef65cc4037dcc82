//! COLMAP text and binary: real models, round trips, truncated and corrupt files.

mod common;

use common::*;
use nevstereo_geom::CameraModel;
use nevstereo_io::shared::shared_data;
use nevstereo_io::{colmap, read_scene, transforms};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

#[test]
fn lund_door_text_model_reprojects() {
    let s = read_scene(&shared_data("multiview/lund_door")).unwrap();
    assert_eq!(s.format, "colmap-text");
    assert_eq!(s.frames.len(), 12);
    assert_eq!(s.cameras.len(), 1);
    assert_eq!(s.cameras[0].model, CameraModel::SimpleRadial);
    assert!(s.frames.iter().all(|f| f.image.is_file()), "images found beside the model");
    let pts = s.points.as_ref().unwrap();
    assert!(pts.points.len() > 10_000, "{} points", pts.points.len());
    let mut errs = Vec::new();
    for p in &pts.points {
        for &(fi, xy) in &p.track {
            let f = &s.frames[fi];
            let xc = f.pose.unwrap().inverse().transform_point(&p.xyz);
            let px = s.camera(f).project(&xc).unwrap();
            errs.push(((px.x - xy[0]).powi(2) + (px.y - xy[1]).powi(2)).sqrt());
        }
    }
    let m = median(errs);
    eprintln!("lund_door: median reprojection error {m:.4} px");
    assert!(m < 0.5, "median reprojection error {m} px");
}

#[test]
fn astrovision_binary_model_reads() {
    let s = read_scene(&shared_data("formats/astrovision")).unwrap();
    assert_eq!(s.format, "colmap-bin");
    assert_eq!(s.frames.len(), 4);
    assert!(s.cameras.iter().all(|c| c.model == CameraModel::Pinhole));
    assert!(s.frames.iter().all(|f| f.image.is_file()));
    assert!(s.points.as_ref().is_some_and(|p| !p.points.is_empty()));
}

#[test]
fn text_binary_text_round_trip_keeps_everything() {
    let a = colmap::read_text(&shared_data("multiview/lund_door/colmap_ground_truth")).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    colmap::write_binary(&a, &tmp.path().join("bin")).unwrap();
    let b = colmap::read_binary(&tmp.path().join("bin")).unwrap();
    colmap::write_text(&b, &tmp.path().join("txt")).unwrap();
    let c = colmap::read_text(&tmp.path().join("txt")).unwrap();
    for s in [&b, &c] {
        assert_same_poses_and_cameras(&a, s, 1e-9);
        assert_eq!(a.points, s.points, "points and tracks kept");
    }
}

#[test]
fn colmap_transforms_colmap_round_trip() {
    let tmp = tempfile::tempdir().unwrap();
    for (k, a) in
        [colmap::read_text(&shared_data("multiview/lund_door/colmap_ground_truth")).unwrap(), small_scene(tmp.path())]
            .into_iter()
            .enumerate()
    {
        let dir = tmp.path().join(format!("case{k}"));
        let json = dir.join("transforms.json");
        transforms::write(&a, &json).unwrap();
        let t = transforms::read_report(&json).map(|(s, _)| s);
        // the small scene's images do not exist: the reader skips them all, so give it images
        let t = match t {
            Ok(t) => t,
            Err(_) => {
                for f in &a.frames {
                    let c = &a.cameras[f.camera];
                    write_png(&f.image, c.width, c.height);
                }
                transforms::read(&json).unwrap()
            }
        };
        assert_same_poses_and_cameras(&a, &t, 1e-9);
        colmap::write_text(&t, &dir.join("sparse")).unwrap();
        let b = colmap::read_text(&dir.join("sparse")).unwrap();
        assert_same_poses_and_cameras(&a, &b, 1e-9);
    }
}

#[test]
fn small_scene_binary_round_trip() {
    let tmp = tempfile::tempdir().unwrap();
    let a = small_scene(tmp.path());
    colmap::write_binary(&a, tmp.path()).unwrap();
    let b = colmap::read_binary(tmp.path()).unwrap();
    assert_same_poses_and_cameras(&a, &b, 1e-12);
    assert_eq!(a.points, b.points);
}

#[test]
fn every_truncation_of_a_binary_model_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let good = tmp.path().join("good");
    colmap::write_binary(&small_scene(tmp.path()), &good).unwrap();
    let bad = tmp.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    for file in ["cameras.bin", "images.bin", "points3D.bin"] {
        let bytes = std::fs::read(good.join(file)).unwrap();
        assert!(bytes.len() > 50, "{file} is {} bytes", bytes.len());
        for other in ["cameras.bin", "images.bin", "points3D.bin"] {
            std::fs::copy(good.join(other), bad.join(other)).unwrap();
        }
        for n in 0..bytes.len() {
            std::fs::write(bad.join(file), &bytes[..n]).unwrap();
            let e = colmap::read_binary(&bad).expect_err(&format!("{file} truncated to {n} bytes must fail"));
            let msg = e.to_string();
            assert!(msg.contains(file), "{file} at {n}: message does not name the file: {msg}");
        }
        // and one byte too many
        let mut longer = bytes.clone();
        longer.push(0);
        std::fs::write(bad.join(file), &longer).unwrap();
        let msg = colmap::read_binary(&bad).unwrap_err().to_string();
        assert!(msg.contains(file) && msg.contains("trailing"), "{msg}");
        std::fs::write(bad.join(file), &bytes).unwrap();
        assert!(colmap::read_binary(&bad).is_ok());
    }
}

#[test]
fn corrupt_binary_fields_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    colmap::write_binary(&small_scene(tmp.path()), tmp.path()).unwrap();
    let cams = std::fs::read(tmp.path().join("cameras.bin")).unwrap();
    // model id of the first camera (bytes 12..16) -> 99
    let mut c = cams.clone();
    c[12..16].copy_from_slice(&99i32.to_le_bytes());
    std::fs::write(tmp.path().join("cameras.bin"), &c).unwrap();
    let msg = colmap::read_binary(tmp.path()).unwrap_err().to_string();
    assert!(msg.contains("cameras.bin") && msg.contains("model id 99"), "{msg}");
    // a huge camera count
    let mut c = cams.clone();
    c[0..8].copy_from_slice(&u64::MAX.to_le_bytes());
    std::fs::write(tmp.path().join("cameras.bin"), &c).unwrap();
    let msg = colmap::read_binary(tmp.path()).unwrap_err().to_string();
    assert!(msg.contains("cameras.bin"), "{msg}");
    std::fs::write(tmp.path().join("cameras.bin"), &cams).unwrap();
    // a NaN quaternion in images.bin (bytes 12..20 = qw of the first image)
    let imgs = std::fs::read(tmp.path().join("images.bin")).unwrap();
    let mut i = imgs.clone();
    i[12..20].copy_from_slice(&f64::NAN.to_le_bytes());
    std::fs::write(tmp.path().join("images.bin"), &i).unwrap();
    let msg = colmap::read_binary(tmp.path()).unwrap_err().to_string();
    assert!(msg.contains("images.bin") && msg.contains("not finite"), "{msg}");
}

#[test]
fn corrupt_text_model_names_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    colmap::write_text(&small_scene(tmp.path()), tmp.path()).unwrap();
    let p = tmp.path().join("cameras.txt");
    let good = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, good.replace("PINHOLE 64 48", "PINHOLE 64 forty-eight")).unwrap();
    let msg = colmap::read_text(tmp.path()).unwrap_err().to_string();
    assert!(msg.contains("cameras.txt") && msg.contains("line 4") && msg.contains("height"), "{msg}");
    std::fs::write(&p, good.replace("PINHOLE 64 48 50.5", "PINHOLE 64 48")).unwrap();
    let msg = colmap::read_text(tmp.path()).unwrap_err().to_string();
    assert!(msg.contains("cameras.txt") && msg.contains("PINHOLE needs 4 parameters"), "{msg}");
    std::fs::write(&p, good).unwrap();
    // image names with spaces and fields separated by several blanks
    let ip = tmp.path().join("images.txt");
    let t = std::fs::read_to_string(&ip).unwrap().replace(" img_0001.png", "   my image 1.png").replacen(" ", "  ", 40);
    std::fs::write(&ip, t).unwrap();
    let s = colmap::read_text(tmp.path()).unwrap();
    assert!(s.frame_index("my image 1.png").is_some(), "{:?}", s.frames.iter().map(|f| &f.name).collect::<Vec<_>>());
    // a 2D point line with a missing value, a track pointing at a missing 2D point
    std::fs::write(&ip, "1 1 0 0 0 0 0 0 1 a.png\n1.0 2.0\n").unwrap();
    let msg = colmap::read_text(tmp.path()).unwrap_err().to_string();
    assert!(msg.contains("images.txt") && msg.contains("line 2"), "{msg}");
    std::fs::write(&ip, "1 1 0 0 0 0 0 0 1 a.png\n1.0 2.0 1\n").unwrap();
    std::fs::write(tmp.path().join("points3D.txt"), "1 0 0 1 255 0 0 0.5 1 3\n").unwrap();
    let msg = colmap::read_text(tmp.path()).unwrap_err().to_string();
    assert!(msg.contains("points3D.txt") && msg.contains("no 2D point 3"), "{msg}");
}
