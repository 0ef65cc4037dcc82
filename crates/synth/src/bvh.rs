//! A bounding-volume hierarchy over triangles (binned SAH), traversed in f32; the closest hit can be
//! refined in f64 on the original vertices for exact depth.

use crate::geometry::Geometry;
use nalgebra::Vector3;

#[derive(Clone, Copy, Debug)]
struct Node {
    lo: [f32; 3],
    hi: [f32; 3],
    /// Leaf: first triangle; inner: index of the left child (right = left + 1).
    first: u32,
    /// Number of triangles (0 = inner node).
    count: u32,
}

/// Precomputed triangle for the f32 intersection test.
#[derive(Clone, Copy, Debug)]
struct TriF {
    v0: [f32; 3],
    e1: [f32; 3],
    e2: [f32; 3],
}

/// The acceleration structure.
#[derive(Clone, Debug)]
pub(crate) struct Bvh {
    nodes: Vec<Node>,
    tris: Vec<TriF>,
    /// Original triangle index of each reordered triangle.
    pub ids: Vec<u32>,
}

/// A ray hit: original triangle index, distance and barycentrics (of vertices 1 and 2).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Hit {
    pub tri: u32,
    pub t: f32,
    pub u: f32,
    pub v: f32,
}

#[inline]
fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
#[inline]
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

const BINS: usize = 12;
const LEAF: usize = 4;

fn area(lo: [f32; 3], hi: [f32; 3]) -> f32 {
    let d = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    if d[0] < 0.0 {
        return 0.0;
    }
    d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
}

impl Bvh {
    /// Builds the hierarchy over all triangles of `g`.
    pub fn build(g: &Geometry) -> Self {
        let n = g.tris.len();
        let tri_lo: Vec<[f32; 3]> = Vec::with_capacity(n);
        let mut b = Builder { lo: tri_lo, hi: Vec::with_capacity(n), c: Vec::with_capacity(n), nodes: Vec::new() };
        for t in &g.tris {
            let p = t.map(|i| g.pos[i as usize].cast::<f32>());
            let lo = p[0].inf(&p[1]).inf(&p[2]);
            let hi = p[0].sup(&p[1]).sup(&p[2]);
            b.lo.push([lo.x, lo.y, lo.z]);
            b.hi.push([hi.x, hi.y, hi.z]);
            let c = (lo + hi) * 0.5;
            b.c.push([c.x, c.y, c.z]);
        }
        let mut ids: Vec<u32> = (0..n as u32).collect();
        b.nodes.push(Node { lo: [0.0; 3], hi: [0.0; 3], first: 0, count: 0 });
        if n > 0 {
            b.split(&mut ids, 0, 0, n);
        }
        let tris = ids
            .iter()
            .map(|&i| {
                let p = g.tris[i as usize].map(|v| {
                    let q = g.pos[v as usize].cast::<f32>();
                    [q.x, q.y, q.z]
                });
                TriF { v0: p[0], e1: sub(p[1], p[0]), e2: sub(p[2], p[0]) }
            })
            .collect();
        Self { nodes: b.nodes, tris, ids }
    }

    #[inline]
    fn slab(n: &Node, o: [f32; 3], inv: [f32; 3], tmax: f32) -> f32 {
        let mut t0 = 0.0f32;
        let mut t1 = tmax;
        for k in 0..3 {
            let a = (n.lo[k] - o[k]) * inv[k];
            let b = (n.hi[k] - o[k]) * inv[k];
            let (near, far) = if a < b { (a, b) } else { (b, a) };
            t0 = if near > t0 { near } else { t0 };
            t1 = if far < t1 { far } else { t1 };
        }
        if t0 <= t1 { t0 } else { f32::INFINITY }
    }

    #[inline]
    fn tri_hit(t: &TriF, o: [f32; 3], d: [f32; 3], tmax: f32) -> Option<(f32, f32, f32)> {
        let p = cross(d, t.e2);
        let det = dot(t.e1, p);
        if det.abs() < 1e-20 {
            return None;
        }
        let inv = 1.0 / det;
        let s = sub(o, t.v0);
        let u = dot(s, p) * inv;
        if !(0.0..=1.0).contains(&u) {
            return None;
        }
        let q = cross(s, t.e1);
        let v = dot(d, q) * inv;
        if v < 0.0 || u + v > 1.0 {
            return None;
        }
        let tt = dot(t.e2, q) * inv;
        (tt > 0.0 && tt < tmax).then_some((tt, u, v))
    }

    /// Closest hit along `o + t d` with `0 < t < tmax`.
    pub fn intersect(&self, o: [f32; 3], d: [f32; 3], tmax: f32) -> Option<Hit> {
        self.traverse(o, d, tmax, false)
    }

    /// True when anything is hit with `0 < t < tmax`.
    pub fn occluded(&self, o: [f32; 3], d: [f32; 3], tmax: f32) -> bool {
        self.traverse(o, d, tmax, true).is_some()
    }

