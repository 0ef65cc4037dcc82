//! instant-ngp / nerfstudio `transforms.json` (read and write) and the Blender synthetic layout
//! (`transforms_{train,val,test}.json` with only `camera_angle_x`).
//!
//! `transform_matrix` is camera-to-world in OpenGL axes (x right, y up, z back); nevstereo flips y and z.
//! Intrinsics: `fl_x fl_y cx cy w h` (or `camera_angle_x`/`camera_angle_y`: `f = 0.5 w / tan(0.5 angle)`),
//! distortion `k1 k2 p1 p2` (OPENCV) or `k1..k4` with `camera_model: OPENCV_FISHEYE`; every key may be given per
//! frame. Missing `cx`/`cy` are `w/2`, `h/2` (pixel centres at +0.5, as nerfstudio). Frames whose image file does
//! not exist (a `file_path` without extension gets `.png`, `.jpg`, ... tried) are skipped with one warning.
//!
//! The writer adds `nevstereo_camera_model` (the exact COLMAP model) and `nevstereo_name` (the frame name) so that a
//! COLMAP -> transforms -> COLMAP round trip keeps every intrinsic and name; other readers ignore these keys.

use crate::{DepthRef, Frame, IoError, Result, Scene, Split, write_atomic};
use nalgebra::{Matrix3, Matrix4, Vector3};
use nevstereo_geom::{Camera, CameraModel, Pose};
use serde_json::{Map, Value, json};
use std::path::{Path, PathBuf};

/// OpenGL <-> OpenCV camera axes: flips y and z.
fn flip() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))
}

/// nevstereo pose (camera-to-world, OpenCV axes) of a camera-to-world matrix in OpenGL axes.
pub fn pose_from_opengl(m: &Matrix4<f64>) -> Pose {
    let p = Pose::from_matrix(m);
    Pose { r: p.r * flip(), t: p.t }
}

/// Camera-to-world matrix in OpenGL axes of a nevstereo pose.
pub fn pose_to_opengl(p: &Pose) -> Matrix4<f64> {
    Pose { r: p.r * flip(), t: p.t }.to_matrix()
}

/// Image file extensions tried for a `file_path` that does not exist as written.
const EXTS: [&str; 6] = ["png", "jpg", "jpeg", "PNG", "JPG", "JPEG"];

/// Resolves a `file_path` relative to `base`, trying image extensions when it has none or does not exist.
pub(crate) fn resolve_image(base: &Path, file_path: &str) -> Option<PathBuf> {
    let p = base.join(file_path);
    if p.is_file() {
        return Some(p);
    }
    for e in EXTS {
        let mut s = p.clone().into_os_string();
        s.push(".");
        s.push(e);
        let q = PathBuf::from(s);
        if q.is_file() {
            return Some(q);
        }
    }
    None
}

/// Frame name of a `file_path`: the path as written without `./`, with the extension of the file found;
/// for an absolute path, the file name.
fn frame_name(file_path: &str, resolved: &Path) -> String {
    let fp = Path::new(file_path);
    let ext = resolved.extension().map(|e| e.to_string_lossy().into_owned());
    let mut name = if fp.is_absolute() {
        fp.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| file_path.to_string())
    } else {
        file_path.trim_start_matches("./").to_string()
    };
    if let Some(e) = ext
        && !name.ends_with(&format!(".{e}"))
    {
        name = format!("{name}.{e}");
    }
    name
}

fn num(v: &Value, key: &str) -> Option<f64> {
    v.get(key).and_then(|x| x.as_f64())
}

/// Intrinsics of one frame: the frame's keys override the file's.
struct Intr<'a> {
    top: &'a Value,
    frame: &'a Value,
}

