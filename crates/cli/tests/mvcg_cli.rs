//! `nevstereo mvcg` end to end on a tiny synthetic data set written to disk.

use nevstereo_bench::fixtures::{SynthCaseConfig, make_case};
use nevstereo_geom::Camera;
use nevstereo_io::{Frame, Scene, image_io};
use std::process::Command;

#[test]
fn mvcg_command_writes_a_data_set() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let depth = tmp.path().join("depth");
    let out = tmp.path().join("out");
    let case = make_case(&SynthCaseConfig { num_views: 12, width: 48, height: 36, images: true, ..Default::default() });
    let mut scene = Scene {
        format: "test".into(),
        root: data.clone(),
        cameras: vec![Camera::from_pinhole(&case.views[0].camera)],
        ..Default::default()
    };
    for (i, v) in case.views.iter().enumerate() {
        let img = data.join("images").join(&v.name);
        image_io::write_rgb_png(&img, v.image.as_ref().unwrap()).unwrap();
        let stem = v.name.trim_end_matches(".png");
        // view 2 gets no depth file: it must be kept and flagged
        if i != 2 {
            image_io::write_depth_exr(&depth.join(format!("{stem}.exr")), &v.depth).unwrap();
        }
        scene.frames.push(Frame { name: v.name.clone(), image: img, camera: 0, pose: Some(v.pose), depth_gt: None });
    }
    nevstereo_io::colmap::write_text(&scene, &data.join("sparse").join("0")).unwrap();
    let cfg = tmp.path().join("cfg.toml");
    std::fs::write(&cfg, "[mvcg]\nwarmup_steps = 5\ncoupling_interval = 5\n").unwrap();
    let bin = env!("CARGO_BIN_EXE_nevstereo");
    let o = Command::new(bin)
        .args(["--quiet", "mvcg"])
        .arg(&data)
        .arg("--depth")
        .arg(&depth)
        .arg("--out")
        .arg(&out)
        .arg("--config")
        .arg(&cfg)
        .args(["--set", "mvcg.total_steps=15", "--json"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(j["views"], 12);
    assert_eq!(j["steps"], 15);
    assert_eq!(j["photometric"], false);
    assert_eq!(j["missing_depth"][0], "view_0002.png");
    // the output folder is a data set with the refined poses
    let s = nevstereo_io::read_scene(&out).unwrap();
    assert_eq!(s.frames.len(), 12);
    assert!(s.has_poses());
    assert!(out.join("transforms.json").is_file());
    assert!(s.frames.iter().all(|f| f.image.is_file()), "images travel with the output");
    for f in [
        "depth/view_0000.exr",
        "depth/view_0000.png",
        "depth/preview/view_0000.png",
        "confidence/view_0000.exr",
        "confidence/view_0000.png",
        "mvcg_log.jsonl",
        "views.json",
        "mvcg_report.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // the image paths of transforms.json are relative (the images are copied into the output)
    let tj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("transforms.json")).unwrap()).unwrap();
    assert_eq!(tj["frames"][0]["file_path"], "images/view_0000.png");
    let views: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("views.json")).unwrap()).unwrap();
    assert_eq!(views.as_array().unwrap().len(), 12);
    assert_eq!(views[2]["flags"][0], "no_valid_depth");
    let log = std::fs::read_to_string(out.join("mvcg_log.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 15);
    // a missing field checkpoint is an error that names it
    let o = Command::new(bin)
        .args(["--quiet", "mvcg"])
        .arg(&data)
        .arg("--depth")
        .arg(&depth)
        .arg("--out")
        .arg(&out)
        .args(["--field", "x.ckpt"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("x.ckpt"));
}
