//! Camera paths for rendering a field from new viewpoints: an orbit fitted to a data set's cameras, poses
//! interpolated between consecutive cameras (rotations by slerp, centres linearly), and nerfstudio's camera path
//! JSON (what `ns-render camera-path --camera-path-filename` reads and its viewer writes): `render_width`,
//! `render_height` and per camera `camera_to_world` (16 numbers, row-major, camera-to-world in OpenGL axes: x
//! right, y up, z back) and `fov` (the vertical field of view in degrees); the principal point is the image
//! centre and the pixels are square.

use anyhow::{Context, Result, bail};
use nalgebra::{Matrix3, Matrix4, Vector3};
use nevstereo_geom::{Pinhole, Pose, so3};
use serde_json::{Value, json};
use std::path::Path;

/// One camera of a path: where it is and what it sees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathCamera {
    /// Camera-to-world, OpenCV axes.
    pub pose: Pose,
    /// The image it renders.
    pub camera: Pinhole,
}

/// An orbit fitted to a set of cameras: a circle of `radius` around `centre`, `height` above it along `up`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Orbit {
    /// What the cameras look at.
    pub centre: Vector3<f64>,
    /// The cameras' mean up axis (unit).
    pub up: Vector3<f64>,
    /// Median distance of the cameras from the axis through `centre` along `up`.
    pub radius: f64,
    /// Median height of the cameras above `centre` along `up`.
    pub height: f64,
    /// Unit direction, perpendicular to `up`, from the axis to the first camera (where the orbit starts).
    pub start: Vector3<f64>,
}

/// The point nearest, in the least-squares sense, to every camera's optical axis, when the axes are not nearly
/// parallel and the point lies in front of most cameras.
pub fn axes_meeting_point(poses: &[Pose]) -> Option<Vector3<f64>> {
    let mut a = Matrix3::<f64>::zeros();
    let mut b = Vector3::<f64>::zeros();
    for p in poses {
        let d = p.forward().normalize();
        let m = Matrix3::identity() - d * d.transpose();
        a += m;
        b += m * p.center();
    }
    let eig = a.symmetric_eigen();
    if poses.len() < 2 || eig.eigenvalues.min() < 0.05 * poses.len() as f64 {
        return None;
    }
    let x = a.try_inverse()? * b;
    let in_front = poses.iter().filter(|p| (x - p.center()).dot(&p.forward()) > 0.0).count();
    (2 * in_front > poses.len() && x.iter().all(|v| v.is_finite())).then_some(x)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// A unit vector perpendicular to `v` (unit).
fn perpendicular(v: &Vector3<f64>) -> Vector3<f64> {
    let a = if v.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    v.cross(&a).normalize()
}

/// The world's up axis as the cameras see it: the direction most nearly perpendicular to every camera's x
/// (right) axis, which is level in an upright photo wherever the camera looks (a mean of the cameras' up axes
/// leans towards what they look down at), signed like their mean up (-y) axis; the mean up axis itself when the
/// x axes do not span a plane (cameras that all face one way).
pub fn up_axis(poses: &[Pose]) -> Vector3<f64> {
    let n = poses.len() as f64;
    let mean_up: Vector3<f64> = poses.iter().map(|p| -p.r.column(1).into_owned()).sum();
    let mean_up = if mean_up.norm() > 1e-9 * n { mean_up.normalize() } else { Vector3::z() };
    let mut m = Matrix3::<f64>::zeros();
    for p in poses {
        let x = p.r.column(0).into_owned();
        m += x * x.transpose();
    }
    let e = m.symmetric_eigen();
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]));
    if e.eigenvalues[idx[1]] < 0.05 * n {
        return mean_up;
    }
    let v = e.eigenvectors.column(idx[0]).into_owned().normalize();
    if v.dot(&mean_up) < 0.0 { -v } else { v }
}