impl Intr<'_> {
    fn get(&self, key: &str) -> Option<f64> {
        num(self.frame, key).or_else(|| num(self.top, key))
    }
    /// A key that is present must be a number: `fl_x` as a string is an error naming the key and the value.
    fn check_number(&self, key: &str, json: &Path, k: usize) -> Result<()> {
        for v in [self.frame.get(key), self.top.get(key)].into_iter().flatten() {
            let kind = match v {
                Value::Number(_) => continue,
                Value::String(s) => format!("string {s:?}"),
                Value::Bool(b) => format!("boolean {b}"),
                Value::Null => "null".into(),
                Value::Array(_) => "an array".into(),
                Value::Object(_) => "an object".into(),
            };
            return Err(IoError::format(json, format!("frame {k}: {key} must be a number, got {kind}")));
        }
        Ok(())
    }
    fn get_str(&self, key: &str) -> Option<&str> {
        self.frame.get(key).and_then(|v| v.as_str()).or_else(|| self.top.get(key).and_then(|v| v.as_str()))
    }
}

fn image_size(path: &Path) -> Result<(u32, u32)> {
    image::image_dimensions(path).map_err(|e| IoError::Decode { path: path.to_path_buf(), msg: e.to_string() })
}

fn camera_of(intr: &Intr, json: &Path, image: &Path, k: usize) -> Result<Camera> {
    let (w, h) = match (intr.get("w"), intr.get("h")) {
        (Some(w), Some(h)) if w >= 1.0 && h >= 1.0 => (w as u32, h as u32),
        (Some(_), Some(_)) => return Err(IoError::format(json, format!("frame {k}: bad image size w/h"))),
        _ => image_size(image)?,
    };
    for key in ["fl_x", "fl_y", "cx", "cy", "w", "h", "camera_angle_x", "camera_angle_y"] {
        intr.check_number(key, json, k)?;
    }
    let fx = match (intr.get("fl_x"), intr.get("camera_angle_x")) {
        (Some(f), _) => f,
        (None, Some(a)) => 0.5 * w as f64 / (0.5 * a).tan(),
        _ => return Err(IoError::format(json, format!("frame {k}: no focal length (fl_x or camera_angle_x)"))),
    };
    let fy = match (intr.get("fl_y"), intr.get("camera_angle_y")) {
        (Some(f), _) => f,
        (None, Some(a)) => 0.5 * h as f64 / (0.5 * a).tan(),
        _ => fx,
    };
    let cx = intr.get("cx").unwrap_or(w as f64 * 0.5);
    let cy = intr.get("cy").unwrap_or(h as f64 * 0.5);
    for (n, v) in [("fl_x", fx), ("fl_y", fy), ("cx", cx), ("cy", cy)] {
        if !v.is_finite() || (n.starts_with("fl") && v <= 0.0) {
            return Err(IoError::format(json, format!("frame {k}: bad {n} = {v}")));
        }
    }
    let d = |key: &str| intr.get(key).unwrap_or(0.0);
    let explicit = intr.get_str("nevstereo_camera_model");
    let model = match explicit {
        Some(name) => CameraModel::from_name(name)
            .map_err(|_| IoError::format(json, format!("frame {k}: unknown nevstereo_camera_model '{name}'")))?,
        None => match intr.get_str("camera_model") {
            Some("OPENCV_FISHEYE") => CameraModel::OpencvFisheye,
            _ if [d("k1"), d("k2"), d("p1"), d("p2")].iter().any(|&v| v != 0.0) => CameraModel::Opencv,
            _ => CameraModel::Pinhole,
        },
    };
    if explicit.is_none() && model == CameraModel::Opencv && d("k3") != 0.0 {
        tracing::warn!(
            "{}: frame {k}: k3 = {} is not part of the OPENCV model and is ignored",
            json.display(),
            d("k3")
        );
    }
    let params = match model {
        CameraModel::SimplePinhole => vec![fx, cx, cy],
        CameraModel::Pinhole => vec![fx, fy, cx, cy],
        CameraModel::SimpleRadial => vec![fx, cx, cy, d("k1")],
        CameraModel::Radial => vec![fx, cx, cy, d("k1"), d("k2")],
        CameraModel::Opencv => vec![fx, fy, cx, cy, d("k1"), d("k2"), d("p1"), d("p2")],
        CameraModel::OpencvFisheye => vec![fx, fy, cx, cy, d("k1"), d("k2"), d("k3"), d("k4")],
    };
    Ok(Camera::new(model, w, h, params)?)
}

