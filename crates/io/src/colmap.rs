//! COLMAP sparse models, text (`cameras.txt`, `images.txt`, `points3D.txt`) and binary (`*.bin`), read and write.
//!
//! COLMAP stores world-to-camera poses (`X_cam = R(q) X_world + t`, OpenCV axes, Hamilton quaternion `w x y z`)
//! and uses pixel centres at +0.5, like nevstereo; only the pose direction is converted here.
//!
//! Reading: frames are sorted by image name, cameras by COLMAP camera id; the images are looked for in
//! `<model>/images`, `<model>/../images`, `<model>/../../images` (the `sparse/0` layout), else beside the model.
//! Writing: camera `i` gets id `i + 1`, frame `i` image id `i + 1`, point `i` point id `i + 1`; each image lists
//! only the 2D observations of the tracks (2D points without a 3D point are not kept). Frames without a pose
//! cannot be stored in COLMAP and are skipped with a warning.

use crate::{Frame, IoError, Result, Scene, SparsePoint, SparsePoints, write_atomic_with};
use nalgebra::Vector3;
use nevstereo_geom::{Camera, CameraModel, Pose};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Camera-to-world pose from COLMAP's world-to-camera quaternion (w, x, y, z) and translation.
pub fn pose_from_colmap(q: [f64; 4], t: [f64; 3]) -> Pose {
    Pose::from_quaternion(q, Vector3::new(t[0], t[1], t[2])).inverse()
}

/// COLMAP's world-to-camera quaternion (w, x, y, z; w >= 0) and translation of a camera-to-world pose.
pub fn pose_to_colmap(p: &Pose) -> ([f64; 4], [f64; 3]) {
    let w2c = p.inverse();
    (w2c.quaternion(), [w2c.t.x, w2c.t.y, w2c.t.z])
}

/// One image record of a COLMAP model before it becomes a [`Frame`].
struct RawImage {
    id: u64,
    q: [f64; 4],
    t: [f64; 3],
    camera_id: u64,
    name: String,
    points2d: Vec<([f64; 2], i64)>,
}

/// One point record of a COLMAP model: xyz, rgb, error, track of (image id, point2D index).
struct RawPoint {
    xyz: [f64; 3],
    rgb: [u8; 3],
    error: f64,
    track: Vec<(u64, u64)>,
}

/// True when `dir` holds a COLMAP text model.
pub fn is_text_model(dir: &Path) -> bool {
    dir.join("cameras.txt").is_file() && dir.join("images.txt").is_file()
}

/// True when `dir` holds a COLMAP binary model.
pub fn is_binary_model(dir: &Path) -> bool {
    dir.join("cameras.bin").is_file() && dir.join("images.bin").is_file()
}

/// The folder that holds the images of the model in `dir` (see the module docs).
pub fn find_image_dir(dir: &Path, names: &[&str]) -> PathBuf {
    let mut candidates = vec![dir.join("images")];
    if let Some(p) = dir.parent() {
        candidates.push(p.join("images"));
        if let Some(pp) = p.parent() {
            candidates.push(pp.join("images"));
        }
    }
    candidates.push(dir.to_path_buf());
    let probe = names.first();
    for c in &candidates {
        match probe {
            Some(n) if c.join(n).is_file() => return c.clone(),
            None if c.is_dir() => return c.clone(),
            _ => {}
        }
    }
    // no image found anywhere: the first existing candidate folder (missing images are reported by the caller)
    candidates.into_iter().find(|c| c.is_dir()).unwrap_or_else(|| dir.to_path_buf())
}

// ---------------------------------------------------------------- text

fn read_to_string(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| IoError::io(path, e))
}

fn parse_f64(tok: Option<&str>, path: &Path, line: usize, what: &str) -> Result<f64> {
    let tok = tok.ok_or_else(|| IoError::format(path, format!("line {line}: missing {what}")))?;
    let v: f64 = tok.parse().map_err(|_| IoError::format(path, format!("line {line}: bad {what} '{tok}'")))?;
    if !v.is_finite() {
        return Err(IoError::format(path, format!("line {line}: {what} is not finite")));
    }
    Ok(v)
}

