//! Readers of the RGB-D and multi-view layouts other than COLMAP and transforms.json: Redwood / Tanks and Temples
//! `.log`, TUM RGB-D, NVIDIA HOPE-Video, ScanNet++ (dslr), MobileBrick, Bundler `bundle.out`, the synthetic layout
//! of `nevstereo-synth`, and a plain folder of images.
//!
//! Intrinsics given as an OpenCV matrix (pixel centres at integers: Redwood, TUM, HOPE, MobileBrick) get 0.5 added
//! to `cx`, `cy`, so that they follow nevstereo's convention (pixel centres at +0.5).

use crate::transforms::intern_camera;
use crate::{DepthRef, Frame, IoError, Result, Scene, SparsePoint, SparsePoints, Split};
use nalgebra::{Matrix3, Matrix4, Vector3};
use nevstereo_geom::{Camera, CameraModel, Pose};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Image file extensions recognised in folders.
pub const IMAGE_EXTS: [&str; 8] = ["png", "jpg", "jpeg", "tif", "tiff", "bmp", "ppm", "webp"];

/// True when the file name has an image extension.
pub fn is_image(p: &Path) -> bool {
    p.extension().and_then(|e| e.to_str()).is_some_and(|e| IMAGE_EXTS.contains(&e.to_ascii_lowercase().as_str()))
}

/// Sorted image files directly in `dir`.
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| IoError::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && is_image(p))
        .collect();
    v.sort();
    Ok(v)
}

fn file_name(p: &Path) -> String {
    p.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

fn read_text(p: &Path) -> Result<String> {
    std::fs::read_to_string(p).map_err(|e| IoError::io(p, e))
}

fn image_size(path: &Path) -> Result<(u32, u32)> {
    image::image_dimensions(path).map_err(|e| IoError::Decode { path: path.to_path_buf(), msg: e.to_string() })
}

/// A pinhole camera of an OpenCV intrinsic matrix (pixel centres at integers), in nevstereo's convention.
pub fn camera_from_opencv_k(k: &Matrix3<f64>, width: u32, height: u32) -> Camera {
    Camera {
        model: CameraModel::Pinhole,
        width,
        height,
        params: vec![k[(0, 0)], k[(1, 1)], k[(0, 2)] + 0.5, k[(1, 2)] + 0.5],
    }
}

/// Parses whitespace-separated numbers; `n` of them when given.
fn numbers(text: &str, path: &Path, n: Option<usize>) -> Result<Vec<f64>> {
    let v = text
        .split_whitespace()
        .map(|t| t.parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect::<Option<Vec<f64>>>()
        .ok_or_else(|| IoError::format(path, "expected numbers only"))?;
    if let Some(n) = n
        && v.len() != n
    {
        return Err(IoError::format(path, format!("expected {n} numbers, found {}", v.len())));
    }
    Ok(v)
}

fn check_rotation(m: &Matrix4<f64>, path: &Path, what: &str) -> Result<()> {
    let r = m.fixed_view::<3, 3>(0, 0).into_owned();
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    let det = r.determinant();
    if err <= 1e-3 && det < 0.0 {
        return Err(IoError::format(path, format!("{what}: rotation is a reflection (det = {det:.0})")));
    }
    if err > 1e-3 || det < 0.0 {
        return Err(IoError::format(
            path,
            format!("{what}: rotation block is not a rotation (|R^T R - I| = {err:.2e})"),
        ));
    }
    Ok(())
}

/// The file in `dir` with stem `stem` holding depth: `.exr`, `.pfm`, `.npy` (metres, scale 1) preferred,
/// else `.png` (16-bit, stored value times `png_scale` = metres).
pub fn depth_file(dir: &Path, stem: &str, png_scale: f64) -> Option<DepthRef> {
    crate::image_io::find_depth(dir, stem).map(|path| {
        let scale = if crate::transforms::is_metric(&path) { 1.0 } else { png_scale };
        DepthRef { path, scale }
    })
}

/// Sets `depth_gt` of every frame for which `depth_dir` holds a depth file of the frame's stem (see
/// [`depth_file`]); returns how many frames got one.
pub fn attach_depth(scene: &mut Scene, depth_dir: &Path, png_scale: f64) -> usize {
    let mut n = 0;
    for f in &mut scene.frames {
        if let Some(d) = depth_file(depth_dir, &f.stem(), png_scale) {
            f.depth_gt = Some(d);
            n += 1;
        }
    }
    n
}

// ------------------------------------------------------------------------------------------ Redwood / T&T .log

/// Reads a Redwood / Tanks and Temples trajectory `.log`: blocks of a metadata line `i j n` and a 4x4
/// camera-to-world matrix. Returns the poses in file order.
pub fn read_log(path: &Path) -> Result<Vec<Pose>> {
    let text = read_text(path)?;
    let lines: Vec<(usize, &str)> =
        text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()).map(|(i, l)| (i + 1, l)).collect();
    if !lines.len().is_multiple_of(5) {
        return Err(IoError::format(
            path,
            format!("{} non-empty lines: a .log needs blocks of 5 (metadata line + 4x4 matrix)", lines.len()),
        ));
    }
    let mut out = Vec::with_capacity(lines.len() / 5);
    for (b, block) in lines.chunks(5).enumerate() {
        let (ln, meta) = block[0];
        if meta.split_whitespace().count() != 3 {
            return Err(IoError::format(path, format!("line {ln}: expected the metadata line 'i j n'")));
        }
        let mut m = Matrix4::zeros();
        for (r, (ln, row)) in block[1..].iter().enumerate() {
            let v = numbers(row, path, Some(4))
                .map_err(|_| IoError::format(path, format!("line {ln}: expected 4 numbers")))?;
            for c in 0..4 {
                m[(r, c)] = v[c];
            }
        }
        check_rotation(&m, path, &format!("pose {b}"))?;
        out.push(Pose::from_matrix(&m));
    }
    Ok(out)
}

/// Reads an Open3D pinhole camera json (`width`, `height`, `intrinsic_matrix` column-major 3x3).
pub fn read_open3d_camera(path: &Path) -> Result<Camera> {
    let v: Value =
        serde_json::from_str(&read_text(path)?).map_err(|e| IoError::format(path, format!("invalid JSON: {e}")))?;
    let w = v.get("width").and_then(|x| x.as_u64()).ok_or_else(|| IoError::format(path, "no 'width'"))?;
    let h = v.get("height").and_then(|x| x.as_u64()).ok_or_else(|| IoError::format(path, "no 'height'"))?;
    let m: Vec<f64> = v
        .get("intrinsic_matrix")
        .and_then(|x| x.as_array())
        .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
        .filter(|m: &Vec<f64>| m.len() == 9)
        .ok_or_else(|| IoError::format(path, "'intrinsic_matrix' must be 9 numbers (column-major)"))?;
    let k = Matrix3::from_column_slice(&m);
    Ok(camera_from_opencv_k(&k, w as u32, h as u32))
}

fn find_log(dir: &Path) -> Option<PathBuf> {
    let mut logs: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.extension().is_some_and(|e| e == "log"))
        .collect();
    logs.sort();
    if let Some(t) = logs.iter().find(|p| file_name(p) == "trajectory.log") {
        return Some(t.clone());
    }
    logs.into_iter().find(|p| !file_name(p).contains("odometry"))
}