/// Parses a 4x4 (or 3x4) `transform_matrix` and checks that its rotation block is a rotation.
fn parse_matrix(v: Option<&Value>, json: &Path, k: usize) -> Result<Matrix4<f64>> {
    let bad = |msg: &str| IoError::format(json, format!("frame {k}: transform_matrix {msg}"));
    let rows = v.and_then(|v| v.as_array()).ok_or_else(|| bad("is missing or not an array"))?;
    if rows.len() != 4 && rows.len() != 3 {
        return Err(bad(&format!("has {} rows, expected 4", rows.len())));
    }
    let mut m = Matrix4::identity();
    for (i, row) in rows.iter().enumerate() {
        let row = row.as_array().ok_or_else(|| bad(&format!("row {i} is not an array")))?;
        if row.len() != 4 {
            return Err(bad(&format!("row {i} has {} entries, expected 4", row.len())));
        }
        for (j, x) in row.iter().enumerate() {
            let x = x
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| bad(&format!("entry ({i}, {j}) is not a number")))?;
            m[(i, j)] = x;
        }
    }
    let r = m.fixed_view::<3, 3>(0, 0).into_owned();
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    let det = r.determinant();
    if err <= 1e-3 && det < 0.0 {
        return Err(bad(&format!(
            "has a rotation block that is not a rotation: rotation is a reflection (det = {det:.0})"
        )));
    }
    if err > 1e-3 || det < 0.0 {
        return Err(bad(&format!("has a rotation block that is not a rotation (|R^T R - I| = {err:.2e})")));
    }
    Ok(m)
}

/// Interns `cam` into `cams`, returning its index.
pub(crate) fn intern_camera(cams: &mut Vec<Camera>, cam: Camera) -> usize {
    if let Some(i) = cams.iter().position(|c| *c == cam) {
        return i;
    }
    cams.push(cam);
    cams.len() - 1
}

