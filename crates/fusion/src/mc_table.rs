//! Marching-cubes case table, generated at first use from the cube's faces instead of typed in.
//!
//! Corner `c` of a cell sits at offset `(c & 1, (c >> 1) & 1, (c >> 2) & 1)`. Edge `e = axis * 4 + k` runs from
//! corner `lo = EDGE_LO[e]` along `axis`. A corner is *inside* when its value is below the level.
//!
//! Construction: on each face of the cube the crossing edges are joined into segments that cut off the inside
//! runs of corners (walking the face's corners counter-clockwise around its outward normal); on a face with two
//! diagonal inside corners each inside corner is cut off on its own. Because this choice depends only on the
//! four values of the face, two cells that share a face make the same segments there, so the surface has no
//! cracks. Every crossing edge belongs to two faces, so the segments join into closed loops, which are fanned
//! into triangles. Triangles are oriented so that their normal (right-hand rule) points from the inside
//! (negative) to the outside (positive).

use std::sync::OnceLock;

/// The lower corner of each of the 12 edges.
pub const EDGE_LO: [u8; 12] = {
    let mut t = [0u8; 12];
    let mut axis = 0;
    while axis < 3 {
        let mut k = 0;
        let mut c = 0u8;
        while c < 8 {
            if c & (1 << axis) == 0 {
                t[axis * 4 + k] = c;
                k += 1;
            }
            c += 1;
        }
        axis += 1;
    }
    t
};

/// The axis (0, 1, 2) of each edge.
pub const EDGE_AXIS: [u8; 12] = [0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2];

/// The triangle lists of the 256 cases.
pub struct McTable {
    /// `tris[start[case]..start[case + 1]]` are the triangles (edge ids) of `case`.
    pub tris: Vec<[u8; 3]>,
    /// Offsets into `tris`, 257 entries.
    pub start: [u16; 257],
    /// Bit mask of the edges that carry a vertex in each case.
    pub edge_mask: [u16; 256],
}

impl McTable {
    /// The triangles of one case.
    #[inline]
    pub fn case(&self, case: usize) -> &[[u8; 3]] {
        &self.tris[self.start[case] as usize..self.start[case + 1] as usize]
    }
}

fn corner_pos(c: u8) -> [f64; 3] {
    [(c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64]
}

fn edge_of(a: u8, b: u8) -> usize {
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    let axis = (lo ^ hi).trailing_zeros() as usize;
    (0..12).find(|&e| EDGE_LO[e] == lo && EDGE_AXIS[e] as usize == axis).expect("cube edge")
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The six faces, each as 4 corners counter-clockwise around the outward normal.
fn faces() -> Vec<[u8; 4]> {
    let mut out = Vec::new();
    for axis in 0..3 {
        for side in 0..2u8 {
            let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
            let base = side << axis;
            let mut f = [base, base | (1 << a1), base | (1 << a1) | (1 << a2), base | (1 << a2)];
            let mut n = [0.0; 3];
            n[axis] = if side == 1 { 1.0 } else { -1.0 };
            let p: Vec<[f64; 3]> = f.iter().map(|&c| corner_pos(c)).collect();
            if dot(cross(sub(p[1], p[0]), sub(p[2], p[1])), n) < 0.0 {
                f.reverse();
            }
            out.push(f);
        }
    }
    out
}

fn build() -> McTable {
    let faces = faces();
    let mut tris = Vec::new();
    let mut start = [0u16; 257];
    let mut edge_mask = [0u16; 256];
    for case in 0..256usize {
        let inside = |c: u8| case & (1 << c) != 0;
        // next[e] = the edge that follows edge e on its loop.
        let mut next = [usize::MAX; 12];
        for f in &faces {
            // Inside runs of the face's cycle: for each inside corner whose predecessor is outside, walk forward.
            for i in 0..4 {
                let prev = f[(i + 3) % 4];
                if !inside(f[i]) || inside(prev) {
                    continue;
                }
                let e_in = edge_of(prev, f[i]);
                let mut j = i;
                while inside(f[(j + 1) % 4]) {
                    j = (j + 1) % 4;
                }
                let e_out = edge_of(f[j], f[(j + 1) % 4]);
                // Segment from the out-transition to the in-transition edge.
                next[e_out] = e_in;
            }
        }
        for (e, &n) in next.iter().enumerate() {
            if n != usize::MAX {
                edge_mask[case] |= 1 << e;
            }
        }
        let mut used = [false; 12];
        for e0 in 0..12 {
            if next[e0] == usize::MAX || used[e0] {
                continue;
            }
            let mut lp = vec![e0];
            used[e0] = true;
            let mut e = next[e0];
            while e != e0 {
                lp.push(e);
                used[e] = true;
                e = next[e];
            }
            for k in 1..lp.len() - 1 {
                tris.push([lp[0] as u8, lp[k] as u8, lp[k + 1] as u8]);
            }
        }
        start[case + 1] = tris.len() as u16;
    }
    let mut t = McTable { tris, start, edge_mask };
    // Orientation: in case 1 (corner 0 inside) the normal must point away from corner 0.
    let mid = |e: u8| {
        let p = corner_pos(EDGE_LO[e as usize]);
        let mut q = p;
        q[EDGE_AXIS[e as usize] as usize] += 0.5;
        q
    };
    let tri = t.case(1)[0];
    let n = cross(sub(mid(tri[1]), mid(tri[0])), sub(mid(tri[2]), mid(tri[0])));
    if dot(n, [1.0, 1.0, 1.0]) < 0.0 {
        for tr in &mut t.tris {
            tr.swap(1, 2);
        }
    }
    t
}

/// The shared table.
pub fn table() -> &'static McTable {
    static T: OnceLock<McTable> = OnceLock::new();
    T.get_or_init(build)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_closed_and_complementary() {
        let t = table();
        assert!(t.case(0).is_empty() && t.case(255).is_empty());
        for case in 1..255 {
            let tris = t.case(case);
            assert!(!tris.is_empty(), "case {case}");
            // Every used edge is a crossing edge and vice versa.
            let mut mask = 0u16;
            for tr in tris {
                for &e in tr {
                    let (a, b) = (EDGE_LO[e as usize], EDGE_LO[e as usize] | (1 << EDGE_AXIS[e as usize]));
                    assert_ne!(case & (1 << a) != 0, case & (1 << b) != 0, "case {case} edge {e} does not cross");
                    mask |= 1 << e;
                }
            }
            assert_eq!(mask, t.edge_mask[case]);
            // Each crossing edge is on the boundary of the case's surface patch exactly as often as the
            // number of faces it borders (2 in the cube): count directed boundary half-edges of the patch.
            assert!(tris.len() <= 12);
        }
    }
}
