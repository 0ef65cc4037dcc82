//! The report's 3D view: the mesh (vertex colours, decimated by vertex clustering to a face budget), the fused
//! points (subsampled) and the camera frusta of the input and the refined poses, embedded in the page as JSON with
//! base64 float32 / uint32 arrays, drawn by `viewer.js` (WebGL2, no library).

use super::pictures::ViewFiles;
use super::run_folder::RunFolder;
use anyhow::{Context, Result};
use nalgebra::Vector3;
use nevstereo_io::{Mesh, PointCloud, Scene};
use serde_json::{Value, json};
use std::collections::HashMap;
use std::path::Path;

/// The viewer's script (embedded in every report).
pub const VIEWER_JS: &str = include_str!("viewer.js");

/// How much geometry the page carries.
#[derive(Clone, Copy, Debug)]
pub struct ViewerLimits {
    /// Most triangles of the mesh (more are decimated by vertex clustering).
    pub max_faces: usize,
    /// Most points (more are subsampled evenly).
    pub max_points: usize,
}

impl Default for ViewerLimits {
    /// About 400k triangles and 200k points: 13 MB of base64 at most.
    fn default() -> Self {
        ViewerLimits { max_faces: 400_000, max_points: 200_000 }
    }
}

/// Standard base64 (RFC 4648, with padding).
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let n = (c[0] as u32) << 16 | (*c.get(1).unwrap_or(&0) as u32) << 8 | *c.get(2).unwrap_or(&0) as u32;
        s.push(A[(n >> 18) as usize & 63] as char);
        s.push(A[(n >> 12) as usize & 63] as char);
        s.push(if c.len() > 1 { A[(n >> 6) as usize & 63] as char } else { '=' });
        s.push(if c.len() > 2 { A[n as usize & 63] as char } else { '=' });
    }
    s
}

fn f32s(v: impl IntoIterator<Item = f32>) -> String {
    base64(&v.into_iter().flat_map(f32::to_le_bytes).collect::<Vec<u8>>())
}

fn u32s(v: impl IntoIterator<Item = u32>) -> String {
    base64(&v.into_iter().flat_map(u32::to_le_bytes).collect::<Vec<u8>>())
}

/// RGBA packed little-endian (r in the lowest byte), alpha 255.
fn rgba(c: [u8; 3]) -> u32 {
    c[0] as u32 | (c[1] as u32) << 8 | (c[2] as u32) << 16 | 0xff00_0000
}

/// Vertex clustering on a grid of `res` cells along the longest side: one vertex per occupied cell (the mean of its
/// vertices and colours), triangles that collapse dropped.
fn cluster(mesh: &Mesh, res: f32) -> Mesh {
    let (lo, hi) = bounds(mesh.vertices.iter());
    let cell = ((hi - lo).max() / res).max(1e-12);
    let mut cells: HashMap<[i32; 3], u32> = HashMap::new();
    let mut sums: Vec<(Vector3<f64>, [u32; 3], u32)> = vec![];
    let mut map = Vec::with_capacity(mesh.vertices.len());
    for (i, v) in mesh.vertices.iter().enumerate() {
        let key = [0, 1, 2].map(|k| ((v[k] - lo[k]) / cell).floor() as i32);
        let id = *cells.entry(key).or_insert_with(|| {
            sums.push((Vector3::zeros(), [0; 3], 0));
            sums.len() as u32 - 1
        });
        let s = &mut sums[id as usize];
        s.0 += v.cast::<f64>();
        if let Some(c) = mesh.colors.get(i) {
            for (sum, x) in s.1.iter_mut().zip(c) {
                *sum += *x as u32;
            }
        }
        s.2 += 1;
        map.push(id);
    }
    let faces = mesh
        .faces
        .iter()
        .map(|f| f.map(|i| map[i as usize]))
        .filter(|f| f[0] != f[1] && f[1] != f[2] && f[0] != f[2])
        .collect();
    let colored = !mesh.colors.is_empty();
    Mesh {
        vertices: sums.iter().map(|s| (s.0 / s.2 as f64).cast::<f32>()).collect(),
        colors: if colored { sums.iter().map(|s| s.1.map(|c| (c / s.2) as u8)).collect() } else { vec![] },
        faces,
        normals: vec![],
    }
}