fn find_camera_json(dirs: &[&Path]) -> Option<PathBuf> {
    for d in dirs {
        let Ok(rd) = std::fs::read_dir(d) else { continue };
        let mut js: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                let n = file_name(p).to_ascii_lowercase();
                n.ends_with(".json") && (n.starts_with("camera") || n.starts_with("intrinsic"))
            })
            .collect();
        js.sort();
        if let Some(j) = js.into_iter().next() {
            return Some(j);
        }
    }
    None
}

/// The folder of colour images of a Redwood-like layout.
fn redwood_color_dir(dir: &Path, log: &Path) -> Option<PathBuf> {
    for n in ["color", "rgb", "image", "images"] {
        if dir.join(n).is_dir() {
            return Some(dir.join(n));
        }
    }
    // Tanks and Temples: `Barn_COLMAP_SfM.log` beside `Barn/`
    let ls = stem(log);
    let mut subs: Vec<PathBuf> =
        std::fs::read_dir(dir).ok()?.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_dir()).collect();
    subs.sort();
    subs.into_iter().find(|p| ls.starts_with(&file_name(p)))
}

/// The Redwood-like folder at or below `dir`: the folder holding a trajectory `.log` and a colour folder.
pub fn find_redwood(dir: &Path) -> Option<(PathBuf, PathBuf)> {
    let check = |d: &Path| find_log(d).filter(|l| redwood_color_dir(d, l).is_some()).map(|l| (d.to_path_buf(), l));
    if let Some(r) = check(dir) {
        return Some(r);
    }
    let mut subs: Vec<PathBuf> =
        std::fs::read_dir(dir).ok()?.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_dir()).collect();
    subs.sort();
    subs.iter().find_map(|s| check(s))
}

