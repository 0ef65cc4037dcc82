//! Outputs that open anywhere: a run's output folder, moved elsewhere, re-reads with nevstereo's own readers
//! (`nevstereo info` on `poses/` and on every `transforms.json`, the PLY readers) with no missing file, its poses
//! are the run's refined poses, `points.ply` is a point cloud of the depth (not the mesh's vertices), and every
//! `nevstereo export` layout reads back.

use nevstereo_io::Scene;
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_nevstereo"));
    c.env("RUST_LOG", "warn");
    c
}

fn ok(c: &mut Command) -> String {
    let o = c.output().expect("run nevstereo");
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "nevstereo failed: {err}");
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn info(p: &Path) -> serde_json::Value {
    let out = ok(bin().args(["info", "--json"]).arg(p));
    serde_json::from_str(out.lines().last().unwrap()).unwrap()
}

/// `info` reads `p` with every frame posed, with depth (when `depth`), and names no missing file.
fn check_info(p: &Path, frames: usize, depth: bool) {
    let v = info(p);
    assert_eq!(v["frames"], frames, "{}: {v}", p.display());
    assert_eq!(v["frames_with_pose"], frames, "{}: {v}", p.display());
    if depth {
        assert_eq!(v["frames_with_depth"], frames, "{}: {v}", p.display());
    }
    assert_eq!(v["missing"], serde_json::json!([]), "{}: {v}", p.display());
}

/// Every frame of `s` has an existing image and the pose of the same frame of `refined` (by name).
fn same_poses(s: &Scene, refined: &Scene, what: &str) {
    assert_eq!(s.frames.len(), refined.frames.len(), "{what}");
    for f in &s.frames {
        assert!(f.image.is_file(), "{what}: {} missing", f.image.display());
        let stem = f.stem();
        let r = refined.frames.iter().find(|g| g.stem() == stem).unwrap_or_else(|| panic!("{what}: {stem}"));
        let (a, b) = (f.pose.unwrap(), r.pose.unwrap());
        assert!((a.t - b.t).norm() < 1e-6 && (a.r - b.r).norm() < 1e-6, "{what}: pose of {stem} differs");
    }
}

/// The paths a transforms.json names: relative, and existing beside it.
fn check_transforms_paths(file: &Path, with_ply: bool) {
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(file).unwrap()).unwrap();
    let base = file.parent().unwrap();
    let mut named = vec![];
    for fr in v["frames"].as_array().unwrap() {
        named.push(fr["file_path"].as_str().unwrap().to_string());
        named.push(
            fr["depth_file_path"].as_str().unwrap_or_else(|| panic!("{}: no depth_file_path", file.display())).into(),
        );
    }
    assert_eq!(v["depth_unit_scale_factor"], 0.001, "{}", file.display());
    if with_ply {
        named.push(v["ply_file_path"].as_str().unwrap().to_string());
    }
    for p in named {
        assert!(!Path::new(&p).is_absolute(), "{}: absolute path {p}", file.display());
        assert!(base.join(&p).is_file(), "{}: {p} not found", file.display());
    }
}