/// The mesh with at most `max_faces` triangles (vertex clustering, coarser until it fits).
pub fn decimate(mesh: &Mesh, max_faces: usize) -> Mesh {
    if mesh.faces.len() <= max_faces {
        return mesh.clone();
    }
    let mut res = 1024.0;
    loop {
        let m = cluster(mesh, res);
        if m.faces.len() <= max_faces || res < 4.0 {
            return m;
        }
        res *= 0.7;
    }
}

fn bounds<'a>(pts: impl Iterator<Item = &'a Vector3<f32>>) -> (Vector3<f32>, Vector3<f32>) {
    let mut lo = Vector3::repeat(f32::INFINITY);
    let mut hi = Vector3::repeat(f32::NEG_INFINITY);
    for p in pts.filter(|p| p.iter().all(|x| x.is_finite())) {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    (lo, hi)
}

/// What the posed views look at: the point nearest every optical axis (`camera_path::axes_meeting_point`).
fn look_at_point(scene: &Scene) -> Option<Vector3<f32>> {
    let poses: Vec<_> = scene.frames.iter().filter_map(|f| f.pose).collect();
    crate::camera_path::axes_meeting_point(&poses).map(|x| x.cast::<f32>())
}

/// Each posed view's frustum: the camera centre and the four image corners at `depth`, 15 floats.
fn frusta(scene: &Scene, depth: f64) -> Vec<Value> {
    let mut v = vec![];
    for (i, f) in scene.frames.iter().enumerate() {
        let Some(pose) = f.pose else { continue };
        let cam = scene.pinhole(i);
        let (w, h) = (cam.width as f64, cam.height as f64);
        let mut pts = vec![pose.center()];
        for (x, y) in [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)] {
            pts.push(pose.transform_point(&cam.unproject(x, y, depth)));
        }
        let flat: Vec<f64> = pts.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
        v.push(json!({"name": f.name, "pts": flat}));
    }
    v
}

/// The viewer's data (JSON), or `None` when the run has nothing to show in 3D yet (no posed views).
pub fn data(rf: &RunFolder, views: &[ViewFiles], limits: &ViewerLimits) -> Result<Option<Value>> {
    let Some(scene) = rf.scene.as_ref().filter(|s| s.has_poses()) else { return Ok(None) };
    let mesh = rf.product("mesh.ply", "tsdf_mesh");
    let points = rf.product("points.ply", "tsdf_mesh");
    scene_data(scene, rf.refined.as_ref(), mesh.as_deref(), points.as_deref(), views, limits).map(Some)
}