fn parse_int<T: std::str::FromStr>(tok: Option<&str>, path: &Path, line: usize, what: &str) -> Result<T> {
    let tok = tok.ok_or_else(|| IoError::format(path, format!("line {line}: missing {what}")))?;
    tok.parse().map_err(|_| IoError::format(path, format!("line {line}: bad {what} '{tok}'")))
}

fn read_cameras_text(path: &Path) -> Result<Vec<(u64, Camera)>> {
    let text = read_to_string(path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let ln = i + 1;
        let mut it = line.split_whitespace();
        let id: u64 = parse_int(it.next(), path, ln, "camera id")?;
        let model_name = it.next().ok_or_else(|| IoError::format(path, format!("line {ln}: missing model")))?;
        let model = CameraModel::from_name(model_name)
            .map_err(|_| IoError::format(path, format!("line {ln}: unsupported camera model '{model_name}'")))?;
        let w: u32 = parse_int(it.next(), path, ln, "width")?;
        let h: u32 = parse_int(it.next(), path, ln, "height")?;
        if w == 0 || h == 0 {
            return Err(IoError::format(path, format!("line {ln}: image size {w}x{h}")));
        }
        let params = it.map(|t| parse_f64(Some(t), path, ln, "parameter")).collect::<Result<Vec<_>>>()?;
        let cam = Camera::new(model, w, h, params).map_err(|e| IoError::format(path, format!("line {ln}: {e}")))?;
        check_focal(&cam, id).map_err(|m| IoError::format(path, format!("line {ln}: {m}")))?;
        out.push((id, cam));
    }
    Ok(out)
}

fn read_images_text(path: &Path) -> Result<Vec<RawImage>> {
    let text = read_to_string(path)?;
    let lines: Vec<(usize, &str)> =
        text.lines().enumerate().filter(|(_, l)| !l.trim_start().starts_with('#')).map(|(i, l)| (i + 1, l)).collect();
    let mut out = Vec::new();
    let mut k = 0;
    while k < lines.len() {
        let (ln, header) = lines[k];
        if header.trim().is_empty() {
            k += 1;
            continue;
        }
        let (pln, pts) = lines.get(k + 1).copied().unwrap_or((ln + 1, ""));
        k += 2;
        let mut it = header.split_whitespace();
        let id: u64 = parse_int(it.next(), path, ln, "image id")?;
        let mut q = [0.0; 4];
        for (j, v) in q.iter_mut().enumerate() {
            *v = parse_f64(it.next(), path, ln, &format!("quaternion component {j}"))?;
        }
        let mut t = [0.0; 3];
        for (j, v) in t.iter_mut().enumerate() {
            *v = parse_f64(it.next(), path, ln, &format!("translation component {j}"))?;
        }
        let camera_id: u64 = parse_int(it.next(), path, ln, "camera id")?;
        // the name is the rest of the line after 9 fields (it may contain spaces)
        let name = rest_after_fields(header, 9)
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
            .ok_or_else(|| IoError::format(path, format!("line {ln}: missing image name")))?;
        let toks: Vec<&str> = pts.split_whitespace().collect();
        if !toks.len().is_multiple_of(3) {
            return Err(IoError::format(path, format!("line {pln}: 2D points need 3 values each (x y point3D_id)")));
        }
        let mut points2d = Vec::with_capacity(toks.len() / 3);
        for c in toks.chunks(3) {
            let x = parse_f64(Some(c[0]), path, pln, "2D x")?;
            let y = parse_f64(Some(c[1]), path, pln, "2D y")?;
            let pid: i64 = parse_int(Some(c[2]), path, pln, "point3D id")?;
            points2d.push(([x, y], pid));
        }
        check_quaternion(&q, path, &format!("line {ln}"))?;
        out.push(RawImage { id, q, t, camera_id, name, points2d });
    }
    Ok(out)
}

/// The text of `line` after its first `n` whitespace-separated fields.
fn rest_after_fields(line: &str, n: usize) -> Option<&str> {
    let mut rest = line.trim_start();
    for _ in 0..n {
        let end = rest.find(char::is_whitespace)?;
        rest = rest[end..].trim_start();
    }
    Some(rest)
}