/// Reads a Redwood RGB-D layout (`color/` or `rgb/`, `depth/` uint16 mm, a trajectory `.log` camera-to-world,
/// optionally an Open3D camera json here or one folder up), also the Tanks and Temples layout (`Scene.log`
/// beside `Scene/`). Image `k` (sorted) takes pose `k` when the counts agree; otherwise the number in the file
/// name indexes the trajectory (0-based when some image is numbered 0, else 1-based as Tanks and Temples).
/// Without a camera json, 640x480 images get the PrimeSense intrinsics of the Redwood data sets (with a warning);
/// other sizes are an error.
pub fn read_redwood(dir: &Path, log: &Path, top: &Path) -> Result<Scene> {
    let poses = read_log(log)?;
    let color =
        redwood_color_dir(dir, log).ok_or_else(|| IoError::format(dir, "no colour image folder (color/, rgb/)"))?;
    let images = list_images(&color)?;
    if images.is_empty() {
        return Err(IoError::format(&color, "no images"));
    }
    let cam = match find_camera_json(&[dir, top, dir.parent().unwrap_or(dir)]) {
        Some(j) => read_open3d_camera(&j)?,
        None => {
            let (w, h) = image_size(&images[0])?;
            if (w, h) != (640, 480) {
                return Err(IoError::format(
                    dir,
                    format!(
                        "no camera json (camera*.json / intrinsic*.json) and the images are {w}x{h}, not the Redwood 640x480"
                    ),
                ));
            }
            tracing::warn!("{}: no camera json, using the PrimeSense intrinsics 525/525/319.5/239.5", dir.display());
            camera_from_opencv_k(&Matrix3::new(525.0, 0.0, 319.5, 0.0, 525.0, 239.5, 0.0, 0.0, 1.0), 640, 480)
        }
    };
    let index: Vec<usize> = if images.len() == poses.len() {
        (0..images.len()).collect()
    } else {
        let nums: Vec<Option<usize>> = images.iter().map(|p| stem(p).parse::<usize>().ok()).collect();
        if nums.iter().any(|n| n.is_none()) {
            return Err(IoError::format(
                dir,
                format!(
                    "{} images vs {} poses in {} and image names are not frame numbers",
                    images.len(),
                    poses.len(),
                    log.display()
                ),
            ));
        }
        let nums: Vec<usize> = nums.into_iter().flatten().collect();
        let offset = if nums.contains(&0) { 0 } else { 1 };
        tracing::info!(
            "{}: {} images, {} poses: frame number - {offset} indexes the trajectory",
            dir.display(),
            images.len(),
            poses.len()
        );
        nums.iter().map(|n| n - offset).collect()
    };
    let depth_dir = dir.join("depth");
    let mut frames = Vec::new();
    for (img, &k) in images.iter().zip(&index) {
        let pose = poses.get(k).copied().ok_or_else(|| {
            IoError::format(
                log,
                format!("image {} needs pose {k} but the trajectory has {}", img.display(), poses.len()),
            )
        })?;
        let st = stem(img);
        frames.push(Frame {
            name: file_name(img),
            image: img.clone(),
            camera: 0,
            pose: Some(pose),
            depth_gt: depth_file(&depth_dir, &st, 1e-3),
        });
    }
    Ok(Scene { format: "redwood".into(), root: dir.to_path_buf(), cameras: vec![cam], frames, ..Default::default() })
}

// ------------------------------------------------------------------------------------------ TUM RGB-D

fn tum_list(path: &Path) -> Result<Vec<(f64, Vec<String>)>> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut it = line.split_whitespace();
        let t: f64 = it
            .next()
            .and_then(|t| t.parse().ok())
            .ok_or_else(|| IoError::format(path, format!("line {}: bad timestamp", i + 1)))?;
        out.push((t, it.map(|s| s.to_string()).collect()));
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(out)
}

fn nearest<T>(list: &[(f64, T)], t: f64, max_dt: f64) -> Option<&T> {
    let i = list.partition_point(|(s, _)| *s < t);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|j| list.get(j))
        .filter(|(s, _)| (s - t).abs() <= max_dt)
        .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
        .map(|(_, v)| v)
}