#[test]
fn a_moved_run_reads_back_whole_and_exports_to_every_layout() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    ok(bin()
        .args(["--quiet", "synth", "--scene", "tabletop", "--views", "24", "--width", "64", "--height", "48"])
        .args(["--seed", "3", "--pose-noise-deg", "1", "--pose-noise-rel", "0.01", "--holdout", "8", "--out"])
        .arg(&data));
    let run = tmp.path().join("run");
    ok(bin().args(["--quiet", "run", "--preset", "test", "--out"]).arg(&run).arg(data.join("noisy")));
    let n = 24;
    let mut names: Vec<_> = std::fs::read_dir(run.join("poses/images")).unwrap().flatten().map(|e| e.path()).collect();
    names.sort();
    assert_eq!(names.len(), n);
    let first = names[0].clone();
    let first_depth = run.join("poses/depth").join(first.file_stem().unwrap()).with_extension("png");
    assert!(first.symlink_metadata().unwrap().file_type().is_file(), "poses/images holds copies by default");
    // every stage is finished: the rerun only rewrites the products, now with relative symbolic links
    ok(bin()
        .args(["--quiet", "run", "--preset", "test", "--link-images", "sym", "--out"])
        .arg(&run)
        .arg(data.join("noisy")));
    assert!(first.symlink_metadata().unwrap().file_type().is_symlink());
    assert!(first_depth.symlink_metadata().unwrap().file_type().is_symlink());
    let moved_root = tmp.path().join("elsewhere/deeper");
    std::fs::create_dir_all(&moved_root).unwrap();
    let out: PathBuf = moved_root.join("moved");
    std::fs::rename(&run, &out).unwrap();
    assert!(!run.exists());

    // the refined poses of the run: Mv-CG's model, read after the move
    let refined = nevstereo_io::colmap::read_text(&out.join("05_mvcg/sparse/0")).unwrap();
    check_info(&out.join("poses"), n, true);
    check_info(&out.join("poses/transforms.json"), n, true);
    check_info(&out.join("05_mvcg/transforms.json"), n, true);
    check_transforms_paths(&out.join("poses/transforms.json"), true);
    check_transforms_paths(&out.join("05_mvcg/transforms.json"), false);
    // every transforms.json of the run names files that exist
    for e in std::fs::read_dir(&out).unwrap().flatten() {
        let t = e.path().join("transforms.json");
        if t.is_file() {
            check_info(&t, n, false);
        }
    }
    same_poses(&nevstereo_io::read_scene(&out.join("poses")).unwrap(), &refined, "poses/");
    same_poses(&nevstereo_io::read_scene(&out.join("poses/transforms.json")).unwrap(), &refined, "transforms");

    // points.ply: the confident depth pixels, coloured, with normals; not the mesh's vertices
    let pts = nevstereo_io::ply::read_points(&out.join("points.ply")).unwrap();
    let mesh = nevstereo_io::ply::read_mesh(&out.join("mesh.ply")).unwrap();
    assert!(pts.points.len() > 100, "{} points", pts.points.len());
    assert_eq!((pts.colors.len(), pts.normals.len()), (pts.points.len(), pts.points.len()));
    assert!(!mesh.faces.is_empty());
    assert_ne!(std::fs::read(out.join("points.ply")).unwrap(), std::fs::read(out.join("mesh.ply")).unwrap());
    assert_ne!(pts.points, mesh.vertices, "points.ply must not be the mesh's vertices");
    assert!(pts.normals.iter().all(|v| (v.norm() - 1.0).abs() < 1e-3), "unit normals");
    // each point lies near the mesh's bounding box (same world frame)
    let lo = mesh.vertices.iter().fold([f32::MAX; 3], |a, v| [a[0].min(v.x), a[1].min(v.y), a[2].min(v.z)]);
    let hi = mesh.vertices.iter().fold([f32::MIN; 3], |a, v| [a[0].max(v.x), a[1].max(v.y), a[2].max(v.z)]);
    let diag = ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt();
    let inside = pts
        .points
        .iter()
        .filter(|p| (0..3).all(|k| p[k] >= lo[k] - 0.05 * diag && p[k] <= hi[k] + 0.05 * diag))
        .count();
    assert!(inside as f64 >= 0.95 * pts.points.len() as f64, "{inside} of {} points near the mesh", pts.points.len());

    // export round trips
    let ns = tmp.path().join("x/ns");
    let line = ok(bin().args(["export"]).arg(&out).args(["--to", "nerfstudio", "--json", "--dest"]).arg(&ns));
    let v: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
    assert_eq!((v["to"].as_str(), v["frames"].as_u64()), (Some("nerfstudio"), Some(n as u64)));
    check_info(&ns.join("transforms.json"), n, true);
    check_transforms_paths(&ns.join("transforms.json"), true);
    same_poses(&nevstereo_io::read_scene(&ns.join("transforms.json")).unwrap(), &refined, "export nerfstudio");
    // the held-out split travels with the export
    let split = std::fs::read(out.join("poses/split.json")).expect("poses/split.json (the data set has a holdout)");
    assert_eq!(std::fs::read(ns.join("split.json")).expect("the export's split.json"), split);

    let cm = tmp.path().join("x/colmap");
    ok(bin().args(["export"]).arg(&out).args(["--to", "colmap", "--dest"]).arg(&cm));
    check_info(&cm, n, false);
    same_poses(&nevstereo_io::colmap::read(&cm.join("sparse/0")).unwrap(), &refined, "export colmap");

    let o3 = tmp.path().join("x/o3d");
    ok(bin().args(["export"]).arg(&out).args(["--to", "open3d", "--dest"]).arg(&o3));
    for f in ["camera_intrinsic.json", "trajectory.json", "trajectory.log", "mesh.ply", "points.ply"] {
        assert!(o3.join(f).is_file(), "{f}");
    }
    check_info(&o3, n, true);
    let back = nevstereo_io::read_scene(&o3).unwrap();
    same_poses(&back, &refined, "export open3d");
    let (c0, r0) = (&back.cameras[0], &refined.cameras[0]);
    for (a, b) in c0.params.iter().zip(&r0.params) {
        assert!((a - b).abs() < 1e-9, "open3d intrinsics {:?} vs {:?}", c0.params, r0.params);
    }
    let tj: serde_json::Value = serde_json::from_slice(&std::fs::read(o3.join("trajectory.json")).unwrap()).unwrap();
    assert_eq!(tj["class_name"], "PinholeCameraTrajectory");
    assert_eq!(tj["parameters"].as_array().unwrap().len(), n);

    let ply = tmp.path().join("x/ply");
    let line = ok(bin().args(["export"]).arg(&out).args(["--to", "ply", "--dest"]).arg(&ply));
    assert!(line.starts_with("ply: 0 frames, 2 files in "), "{line}");
    assert_eq!(nevstereo_io::ply::read_points(&ply.join("points.ply")).unwrap(), pts);

    // a destination that is not empty is refused, naming itself
    let o = bin().args(["export"]).arg(&out).args(["--to", "ply", "--dest"]).arg(&ply).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("the destination is not empty") && err.contains(&*ply.to_string_lossy()), "{err}");
}