fn read_points_text(path: &Path) -> Result<Vec<RawPoint>> {
    let text = read_to_string(path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let ln = i + 1;
        let toks: Vec<&str> = line.split_whitespace().collect();
        if toks.len() < 8 || !(toks.len() - 8).is_multiple_of(2) {
            return Err(IoError::format(
                path,
                format!("line {ln}: expected ID X Y Z R G B ERROR (IMAGE_ID POINT2D_IDX)*"),
            ));
        }
        let _id: u64 = parse_int(Some(toks[0]), path, ln, "point id")?;
        let xyz = [
            parse_f64(Some(toks[1]), path, ln, "X")?,
            parse_f64(Some(toks[2]), path, ln, "Y")?,
            parse_f64(Some(toks[3]), path, ln, "Z")?,
        ];
        let rgb = [
            parse_int(Some(toks[4]), path, ln, "R")?,
            parse_int(Some(toks[5]), path, ln, "G")?,
            parse_int(Some(toks[6]), path, ln, "B")?,
        ];
        let error = parse_f64(Some(toks[7]), path, ln, "error")?;
        let mut track = Vec::with_capacity((toks.len() - 8) / 2);
        for c in toks[8..].chunks(2) {
            track.push((
                parse_int(Some(c[0]), path, ln, "image id")?,
                parse_int(Some(c[1]), path, ln, "point2D index")?,
            ));
        }
        out.push(RawPoint { xyz, rgb, error, track });
    }
    Ok(out)
}

/// A camera's focal lengths must be positive and finite (its parameters are finite already).
fn check_focal(cam: &Camera, id: u64) -> std::result::Result<(), String> {
    let (fx, fy, _, _) = cam.focal_principal();
    if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0) {
        return Err(format!(
            "camera {id} ({}): focal length fx = {fx}, fy = {fy}; both must be positive and finite",
            cam.model.name()
        ));
    }
    Ok(())
}

fn check_quaternion(q: &[f64; 4], path: &Path, at: &str) -> Result<()> {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !n.is_finite() || n < 1e-6 {
        return Err(IoError::format(path, format!("{at}: quaternion {q:?} is not a rotation")));
    }
    Ok(())
}

/// Reads a COLMAP text model from the folder `dir` (`points3D.txt` is optional).
pub fn read_text(dir: &Path) -> Result<Scene> {
    let cams = read_cameras_text(&dir.join("cameras.txt"))?;
    let imgs = read_images_text(&dir.join("images.txt"))?;
    let pts_path = dir.join("points3D.txt");
    let pts = if pts_path.is_file() { Some(read_points_text(&pts_path)?) } else { None };
    assemble(dir, "colmap-text", cams, imgs, pts, &dir.join("images.txt"), &pts_path)
}

/// Reads a COLMAP binary model from the folder `dir` (`points3D.bin` is optional).
pub fn read_binary(dir: &Path) -> Result<Scene> {
    let cams = read_cameras_binary(&dir.join("cameras.bin"))?;
    let imgs = read_images_binary(&dir.join("images.bin"))?;
    let pts_path = dir.join("points3D.bin");
    let pts = if pts_path.is_file() { Some(read_points_binary(&pts_path)?) } else { None };
    assemble(dir, "colmap-bin", cams, imgs, pts, &dir.join("images.bin"), &pts_path)
}

/// Reads the COLMAP model in `dir`, text or binary (text when both are there).
pub fn read(dir: &Path) -> Result<Scene> {
    if is_text_model(dir) {
        read_text(dir)
    } else if is_binary_model(dir) {
        read_binary(dir)
    } else {
        Err(IoError::UnknownFormat {
            path: dir.to_path_buf(),
            msg: "no cameras.txt/images.txt or cameras.bin/images.bin".into(),
        })
    }
}

