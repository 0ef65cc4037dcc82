//! Wrong inputs named by the readers (issue 18, items 5, 6 and 10): COLMAP focal lengths checked at read time,
//! an empty images.txt named as such, a mirrored rotation and a focal length given as a string reported for
//! what they are, depth PNGs of the wrong kind, NPY shapes that overflow, a truncated JPEG, PLY faces with a
//! negative index and non-finite vertices, a TUM frame without its depth file.

mod common;

use nevstereo_io::{colmap, formats, image_io, ply, transforms};
use std::path::Path;

fn err<T: std::fmt::Debug>(r: nevstereo_io::Result<T>) -> String {
    r.expect_err("must be an error").to_string()
}

#[test]
fn colmap_focal_lengths_are_checked_at_read_time_text_and_binary() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let scene = common::small_scene(dir);
    colmap::write_text(&scene, dir).unwrap();
    let cams = std::fs::read_to_string(dir.join("cameras.txt")).unwrap();
    for bad in ["0", "-50.5"] {
        std::fs::write(dir.join("cameras.txt"), cams.replace("PINHOLE 64 48 50.5 ", &format!("PINHOLE 64 48 {bad} ")))
            .unwrap();
        let e = err(colmap::read_text(dir));
        assert!(
            e.contains("cameras.txt") && e.contains(&format!("camera 1 (PINHOLE): focal length fx = {bad}")),
            "{e}"
        );
        assert!(e.contains("must be positive and finite"), "{e}");
    }
    let mut s = scene.clone();
    s.cameras[1].params[1] = -71.0;
    let bdir = dir.join("bin");
    colmap::write_binary(&s, &bdir).unwrap();
    let e = err(colmap::read_binary(&bdir));
    assert!(e.contains("cameras.bin") && e.contains("camera 2 (OPENCV): focal length fx = 70, fy = -71"), "{e}");
}

#[test]
fn an_empty_images_file_is_named_not_points3d() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    colmap::write_text(&common::small_scene(dir), dir).unwrap();
    std::fs::write(dir.join("images.txt"), "# Image list with two lines of data per image:\n").unwrap();
    let e = err(colmap::read_text(dir));
    assert!(e.contains("images.txt: has no images"), "{e}");
    assert!(!e.contains("points3D"), "{e}");
}

#[test]
fn transforms_messages_say_what_is_wrong() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("transforms.json");
    let scene = common::small_scene(tmp.path());
    for (f, (w, h)) in scene.frames.iter().zip([(64, 48), (80, 60), (64, 48)]) {
        common::write_png(&f.image, w, h);
    }
    transforms::write(&scene, &file).unwrap();
    let text = std::fs::read_to_string(&file).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    // a mirrored rotation: the first column negated
    let mut m = v.clone();
    for row in 0..3 {
        let x = m["frames"][0]["transform_matrix"][row][0].as_f64().unwrap();
        m["frames"][0]["transform_matrix"][row][0] = serde_json::json!(-x);
    }
    std::fs::write(&file, serde_json::to_string(&m).unwrap()).unwrap();
    let e = err(transforms::read(&file));
    assert!(e.contains("frame 0: transform_matrix") && e.contains("rotation is a reflection (det = -1)"), "{e}");
    assert!(!e.contains("R^T R"), "{e}");
    // fl_x as a string, at the top or in a frame
    let top = v.get("fl_x").is_some();
    let target = if top { &mut v } else { &mut v["frames"][0] };
    target["fl_x"] = serde_json::json!("500");
    std::fs::write(&file, serde_json::to_string(&v).unwrap()).unwrap();
    let e = err(transforms::read(&file));
    assert!(e.contains("fl_x must be a number, got string \"500\""), "{e}");
    assert!(!e.contains("no focal length"), "{e}");
}

#[test]
fn a_reflection_in_a_trajectory_log_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("t.log");
    std::fs::write(&log, "0 0 1\n-1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n").unwrap();
    let e = err(formats::read_log(&log));
    assert!(e.contains("rotation is a reflection (det = -1)"), "{e}");
}

#[test]
fn depth_pngs_must_be_16_bit_single_channel() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("depth");
    std::fs::create_dir_all(&d).unwrap();
    let rgb8 = d.join("0003.png");
    common::write_png(&rgb8, 8, 6);
    let e = err(image_io::read_depth(&rgb8, None));
    assert!(e.contains("depth/0003.png: is an 8-bit RGB image; depth PNGs must be 16-bit single-channel"), "{e}");
    let gray8 = d.join("g8.png");
    image::GrayImage::from_pixel(8, 6, image::Luma([7])).save(&gray8).unwrap();
    assert!(err(image_io::read_depth(&gray8, None)).contains("is an 8-bit grayscale image"));
    let rgb16 = d.join("rgb16.png");
    image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_pixel(8, 6, image::Rgb([1, 2, 3])).save(&rgb16).unwrap();
    assert!(err(image_io::read_depth(&rgb16, None)).contains("is a 16-bit RGB image"));
    let rgba8 = d.join("rgba.png");
    image::RgbaImage::from_pixel(8, 6, image::Rgba([1, 2, 3, 4])).save(&rgba8).unwrap();
    assert!(err(image_io::read_depth(&rgba8, None)).contains("is an 8-bit RGBA image"));
    // the right kind reads, in millimetres by default
    let ok = d.join("ok.png");
    common::write_depth16(&ok, 8, 6, 1500);
    let m = image_io::read_depth(&ok, None).unwrap();
    assert_eq!((m.width, m.height, m.channels), (8, 6, 1));
    assert!((m.data[0] - 1.5).abs() < 1e-6);
    // a disparity map may be 8-bit (Middlebury)
    assert_eq!(image_io::read_disparity(&gray8, Some(1.0)).unwrap().data[0], 7.0);
}

