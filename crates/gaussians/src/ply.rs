//! The standard 3DGS PLY (the Inria / gsplat layout that SuperSplat, brush and nerfstudio's viewer open):
//! binary little-endian, one `vertex` element with the float properties
//! `x y z nx ny nz f_dc_0..2 f_rest_0..(3 K - 1) opacity scale_0..2 rot_0..3`, K = (degree + 1)^2 - 1 higher
//! SH coefficients per channel stored channel-major (`f_rest[c * K + k]`); opacity is the logit, scales are
//! logarithms, `rot` is the raw quaternion (w, x, y, z); normals are zero.

use crate::model::{Gaussians, SH_REST};
use crate::{GsError, Result};
use std::io::{BufRead, BufReader, BufWriter, Read, Write};
use std::path::Path;

fn err(path: &Path, msg: impl Into<String>) -> GsError {
    GsError::File { path: path.to_path_buf(), msg: msg.into() }
}

fn rest_per_channel(deg: usize) -> usize {
    (deg + 1) * (deg + 1) - 1
}

/// The property names of a file of SH degree `deg`, in order.
pub fn property_names(deg: usize) -> Vec<String> {
    let mut n: Vec<String> = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"].map(String::from).into();
    n.extend((0..3 * rest_per_channel(deg)).map(|i| format!("f_rest_{i}")));
    n.push("opacity".into());
    n.extend((0..3).map(|i| format!("scale_{i}")));
    n.extend((0..4).map(|i| format!("rot_{i}")));
    n
}

/// Writes `g` (its SH up to `g.sh_degree`) to `path`.
pub fn write(path: &Path, g: &Gaussians) -> Result<()> {
    g.check().map_err(|e| err(path, format!("not written: {e}")))?;
    let k = rest_per_channel(g.sh_degree);
    let names = property_names(g.sh_degree);
    let mut hdr = format!("ply\nformat binary_little_endian 1.0\nelement vertex {}\n", g.len());
    for n in &names {
        hdr.push_str(&format!("property float {n}\n"));
    }
    hdr.push_str("end_header\n");
    let tmp = path.with_extension("ply.tmp");
    let f = std::fs::File::create(&tmp).map_err(|e| err(&tmp, format!("cannot create: {e}")))?;
    let mut w = BufWriter::new(f);
    let mut buf: Vec<u8> = hdr.into_bytes();
    let mut row = Vec::with_capacity(names.len());
    for i in 0..g.len() {
        row.clear();
        row.extend_from_slice(&g.means[3 * i..3 * i + 3]);
        row.extend_from_slice(&[0.0; 3]);
        row.extend_from_slice(&g.sh_dc[3 * i..3 * i + 3]);
        for c in 0..3 {
            for j in 0..k {
                row.push(g.sh_rest[i * SH_REST + j * 3 + c]);
            }
        }
        row.push(g.opacities[i]);
        row.extend_from_slice(&g.log_scales[3 * i..3 * i + 3]);
        row.extend_from_slice(&g.quats[4 * i..4 * i + 4]);
        for v in &row {
            buf.extend_from_slice(&(*v as f32).to_le_bytes());
        }
        if buf.len() > 1 << 20 {
            w.write_all(&buf).map_err(|e| err(&tmp, format!("write failed: {e}")))?;
            buf.clear();
        }
    }
    w.write_all(&buf).and_then(|_| w.flush()).map_err(|e| err(&tmp, format!("write failed: {e}")))?;
    drop(w);
    std::fs::rename(&tmp, path).map_err(|e| err(path, format!("cannot move {} here: {e}", tmp.display())))
}

#[derive(Clone, Copy)]
enum Ty {
    F32,
    F64,
    Other(usize),
}

fn ty(path: &Path, s: &str) -> Result<Ty> {
    Ok(match s {
        "float" | "float32" => Ty::F32,
        "double" | "float64" => Ty::F64,
        "char" | "uchar" | "int8" | "uint8" => Ty::Other(1),
        "short" | "ushort" | "int16" | "uint16" => Ty::Other(2),
        "int" | "uint" | "int32" | "uint32" => Ty::Other(4),
        _ => return Err(err(path, format!("unknown property type '{s}'"))),
    })
}