fn assemble(
    dir: &Path,
    format: &str,
    cams: Vec<(u64, Camera)>,
    mut imgs: Vec<RawImage>,
    pts: Option<Vec<RawPoint>>,
    images_path: &Path,
    points_path: &Path,
) -> Result<Scene> {
    if imgs.is_empty() {
        return Err(IoError::format(images_path, "has no images (the model has no registered image)"));
    }
    let mut cams = cams;
    cams.sort_by_key(|(id, _)| *id);
    let mut cam_index = HashMap::new();
    for (k, (id, _)) in cams.iter().enumerate() {
        if cam_index.insert(*id, k).is_some() {
            return Err(IoError::format(dir.join("cameras"), format!("camera id {id} appears twice")));
        }
    }
    imgs.sort_by(|a, b| a.name.cmp(&b.name));
    let names: Vec<&str> = imgs.iter().map(|i| i.name.as_str()).collect();
    let image_dir = find_image_dir(dir, &names);
    let mut frames = Vec::with_capacity(imgs.len());
    let mut img_index = HashMap::new();
    for (k, im) in imgs.iter().enumerate() {
        let cam = *cam_index.get(&im.camera_id).ok_or_else(|| {
            IoError::format(
                images_path,
                format!("image '{}' uses camera id {} that is not in the cameras file", im.name, im.camera_id),
            )
        })?;
        if img_index.insert(im.id, k).is_some() {
            return Err(IoError::format(images_path, format!("image id {} appears twice", im.id)));
        }
        frames.push(Frame {
            name: im.name.clone(),
            image: image_dir.join(&im.name),
            camera: cam,
            pose: Some(pose_from_colmap(im.q, im.t)),
            depth_gt: None,
        });
    }
    let points = match pts {
        None => None,
        Some(pts) => {
            let mut out = Vec::with_capacity(pts.len());
            for (pi, p) in pts.into_iter().enumerate() {
                let mut track = Vec::with_capacity(p.track.len());
                for (img_id, idx) in p.track {
                    let k = *img_index.get(&img_id).ok_or_else(|| {
                        IoError::format(
                            points_path,
                            format!("point {pi}: track names image id {img_id} that is not in the model"),
                        )
                    })?;
                    let xy = imgs[k].points2d.get(idx as usize).ok_or_else(|| {
                        IoError::format(
                            points_path,
                            format!(
                                "point {pi}: image {img_id} has no 2D point {idx} ({} points)",
                                imgs[k].points2d.len()
                            ),
                        )
                    })?;
                    track.push((k, xy.0));
                }
                out.push(SparsePoint { xyz: Vector3::from(p.xyz), rgb: p.rgb, error: p.error, track });
            }
            Some(SparsePoints { points: out })
        }
    };
    Ok(Scene {
        format: format.to_string(),
        root: dir.to_path_buf(),
        cameras: cams.into_iter().map(|(_, c)| c).collect(),
        frames,
        points,
        gt_mesh: None,
        split: None,
    })
}

// ---------------------------------------------------------------- binary

/// A little-endian reader over a whole file that reports truncation with the file name.
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    path: &'a Path,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8]> {
        if self.buf.len() - self.pos < n {
            return Err(IoError::Truncated { path: self.path.to_path_buf(), what: what.to_string() });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    fn u64(&mut self, what: &str) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().unwrap_or([0; 8])))
    }
    fn i64(&mut self, what: &str) -> Result<i64> {
        Ok(i64::from_le_bytes(self.take(8, what)?.try_into().unwrap_or([0; 8])))
    }
    fn u32(&mut self, what: &str) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take(4, what)?.try_into().unwrap_or([0; 4])))
    }
    fn i32(&mut self, what: &str) -> Result<i32> {
        Ok(i32::from_le_bytes(self.take(4, what)?.try_into().unwrap_or([0; 4])))
    }
    fn f64(&mut self, what: &str) -> Result<f64> {
        Ok(f64::from_le_bytes(self.take(8, what)?.try_into().unwrap_or([0; 8])))
    }
    fn finite(&mut self, what: &str) -> Result<f64> {
        let v = self.f64(what)?;
        if !v.is_finite() {
            return Err(self.err(format!("{what} is not finite")));
        }
        Ok(v)
    }
    fn u8(&mut self, what: &str) -> Result<u8> {
        Ok(self.take(1, what)?[0])
    }
    /// A count of records of at least `min_size` bytes each, checked against the bytes left.
    fn count(&mut self, what: &str, min_size: usize) -> Result<usize> {
        let n = self.u64(&format!("the number of {what}"))?;
        let left = (self.buf.len() - self.pos) as u64;
        if n.saturating_mul(min_size as u64) > left {
            return Err(IoError::Truncated {
                path: self.path.to_path_buf(),
                what: format!("{n} {what} (only {left} bytes left)"),
            });
        }
        Ok(n as usize)
    }
    fn err(&self, msg: String) -> IoError {
        IoError::format(self.path, format!("at byte {}: {msg}", self.pos))
    }
    fn finish(&self) -> Result<()> {
        if self.pos != self.buf.len() {
            return Err(self.err(format!("{} unexpected trailing bytes", self.buf.len() - self.pos)));
        }
        Ok(())
    }
}

fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| IoError::io(path, e))
}

fn read_cameras_binary(path: &Path) -> Result<Vec<(u64, Camera)>> {
    let buf = read_file(path)?;
    let mut r = Reader { buf: &buf, pos: 0, path };
    let n = r.count("cameras", 24 + 3 * 8)?;
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let what = format!("camera {i}");
        let id = r.i32(&what)?;
        let mid = r.i32(&what)?;
        let model = CameraModel::from_id(mid).ok_or_else(|| r.err(format!("camera {id}: unknown model id {mid}")))?;
        let w = r.u64(&what)?;
        let h = r.u64(&what)?;
        if w == 0 || h == 0 || w > u32::MAX as u64 || h > u32::MAX as u64 {
            return Err(r.err(format!("camera {id}: bad image size {w}x{h}")));
        }
        let params = (0..model.num_params()).map(|_| r.finite(&what)).collect::<Result<Vec<_>>>()?;
        if id < 0 {
            return Err(r.err(format!("negative camera id {id}")));
        }
        let cam = Camera::new(model, w as u32, h as u32, params)?;
        check_focal(&cam, id as u64).map_err(|m| r.err(m))?;
        out.push((id as u64, cam));
    }
    r.finish()?;
    Ok(out)
}

fn read_images_binary(path: &Path) -> Result<Vec<RawImage>> {
    let buf = read_file(path)?;
    let mut r = Reader { buf: &buf, pos: 0, path };
    let n = r.count("images", 4 + 7 * 8 + 4 + 1 + 8)?;
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let what = format!("image {i}");
        let id = r.u32(&what)? as u64;
        let mut q = [0.0; 4];
        for v in q.iter_mut() {
            *v = r.finite(&what)?;
        }
        check_quaternion(&q, path, &what)?;
        let mut t = [0.0; 3];
        for v in t.iter_mut() {
            *v = r.finite(&what)?;
        }
        let camera_id = r.u32(&what)? as u64;
        let mut name = Vec::new();
        loop {
            let c = r.u8(&format!("the name of {what}"))?;
            if c == 0 {
                break;
            }
            name.push(c);
        }
        let name = String::from_utf8(name).map_err(|_| r.err(format!("{what}: name is not UTF-8")))?;
        if name.is_empty() {
            return Err(r.err(format!("{what}: empty name")));
        }
        let n2d = r.count(&format!("2D points of {what}"), 24)?;
        let mut points2d = Vec::with_capacity(n2d);
        for _ in 0..n2d {
            let x = r.f64(&what)?;
            let y = r.f64(&what)?;
            let pid = r.i64(&what)?;
            points2d.push(([x, y], pid));
        }
        out.push(RawImage { id, q, t, camera_id, name, points2d });
    }
    r.finish()?;
    Ok(out)
}