fn npy_with_shape(path: &Path, shape: &str) {
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
    header.push_str(&" ".repeat((64 - (10 + header.len() + 1) % 64) % 64));
    header.push('\n');
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend_from_slice(&(header.len() as u16).to_le_bytes());
    b.extend_from_slice(header.as_bytes());
    b.extend_from_slice(&[0u8; 16]);
    std::fs::write(path, b).unwrap();
}

#[test]
fn npy_shapes_that_overflow_are_too_large_not_a_size_mismatch() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("d.npy");
    for shape in
        ["(1099511627776, 1099511627776)", "(4294967296, 4294967296, 4294967296)", "(4294967295, 4294967295, 9)"]
    {
        npy_with_shape(&p, shape);
        let e = err(image_io::read_npy(&p));
        assert!(e.contains("shape too large") || e.contains("unexpected end of file"), "{shape}: {e}");
        assert!(!e.contains("0x0x1"), "{e}");
    }
    npy_with_shape(&p, "(1099511627776, 1099511627776)");
    assert!(err(image_io::read_npy(&p)).contains("NPY array of shape [1099511627776, 1099511627776]: shape too large"));
    // a shape without its parenthesis is an error, not a panic
    npy_with_shape(&p, ")");
    assert!(err(image_io::read_npy(&p)).contains("bad NPY shape"));
}

#[test]
fn a_truncated_jpeg_is_an_error_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("photo.jpg");
    let img =
        image::RgbImage::from_fn(96, 64, |x, y| image::Rgb([(x * 2) as u8, (y * 3) as u8, ((x + y) % 256) as u8]));
    img.save(&p).unwrap();
    image_io::read_rgb(&p).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let e = err(image_io::read_rgb(&p));
    assert!(e.contains("photo.jpg") && e.contains("cut short"), "{e}");
}

fn ascii_ply(path: &Path, vertices: &[&str], faces: &[&str]) {
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        vertices.len(),
        faces.len()
    );
    for v in vertices.iter().chain(faces) {
        s.push_str(v);
        s.push('\n');
    }
    std::fs::write(path, s).unwrap();
}

#[test]
fn ply_negative_face_indices_and_non_finite_vertices_are_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("m.ply");
    let v = ["0 0 0", "1 0 0", "0 1 0", "0 0 1"];
    ascii_ply(&p, &v, &["3 0 1 2", "3 0 -1 3"]);
    let e = err(ply::read_mesh(&p));
    assert!(e.contains("m.ply") && e.contains("face 1: vertex index -1 is negative"), "{e}");
    ascii_ply(&p, &["0 0 0", "1 0 0", "0 nan 0", "0 0 1"], &["3 0 1 2"]);
    let e = err(ply::read_mesh(&p));
    assert!(e.contains("vertex 2: position (0, NaN, 0) is not finite"), "{e}");
    ascii_ply(&p, &["0 0 0", "1 0 inf", "0 1 0"], &[]);
    assert!(err(ply::read_points(&p)).contains("vertex 1: position"));
    // the out-of-range index stays an error, a good mesh reads
    ascii_ply(&p, &v, &["3 0 1 9"]);
    assert!(err(ply::read_mesh(&p)).contains("refers to a vertex beyond the 4 vertices"));
    ascii_ply(&p, &v, &["3 0 1 2", "3 0 1 3"]);
    assert_eq!(ply::read_mesh(&p).unwrap().faces.len(), 2);
}

#[test]
fn a_tum_frame_without_its_depth_file_is_skipped() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("rgbd_dataset_freiburg1_x");
    let (mut rgb, mut depth, mut gt) = (String::new(), String::new(), String::new());
    for k in 0..3 {
        common::write_png(&dir.join(format!("rgb/{k}.png")), 16, 12);
        if k != 1 {
            common::write_depth16(&dir.join(format!("depth/{k}.png")), 16, 12, 4000);
        }
        rgb.push_str(&format!("{k}.0 rgb/{k}.png\n"));
        depth.push_str(&format!("{k}.001 depth/{k}.png\n"));
        gt.push_str(&format!("{k}.0 {k} 0 0 0 0 0 1\n"));
    }
    std::fs::write(dir.join("rgb.txt"), rgb).unwrap();
    std::fs::write(dir.join("depth.txt"), depth).unwrap();
    std::fs::write(dir.join("groundtruth.txt"), gt).unwrap();
    let s = formats::read_tum(&dir).unwrap();
    let names: Vec<&str> = s.frames.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["rgb/0.png", "rgb/2.png"]);
    assert!(s.frames.iter().all(|f| f.depth_gt.as_ref().is_some_and(|d| d.path.is_file())));
}
