//! PLY read/write: point clouds with colours and normals, triangle meshes with vertex colours;
//! ASCII and binary little-endian (binary big-endian is read too).

use crate::{IoError, Mesh, PointCloud, Result, write_atomic};
use nalgebra::Vector3;
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Ty {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Ty {
    fn parse(s: &str) -> Option<Ty> {
        Some(match s {
            "char" | "int8" => Ty::I8,
            "uchar" | "uint8" => Ty::U8,
            "short" | "int16" => Ty::I16,
            "ushort" | "uint16" => Ty::U16,
            "int" | "int32" => Ty::I32,
            "uint" | "uint32" => Ty::U32,
            "float" | "float32" => Ty::F32,
            "double" | "float64" => Ty::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Ty::I8 | Ty::U8 => 1,
            Ty::I16 | Ty::U16 => 2,
            Ty::I32 | Ty::U32 | Ty::F32 => 4,
            Ty::F64 => 8,
        }
    }
}

#[derive(Debug)]
struct Prop {
    name: String,
    ty: Ty,
    /// For list properties: the count type.
    list: Option<Ty>,
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Prop>,
}

#[derive(Clone, Copy, PartialEq)]
enum Encoding {
    Ascii,
    Le,
    Be,
}

/// The contents of a PLY file that nevstereo uses.
#[derive(Default)]
struct PlyData {
    xyz: Vec<Vector3<f32>>,
    normals: Vec<Vector3<f32>>,
    colors: Vec<[u8; 3]>,
    faces: Vec<[u32; 3]>,
}

struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    enc: Encoding,
    path: &'a Path,
}

impl Reader<'_> {
    fn trunc(&self, what: &str) -> IoError {
        IoError::Truncated { path: self.path.to_path_buf(), what: what.to_string() }
    }
    fn ascii_token(&mut self) -> Option<&str> {
        while self.pos < self.bytes.len() && self.bytes[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        let s = self.pos;
        while self.pos < self.bytes.len() && !self.bytes[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        (s < self.pos).then(|| std::str::from_utf8(&self.bytes[s..self.pos]).unwrap_or(""))
    }
    fn read(&mut self, ty: Ty, what: &str) -> Result<f64> {
        if self.enc == Encoding::Ascii {
            let path = self.path;
            let t = self
                .ascii_token()
                .ok_or_else(|| IoError::Truncated { path: path.to_path_buf(), what: what.into() })?
                .to_string();
            return t.parse::<f64>().map_err(|_| IoError::format(path, format!("bad number '{t}' in {what}")));
        }
        let n = ty.size();
        if self.pos + n > self.bytes.len() {
            return Err(self.trunc(what));
        }
        let mut b = [0u8; 8];
        b[..n].copy_from_slice(&self.bytes[self.pos..self.pos + n]);
        if self.enc == Encoding::Be {
            b[..n].reverse();
        }
        self.pos += n;
        Ok(match ty {
            Ty::I8 => b[0] as i8 as f64,
            Ty::U8 => b[0] as f64,
            Ty::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Ty::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Ty::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Ty::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Ty::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Ty::F64 => f64::from_le_bytes(b),
        })
    }
}

fn read_ply(path: &Path) -> Result<PlyData> {
    let bytes = std::fs::read(path).map_err(|e| IoError::io(path, e))?;
    let fmt = |m: String| IoError::format(path, m);
    if !bytes.starts_with(b"ply") {
        return Err(fmt("not a PLY file (no 'ply' magic)".into()));
    }
    let end = bytes
        .windows(10)
        .position(|w| w == b"end_header")
        .ok_or_else(|| IoError::Truncated { path: path.to_path_buf(), what: "PLY header (no end_header)".into() })?;
    let header = String::from_utf8_lossy(&bytes[..end]).into_owned();
    let mut body = end + 10;
    while body < bytes.len() && bytes[body] != b'\n' {
        body += 1;
    }
    body += 1;
    let mut enc = None;
    let mut elements: Vec<Element> = vec![];
    for line in header.lines().skip(1) {
        let t: Vec<&str> = line.split_whitespace().collect();
        match t.first().copied() {
            Some("format") => {
                enc = Some(match t.get(1).copied() {
                    Some("ascii") => Encoding::Ascii,
                    Some("binary_little_endian") => Encoding::Le,
                    Some("binary_big_endian") => Encoding::Be,
                    f => return Err(fmt(format!("unknown PLY format {f:?}"))),
                })
            }
            Some("element") => {
                let (Some(name), Some(count)) = (t.get(1), t.get(2).and_then(|c| c.parse::<usize>().ok())) else {
                    return Err(fmt(format!("bad element line '{line}'")));
                };
                elements.push(Element { name: name.to_string(), count, props: vec![] });
            }
            Some("property") => {
                let el = elements.last_mut().ok_or_else(|| fmt("property before any element".into()))?;
                let prop = if t.get(1) == Some(&"list") {
                    let (Some(c), Some(ty), Some(n)) =
                        (t.get(2).and_then(|s| Ty::parse(s)), t.get(3).and_then(|s| Ty::parse(s)), t.get(4))
                    else {
                        return Err(fmt(format!("bad list property '{line}'")));
                    };
                    Prop { name: n.to_string(), ty, list: Some(c) }
                } else {
                    let (Some(ty), Some(n)) = (t.get(1).and_then(|s| Ty::parse(s)), t.get(2)) else {
                        return Err(fmt(format!("bad property '{line}'")));
                    };
                    Prop { name: n.to_string(), ty, list: None }
                };
                el.props.push(prop);
            }
            _ => {}
        }
    }
    let enc = enc.ok_or_else(|| fmt("PLY header has no format line".into()))?;
    let mut r = Reader { bytes: &bytes, pos: body, enc, path };
    let mut out = PlyData::default();
    for el in &elements {
        let idx = |n: &[&str]| el.props.iter().position(|p| n.contains(&p.name.as_str()));
        let (ix, iy, iz) = (idx(&["x"]), idx(&["y"]), idx(&["z"]));
        let (inx, iny, inz) = (idx(&["nx"]), idx(&["ny"]), idx(&["nz"]));
        let (ir, ig, ib) = (
            idx(&["red", "r", "diffuse_red"]),
            idx(&["green", "g", "diffuse_green"]),
            idx(&["blue", "b", "diffuse_blue"]),
        );
        let iface = idx(&["vertex_indices", "vertex_index"]);
        let is_vertex = el.name == "vertex";
        let is_face = el.name == "face";
        let has_n = is_vertex && inx.is_some() && iny.is_some() && inz.is_some();
        let has_c = is_vertex && ir.is_some() && ig.is_some() && ib.is_some();
        let mut vals = vec![0f64; el.props.len()];
        for k in 0..el.count {
            let what = format!("{} {k} of {}", el.name, el.count);
            let mut poly: Vec<u32> = vec![];
            for (pi, p) in el.props.iter().enumerate() {
                if let Some(ct) = p.list {
                    let n = r.read(ct, &what)?;
                    if !(0.0..=1e6).contains(&n) {
                        return Err(fmt(format!("bad list length {n} in {what}")));
                    }
                    let keep = is_face && Some(pi) == iface;
                    for _ in 0..n as usize {
                        let v = r.read(p.ty, &what)?;
                        if keep {
                            if !(v >= 0.0 && v <= u32::MAX as f64 && v.fract() == 0.0) {
                                return Err(fmt(format!(
                                    "face {k}: vertex index {v} is {}",
                                    if v < 0.0 { "negative" } else { "not a valid index" }
                                )));
                            }
                            poly.push(v as u32);
                        }
                    }
                } else {
                    vals[pi] = r.read(p.ty, &what)?;
                }
            }
            if is_vertex {
                let g = |i: Option<usize>| i.map(|i| vals[i]).unwrap_or(0.0) as f32;
                let xyz = Vector3::new(g(ix), g(iy), g(iz));
                if !xyz.iter().all(|c| c.is_finite()) {
                    return Err(fmt(format!("vertex {k}: position ({}, {}, {}) is not finite", xyz.x, xyz.y, xyz.z)));
                }
                out.xyz.push(xyz);
                if has_n {
                    out.normals.push(Vector3::new(g(inx), g(iny), g(inz)));
                }
                if has_c {
                    let cv = |i: Option<usize>| {
                        let p = &el.props[i.unwrap_or(0)];
                        let v = vals[i.unwrap_or(0)];
                        (if matches!(p.ty, Ty::F32 | Ty::F64) { v * 255.0 } else { v }).round().clamp(0.0, 255.0) as u8
                    };
                    out.colors.push([cv(ir), cv(ig), cv(ib)]);
                }
            } else if is_face && poly.len() >= 3 {
                for j in 1..poly.len() - 1 {
                    out.faces.push([poly[0], poly[j], poly[j + 1]]);
                }
            }
        }
    }
    let nv = out.xyz.len() as u32;
    if let Some(f) = out.faces.iter().find(|f| f.iter().any(|&i| i >= nv)) {
        return Err(fmt(format!("face {f:?} refers to a vertex beyond the {nv} vertices")));
    }
    Ok(out)
}

/// Reads a triangle mesh (polygons are fan-triangulated). Colours and normals are read when present.
pub fn read_mesh(path: &Path) -> Result<Mesh> {
    let d = read_ply(path)?;
    Ok(Mesh { vertices: d.xyz, faces: d.faces, colors: d.colors, normals: d.normals })
}

/// Reads the vertices of a PLY file as a point cloud (faces are ignored).
pub fn read_points(path: &Path) -> Result<PointCloud> {
    let d = read_ply(path)?;
    Ok(PointCloud { points: d.xyz, colors: d.colors, normals: d.normals })
}

fn write_ply(
    path: &Path,
    pts: &[Vector3<f32>],
    normals: &[Vector3<f32>],
    colors: &[[u8; 3]],
    faces: &[[u32; 3]],
    binary: bool,
) -> Result<()> {
    let has_n = !normals.is_empty();
    let has_c = !colors.is_empty();
    if has_n && normals.len() != pts.len() {
        return Err(IoError::format(path, format!("{} normals for {} vertices", normals.len(), pts.len())));
    }
    if has_c && colors.len() != pts.len() {
        return Err(IoError::format(path, format!("{} colours for {} vertices", colors.len(), pts.len())));
    }
    let mut h = format!(
        "ply\nformat {} 1.0\ncomment written by nevstereo\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n",
        if binary { "binary_little_endian" } else { "ascii" },
        pts.len()
    );
    if has_n {
        h.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if has_c {
        h.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    if !faces.is_empty() {
        h.push_str(&format!("element face {}\nproperty list uchar int vertex_indices\n", faces.len()));
    }
    h.push_str("end_header\n");
    let mut buf = h.into_bytes();
    if binary {
        buf.reserve(pts.len() * 27 + faces.len() * 13);
        for i in 0..pts.len() {
            for v in pts[i].iter() {
                buf.extend_from_slice(&v.to_le_bytes());
            }
            if has_n {
                for v in normals[i].iter() {
                    buf.extend_from_slice(&v.to_le_bytes());
                }
            }
            if has_c {
                buf.extend_from_slice(&colors[i]);
            }
        }
        for f in faces {
            buf.push(3);
            for v in f {
                buf.extend_from_slice(&(*v as i32).to_le_bytes());
            }
        }
    } else {
        use std::fmt::Write;
        let mut s = String::new();
        for i in 0..pts.len() {
            let p = pts[i];
            let _ = write!(s, "{} {} {}", p.x, p.y, p.z);
            if has_n {
                let n = normals[i];
                let _ = write!(s, " {} {} {}", n.x, n.y, n.z);
            }
            if has_c {
                let c = colors[i];
                let _ = write!(s, " {} {} {}", c[0], c[1], c[2]);
            }
            s.push('\n');
        }
        for f in faces {
            let _ = writeln!(s, "3 {} {} {}", f[0], f[1], f[2]);
        }
        buf.extend_from_slice(s.as_bytes());
    }
    write_atomic(path, &buf)
}

/// Writes a triangle mesh with optional vertex colours and normals.
pub fn write_mesh(path: &Path, mesh: &Mesh, binary: bool) -> Result<()> {
    if let Some(f) = mesh.faces.iter().find(|f| f.iter().any(|&i| i as usize >= mesh.vertices.len())) {
        return Err(IoError::format(
            path,
            format!("face {f:?} refers to a vertex beyond the {} vertices", mesh.vertices.len()),
        ));
    }
    write_ply(path, &mesh.vertices, &mesh.normals, &mesh.colors, &mesh.faces, binary)
}

/// Writes a point cloud with optional colours and normals.
pub fn write_points(path: &Path, pc: &PointCloud, binary: bool) -> Result<()> {
    write_ply(path, &pc.points, &pc.normals, &pc.colors, &[], binary)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tet() -> Mesh {
        Mesh {
            vertices: vec![
                Vector3::new(0.0, 0.0, 0.0),
                Vector3::new(1.0, 0.0, 0.0),
                Vector3::new(0.0, 1.0, 0.0),
                Vector3::new(0.0, 0.0, 1.5),
            ],
            faces: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            colors: vec![[255, 0, 0], [0, 255, 0], [0, 0, 255], [7, 8, 9]],
            normals: vec![Vector3::new(0.0, 0.0, -1.0); 4],
        }
    }

    #[test]
    fn mesh_round_trip_ascii_and_binary() {
        let dir = tempfile::tempdir().unwrap();
        for binary in [false, true] {
            let p = dir.path().join(format!("m{binary}.ply"));
            write_mesh(&p, &tet(), binary).unwrap();
            assert_eq!(read_mesh(&p).unwrap(), tet());
        }
    }

    #[test]
    fn truncated_binary_is_an_error_not_a_panic() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.ply");
        write_mesh(&p, &tet(), true).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        for n in 0..bytes.len() {
            let q = dir.path().join("t.ply");
            std::fs::write(&q, &bytes[..n]).unwrap();
            let e = read_mesh(&q);
            assert!(e.is_err(), "truncation at {n} of {} accepted", bytes.len());
            assert!(e.unwrap_err().to_string().contains("t.ply"));
        }
    }

    #[test]
    fn reads_the_astrovision_mesh() {
        let p = crate::shared::shared_data("formats/astrovision/vesta_5002.ply");
        let m = read_mesh(&p).unwrap();
        assert_eq!(m.vertices.len(), 5002);
        assert_eq!(m.faces.len(), 10000);
        assert!(m.area() > 0.0);
    }
}
