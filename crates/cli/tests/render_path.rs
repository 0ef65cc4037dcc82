//! `render --orbit 24` of a trained field (the test preset on a small synthetic tabletop): 24 frames of every
//! kind, and median-depth maps that agree with the scene's mesh ray-cast at the path's cameras (read back from the
//! `camera_path.json` the render wrote, nerfstudio's OpenGL axes), where the same maps against the mesh seen with
//! the camera convention broken (the OpenGL pose taken as OpenCV) do not.

use nevstereo_geom::Pose;

mod common;
use common::{bin, ok};

/// Mean relative difference of `depth` to the mesh's depth along the optical axis at `pose`, over the pixels
/// where both have a depth (every other pixel), and the share of such pixels.
fn mesh_agreement(
    bvh: &nevstereo_eval::bvh::TriangleBvh,
    cam: &nevstereo_geom::Pinhole,
    pose: &Pose,
    depth: &nevstereo_geom::DepthMap,
) -> (f64, f64) {
    let (mut sum, mut n, mut all) = (0.0, 0usize, 0usize);
    let fwd = pose.forward();
    for y in (0..cam.height).step_by(2) {
        for x in (0..cam.width).step_by(2) {
            all += 1;
            let zf = depth.data[(y * cam.width + x) as usize] as f64;
            let (o, d) = cam.ray_pixel(pose, x, y);
            let Some(t) = bvh.raycast([o.x, o.y, o.z], [d.x, d.y, d.z], 1e-6, 1e9) else { continue };
            let zm = t * d.dot(&fwd);
            if zf.is_finite() && zf > 0.0 && zm > 0.0 {
                sum += (zf - zm).abs() / zm;
                n += 1;
            }
        }
    }
    (if n > 0 { sum / n as f64 } else { f64::INFINITY }, n as f64 / all as f64)
}

/// The 16-view 64x48 synthetic tabletop (seed 5) in `dir/data`.
fn tabletop16(dir: &std::path::Path) -> std::path::PathBuf {
    let data = dir.join("data");
    ok(bin()
        .args(["--quiet", "synth", "--scene", "tabletop", "--views", "16", "--width", "64", "--height", "48"])
        .args(["--seed", "5", "--supersampling", "1", "--shadow-rays", "1", "--out"])
        .arg(&data));
    data
}

#[test]
fn an_orbit_of_a_trained_field_writes_24_frames_whose_depth_is_the_meshs() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tabletop16(tmp.path());
    let ckpt = tmp.path().join("field");
    ok(bin().args(["--quiet", "train", "--preset", "test"]).arg(&data).arg("--out").arg(&ckpt));
    let out = tmp.path().join("orbit");
    let (stdout, stderr) = ok(bin()
        .args(["render"])
        .arg(ckpt.join("checkpoint"))
        .arg("--data")
        .arg(&data)
        .args(["--orbit", "24", "--json", "--out"])
        .arg(&out));
    let summary: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(summary["rendered"], 24, "{stdout}");
    // with ffmpeg on the PATH (CI puts one there): both MP4s, each decoding to 24 frames; then, and without
    // ffmpeg, a render whose PATH has none says so and writes no MP4
    match ffmpeg_on_path() {
        Some(ff) => {
            for name in ["rgb.mp4", "depth.mp4"] {
                assert_eq!(decoded_frames(&ff, &out.join(name)), 24, "{name}");
            }
            let empty = tmp.path().join("no-tools");
            std::fs::create_dir_all(&empty).unwrap();
            let short = tmp.path().join("orbit-no-ffmpeg");
            let (_, e) = ok(bin()
                .env("PATH", &empty)
                .args(["render"])
                .arg(ckpt.join("checkpoint"))
                .arg("--data")
                .arg(&data)
                .args(["--orbit", "2", "--out"])
                .arg(&short));
            assert!(e.contains("ffmpeg is not on the PATH"), "{e}");
            assert!(!short.join("rgb.mp4").exists());
        }
        None => {
            eprintln!("ffmpeg is not on the PATH: the MP4 path is not checked here (CI installs one)");
            assert!(stderr.contains("ffmpeg is not on the PATH"), "{stderr}");
            assert!(!out.join("rgb.mp4").exists());
        }
    }
    for (dir, ext) in
        [("rgb", "png"), ("depth", "png"), ("depth", "exr"), ("depth_preview", "png"), ("accumulation", "png")]
    {
        for i in 0..24 {
            let p = out.join(dir).join(format!("{i:05}.{ext}"));
            assert!(p.is_file(), "{} is missing", p.display());
        }
    }
    let cams = nevstereo_pipeline::camera_path::read_nerfstudio(&out.join("camera_path.json")).unwrap();
    assert_eq!(cams.len(), 24);
    let scene = nevstereo_io::read_scene(&data).unwrap();
    let mesh = nevstereo_io::ply::read_mesh(scene.gt_mesh.as_ref().unwrap()).unwrap();
    let bvh = nevstereo_eval::bvh::TriangleBvh::new(&mesh).unwrap();
    let flip = nevstereo_geom::Matrix3::from_diagonal(&nevstereo_geom::Vector3::new(1.0, -1.0, -1.0));
    let (mut good, mut broken, mut cover) = (0.0, 0.0, 1.0f64);
    for (i, c) in cams.iter().enumerate() {
        let depth = nevstereo_io::image_io::read_exr(&out.join("depth").join(format!("{i:05}.exr"))).unwrap();
        assert_eq!((depth.width, depth.height), (c.camera.width, c.camera.height));
        let (rel, share) = mesh_agreement(&bvh, &c.camera, &c.pose, &depth);
        good += rel / 24.0;
        cover = cover.min(share);
        // the convention broken: nerfstudio's OpenGL camera-to-world used as an OpenCV pose
        let wrong = Pose::new(c.pose.r * flip, c.pose.t);
        let (rel_wrong, share_wrong) = mesh_agreement(&bvh, &c.camera, &wrong, &depth);
        broken += if share_wrong > 0.2 { rel_wrong / 24.0 } else { f64::INFINITY };
    }
    eprintln!(
        "orbit depth vs the mesh: mean relative difference {good:.4} (broken convention {broken:.4}), least coverage {cover:.2}"
    );
    assert!(cover > 0.8, "a frame has depth on only {cover:.2} of its pixels");
    assert!(good < BOUND, "the orbit's depth differs from the mesh's by {good:.4} on average");
    assert!(broken > 2.0 * BOUND, "the broken convention passes too ({broken:.4})");
}

