//! The 3DGS PLY: write -> read gives the same renders; the header has the standard layout; errors name the
//! file and the problem.

mod common;

use common::*;
use nevstereo_gaussians::{ply, render};

#[test]
fn write_read_gives_the_same_renders() {
    let dir = tempfile::tempdir().unwrap();
    for deg in [3, 1] {
        let mut g = tiny(40, 21 + deg as u64);
        g.sh_degree = deg;
        let p = dir.path().join(format!("g{deg}.ply"));
        ply::write(&p, &g).unwrap();
        let h = ply::read(&p).unwrap();
        assert_eq!(h.len(), g.len());
        assert_eq!(h.sh_degree, deg);
        let view = view8();
        let (a, b) = (render(&g, &view, [0.2; 3]), render(&h, &view, [0.2; 3]));
        let d = a.rgb.data.iter().zip(&b.rgb.data).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        let dd = a.depth.data.iter().zip(&b.depth.data).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        assert!(d < 1e-5, "degree {deg}: max pixel difference {d}");
        assert!(dd < 1e-5, "degree {deg}: max depth difference {dd}");
        assert!(a.alpha.data.iter().any(|&v| v > 0.5), "the test view shows the Gaussians");
        // the file of the read-back set is byte-identical (f32 values round-trip exactly)
        let q = dir.path().join("again.ply");
        ply::write(&q, &h).unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), std::fs::read(&q).unwrap());
    }
}

#[test]
fn header_has_the_inria_layout() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("g.ply");
    ply::write(&p, &tiny(2, 1)).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let hdr = std::str::from_utf8(&bytes[..end]).unwrap();
    let props: Vec<&str> = hdr.lines().filter_map(|l| l.strip_prefix("property float ")).collect();
    assert_eq!(props.len(), 62);
    assert_eq!(&props[..9], &["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]);
    assert_eq!(props[9], "f_rest_0");
    assert_eq!(props[53], "f_rest_44");
    assert_eq!(&props[54..], &["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]);
    assert!(hdr.starts_with("ply\nformat binary_little_endian 1.0\nelement vertex 2\n"));
    assert_eq!(bytes.len() - end, 2 * 62 * 4);
}

#[test]
fn bad_files_are_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.ply");
    std::fs::write(&p, "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n0\n").unwrap();
    let e = ply::read(&p).unwrap_err().to_string();
    assert!(e.contains("bad.ply") && e.contains("format ascii is not supported"), "{e}");
    std::fs::write(&p, "ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nend_header\n")
        .unwrap();
    let e = ply::read(&p).unwrap_err().to_string();
    assert!(e.contains("missing vertex property 'y'"), "{e}");
    let good = dir.path().join("good.ply");
    ply::write(&good, &tiny(3, 2)).unwrap();
    let b = std::fs::read(&good).unwrap();
    std::fs::write(&p, &b[..b.len() - 10]).unwrap();
    let e = ply::read(&p).unwrap_err().to_string();
    assert!(e.contains("truncated"), "{e}");
}