/// Reads the frames of one transforms file into `scene`; names of missing files go to `missing`.
/// Returns the names of the frames read.
fn read_into(
    path: &Path,
    image_dir: Option<&Path>,
    scene: &mut Scene,
    missing: &mut Vec<PathBuf>,
) -> Result<Vec<String>> {
    let text = std::fs::read_to_string(path).map_err(|e| IoError::io(path, e))?;
    let top: Value = serde_json::from_str(&text).map_err(|e| IoError::format(path, format!("invalid JSON: {e}")))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let mut frames: Vec<&Value> = top
        .get("frames")
        .and_then(|f| f.as_array())
        .ok_or_else(|| IoError::format(path, "no 'frames' array"))?
        .iter()
        .collect();
    // ScanNet++ lists its test views apart
    frames.extend(top.get("test_frames").and_then(|f| f.as_array()).into_iter().flatten());
    let depth_scale = num(&top, "depth_unit_scale_factor").unwrap_or(1e-3);
    let mut names = Vec::new();
    let mut by_file = std::collections::HashMap::new();
    for (k, &fr) in frames.iter().enumerate() {
        let fp = fr
            .get("file_path")
            .and_then(|v| v.as_str())
            .ok_or_else(|| IoError::format(path, format!("frame {k}: no file_path")))?;
        let m = parse_matrix(fr.get("transform_matrix"), path, k)?;
        let Some(image) = resolve_image(base, fp).or_else(|| image_dir.and_then(|d| resolve_image(d, fp))) else {
            missing.push(image_dir.unwrap_or(base).join(fp));
            continue;
        };
        let cam = camera_of(&Intr { top: &top, frame: fr }, path, &image, k)?;
        let camera = intern_camera(&mut scene.cameras, cam);
        let name = match fr.get("nevstereo_name").and_then(|v| v.as_str()) {
            Some(n) => n.to_string(),
            None => frame_name(fp, &image),
        };
        let depth_gt = fr.get("depth_file_path").and_then(|v| v.as_str()).and_then(|d| {
            let p = base.join(d);
            if p.is_file() {
                let scale = num(fr, "nevstereo_depth_scale").unwrap_or(if is_metric(&p) { 1.0 } else { depth_scale });
                Some(DepthRef { path: p, scale })
            } else {
                missing.push(p);
                None
            }
        });
        names.push(name.clone());
        by_file.insert(fp.trim_start_matches("./").to_string(), name.clone());
        scene.frames.push(Frame { name, image, camera, pose: Some(pose_from_opengl(&m)), depth_gt });
    }
    // nerfstudio's explicit split lists
    let list = |key: &str| -> Option<Vec<String>> {
        top.get(key).and_then(|v| v.as_array()).map(|a| {
            a.iter()
                .filter_map(|s| s.as_str())
                .filter_map(|s| by_file.get(s.trim_start_matches("./")).cloned())
                .collect()
        })
    };
    if let Some(train) = list("train_filenames") {
        let mut val = list("val_filenames").unwrap_or_default();
        val.extend(list("test_filenames").unwrap_or_default());
        scene.split = Some(Split { train, val });
    }
    Ok(names)
}

/// True for depth files stored in metres (EXR, PFM, NPY).
pub(crate) fn is_metric(p: &Path) -> bool {
    matches!(
        p.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref(),
        Some("exr" | "pfm" | "npy")
    )
}

fn warn_missing(path: &Path, missing: &[PathBuf]) {
    if !missing.is_empty() {
        let list: Vec<String> = missing.iter().map(|p| p.display().to_string()).collect();
        tracing::warn!(
            "{}: {} files not found (frames without their image are skipped): {}",
            path.display(),
            missing.len(),
            list.join(", ")
        );
    }
}

/// Reads a `transforms.json` (the file itself, or a folder that holds `transforms.json`).
pub fn read(path: &Path) -> Result<Scene> {
    read_report(path).map(|(s, _)| s)
}

/// [`read`], also returning the files that are named but missing (those frames are skipped).
pub fn read_report(path: &Path) -> Result<(Scene, Vec<PathBuf>)> {
    let file = if path.is_dir() { path.join("transforms.json") } else { path.to_path_buf() };
    let root = file.parent().unwrap_or(Path::new(".")).to_path_buf();
    let mut scene = Scene { format: "transforms".into(), root, ..Default::default() };
    let mut missing = Vec::new();
    read_into(&file, None, &mut scene, &mut missing)?;
    warn_missing(&file, &missing);
    if scene.frames.is_empty() {
        return Err(IoError::format(&file, "no frame with an existing image file"));
    }
    Ok((scene, missing))
}

/// Reads a transforms file whose `file_path`s are relative to `image_dir` (when not found beside the file), as
/// ScanNet++'s `dslr/nerfstudio/*.json`.
pub fn read_with_image_dir(file: &Path, image_dir: &Path) -> Result<(Scene, Vec<PathBuf>)> {
    let root = file.parent().unwrap_or(Path::new(".")).to_path_buf();
    let mut scene = Scene { format: "transforms".into(), root, ..Default::default() };
    let mut missing = Vec::new();
    read_into(file, Some(image_dir), &mut scene, &mut missing)?;
    warn_missing(file, &missing);
    if scene.frames.is_empty() {
        return Err(IoError::format(file, "no frame with an existing image file"));
    }
    Ok((scene, missing))
}