/// Reads a TUM RGB-D sequence: `rgb.txt` and `depth.txt` (`timestamp path`), `groundtruth.txt`
/// (`t tx ty tz qx qy qz qw`, camera-to-world), depth uint16 / 5000. Colour frames are associated with the
/// nearest depth and ground-truth stamp within 0.02 s (as TUM's `associate.py`); with a ground truth, frames
/// without a pose are dropped. Intrinsics: an Open3D camera json when present, else TUM's calibration of the
/// sensor named in the folder name (`freiburg1/2/3`), else the ROS default 525/525/319.5/239.5 (warning).
pub fn read_tum(dir: &Path) -> Result<Scene> {
    let rgb = tum_list(&dir.join("rgb.txt"))?;
    let depth = if dir.join("depth.txt").is_file() { tum_list(&dir.join("depth.txt"))? } else { vec![] };
    let gt_path = dir.join("groundtruth.txt");
    let gt: Vec<(f64, Pose)> = if gt_path.is_file() {
        tum_list(&gt_path)?
            .into_iter()
            .map(|(t, v)| {
                let v: Vec<f64> = v.iter().filter_map(|s| s.parse().ok()).collect();
                if v.len() != 7 {
                    return Err(IoError::format(&gt_path, format!("stamp {t}: expected tx ty tz qx qy qz qw")));
                }
                Ok((t, Pose::from_quaternion([v[6], v[3], v[4], v[5]], Vector3::new(v[0], v[1], v[2]))))
            })
            .collect::<Result<_>>()?
    } else {
        vec![]
    };
    let first = rgb.first().ok_or_else(|| IoError::format(dir.join("rgb.txt"), "no frames"))?;
    let first_img = dir.join(first.1.first().map(String::as_str).unwrap_or(""));
    let cam = match find_camera_json(&[dir]) {
        Some(j) => read_open3d_camera(&j)?,
        None => {
            let (w, h) = image_size(&first_img)?;
            let name = dir.to_string_lossy().to_ascii_lowercase();
            let k = if name.contains("freiburg1") {
                [517.3, 516.5, 318.6, 255.3]
            } else if name.contains("freiburg2") {
                [520.9, 521.0, 325.1, 249.7]
            } else if name.contains("freiburg3") {
                [535.4, 539.2, 320.1, 247.6]
            } else {
                tracing::warn!(
                    "{}: no camera json and no freiburg1/2/3 in the name: using 525/525/319.5/239.5",
                    dir.display()
                );
                [525.0, 525.0, 319.5, 239.5]
            };
            camera_from_opencv_k(&Matrix3::new(k[0], 0.0, k[2], 0.0, k[1], k[3], 0.0, 0.0, 1.0), w, h)
        }
    };
    let mut frames = Vec::new();
    let mut dropped = 0;
    let mut no_depth = vec![];
    for (t, v) in &rgb {
        let rel = v.first().ok_or_else(|| IoError::format(dir.join("rgb.txt"), format!("stamp {t}: no file")))?;
        let pose = if gt.is_empty() { None } else { nearest(&gt, *t, 0.02).copied() };
        if !gt.is_empty() && pose.is_none() {
            dropped += 1;
            continue;
        }
        let depth_gt = nearest(&depth, *t, 0.02)
            .and_then(|d| d.first())
            .map(|d| DepthRef { path: dir.join(d), scale: 1.0 / 5000.0 });
        if let Some(d) = &depth_gt
            && !d.path.is_file()
        {
            no_depth.push(d.path.display().to_string());
            continue;
        }
        frames.push(Frame { name: rel.clone(), image: dir.join(rel), camera: 0, pose, depth_gt });
    }
    if dropped > 0 {
        tracing::info!(
            "{}: {dropped} colour frames have no ground-truth pose within 0.02 s and are dropped",
            dir.display()
        );
    }
    if !no_depth.is_empty() {
        tracing::warn!(
            "{}: {} colour frame(s) skipped, their depth file is missing: {}",
            dir.display(),
            no_depth.len(),
            no_depth.join(", ")
        );
    }
    if frames.is_empty() {
        return Err(IoError::format(dir, "no colour frame with a ground-truth pose"));
    }
    Ok(Scene { format: "tum".into(), root: dir.to_path_buf(), cameras: vec![cam], frames, ..Default::default() })
}

// ------------------------------------------------------------------------------------------ HOPE-Video