    fn traverse(&self, o: [f32; 3], d: [f32; 3], tmax: f32, any: bool) -> Option<Hit> {
        if self.tris.is_empty() {
            return None;
        }
        let inv = d.map(|v| if v.abs() > 1e-30 { 1.0 / v } else { 1e30f32.copysign(v) });
        let mut best: Option<Hit> = None;
        let mut tbest = tmax;
        let mut stack = [0u32; 64];
        let mut sp = 0usize;
        let root = &self.nodes[0];
        if Self::slab(root, o, inv, tbest) == f32::INFINITY {
            return None;
        }
        let mut node = 0u32;
        loop {
            let n = &self.nodes[node as usize];
            if n.count > 0 {
                for k in n.first..n.first + n.count {
                    if let Some((t, u, v)) = Self::tri_hit(&self.tris[k as usize], o, d, tbest) {
                        tbest = t;
                        best = Some(Hit { tri: self.ids[k as usize], t, u, v });
                        if any {
                            return best;
                        }
                    }
                }
            } else {
                let (l, r) = (n.first, n.first + 1);
                let tl = Self::slab(&self.nodes[l as usize], o, inv, tbest);
                let tr = Self::slab(&self.nodes[r as usize], o, inv, tbest);
                let (near, far, tn, tf) = if tl <= tr { (l, r, tl, tr) } else { (r, l, tr, tl) };
                if tn != f32::INFINITY {
                    if tf != f32::INFINITY && sp < stack.len() {
                        stack[sp] = far;
                        sp += 1;
                    }
                    node = near;
                    continue;
                }
            }
            // pop, skipping nodes now farther than the best hit
            loop {
                if sp == 0 {
                    return best;
                }
                sp -= 1;
                let c = stack[sp];
                if Self::slab(&self.nodes[c as usize], o, inv, tbest) != f32::INFINITY {
                    node = c;
                    break;
                }
            }
        }
    }
}

struct Builder {
    lo: Vec<[f32; 3]>,
    hi: Vec<[f32; 3]>,
    c: Vec<[f32; 3]>,
    nodes: Vec<Node>,
}

impl Builder {
    fn split(&mut self, ids: &mut [u32], node: usize, start: usize, end: usize) {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        let mut clo = [f32::INFINITY; 3];
        let mut chi = [f32::NEG_INFINITY; 3];
        for &i in &ids[start..end] {
            let i = i as usize;
            for k in 0..3 {
                lo[k] = lo[k].min(self.lo[i][k]);
                hi[k] = hi[k].max(self.hi[i][k]);
                clo[k] = clo[k].min(self.c[i][k]);
                chi[k] = chi[k].max(self.c[i][k]);
            }
        }
        let count = end - start;
        self.nodes[node] = Node { lo, hi, first: start as u32, count: count as u32 };
        if count <= LEAF {
            return;
        }
        // binned SAH over the centroid bounds
        let mut best = (f32::INFINITY, 0usize, 0usize);
        for axis in 0..3 {
            let ext = chi[axis] - clo[axis];
            if ext <= 0.0 {
                continue;
            }
            let mut bl = [[f32::INFINITY; 3]; BINS];
            let mut bh = [[f32::NEG_INFINITY; 3]; BINS];
            let mut bc = [0usize; BINS];
            for &i in &ids[start..end] {
                let i = i as usize;
                let b = (((self.c[i][axis] - clo[axis]) / ext * BINS as f32) as usize).min(BINS - 1);
                bc[b] += 1;
                for k in 0..3 {
                    bl[b][k] = bl[b][k].min(self.lo[i][k]);
                    bh[b][k] = bh[b][k].max(self.hi[i][k]);
                }
            }
            // sweep
            let mut right_cost = [0.0f32; BINS];
            let (mut rl, mut rh, mut rc) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3], 0usize);
            for b in (1..BINS).rev() {
                for k in 0..3 {
                    rl[k] = rl[k].min(bl[b][k]);
                    rh[k] = rh[k].max(bh[b][k]);
                }
                rc += bc[b];
                right_cost[b] = area(rl, rh) * rc as f32;
            }
            let (mut ll, mut lh, mut lc) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3], 0usize);
            for b in 0..BINS - 1 {
                for k in 0..3 {
                    ll[k] = ll[k].min(bl[b][k]);
                    lh[k] = lh[k].max(bh[b][k]);
                }
                lc += bc[b];
                if lc == 0 || lc == count {
                    continue;
                }
                let cost = area(ll, lh) * lc as f32 + right_cost[b + 1];
                if cost < best.0 {
                    best = (cost, axis, b);
                }
            }
        }
        let mid = if best.0.is_finite() {
            let (axis, bin) = (best.1, best.2);
            let ext = chi[axis] - clo[axis];
            let slice = &mut ids[start..end];
            let mut m = 0;
            for j in 0..slice.len() {
                let i = slice[j] as usize;
                let b = (((self.c[i][axis] - clo[axis]) / ext * BINS as f32) as usize).min(BINS - 1);
                if b <= bin {
                    slice.swap(j, m);
                    m += 1;
                }
            }
            start + m
        } else {
            // all centroids coincide: split in the middle
            start + count / 2
        };
        if mid == start || mid == end {
            return;
        }
        let left = self.nodes.len();
        self.nodes.push(Node { lo: [0.0; 3], hi: [0.0; 3], first: 0, count: 0 });
        self.nodes.push(Node { lo: [0.0; 3], hi: [0.0; 3], first: 0, count: 0 });
        self.nodes[node].first = left as u32;
        self.nodes[node].count = 0;
        self.split(ids, left, start, mid);
        self.split(ids, left + 1, mid, end);
    }
}

/// Exact (f64) distance along the ray `o + t d` to the plane of triangle `tri` of `g` (Moller-Trumbore).
pub(crate) fn refine_t(g: &Geometry, tri: u32, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
    let [a, b, c] = g.tris[tri as usize].map(|v| g.pos[v as usize]);
    let (e1, e2) = (b - a, c - a);
    let p = d.cross(&e2);
    let det = e1.dot(&p);
    if det.abs() < 1e-300 {
        return None;
    }
    let s = o - a;
    let q = s.cross(&e1);
    Some(e2.dot(&q) / det)
}