impl Orbit {
    /// Fits the orbit to camera poses: the centre is the point nearest every optical axis
    /// ([`axes_meeting_point`]), else (nearly parallel axes) the cameras' look-at point, their mean centre moved
    /// along their mean viewing direction by the cameras' spread; up is [`up_axis`]; radius and height are the
    /// cameras' medians.
    pub fn fit(poses: &[Pose]) -> Result<Orbit> {
        if poses.is_empty() {
            bail!("an orbit needs at least one camera pose");
        }
        if poses.iter().any(|p| !p.is_finite()) {
            bail!("an orbit needs finite camera poses");
        }
        let n = poses.len() as f64;
        let up = up_axis(poses);
        let centre = axes_meeting_point(poses).unwrap_or_else(|| {
            let mean = poses.iter().map(|p| p.center()).sum::<Vector3<f64>>() / n;
            let fwd: Vector3<f64> = poses.iter().map(|p| p.forward()).sum();
            let fwd = if fwd.norm() > 1e-9 { fwd.normalize() } else { poses[0].forward() };
            let spread = median(poses.iter().map(|p| (p.center() - mean).norm()).collect());
            mean + fwd * if spread > 1e-9 { 2.0 * spread } else { 1.0 }
        });
        let horizontal = |c: &Vector3<f64>| {
            let d = c - centre;
            d - up * d.dot(&up)
        };
        let radius = median(poses.iter().map(|p| horizontal(&p.center()).norm()).collect());
        let height = median(poses.iter().map(|p| (p.center() - centre).dot(&up)).collect());
        let h0 = horizontal(&poses[0].center());
        let start = if h0.norm() > 1e-9 { h0.normalize() } else { perpendicular(&up) };
        // cameras straight above the centre: a circle of the height's size
        let radius = if radius > 1e-9 { radius } else { height.abs().max(1e-3) };
        Ok(Orbit { centre, up, radius, height, start })
    }

    /// `n` poses evenly around the orbit, from the first camera's side, each looking at the centre.
    pub fn poses(&self, n: usize) -> Vec<Pose> {
        let side = self.up.cross(&self.start);
        (0..n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                let dir = self.start * a.cos() + side * a.sin();
                look_at(&(self.centre + dir * self.radius + self.up * self.height), &self.centre, &self.up)
            })
            .collect()
    }
}

/// The pose of a camera at `eye` looking at `target` with `up` (world) up in its image (OpenCV axes: x right, y
/// down, z forward).
pub fn look_at(eye: &Vector3<f64>, target: &Vector3<f64>, up: &Vector3<f64>) -> Pose {
    let fwd = (target - eye).try_normalize(1e-12).unwrap_or_else(|| -up.normalize());
    let right = fwd.cross(up).try_normalize(1e-9).unwrap_or_else(|| perpendicular(&fwd));
    let down = fwd.cross(&right);
    Pose::new(Matrix3::from_columns(&[right, down, fwd]), *eye)
}

/// The pose a fraction `t` of the way from `a` to `b`: the rotation by slerp (along the shortest arc), the centre
/// linearly.
pub fn lerp_pose(a: &Pose, b: &Pose, t: f64) -> Pose {
    let w = so3::log(&(a.r.transpose() * b.r));
    Pose::new(a.r * so3::exp(&(w * t)), a.t + (b.t - a.t) * t)
}

/// `k` poses between each pair of consecutive poses, and the poses themselves: `(n - 1) (k + 1) + 1` poses.
pub fn interpolate(poses: &[Pose], k: usize) -> Vec<Pose> {
    let mut out = Vec::with_capacity(poses.len().saturating_sub(1) * (k + 1) + 1);
    for w in poses.windows(2) {
        out.push(w[0]);
        for j in 1..=k {
            out.push(lerp_pose(&w[0], &w[1], j as f64 / (k + 1) as f64));
        }
    }
    out.extend(poses.last());
    out
}

/// A camera of `width` x `height` with the vertical field of view `fov_deg`, square pixels, the principal point in
/// the centre (what nerfstudio's camera path describes).
pub fn camera_from_fov(fov_deg: f64, width: u32, height: u32) -> Pinhole {
    let f = 0.5 * height as f64 / (0.5 * fov_deg.to_radians()).tan();
    Pinhole::new(f, f, 0.5 * width as f64, 0.5 * height as f64, width, height)
}

/// The vertical field of view of `cam` in degrees.
pub fn vertical_fov_deg(cam: &Pinhole) -> f64 {
    2.0 * (0.5 * cam.height as f64 / cam.fy).atan().to_degrees()
}