fn json_matrix<const R: usize, const C: usize>(v: Option<&Value>, path: &Path, what: &str) -> Result<[[f64; C]; R]> {
    let bad = || IoError::format(path, format!("{what} must be a {R}x{C} matrix of numbers"));
    let v = v.ok_or_else(bad)?;
    let flat: Vec<f64> = match v.as_array() {
        Some(rows) if rows.iter().all(|r| r.is_array()) => {
            if rows.len() != R {
                return Err(bad());
            }
            let mut f = Vec::new();
            for r in rows {
                let r = r.as_array().ok_or_else(bad)?;
                if r.len() != C {
                    return Err(bad());
                }
                for x in r {
                    f.push(x.as_f64().filter(|x| x.is_finite()).ok_or_else(bad)?);
                }
            }
            f
        }
        Some(flat) => {
            flat.iter().map(|x| x.as_f64().filter(|x| x.is_finite())).collect::<Option<Vec<_>>>().ok_or_else(bad)?
        }
        None => return Err(bad()),
    };
    if flat.len() != R * C {
        return Err(bad());
    }
    let mut m = [[0.0; C]; R];
    for r in 0..R {
        for c in 0..C {
            m[r][c] = flat[r * C + c];
        }
    }
    Ok(m)
}

/// True when `dir` has HOPE-Video frames (`NNNN_rgb.jpg` beside `NNNN.json`).
pub fn is_hope(dir: &Path) -> bool {
    list_images(dir).ok().is_some_and(|v| {
        v.iter().any(|p| {
            let s = stem(p);
            s.strip_suffix("_rgb").is_some_and(|n| dir.join(format!("{n}.json")).is_file())
        })
    })
}

/// Reads a NVIDIA HOPE-Video scene folder: per frame `NNNN_rgb.jpg`, `NNNN_depth.png` (uint16 mm) and `NNNN.json`
/// with `camera.intrinsics` (3x3) and `camera.extrinsics` (4x4 world-to-camera, metres); `scene.ply` (a point cloud
/// in metres) becomes `gt_mesh`.
pub fn read_hope(dir: &Path) -> Result<Scene> {
    let mut scene = Scene { format: "hope".into(), root: dir.to_path_buf(), ..Default::default() };
    for img in list_images(dir)? {
        let s = stem(&img);
        let Some(n) = s.strip_suffix("_rgb") else { continue };
        let jp = dir.join(format!("{n}.json"));
        if !jp.is_file() {
            continue;
        }
        let v: Value =
            serde_json::from_str(&read_text(&jp)?).map_err(|e| IoError::format(&jp, format!("invalid JSON: {e}")))?;
        let c = v.get("camera").ok_or_else(|| IoError::format(&jp, "no 'camera'"))?;
        let k = json_matrix::<3, 3>(c.get("intrinsics"), &jp, "camera.intrinsics")?;
        let e = json_matrix::<4, 4>(c.get("extrinsics"), &jp, "camera.extrinsics")?;
        let mut m = Matrix4::zeros();
        for r in 0..4 {
            for cc in 0..4 {
                m[(r, cc)] = e[r][cc];
            }
        }
        check_rotation(&m, &jp, "camera.extrinsics")?;
        let (w, h) = match (c.get("width").and_then(|x| x.as_u64()), c.get("height").and_then(|x| x.as_u64())) {
            (Some(w), Some(h)) => (w as u32, h as u32),
            _ => image_size(&img)?,
        };
        let km = Matrix3::new(k[0][0], k[0][1], k[0][2], k[1][0], k[1][1], k[1][2], k[2][0], k[2][1], k[2][2]);
        let camera = intern_camera(&mut scene.cameras, camera_from_opencv_k(&km, w, h));
        let depth = dir.join(format!("{n}_depth.png"));
        scene.frames.push(Frame {
            name: file_name(&img),
            image: img.clone(),
            camera,
            pose: Some(Pose::from_matrix(&m).inverse()),
            depth_gt: depth.is_file().then_some(DepthRef { path: depth, scale: 1e-3 }),
        });
    }
    if scene.frames.is_empty() {
        return Err(IoError::format(dir, "no HOPE-Video frame (NNNN_rgb.jpg + NNNN.json)"));
    }
    let ply = dir.join("scene.ply");
    scene.gt_mesh = ply.is_file().then_some(ply);
    Ok(scene)
}

// ------------------------------------------------------------------------------------------ ScanNet++

/// The `dslr` folder of a ScanNet++ scene at `dir` (the scene folder or its `dslr` folder).
pub fn find_scannetpp(dir: &Path) -> Option<PathBuf> {
    let d = if file_name(dir) == "dslr" { dir.to_path_buf() } else { dir.join("dslr") };
    (d.join("nerfstudio").is_dir() || d.join("colmap").is_dir()).then_some(d)
}