/// Reads a 3DGS PLY written by [`write`], the Inria code, gsplat or another tool with the same layout
/// (properties in any order; float or double; extra properties are skipped).
pub fn read(path: &Path) -> Result<Gaussians> {
    let f = std::fs::File::open(path).map_err(|e| err(path, format!("cannot open: {e}")))?;
    let mut r = BufReader::new(f);
    let mut line = String::new();
    let mut next = |r: &mut BufReader<std::fs::File>| -> Result<String> {
        line.clear();
        let n = r.read_line(&mut line).map_err(|e| err(path, format!("reading the header: {e}")))?;
        if n == 0 {
            return Err(err(path, "the header ends before end_header"));
        }
        Ok(line.trim_end().to_string())
    };
    if next(&mut r)? != "ply" {
        return Err(err(path, "not a PLY file (no 'ply' magic)"));
    }
    let mut count = None;
    let mut props: Vec<(String, Ty)> = vec![];
    let mut in_vertex = false;
    let mut before_vertex = false;
    loop {
        let l = next(&mut r)?;
        let t: Vec<&str> = l.split_whitespace().collect();
        match t.as_slice() {
            ["end_header"] => break,
            ["format", f, _] if *f != "binary_little_endian" => {
                return Err(err(path, format!("format {f} is not supported (binary_little_endian only)")));
            }
            ["element", "vertex", n] => {
                count = Some(n.parse::<usize>().map_err(|_| err(path, format!("bad vertex count '{n}'")))?);
                in_vertex = true;
            }
            ["element", ..] => {
                if count.is_none() {
                    before_vertex = true;
                }
                in_vertex = false;
            }
            ["property", "list", ..] if in_vertex => return Err(err(path, "list property in the vertex element")),
            ["property", t_, name] if in_vertex => props.push((name.to_string(), ty(path, t_)?)),
            _ => {}
        }
    }
    if before_vertex {
        return Err(err(path, "an element before 'vertex' is not supported"));
    }
    let n = count.ok_or_else(|| err(path, "no vertex element"))?;
    let n_rest = props.iter().filter(|(p, _)| p.starts_with("f_rest_")).count();
    let deg = match n_rest {
        0 => 0,
        9 => 1,
        24 => 2,
        45 => 3,
        k => return Err(err(path, format!("{k} f_rest properties (expected 0, 9, 24 or 45)"))),
    };
    let want = property_names(deg);
    let pos: Vec<usize> = want
        .iter()
        .filter(|w| !w.starts_with('n'))
        .map(|w| {
            props.iter().position(|(p, _)| p == w).ok_or_else(|| err(path, format!("missing vertex property '{w}'")))
        })
        .collect::<Result<_>>()?;
    let mut offs = vec![];
    let mut o = 0;
    for (_, t) in &props {
        offs.push(o);
        o += match t {
            Ty::F32 => 4,
            Ty::F64 => 8,
            Ty::Other(s) => *s,
        };
    }
    for &p in &pos {
        if let Ty::Other(_) = props[p].1 {
            return Err(err(path, format!("property '{}' is not float or double", props[p].0)));
        }
    }
    let stride = o;
    let mut data = vec![0u8; stride * n];
    r.read_exact(&mut data)
        .map_err(|e| err(path, format!("the data of {n} vertices ({} bytes) is truncated: {e}", stride * n)))?;
    let k = rest_per_channel(deg);
    let mut g = Gaussians::empty(deg);
    let mut vals = vec![0.0; pos.len()];
    for i in 0..n {
        let rec = &data[i * stride..(i + 1) * stride];
        for (v, &p) in vals.iter_mut().zip(&pos) {
            let b = &rec[offs[p]..];
            *v = match props[p].1 {
                Ty::F32 => f32::from_le_bytes(b[..4].try_into().expect("4 bytes")) as f64,
                _ => f64::from_le_bytes(b[..8].try_into().expect("8 bytes")),
            };
        }
        g.means.extend_from_slice(&vals[0..3]);
        g.sh_dc.extend_from_slice(&vals[3..6]);
        let mut rest = [0.0; SH_REST];
        for c in 0..3 {
            for j in 0..k {
                rest[j * 3 + c] = vals[6 + c * k + j];
            }
        }
        g.sh_rest.extend_from_slice(&rest);
        let b = 6 + 3 * k;
        g.opacities.push(vals[b]);
        g.log_scales.extend_from_slice(&vals[b + 1..b + 4]);
        g.quats.extend_from_slice(&vals[b + 4..b + 8]);
    }
    g.check().map_err(|e| err(path, e))?;
    Ok(g)
}