/// The bound on the mean relative depth difference: the test preset's field has a held-out median-depth AbsRel of
/// about 0.11 at the data set's own cameras, and measured 0.12 on this orbit (18 Dec 2026), where the broken camera
/// convention measured 0.59.
const BOUND: f64 = 0.2;

fn ffmpeg_on_path() -> Option<std::path::PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).map(|d| d.join("ffmpeg")).find(|p| p.is_file())
}

/// The frames `ffmpeg` decodes from the video `file` (its last progress line's `frame=` count).
fn decoded_frames(ffmpeg: &std::path::Path, file: &std::path::Path) -> usize {
    assert!(file.is_file(), "{} is missing", file.display());
    let o = std::process::Command::new(ffmpeg).arg("-i").arg(file).args(["-f", "null", "-"]).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "ffmpeg could not decode {}: {e}", file.display());
    let last = e.rsplit("frame=").next().unwrap_or("");
    last.split_whitespace().next().and_then(|n| n.parse().ok()).unwrap_or_else(|| panic!("no frame count: {e}"))
}

#[test]
fn render_paths_refuse_bad_requests_with_a_message() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("camera_path.json");
    std::fs::write(
        &bad,
        br#"{"render_width": 8, "render_height": 6, "camera_path": [{"camera_to_world": [1], "fov": 40}]}"#,
    )
    .unwrap();
    let o =
        bin().args(["render", "nowhere", "--path"]).arg(&bad).arg("--out").arg(tmp.path().join("o")).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    // the path is read (and refused, naming the file and the camera) before the field is loaded
    assert!(!o.status.success() && err.contains("camera_path.json") && err.contains("camera 0"), "{err}");
    let o = bin().args(["render", "x", "--orbit", "3", "--path", "y", "--out", "z"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("cannot be used with"), "{err}");
}

/// The same through the 3DGS backbone: `render` takes `gs-train`'s PLY (a Gaussians file, not a field
/// checkpoint), and its orbit's median depth agrees with the mesh.
#[test]
fn an_orbit_of_trained_gaussians_agrees_with_the_mesh() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tabletop16(tmp.path());
    let gs = tmp.path().join("gs");
    ok(bin().args(["--quiet", "gs-train", "--iters", "300"]).arg(&data).arg("--out").arg(&gs));
    let ply = gs.join("point_cloud.ply");
    let out = tmp.path().join("orbit");
    let (stdout, _) =
        ok(bin().arg("render").arg(&ply).arg("--data").arg(&data).args(["--orbit", "8", "--json", "--out"]).arg(&out));
    let summary: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(summary["rendered"], 8, "{stdout}");
    let cams = nevstereo_pipeline::camera_path::read_nerfstudio(&out.join("camera_path.json")).unwrap();
    let scene = nevstereo_io::read_scene(&data).unwrap();
    let mesh = nevstereo_io::ply::read_mesh(scene.gt_mesh.as_ref().unwrap()).unwrap();
    let bvh = nevstereo_eval::bvh::TriangleBvh::new(&mesh).unwrap();
    let (mut good, mut cover) = (0.0, 1.0f64);
    for (i, c) in cams.iter().enumerate() {
        let depth = nevstereo_io::image_io::read_exr(&out.join("depth").join(format!("{i:05}.exr"))).unwrap();
        let (rel, share) = mesh_agreement(&bvh, &c.camera, &c.pose, &depth);
        good += rel / cams.len() as f64;
        cover = cover.min(share);
    }
    eprintln!("3dgs orbit depth vs the mesh: mean relative difference {good:.4}, least coverage {cover:.2}");
    assert!(cover > 0.5, "a frame has depth on only {cover:.2} of its pixels");
    assert!(good < BOUND, "the orbit's depth differs from the mesh's by {good:.4} on average");
    // the same folder (gs-train's output) is found too; a folder with neither is refused by name
    ok(bin()
        .arg("render")
        .arg(&gs)
        .arg("--data")
        .arg(&data)
        .args(["--split", "val", "--out"])
        .arg(tmp.path().join("v")));
    let o = bin().arg("render").arg(&data).arg("--data").arg(&data).arg("--out").arg(tmp.path().join("w")).output();
    let err = String::from_utf8_lossy(&o.unwrap().stderr).into_owned();
    assert!(err.contains("neither a field checkpoint") && err.contains("3DGS"), "{err}");
    // 3DGS has no samples per ray to scale
    let o = bin()
        .arg("render")
        .arg(&ply)
        .arg("--data")
        .arg(&data)
        .args(["--sample-scale", "0.5", "--out"])
        .arg(tmp.path().join("s"))
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("no samples per ray"));
}