/// Reads the DSLR part of a ScanNet++ scene: `dslr/nerfstudio/transforms_undistorted.json` with
/// `resized_undistorted_images/` (PINHOLE) when present, else `transforms.json` with `resized_images/`
/// (OPENCV_FISHEYE), else the COLMAP model `dslr/colmap/` with `resized_images/`. Split from
/// `train_test_lists.json` (test -> val); `scans/mesh_aligned_0.05.ply` becomes `gt_mesh`.
pub fn read_scannetpp(dslr: &Path) -> Result<(Scene, Vec<PathBuf>)> {
    let ns = dslr.join("nerfstudio");
    let und = ns.join("transforms_undistorted.json");
    let dist = ns.join("transforms.json");
    let (mut scene, missing) = if und.is_file() {
        crate::transforms::read_with_image_dir(&und, &dslr.join("resized_undistorted_images"))?
    } else if dist.is_file() {
        crate::transforms::read_with_image_dir(&dist, &dslr.join("resized_images"))?
    } else {
        let mut s = crate::colmap::read(&dslr.join("colmap"))?;
        for f in &mut s.frames {
            f.image = dslr.join("resized_images").join(&f.name);
        }
        (s, vec![])
    };
    scene.format = "scannetpp".into();
    scene.root = dslr.to_path_buf();
    let lists = dslr.join("train_test_lists.json");
    if lists.is_file() {
        let v: Value = serde_json::from_str(&read_text(&lists)?)
            .map_err(|e| IoError::format(&lists, format!("invalid JSON: {e}")))?;
        let get = |k: &str| -> Vec<String> {
            v.get(k)
                .and_then(|a| a.as_array())
                .map(|a| a.iter().filter_map(|s| s.as_str().map(String::from)).collect())
                .unwrap_or_default()
        };
        scene.split = Some(Split { train: get("train"), val: get("test") });
    }
    let mesh = dslr.parent().unwrap_or(dslr).join("scans").join("mesh_aligned_0.05.ply");
    scene.gt_mesh = mesh.is_file().then_some(mesh);
    Ok((scene, missing))
}

// ------------------------------------------------------------------------------------------ MobileBrick

/// True when `dir` has the MobileBrick layout (`image/`, `intrinsic/`, `pose/`).
pub fn is_mobilebrick(dir: &Path) -> bool {
    dir.join("image").is_dir() && dir.join("intrinsic").is_dir() && dir.join("pose").is_dir()
}

/// Reads a MobileBrick sequence: `image/*.jpg`, `intrinsic/<stem>.txt` (3x3), `pose/<stem>.txt` (4x4
/// camera-to-world), `gt_depth/<stem>.png` (uint16 mm) and `mesh/gt_mesh.ply` when present.
pub fn read_mobilebrick(dir: &Path) -> Result<Scene> {
    let mut scene = Scene { format: "mobilebrick".into(), root: dir.to_path_buf(), ..Default::default() };
    for img in list_images(&dir.join("image"))? {
        let s = stem(&img);
        let kp = dir.join("intrinsic").join(format!("{s}.txt"));
        let pp = dir.join("pose").join(format!("{s}.txt"));
        let k = numbers(&read_text(&kp)?, &kp, Some(9))?;
        let p = numbers(&read_text(&pp)?, &pp, Some(16))?;
        let m = Matrix4::from_row_slice(&p);
        check_rotation(&m, &pp, "pose")?;
        let (w, h) = image_size(&img)?;
        let camera = intern_camera(&mut scene.cameras, camera_from_opencv_k(&Matrix3::from_row_slice(&k), w, h));
        scene.frames.push(Frame {
            name: file_name(&img),
            image: img.clone(),
            camera,
            pose: Some(Pose::from_matrix(&m)),
            depth_gt: depth_file(&dir.join("gt_depth"), &s, 1e-3),
        });
    }
    if scene.frames.is_empty() {
        return Err(IoError::format(dir.join("image"), "no images"));
    }
    let mesh = dir.join("mesh").join("gt_mesh.ply");
    scene.gt_mesh = mesh.is_file().then_some(mesh);
    Ok(scene)
}

// ------------------------------------------------------------------------------------------ Bundler

/// The `bundle.out` at `dir`, in `dir` or in one of its subfolders.
pub fn find_bundle(dir: &Path) -> Option<PathBuf> {
    if dir.is_file() {
        return (file_name(dir) == "bundle.out").then(|| dir.to_path_buf());
    }
    if dir.join("bundle.out").is_file() {
        return Some(dir.join("bundle.out"));
    }
    let mut subs: Vec<PathBuf> =
        std::fs::read_dir(dir).ok()?.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_dir()).collect();
    subs.sort();
    subs.into_iter().map(|s| s.join("bundle.out")).find(|p| p.is_file())
}