/// Writes `cams` as a nerfstudio camera path (`fps` frames per second). The format has one image size, square
/// pixels and a centred principal point: cameras of another size are an error, and a camera that is not so is
/// written with its vertical field of view (a warning says so).
pub fn write_nerfstudio(path: &Path, cams: &[PathCamera], fps: f64) -> Result<()> {
    let Some(first) = cams.first() else { bail!("{}: a camera path needs at least one camera", path.display()) };
    let (w, h) = (first.camera.width, first.camera.height);
    let mut list = vec![];
    let mut off_centre = 0;
    for (i, c) in cams.iter().enumerate() {
        if (c.camera.width, c.camera.height) != (w, h) {
            bail!(
                "{}: camera {i} is {}x{}, the path's first {w}x{h} (nerfstudio's camera path has one image size)",
                path.display(),
                c.camera.width,
                c.camera.height
            );
        }
        let k = &c.camera;
        if (k.fx - k.fy).abs() > 1e-6 * k.fy
            || (k.cx - 0.5 * w as f64).abs() > 0.5
            || (k.cy - 0.5 * h as f64).abs() > 0.5
        {
            off_centre += 1;
        }
        let m = nevstereo_io::transforms::pose_to_opengl(&c.pose);
        let flat: Vec<f64> = (0..4).flat_map(|r| (0..4).map(move |col| m[(r, col)])).collect();
        list.push(json!({"camera_to_world": flat, "fov": vertical_fov_deg(k), "aspect": w as f64 / h as f64}));
    }
    if off_centre > 0 {
        tracing::warn!(
            "{}: {off_centre} of {} cameras have non-square pixels or an off-centre principal point, which \
             nerfstudio's camera path cannot hold; written with their vertical field of view",
            path.display(),
            cams.len()
        );
    }
    let doc = json!({
        "camera_type": "perspective",
        "render_width": w,
        "render_height": h,
        "fps": fps,
        "seconds": cams.len() as f64 / fps,
        "smoothness_value": 0.0,
        "is_cycle": false,
        "crop": null,
        "keyframes": [],
        "camera_path": list,
    });
    nevstereo_io::write_atomic(path, &serde_json::to_vec_pretty(&doc)?)?;
    Ok(())
}

/// The largest image side a camera path may ask for.
pub const MAX_PATH_SIDE: u64 = 16384;

fn positive_int(doc: &Value, key: &str) -> Result<u32> {
    match doc.get(key).and_then(Value::as_u64) {
        Some(v) if (1..=MAX_PATH_SIDE).contains(&v) => Ok(v as u32),
        Some(v) => bail!("'{key}' is {v}, not in 1..={MAX_PATH_SIDE}"),
        None => bail!("'{key}' is missing or not a positive integer"),
    }
}

/// The cameras of a nerfstudio camera path (see the module's documentation); errors name the file and the camera.
pub fn read_nerfstudio(path: &Path) -> Result<Vec<PathCamera>> {
    let text = std::fs::read(path).with_context(|| format!("reading the camera path {}", path.display()))?;
    let doc: Value =
        serde_json::from_slice(&text).with_context(|| format!("{}: not a JSON camera path", path.display()))?;
    parse_nerfstudio(&doc).with_context(|| format!("{}: not a nerfstudio camera path", path.display()))
}