fn read_points_binary(path: &Path) -> Result<Vec<RawPoint>> {
    let buf = read_file(path)?;
    let mut r = Reader { buf: &buf, pos: 0, path };
    let n = r.count("points", 8 + 24 + 3 + 8 + 8)?;
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let what = format!("point {i}");
        let _id = r.u64(&what)?;
        let xyz = [r.finite(&what)?, r.finite(&what)?, r.finite(&what)?];
        let rgb = [r.u8(&what)?, r.u8(&what)?, r.u8(&what)?];
        let error = r.f64(&what)?;
        let len = r.count(&format!("track elements of {what}"), 8)?;
        let mut track = Vec::with_capacity(len);
        for _ in 0..len {
            let img = r.i32(&what)?;
            let idx = r.i32(&what)?;
            if img < 0 || idx < 0 {
                return Err(r.err(format!("{what}: negative track entry ({img}, {idx})")));
            }
            track.push((img as u64, idx as u64));
        }
        out.push(RawPoint { xyz, rgb, error, track });
    }
    r.finish()?;
    Ok(out)
}

// ---------------------------------------------------------------- writing

/// A point to write: its id, the point, its track as (image id, point2D index).
type Track<'a> = (u64, &'a SparsePoint, Vec<(u32, u32)>);

/// What both writers need: the frames with poses and, per kept frame, its 2D observations.
struct Export<'a> {
    /// (image id, frame, world-to-camera q, t)
    images: Vec<(u32, &'a Frame, [f64; 4], [f64; 3])>,
    /// per kept image: (x, y, point id)
    obs: Vec<Vec<([f64; 2], i64)>>,
    /// per point: its point id and its track as (image id, point2D index)
    tracks: Vec<Track<'a>>,
}

fn export<'a>(scene: &'a Scene, dir: &Path) -> Result<Export<'a>> {
    if scene.cameras.is_empty() {
        return Err(IoError::format(dir, "cannot write a COLMAP model without cameras"));
    }
    let mut images = Vec::new();
    let mut slot = vec![None; scene.frames.len()];
    let mut skipped = Vec::new();
    for (k, f) in scene.frames.iter().enumerate() {
        if f.camera >= scene.cameras.len() {
            return Err(IoError::format(
                dir,
                format!("frame '{}' names camera {} of {}", f.name, f.camera, scene.cameras.len()),
            ));
        }
        match &f.pose {
            Some(p) => {
                let (q, t) = pose_to_colmap(p);
                slot[k] = Some(images.len());
                images.push(((k + 1) as u32, f, q, t));
            }
            None => skipped.push(f.name.clone()),
        }
    }
    if images.is_empty() {
        return Err(IoError::format(dir, "cannot write a COLMAP model: no frame has a pose (run SfM first)"));
    }
    if !skipped.is_empty() {
        tracing::warn!(
            "{}: {} frames without a pose are not written: {}",
            dir.display(),
            skipped.len(),
            skipped.join(", ")
        );
    }
    let mut obs: Vec<Vec<([f64; 2], i64)>> = vec![Vec::new(); images.len()];
    let mut tracks = Vec::new();
    if let Some(pts) = &scene.points {
        for (pi, p) in pts.points.iter().enumerate() {
            let pid = (pi + 1) as u64;
            let mut tr = Vec::with_capacity(p.track.len());
            for &(fi, xy) in &p.track {
                let Some(Some(s)) = slot.get(fi) else {
                    continue; // observation in a frame that is not written
                };
                tr.push((images[*s].0, obs[*s].len() as u32));
                obs[*s].push((xy, pid as i64));
            }
            tracks.push((pid, p, tr));
        }
    }
    Ok(Export { images, obs, tracks })
}