/// Reads a Bundler v0.3 `bundle.out`. Images: `list.txt` (first column) beside the bundle or in `image_dir`, else
/// the sorted images of `image_dir` (the folder given, or the bundle's parent); their number must equal the number
/// of cameras. Cameras become RADIAL (f, w/2, h/2, k1, k2); cameras with f = 0 (not registered) have no pose.
/// Bundler's camera looks down -z with y up: nevstereo flips y and z. Track positions are relative to the image
/// centre with y up.
pub fn read_bundler(bundle: &Path, image_dir: &Path) -> Result<Scene> {
    let text = read_text(bundle)?;
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim_start().starts_with('#') && !l.trim().is_empty());
    let mut next = |what: &str| -> Result<(usize, Vec<f64>)> {
        let (i, l) =
            lines.next().ok_or_else(|| IoError::Truncated { path: bundle.to_path_buf(), what: what.into() })?;
        let v = numbers(l, bundle, None)
            .map_err(|_| IoError::format(bundle, format!("line {}: {what}: expected numbers", i + 1)))?;
        Ok((i + 1, v))
    };
    let (ln, head) = next("the header")?;
    if head.len() != 2 {
        return Err(IoError::format(bundle, format!("line {ln}: expected 'num_cameras num_points'")));
    }
    let (nc, np) = (head[0] as usize, head[1] as usize);
    // the image list
    let list = [bundle.parent().unwrap_or(image_dir).join("list.txt"), image_dir.join("list.txt")]
        .into_iter()
        .find(|p| p.is_file());
    let images: Vec<PathBuf> = match list {
        Some(l) => read_text(&l)?
            .lines()
            .filter_map(|s| s.split_whitespace().next())
            .map(|s| l.parent().unwrap_or(image_dir).join(s))
            .collect(),
        None => list_images(image_dir)?,
    };
    if images.len() != nc {
        return Err(IoError::format(
            bundle,
            format!("{nc} cameras but {} images in {}", images.len(), image_dir.display()),
        ));
    }
    let flip = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
    let mut scene = Scene { format: "bundler".into(), root: image_dir.to_path_buf(), ..Default::default() };
    let mut centres = Vec::with_capacity(nc.min(1 << 20));
    for (c, img) in images.iter().enumerate() {
        let what = format!("camera {c}");
        let (ln, fk) = next(&what)?;
        let mut rows = Vec::new();
        for _ in 0..4 {
            rows.push(next(&what)?);
        }
        if fk.len() != 3 || rows.iter().any(|(_, r)| r.len() != 3) {
            return Err(IoError::format(
                bundle,
                format!("line {ln}: {what}: expected 'f k1 k2', 3 rotation rows, 't'"),
            ));
        }
        let r = Matrix3::new(
            rows[0].1[0],
            rows[0].1[1],
            rows[0].1[2],
            rows[1].1[0],
            rows[1].1[1],
            rows[1].1[2],
            rows[2].1[0],
            rows[2].1[1],
            rows[2].1[2],
        );
        let t = Vector3::new(rows[3].1[0], rows[3].1[1], rows[3].1[2]);
        let (w, h) = image_size(img)?;
        let (cx, cy) = (w as f64 * 0.5, h as f64 * 0.5);
        centres.push((cx, cy));
        let pose = if fk[0] == 0.0 {
            None
        } else {
            let mut m = Matrix4::identity();
            m.fixed_view_mut::<3, 3>(0, 0).copy_from(&(flip * r));
            m.fixed_view_mut::<3, 1>(0, 3).copy_from(&(flip * t));
            check_rotation(&m, bundle, &what)?;
            Some(Pose::from_matrix(&m).inverse())
        };
        let f = if fk[0] > 0.0 { fk[0] } else { 1.2 * w.max(h) as f64 };
        let camera = intern_camera(
            &mut scene.cameras,
            Camera { model: CameraModel::Radial, width: w, height: h, params: vec![f, cx, cy, fk[1], fk[2]] },
        );
        scene.frames.push(Frame { name: file_name(img), image: img.clone(), camera, pose, depth_gt: None });
    }
    let mut points = Vec::with_capacity(np.min(1 << 20));
    for p in 0..np {
        let what = format!("point {p}");
        let (ln, xyz) = next(&what)?;
        let (_, rgb) = next(&what)?;
        let (vl, view) = next(&what)?;
        let n_obs = view.first().map(|&n| n as usize).unwrap_or(0);
        if xyz.len() != 3
            || rgb.len() != 3
            || view.is_empty()
            || Some(view.len()) != n_obs.checked_mul(4).and_then(|k| k.checked_add(1))
        {
            return Err(IoError::format(
                bundle,
                format!("line {ln}: {what}: expected 'x y z', 'r g b', 'n (cam key x y)*'"),
            ));
        }
        let mut track = Vec::new();
        for o in view[1..].chunks(4) {
            let c = o[0] as usize;
            let &(cx, cy) =
                centres.get(c).ok_or_else(|| IoError::format(bundle, format!("line {vl}: camera {c} out of range")))?;
            track.push((c, [cx + o[2], cy - o[3]]));
        }
        points.push(SparsePoint {
            xyz: Vector3::new(xyz[0], xyz[1], xyz[2]),
            rgb: [rgb[0] as u8, rgb[1] as u8, rgb[2] as u8],
            error: 0.0,
            track,
        });
    }
    scene.points = Some(SparsePoints { points });
    Ok(scene)
}