/// The viewer's data for the posed `scene` (its frusta as the input poses), the `refined` poses, the mesh and the
/// points (PLY files) when given, and the views' pictures.
pub fn scene_data(
    scene: &Scene,
    refined: Option<&Scene>,
    mesh: Option<&Path>,
    points: Option<&Path>,
    views: &[ViewFiles],
    limits: &ViewerLimits,
) -> Result<Value> {
    let mesh = match mesh {
        Some(p) => Some(nevstereo_io::ply::read_mesh(p).with_context(|| format!("reading {}", p.display()))?),
        None => None,
    };
    let points: Option<PointCloud> = match points {
        Some(p) => Some(nevstereo_io::ply::read_points(p).with_context(|| format!("reading {}", p.display()))?),
        None => None,
    };
    let centres: Vec<Vector3<f32>> = scene.frames.iter().filter_map(|f| f.pose).map(|p| p.center().cast()).collect();
    // the scene's centre: the geometry's bounding box where there is geometry, else the cameras'
    let geometry: Vec<&Vector3<f32>> = match (&mesh, &points) {
        (Some(m), _) if !m.faces.is_empty() => m.vertices.iter().collect(),
        (_, Some(p)) if !p.points.is_empty() => p.points.iter().collect(),
        _ => centres.iter().collect(),
    };
    let (lo, hi) = bounds(geometry.into_iter());
    let radius = ((hi - lo).norm() / 2.0).max(1e-3);
    // what the cameras look at (where the optical axes pass closest), else the geometry's centre
    let centre = look_at_point(scene).filter(|p| p.iter().all(|x| x.is_finite())).unwrap_or((lo + hi) / 2.0);
    let mut dists: Vec<f32> = centres.iter().map(|c| (c - centre).norm()).collect();
    dists.sort_by(|a, b| a.total_cmp(b));
    let cam_dist = dists.get(dists.len() / 2).copied().unwrap_or(radius);
    let frustum_depth = (0.12 * cam_dist) as f64;
    // the scene's up: the cameras' mean up axis (-y in OpenCV's camera axes)
    let up: Vector3<f64> = scene.frames.iter().filter_map(|f| f.pose).map(|p| -p.r.column(1).into_owned()).sum();
    let up = if up.norm() > 1e-9 { up.normalize() } else { Vector3::new(0.0, 0.0, 1.0) };
    let mut d = json!({
        "centre": [centre.x, centre.y, centre.z],
        "radius": radius,
        "up": [up.x, up.y, up.z],
        "frusta": {"input": frusta(scene, frustum_depth)},
        "views": views,
    });
    if let Some(r) = refined {
        d["frusta"]["refined"] = Value::Array(frusta(r, frustum_depth));
    }
    if let Some(m) = mesh.filter(|m| !m.faces.is_empty()) {
        let m = decimate(&m, limits.max_faces);
        let col =
            if m.colors.len() == m.vertices.len() { m.colors.clone() } else { vec![[180, 180, 180]; m.vertices.len()] };
        d["mesh"] = json!({
            "positions": f32s(m.vertices.iter().flat_map(|v| [v.x, v.y, v.z])),
            "colours": u32s(col.into_iter().map(rgba)),
            "indices": u32s(m.faces.iter().flatten().copied()),
            "faces": m.faces.len(),
        });
    }
    if let Some(p) = points.filter(|p| !p.points.is_empty()) {
        let step = p.points.len().div_ceil(limits.max_points).max(1);
        let idx: Vec<usize> = (0..p.points.len()).step_by(step).collect();
        let col = |i: usize| p.colors.get(i).copied().unwrap_or([200, 200, 200]);
        d["points"] = json!({
            "positions": f32s(idx.iter().flat_map(|&i| { let v = p.points[i]; [v.x, v.y, v.z] })),
            "colours": u32s(idx.iter().map(|&i| rgba(col(i)))),
            "count": idx.len(),
            "of": p.points.len(),
        });
    }
    Ok(d)
}

/// JSON safe inside a `<script>` element.
pub fn script_json(v: &Value) -> String {
    v.to_string().replace("</", "<\\/")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc_4648() {
        assert_eq!(base64(b""), "");
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"fo"), "Zm8=");
        assert_eq!(base64(b"foo"), "Zm9v");
        assert_eq!(base64(b"foobar"), "Zm9vYmFy");
        assert_eq!(base64(&[0xff, 0xfe]), "//4=");
    }

    #[test]
    fn decimation_keeps_the_shape_under_the_face_budget() {
        // a 100 x 100 grid of quads in the plane z = 0, coloured by x
        let n = 100u32;
        let mut m = Mesh::default();
        for y in 0..=n {
            for x in 0..=n {
                m.vertices.push(Vector3::new(x as f32 / n as f32, y as f32 / n as f32, 0.0));
                m.colors.push([(x * 255 / n) as u8, 0, 0]);
            }
        }
        let id = |x: u32, y: u32| y * (n + 1) + x;
        for y in 0..n {
            for x in 0..n {
                m.faces.push([id(x, y), id(x + 1, y), id(x + 1, y + 1)]);
                m.faces.push([id(x, y), id(x + 1, y + 1), id(x, y + 1)]);
            }
        }
        let d = decimate(&m, 2000);
        assert!(d.faces.len() <= 2000 && d.faces.len() > 500, "{} faces", d.faces.len());
        let (lo, hi) = bounds(d.vertices.iter());
        assert!(lo.x < 0.05 && hi.x > 0.95 && lo.y < 0.05 && hi.y > 0.95, "{lo:?} {hi:?}");
        assert_eq!(d.colors.len(), d.vertices.len());
        // colours follow the positions
        for (v, c) in d.vertices.iter().zip(&d.colors) {
            assert!((c[0] as f32 - v.x * 255.0).abs() < 8.0, "{v:?} {c:?}");
        }
        assert_eq!(decimate(&m, 1_000_000).faces.len(), m.faces.len());
        assert_eq!(script_json(&json!({"a": "</script>"})), "{\"a\":\"<\\/script>\"}");
    }
}