/// [`read_nerfstudio`] of a parsed document.
pub fn parse_nerfstudio(doc: &Value) -> Result<Vec<PathCamera>> {
    if let Some(t) = doc.get("camera_type")
        && t.as_str() != Some("perspective")
    {
        bail!("camera_type {t} is not supported (only \"perspective\")");
    }
    let w = positive_int(doc, "render_width")?;
    let h = positive_int(doc, "render_height")?;
    let Some(list) = doc.get("camera_path").and_then(Value::as_array) else {
        bail!("'camera_path' is missing or not a list");
    };
    if list.is_empty() {
        bail!("'camera_path' has no camera");
    }
    let mut out = Vec::with_capacity(list.len());
    for (i, c) in list.iter().enumerate() {
        let m: Vec<f64> = match c.get("camera_to_world").and_then(Value::as_array) {
            Some(a) => a.iter().filter_map(Value::as_f64).filter(|v| v.is_finite()).collect(),
            None => vec![],
        };
        if m.len() != 16 {
            bail!("camera {i}: 'camera_to_world' is not 16 finite numbers");
        }
        let fov = c.get("fov").and_then(Value::as_f64).unwrap_or(f64::NAN);
        if !(fov > 0.0 && fov < 180.0) {
            bail!("camera {i}: 'fov' is missing or not in (0, 180) degrees");
        }
        let m = Matrix4::from_row_slice(&m);
        let r = m.fixed_view::<3, 3>(0, 0).into_owned();
        if (r.transpose() * r - Matrix3::identity()).abs().max() > 1e-3 || r.determinant() <= 0.0 {
            bail!("camera {i}: 'camera_to_world' does not hold a rotation (scaled or mirrored)");
        }
        let mut pose = nevstereo_io::transforms::pose_from_opengl(&m);
        pose.r = so3::orthonormalize(&pose.r);
        out.push(PathCamera { pose, camera: camera_from_fov(fov, w, h) });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cameras on a circle of radius 3, 1 above the point (1, 2, 0.5) (z up), looking at it.
    fn ring(n: usize) -> (Vec<Pose>, Vector3<f64>) {
        let c = Vector3::new(1.0, 2.0, 0.5);
        let up = Vector3::z();
        let poses = (0..n)
            .map(|i| {
                let a = 0.3 + 1.7 * i as f64 / n as f64;
                look_at(&(c + Vector3::new(3.0 * a.cos(), 3.0 * a.sin(), 1.0)), &c, &up)
            })
            .collect();
        (poses, c)
    }

    #[test]
    fn look_at_sees_the_target_upright() {
        let p = look_at(&Vector3::new(0.0, -5.0, 1.0), &Vector3::zeros(), &Vector3::z());
        // the target projects in front, at the image centre's column; world up is image up (-y)
        let q = p.inverse().transform_point(&Vector3::zeros());
        assert!(q.z > 0.0 && q.x.abs() < 1e-12, "{q:?}");
        let u = p.inverse().transform_vector(&Vector3::z());
        assert!(u.y < -0.9, "world up is {u:?} in the camera");
        assert!((p.r.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_orbit_fit_recovers_the_ring_and_its_poses_look_at_the_centre() {
        let (poses, c) = ring(12);
        let o = Orbit::fit(&poses).unwrap();
        assert!((o.centre - c).norm() < 1e-9, "{:?}", o.centre);
        assert!((o.up - Vector3::z()).norm() < 1e-6, "{:?}", o.up);
        assert!((o.radius - 3.0).abs() < 1e-9 && (o.height - 1.0).abs() < 1e-9, "{o:?}");
        let orbit = o.poses(24);
        assert_eq!(orbit.len(), 24);
        // the first pose is the first camera's; each sees the centre at its principal point, at the ring's distance
        assert!((orbit[0].t - poses[0].t).norm() < 1e-9 && (orbit[0].r - poses[0].r).abs().max() < 1e-9);
        for p in &orbit {
            let q = p.inverse().transform_point(&c);
            assert!(q.x.abs() < 1e-9 && q.y.abs() < 1e-9 && (q.z - 10f64.sqrt()).abs() < 1e-9, "{q:?}");
        }
        // a quarter of the way round is a quarter turn about up
        let d0 = orbit[0].t - c;
        let d6 = orbit[6].t - c;
        assert!((d0.x * d6.x + d0.y * d6.y).abs() < 1e-9);
        // parallel axes (a forward-facing capture): a centre in front of the cameras
        let fwd: Vec<Pose> = (0..5).map(|i| Pose::new(Matrix3::identity(), Vector3::new(i as f64, 0.0, 0.0))).collect();
        let o = Orbit::fit(&fwd).unwrap();
        assert!(o.centre.z > 0.5 && (o.centre.x - 2.0).abs() < 1e-9, "{o:?}");
        assert!(Orbit::fit(&[]).is_err());
    }

    #[test]
    fn interpolation_keeps_the_poses_and_halves_rotation_and_centre() {
        let (poses, _) = ring(3);
        let path = interpolate(&poses, 3);
        assert_eq!(path.len(), 2 * 4 + 1);
        for (i, p) in poses.iter().enumerate() {
            assert!((path[4 * i].r - p.r).abs().max() < 1e-12 && (path[4 * i].t - p.t).norm() < 1e-12);
        }
        let mid = path[2];
        let (a, b) = (&poses[0], &poses[1]);
        assert!((mid.t - (a.t + b.t) / 2.0).norm() < 1e-12);
        let total = a.rotation_angle_to(b);
        assert!((a.rotation_angle_to(&mid) - total / 2.0).abs() < 1e-9);
        assert!((mid.rotation_angle_to(b) - total / 2.0).abs() < 1e-9);
        assert_eq!(interpolate(&poses, 0).len(), 3);
        assert_eq!(interpolate(&poses[..1], 5).len(), 1);
    }

    #[test]
    fn a_nerfstudio_path_written_from_poses_reads_back_to_those_poses() {
        let dir = tempfile::tempdir().unwrap();
        let (poses, _) = ring(7);
        let cam = camera_from_fov(50.0, 160, 120);
        let cams: Vec<PathCamera> = poses.iter().map(|&pose| PathCamera { pose, camera: cam }).collect();
        let p = dir.path().join("camera_path.json");
        write_nerfstudio(&p, &cams, 24.0).unwrap();
        let back = read_nerfstudio(&p).unwrap();
        assert_eq!(back.len(), cams.len());
        for (a, b) in cams.iter().zip(&back) {
            assert!((a.pose.r - b.pose.r).abs().max() < 1e-12 && (a.pose.t - b.pose.t).norm() < 1e-12);
            assert!((a.camera.fy - b.camera.fy).abs() < 1e-9 && a.camera.width == b.camera.width);
            assert_eq!((b.camera.cx, b.camera.cy, b.camera.height), (80.0, 60.0, 120));
        }
        // the file holds OpenGL axes: the camera looks down its -z column
        let doc: Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        let m: Vec<f64> =
            doc["camera_path"][0]["camera_to_world"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let fwd = poses[0].forward();
        assert!((m[2] + fwd.x).abs() < 1e-12 && (m[6] + fwd.y).abs() < 1e-12 && (m[10] + fwd.z).abs() < 1e-12);
        assert!((doc["camera_path"][0]["fov"].as_f64().unwrap() - 50.0).abs() < 1e-9);
    }

    #[test]
    fn bad_camera_paths_are_errors_naming_what_is_wrong() {
        let good = json!({"render_width": 8, "render_height": 6, "camera_path": [
            {"camera_to_world": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1], "fov": 40}]});
        assert_eq!(parse_nerfstudio(&good).unwrap().len(), 1);
        let cases = [
            (json!({"render_height": 6, "camera_path": []}), "render_width"),
            (json!({"render_width": 8, "render_height": 0, "camera_path": []}), "render_height"),
            (json!({"render_width": 8, "render_height": 6}), "camera_path"),
            (json!({"render_width": 8, "render_height": 6, "camera_path": []}), "no camera"),
            (
                json!({"render_width": 8, "render_height": 6, "camera_path": [{"camera_to_world": [1, 2], "fov": 40}]}),
                "16 finite",
            ),
            (
                json!({"render_width": 8, "render_height": 6, "camera_path": [
                {"camera_to_world": [2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1], "fov": 40}]}),
                "rotation",
            ),
            (
                json!({"render_width": 8, "render_height": 6, "camera_path": [
                {"camera_to_world": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1], "fov": 190}]}),
                "fov",
            ),
            (json!({"camera_type": "fisheye", "render_width": 8, "render_height": 6, "camera_path": []}), "fisheye"),
        ];
        for (doc, want) in cases {
            let e = format!("{:#}", parse_nerfstudio(&doc).unwrap_err());
            assert!(e.contains(want), "{doc}: {e}");
        }
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.json");
        std::fs::write(&p, b"{ not json").unwrap();
        assert!(format!("{:#}", read_nerfstudio(&p).unwrap_err()).contains("bad.json"));
    }
}