// ------------------------------------------------------------------------------------------ images folder

/// A folder of images without poses (SfM is needed). One SIMPLE_PINHOLE camera per image size, with COLMAP's
/// prior focal length 1.2 max(w, h) and the principal point at the centre (a prior for SfM, not a calibration).
pub fn read_image_folder(dir: &Path) -> Result<Scene> {
    let images = list_images(dir)?;
    if images.is_empty() {
        return Err(IoError::UnknownFormat {
            path: dir.to_path_buf(),
            msg: "no images and no known data-set layout".into(),
        });
    }
    let mut scene = Scene { format: "images".into(), root: dir.to_path_buf(), ..Default::default() };
    for img in images {
        // the size SfM sees: ingest turns photos by their EXIF orientation
        let (w, h) = crate::photo::photo_size(&img, crate::photo::Orientation::Apply)?;
        let camera = intern_camera(
            &mut scene.cameras,
            Camera {
                model: CameraModel::SimplePinhole,
                width: w,
                height: h,
                params: vec![1.2 * w.max(h) as f64, w as f64 * 0.5, h as f64 * 0.5],
            },
        );
        scene.frames.push(Frame { name: file_name(&img), image: img, camera, pose: None, depth_gt: None });
    }
    tracing::info!(
        "{}: {} images without poses; focal 1.2 max(w, h) is a prior for SfM",
        dir.display(),
        scene.frames.len()
    );
    Ok(scene)
}

// ------------------------------------------------------------------------------------------ synth

/// True when `dir` is the synthetic layout of `nevstereo-synth`: `sparse/0` and (`split.json` or `gt_mesh.ply`).
pub fn is_synth(dir: &Path) -> bool {
    let m = dir.join("sparse").join("0");
    (crate::colmap::is_text_model(&m) || crate::colmap::is_binary_model(&m))
        && (dir.join("split.json").is_file() || dir.join("gt_mesh.ply").is_file())
}

/// Reads the synthetic layout: poses, cameras and points from `sparse/0`, images from `images/`, GT depth from
/// `depth/` (`.exr` in metres preferred over `.png` in mm), `gt_mesh.ply`, `split.json` (`{"train": [names],
/// "val": [names]}`). A `noisy/` subfolder is a data set of its own (read it with its own path).
pub fn read_synth(dir: &Path) -> Result<Scene> {
    let mut scene = crate::colmap::read(&dir.join("sparse").join("0"))?;
    scene.format = "synth".into();
    scene.root = dir.to_path_buf();
    for f in &mut scene.frames {
        f.image = dir.join("images").join(&f.name);
    }
    attach_depth(&mut scene, &dir.join("depth"), 1e-3);
    let mesh = dir.join("gt_mesh.ply");
    scene.gt_mesh = mesh.is_file().then_some(mesh);
    scene.split = read_split(dir)?;
    Ok(scene)
}

/// The `split.json` of a folder (`{"train": [names], "val": [names]}`), if there is one.
pub fn read_split(dir: &Path) -> Result<Option<Split>> {
    let sp = dir.join("split.json");
    if !sp.is_file() {
        return Ok(None);
    }
    let split: Split =
        serde_json::from_str(&read_text(&sp)?).map_err(|e| IoError::format(&sp, format!("invalid split: {e}")))?;
    Ok(Some(split))
}