/// True when `dir` has the Blender synthetic layout (`transforms_train.json`).
pub fn is_blender(dir: &Path) -> bool {
    dir.join("transforms_train.json").is_file()
}

/// Reads a Blender synthetic scene: `transforms_train.json`, `transforms_val.json` and `transforms_test.json`
/// (the last two optional). Split: train = train frames, val = val and test frames.
pub fn read_blender(dir: &Path) -> Result<(Scene, Vec<PathBuf>)> {
    let mut scene = Scene { format: "blender".into(), root: dir.to_path_buf(), ..Default::default() };
    let mut missing = Vec::new();
    let mut split = Split::default();
    for part in ["train", "val", "test"] {
        let f = dir.join(format!("transforms_{part}.json"));
        if !f.is_file() {
            continue;
        }
        let names = read_into(&f, None, &mut scene, &mut missing)?;
        if part == "train" { split.train.extend(names) } else { split.val.extend(names) }
    }
    warn_missing(dir, &missing);
    if scene.frames.is_empty() {
        return Err(IoError::format(dir, "no frame with an existing image file"));
    }
    scene.split = Some(split);
    Ok((scene, missing))
}

/// `p` relative to `base` (with `..` where it lies beside or above it), so that the file and what it names can
/// move together; absolute only when the two share no root (another drive).
pub fn rel_path(p: &Path, base: &Path) -> String {
    use std::ffi::OsString;
    use std::path::Component;
    let abs = |q: &Path| std::path::absolute(q).unwrap_or_else(|_| q.to_path_buf());
    // the lexical components below the root (`..` folded), or None for a path with a drive prefix
    let norm = |q: &Path| -> Option<Vec<OsString>> {
        let mut out: Vec<OsString> = Vec::new();
        for c in abs(q).components() {
            match c {
                Component::Prefix(_) => return None,
                Component::RootDir | Component::CurDir => {}
                Component::ParentDir => {
                    out.pop();
                }
                Component::Normal(s) => out.push(s.to_os_string()),
            }
        }
        Some(out)
    };
    let (Some(pa), Some(ba)) = (norm(p), norm(base)) else {
        return abs(p).to_string_lossy().into_owned();
    };
    let common = pa.iter().zip(&ba).take_while(|(a, b)| a == b).count();
    let mut parts: Vec<String> = vec!["..".to_string(); ba.len() - common];
    parts.extend(pa[common..].iter().map(|c| c.to_string_lossy().into_owned()));
    parts.join("/")
}

fn intrinsics_json(c: &Camera) -> Map<String, Value> {
    let (fx, fy, cx, cy) = c.focal_principal();
    let mut m = Map::new();
    m.insert("fl_x".into(), json!(fx));
    m.insert("fl_y".into(), json!(fy));
    m.insert("cx".into(), json!(cx));
    m.insert("cy".into(), json!(cy));
    m.insert("w".into(), json!(c.width));
    m.insert("h".into(), json!(c.height));
    let p = &c.params;
    let (model, dist): (&str, Vec<(&str, f64)>) = match c.model {
        CameraModel::SimplePinhole | CameraModel::Pinhole => ("PINHOLE", vec![]),
        CameraModel::SimpleRadial => ("OPENCV", vec![("k1", p[3]), ("k2", 0.0), ("p1", 0.0), ("p2", 0.0)]),
        CameraModel::Radial => ("OPENCV", vec![("k1", p[3]), ("k2", p[4]), ("p1", 0.0), ("p2", 0.0)]),
        CameraModel::Opencv => ("OPENCV", vec![("k1", p[4]), ("k2", p[5]), ("p1", p[6]), ("p2", p[7])]),
        CameraModel::OpencvFisheye => ("OPENCV_FISHEYE", vec![("k1", p[4]), ("k2", p[5]), ("k3", p[6]), ("k4", p[7])]),
    };
    m.insert("camera_model".into(), json!(model));
    m.insert("nevstereo_camera_model".into(), json!(c.model.name()));
    for (k, v) in dist {
        m.insert(k.into(), json!(v));
    }
    m
}