/// Writes the scene as a COLMAP text model into the folder `dir` (created if needed), atomically per file.
pub fn write_text(scene: &Scene, dir: &Path) -> Result<()> {
    let ex = export(scene, dir)?;
    write_atomic_with(&dir.join("cameras.txt"), |w| {
        writeln!(w, "# Camera list with one line of data per camera:")?;
        writeln!(w, "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]")?;
        writeln!(w, "# Number of cameras: {}", scene.cameras.len())?;
        for (k, c) in scene.cameras.iter().enumerate() {
            write!(w, "{} {} {} {}", k + 1, c.model.name(), c.width, c.height)?;
            for p in &c.params {
                write!(w, " {p}")?;
            }
            writeln!(w)?;
        }
        Ok(())
    })?;
    write_atomic_with(&dir.join("images.txt"), |w| {
        writeln!(w, "# Image list with two lines of data per image:")?;
        writeln!(w, "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME")?;
        writeln!(w, "#   POINTS2D[] as (X, Y, POINT3D_ID)")?;
        writeln!(w, "# Number of images: {}", ex.images.len())?;
        for (k, (id, f, q, t)) in ex.images.iter().enumerate() {
            writeln!(
                w,
                "{id} {} {} {} {} {} {} {} {} {}",
                q[0],
                q[1],
                q[2],
                q[3],
                t[0],
                t[1],
                t[2],
                f.camera + 1,
                f.name
            )?;
            let line: Vec<String> = ex.obs[k].iter().map(|(xy, pid)| format!("{} {} {pid}", xy[0], xy[1])).collect();
            writeln!(w, "{}", line.join(" "))?;
        }
        Ok(())
    })?;
    write_atomic_with(&dir.join("points3D.txt"), |w| {
        writeln!(w, "# 3D point list with one line of data per point:")?;
        writeln!(w, "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)")?;
        writeln!(w, "# Number of points: {}", ex.tracks.len())?;
        for (pid, p, tr) in &ex.tracks {
            write!(w, "{pid} {} {} {} {} {} {} {}", p.xyz.x, p.xyz.y, p.xyz.z, p.rgb[0], p.rgb[1], p.rgb[2], p.error)?;
            for (img, idx) in tr {
                write!(w, " {img} {idx}")?;
            }
            writeln!(w)?;
        }
        Ok(())
    })?;
    Ok(())
}

/// Writes the scene as a COLMAP binary model into the folder `dir` (created if needed), atomically per file.
pub fn write_binary(scene: &Scene, dir: &Path) -> Result<()> {
    let ex = export(scene, dir)?;
    write_atomic_with(&dir.join("cameras.bin"), |w| {
        w.write_all(&(scene.cameras.len() as u64).to_le_bytes())?;
        for (k, c) in scene.cameras.iter().enumerate() {
            w.write_all(&((k + 1) as i32).to_le_bytes())?;
            w.write_all(&c.model.id().to_le_bytes())?;
            w.write_all(&(c.width as u64).to_le_bytes())?;
            w.write_all(&(c.height as u64).to_le_bytes())?;
            for p in &c.params {
                w.write_all(&p.to_le_bytes())?;
            }
        }
        Ok(())
    })?;
    write_atomic_with(&dir.join("images.bin"), |w| {
        w.write_all(&(ex.images.len() as u64).to_le_bytes())?;
        for (k, (id, f, q, t)) in ex.images.iter().enumerate() {
            w.write_all(&id.to_le_bytes())?;
            for v in q.iter().chain(t.iter()) {
                w.write_all(&v.to_le_bytes())?;
            }
            w.write_all(&((f.camera + 1) as u32).to_le_bytes())?;
            w.write_all(f.name.as_bytes())?;
            w.write_all(&[0])?;
            w.write_all(&(ex.obs[k].len() as u64).to_le_bytes())?;
            for (xy, pid) in &ex.obs[k] {
                w.write_all(&xy[0].to_le_bytes())?;
                w.write_all(&xy[1].to_le_bytes())?;
                w.write_all(&pid.to_le_bytes())?;
            }
        }
        Ok(())
    })?;
    write_atomic_with(&dir.join("points3D.bin"), |w| {
        w.write_all(&(ex.tracks.len() as u64).to_le_bytes())?;
        for (pid, p, tr) in &ex.tracks {
            w.write_all(&pid.to_le_bytes())?;
            for v in [p.xyz.x, p.xyz.y, p.xyz.z] {
                w.write_all(&v.to_le_bytes())?;
            }
            w.write_all(&p.rgb)?;
            w.write_all(&p.error.to_le_bytes())?;
            w.write_all(&(tr.len() as u64).to_le_bytes())?;
            for (img, idx) in tr {
                w.write_all(&(*img as i32).to_le_bytes())?;
                w.write_all(&(*idx as i32).to_le_bytes())?;
            }
        }
        Ok(())
    })?;
    Ok(())
}