/// Writes the scene as a nerfstudio `transforms.json` at `path` (atomically). Image and depth paths are written
/// relative to the file's folder (see [`write_with_points`]). Frames without a pose are skipped with a warning; a
/// scene with no posed frame is an error.
pub fn write(scene: &Scene, path: &Path) -> Result<()> {
    write_with_points(scene, path, None)
}

/// [`write`], naming a point cloud (`ply_file_path`, nerfstudio's initial points for splatfacto) in the scene's
/// world frame. Every path is relative to the file's folder (`..` where needed), so the file and what it names
/// can move together. A frame's depth is `depth_file_path` with its scale in `nevstereo_depth_scale` and, for
/// nerfstudio, `depth_unit_scale_factor` at the top (16-bit PNG in mm: 0.001, nerfstudio's default).
pub fn write_with_points(scene: &Scene, path: &Path, points: Option<&Path>) -> Result<()> {
    let base = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let mut top = if scene.cameras.len() == 1 { intrinsics_json(&scene.cameras[0]) } else { Map::new() };
    let scales: Vec<f64> = scene.frames.iter().filter_map(|f| f.depth_gt.as_ref().map(|d| d.scale)).collect();
    if let Some(&s) = scales.first() {
        top.insert("depth_unit_scale_factor".into(), json!(s));
    }
    let mut frames = Vec::new();
    let mut skipped = Vec::new();
    let mut file_of = std::collections::HashMap::new();
    for f in &scene.frames {
        let Some(pose) = &f.pose else {
            skipped.push(f.name.clone());
            continue;
        };
        let cam = scene.cameras.get(f.camera).ok_or_else(|| {
            IoError::format(path, format!("frame '{}' names camera {} of {}", f.name, f.camera, scene.cameras.len()))
        })?;
        let m = pose_to_opengl(pose);
        let rows: Vec<Value> = (0..4).map(|i| json!([m[(i, 0)], m[(i, 1)], m[(i, 2)], m[(i, 3)]])).collect();
        let mut fr = if scene.cameras.len() == 1 { Map::new() } else { intrinsics_json(cam) };
        let fp = rel_path(&f.image, base);
        file_of.insert(f.name.clone(), fp.clone());
        fr.insert("file_path".into(), json!(fp));
        fr.insert("nevstereo_name".into(), json!(f.name));
        fr.insert("transform_matrix".into(), Value::Array(rows));
        if let Some(d) = &f.depth_gt {
            fr.insert("depth_file_path".into(), json!(rel_path(&d.path, base)));
            fr.insert("nevstereo_depth_scale".into(), json!(d.scale));
        }
        frames.push(Value::Object(fr));
    }
    if frames.is_empty() {
        return Err(IoError::format(path, "cannot write transforms.json: no frame has a pose (run SfM first)"));
    }
    if !skipped.is_empty() {
        tracing::warn!(
            "{}: {} frames without a pose are not written: {}",
            path.display(),
            skipped.len(),
            skipped.join(", ")
        );
    }
    if let Some(s) = &scene.split {
        let files = |names: &[String]| -> Vec<Value> {
            names.iter().filter_map(|n| file_of.get(n)).map(|p| json!(p)).collect()
        };
        top.insert("train_filenames".into(), Value::Array(files(&s.train)));
        top.insert("val_filenames".into(), Value::Array(files(&s.val)));
    }
    if let Some(p) = points {
        top.insert("ply_file_path".into(), json!(rel_path(p, base)));
    }
    top.insert("frames".into(), Value::Array(frames));
    let text = serde_json::to_string_pretty(&Value::Object(top))
        .map_err(|e| IoError::format(path, format!("cannot serialise: {e}")))?;
    write_atomic(path, text.as_bytes())
}
