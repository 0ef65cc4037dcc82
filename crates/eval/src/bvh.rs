//! A bounding-volume hierarchy over the triangles of a mesh, in f64, for exact nearest-point-on-surface
//! queries (point-to-triangle distance) and ray casts (the visibility of GT surface from the cameras).
//!
//! Built by median splits of the triangle centroids along the longest axis (fast and deterministic); queries
//! visit the nearer child first and prune boxes farther than the best distance found so far.

use crate::{EvalError, Result};
use nevstereo_io::Mesh;
use rayon::prelude::*;

type V3 = [f64; 3];

#[inline]
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
#[inline]
fn axpy(a: V3, s: f64, d: V3) -> V3 {
    [a[0] + s * d[0], a[1] + s * d[1], a[2] + s * d[2]]
}
#[inline]
fn norm2(a: V3) -> f64 {
    dot(a, a)
}

/// The point of triangle `(a, b, c)` nearest to `p` (Ericson, Real-Time Collision Detection, 5.1.5): exact up to
/// rounding, degenerate triangles included (they reduce to their edges).
pub fn closest_point_on_triangle(p: V3, a: V3, b: V3, c: V3) -> V3 {
    let ab = sub(b, a);
    let ac = sub(c, a);
    let ap = sub(p, a);
    let d1 = dot(ab, ap);
    let d2 = dot(ac, ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = sub(p, b);
    let d3 = dot(ab, bp);
    let d4 = dot(ac, bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return axpy(a, v, ab);
    }
    let cp = sub(p, c);
    let d5 = dot(ab, cp);
    let d6 = dot(ac, cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return axpy(a, w, ac);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return axpy(b, w, sub(c, b));
    }
    let denom = va + vb + vc;
    if denom.is_nan() || denom <= 0.0 || denom.is_infinite() {
        // degenerate (collinear) triangle that fell through the region tests: nearest point of its edges
        let cands = [seg(p, a, b), seg(p, b, c), seg(p, c, a)];
        return cands.into_iter().min_by(|x, y| norm2(sub(p, *x)).total_cmp(&norm2(sub(p, *y)))).unwrap_or(a);
    }
    let v = vb / denom;
    let w = vc / denom;
    axpy(axpy(a, v, ab), w, ac)
}

fn seg(p: V3, a: V3, b: V3) -> V3 {
    let d = sub(b, a);
    let l = norm2(d);
    if l <= 0.0 {
        return a;
    }
    axpy(a, (dot(sub(p, a), d) / l).clamp(0.0, 1.0), d)
}

#[derive(Clone, Copy, Debug)]
struct Node {
    lo: V3,
    hi: V3,
    /// Leaf: first triangle (in the reordered list); inner: index of the left child (right = left + 1).
    first: u32,
    /// Triangles of a leaf; 0 = inner node.
    count: u32,
}

const LEAF: usize = 4;

/// A triangle BVH for nearest-surface-point and ray queries.
#[derive(Clone, Debug)]
pub struct TriangleBvh {
    nodes: Vec<Node>,
    /// Triangles in leaf order: vertices a, b, c.
    tris: Vec<[V3; 3]>,
    /// Original face index of each reordered triangle.
    ids: Vec<u32>,
    /// Reordered index of each original face (the inverse of `ids`).
    slots: Vec<u32>,
}

/// The nearest surface point of a query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nearest {
    /// Distance to the surface.
    pub distance: f64,
    /// The nearest point.
    pub point: V3,
    /// Index of its face in the mesh.
    pub face: u32,
}

#[inline]
fn box_dist2(n: &Node, p: V3) -> f64 {
    let mut s = 0.0;
    for (k, &x) in p.iter().enumerate() {
        let d = (n.lo[k] - x).max(0.0).max(x - n.hi[k]);
        s += d * d;
    }
    s
}

impl TriangleBvh {
    /// Builds the hierarchy over the faces of `mesh` (f32 vertices taken exactly into f64). Faces that refer to a
    /// missing vertex or have a non-finite vertex are an error; degenerate (zero-area) faces are kept.
    pub fn new(mesh: &Mesh) -> Result<Self> {
        let nv = mesh.vertices.len();
        let mut tris = Vec::with_capacity(mesh.faces.len());
        for (i, f) in mesh.faces.iter().enumerate() {
            if f.iter().any(|&v| v as usize >= nv) {
                return Err(EvalError::Invalid(format!(
                    "face {i} refers to vertex {f:?} but the mesh has {nv} vertices"
                )));
            }
            let t = f.map(|v| {
                let q = mesh.vertices[v as usize].cast::<f64>();
                [q.x, q.y, q.z]
            });
            if t.iter().flatten().any(|x| !x.is_finite()) {
                return Err(EvalError::Invalid(format!("face {i} has a vertex that is not finite")));
            }
            tris.push(t);
        }
        if tris.is_empty() {
            return Err(EvalError::Empty(format!("mesh has no faces ({nv} vertices)")));
        }
        let n = tris.len();
        let boxes: Vec<(V3, V3)> = tris.par_iter().map(bbox).collect();
        let cent: Vec<V3> = boxes
            .iter()
            .map(|(lo, hi)| [(lo[0] + hi[0]) * 0.5, (lo[1] + hi[1]) * 0.5, (lo[2] + hi[2]) * 0.5])
            .collect();
        let mut ids: Vec<u32> = (0..n as u32).collect();
        let mut nodes = Vec::with_capacity(2 * n / LEAF + 1);
        nodes.push(Node { lo: [0.0; 3], hi: [0.0; 3], first: 0, count: 0 });
        // explicit stack of (node, start, end)
        let mut stack = vec![(0usize, 0usize, n)];
        while let Some((ni, s, e)) = stack.pop() {
            let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
            let (mut clo, mut chi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
            for &id in &ids[s..e] {
                let (a, b) = boxes[id as usize];
                let c = cent[id as usize];
                for k in 0..3 {
                    lo[k] = lo[k].min(a[k]);
                    hi[k] = hi[k].max(b[k]);
                    clo[k] = clo[k].min(c[k]);
                    chi[k] = chi[k].max(c[k]);
                }
            }
            nodes[ni].lo = lo;
            nodes[ni].hi = hi;
            let ext = [chi[0] - clo[0], chi[1] - clo[1], chi[2] - clo[2]];
            if e - s <= LEAF || ext.iter().all(|&x| x <= 0.0) {
                nodes[ni].first = s as u32;
                nodes[ni].count = (e - s) as u32;
                continue;
            }
            let axis = if ext[0] >= ext[1] && ext[0] >= ext[2] {
                0
            } else if ext[1] >= ext[2] {
                1
            } else {
                2
            };
            let mid = (s + e) / 2;
            ids[s..e].select_nth_unstable_by(mid - s, |&x, &y| {
                cent[x as usize][axis].total_cmp(&cent[y as usize][axis]).then(x.cmp(&y))
            });
            let left = nodes.len();
            nodes.push(Node { lo: [0.0; 3], hi: [0.0; 3], first: 0, count: 0 });
            nodes.push(Node { lo: [0.0; 3], hi: [0.0; 3], first: 0, count: 0 });
            nodes[ni].first = left as u32;
            nodes[ni].count = 0;
            stack.push((left + 1, mid, e));
            stack.push((left, s, mid));
        }
        let tris = ids.iter().map(|&i| tris[i as usize]).collect();
        let mut slots = vec![0u32; n];
        for (k, &i) in ids.iter().enumerate() {
            slots[i as usize] = k as u32;
        }
        Ok(Self { nodes, tris, ids, slots })
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    /// True when there are no triangles (never, for a built hierarchy).
    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// The nearest point of the surface to `p`.
    pub fn nearest(&self, p: V3) -> Nearest {
        self.nearest_from(p, None)
    }

    /// [`Self::nearest`], starting from the bound that the face at reordered index `hint` gives (the nearest
    /// face of a neighbouring query: most of the tree is then pruned at once). The result does not depend on it.
    fn nearest_from(&self, p: V3, hint: Option<usize>) -> Nearest {
        let mut best = f64::INFINITY;
        let mut best_pt = self.tris[0][0];
        let mut best_i = 0usize;
        if let Some(h) = hint {
            let [a, b, c] = self.tris[h];
            best_pt = closest_point_on_triangle(p, a, b, c);
            best = norm2(sub(p, best_pt));
            best_i = h;
        }
        let mut stack = [(0u32, 0.0f64); 64];
        stack[0] = (0, box_dist2(&self.nodes[0], p));
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let (ni, d) = stack[sp];
            if d >= best {
                continue;
            }
            let n = &self.nodes[ni as usize];
            if n.count > 0 {
                let s = n.first as usize;
                for i in s..s + n.count as usize {
                    let [a, b, c] = self.tris[i];
                    let q = closest_point_on_triangle(p, a, b, c);
                    let d2 = norm2(sub(p, q));
                    if d2 < best {
                        best = d2;
                        best_pt = q;
                        best_i = i;
                    }
                }
                continue;
            }
            let l = n.first;
            let (dl, dr) = (box_dist2(&self.nodes[l as usize], p), box_dist2(&self.nodes[l as usize + 1], p));
            // push the farther child first, so that the nearer one is visited next (the depth of a median-split
            // tree is log2(n / LEAF) + 1, far below the stack's 64 entries for any mesh that fits in memory)
            let (near, dn, far, df) = if dl <= dr { (l, dl, l + 1, dr) } else { (l + 1, dr, l, dl) };
            if df < best {
                stack[sp] = (far, df);
                sp += 1;
            }
            if dn < best {
                stack[sp] = (near, dn);
                sp += 1;
            }
        }
        Nearest { distance: best.sqrt(), point: best_pt, face: self.ids[best_i] }
    }

    /// The nearest surface point of each query (parallel, order kept). The queries are visited in Morton order
    /// (neighbours one after the other: the tree stays in cache), each starting from the bound of the face
    /// nearest to the query before it.
    pub fn nearest_all(&self, queries: &[V3]) -> Vec<Nearest> {
        if queries.is_empty() {
            return vec![];
        }
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for q in queries {
            for k in 0..3 {
                lo[k] = lo[k].min(q[k]);
                hi[k] = hi[k].max(q[k]);
            }
        }
        let scale: Vec<f64> = (0..3).map(|k| if hi[k] > lo[k] { 2097151.0 / (hi[k] - lo[k]) } else { 0.0 }).collect();
        let mut order: Vec<(u64, u32)> = queries
            .par_iter()
            .enumerate()
            .map(|(i, q)| {
                let c = |k: usize| (((q[k] - lo[k]) * scale[k]) as u64).min(2097151);
                (morton(c(0), c(1), c(2)), i as u32)
            })
            .collect();
        order.par_sort_unstable();
        let mut sorted: Vec<(u32, Nearest)> = order
            .par_chunks(4096)
            .flat_map_iter(|chunk| {
                let mut hint = None;
                chunk
                    .iter()
                    .map(|&(_, i)| {
                        let n = self.nearest_from(queries[i as usize], hint);
                        hint = Some(self.slot_of(&n));
                        (i, n)
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        sorted.par_sort_unstable_by_key(|x| x.0);
        sorted.into_iter().map(|x| x.1).collect()
    }

    /// Distance from each query to the surface (parallel, order kept).
    pub fn distances(&self, queries: &[V3]) -> Vec<f64> {
        self.nearest_all(queries).into_iter().map(|n| n.distance).collect()
    }

    /// The reordered index of the nearest face of `n`.
    fn slot_of(&self, n: &Nearest) -> usize {
        self.slots[n.face as usize] as usize
    }

    /// The first hit of the ray `o + t d` with `t` in `(t_min, t_max)`: its `t` (in units of `|d|`).
    pub fn raycast(&self, o: V3, d: V3, t_min: f64, t_max: f64) -> Option<f64> {
        let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        let mut best = t_max;
        let mut hit = false;
        let mut stack: Vec<u32> = Vec::with_capacity(64);
        stack.push(0);
        while let Some(ni) = stack.pop() {
            let n = &self.nodes[ni as usize];
            if !slab(n, o, inv, t_min, best) {
                continue;
            }
            if n.count > 0 {
                let s = n.first as usize;
                for i in s..s + n.count as usize {
                    if let Some(t) = ray_triangle(&self.tris[i], o, d)
                        && t > t_min
                        && t < best
                    {
                        best = t;
                        hit = true;
                    }
                }
            } else {
                stack.push(n.first + 1);
                stack.push(n.first);
            }
        }
        hit.then_some(best)
    }
}

/// Interleaves the low 21 bits of x, y, z.
fn morton(x: u64, y: u64, z: u64) -> u64 {
    fn spread(mut v: u64) -> u64 {
        v &= 0x1f_ffff;
        v = (v | v << 32) & 0x1f_0000_0000_ffff;
        v = (v | v << 16) & 0x1f_0000_ff00_00ff;
        v = (v | v << 8) & 0x100f_00f0_0f00_f00f;
        v = (v | v << 4) & 0x10c3_0c30_c30c_30c3;
        (v | v << 2) & 0x1249_2492_4924_9249
    }
    spread(x) | spread(y) << 1 | spread(z) << 2
}

fn bbox(t: &[V3; 3]) -> (V3, V3) {
    let mut lo = t[0];
    let mut hi = t[0];
    for v in &t[1..] {
        for k in 0..3 {
            lo[k] = lo[k].min(v[k]);
            hi[k] = hi[k].max(v[k]);
        }
    }
    (lo, hi)
}

#[inline]
fn slab(n: &Node, o: V3, inv: V3, t0: f64, t1: f64) -> bool {
    let (mut t0, mut t1) = (t0, t1);
    for k in 0..3 {
        let a = (n.lo[k] - o[k]) * inv[k];
        let b = (n.hi[k] - o[k]) * inv[k];
        let (near, far) = if a < b { (a, b) } else { (b, a) };
        // NaN (0 * inf on a slab face) keeps the current bounds
        if near > t0 {
            t0 = near;
        }
        if far < t1 {
            t1 = far;
        }
    }
    t0 <= t1
}

/// Moeller-Trumbore, f64; hits from both sides.
#[inline]
fn ray_triangle(t: &[V3; 3], o: V3, d: V3) -> Option<f64> {
    let e1 = sub(t[1], t[0]);
    let e2 = sub(t[2], t[0]);
    let p = cross(d, e2);
    let det = dot(e1, p);
    if det.abs() < 1e-300 {
        return None;
    }
    let inv = 1.0 / det;
    let s = sub(o, t[0]);
    let u = dot(s, p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = cross(s, e1);
    let v = dot(d, q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    Some(dot(e2, q) * inv)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_mesh(n: usize, seed: u64) -> Mesh {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        let mut m = Mesh::default();
        for i in 0..n {
            let c = Vector3::new(r.random::<f32>(), r.random::<f32>(), r.random::<f32>());
            for _ in 0..3 {
                let o = Vector3::new(r.random::<f32>(), r.random::<f32>(), r.random::<f32>()) * 0.1;
                m.vertices.push(c + o);
            }
            let k = 3 * i as u32;
            m.faces.push([k, k + 1, k + 2]);
        }
        m
    }

    fn brute(m: &Mesh, p: V3) -> f64 {
        m.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|v| {
                    let q = m.vertices[v as usize].cast::<f64>();
                    [q.x, q.y, q.z]
                });
                norm2(sub(p, closest_point_on_triangle(p, a, b, c))).sqrt()
            })
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn closest_point_regions() {
        let (a, b, c) = ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
        // above the interior, beyond each vertex, beyond each edge
        assert_eq!(closest_point_on_triangle([0.25, 0.25, 2.0], a, b, c), [0.25, 0.25, 0.0]);
        assert_eq!(closest_point_on_triangle([-1.0, -1.0, 0.0], a, b, c), a);
        assert_eq!(closest_point_on_triangle([2.0, -0.5, 0.0], a, b, c), b);
        assert_eq!(closest_point_on_triangle([-0.5, 3.0, 1.0], a, b, c), c);
        assert_eq!(closest_point_on_triangle([0.5, -1.0, 0.0], a, b, c), [0.5, 0.0, 0.0]);
        assert_eq!(closest_point_on_triangle([-1.0, 0.5, 0.0], a, b, c), [0.0, 0.5, 0.0]);
        let q = closest_point_on_triangle([1.0, 1.0, 0.0], a, b, c);
        assert!((q[0] - 0.5).abs() < 1e-15 && (q[1] - 0.5).abs() < 1e-15);
        // degenerate (collinear) triangle: nearest point of the segment
        let q = closest_point_on_triangle([0.5, 1.0, 0.0], a, b, [2.0, 0.0, 0.0]);
        assert!((q[0] - 0.5).abs() < 1e-15 && q[1].abs() < 1e-15, "{q:?}");
    }

    #[test]
    fn nearest_matches_brute_force() {
        let m = random_mesh(500, 1);
        let bvh = TriangleBvh::new(&m).unwrap();
        let mut r = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..500 {
            let p = [r.random::<f64>() * 1.4 - 0.2, r.random::<f64>() * 1.4 - 0.2, r.random::<f64>() * 1.4 - 0.2];
            let n = bvh.nearest(p);
            assert!((n.distance - brute(&m, p)).abs() < 1e-12, "{p:?}");
            assert!((norm2(sub(p, n.point)).sqrt() - n.distance).abs() < 1e-12);
        }
        // the batch (Morton order, hinted) gives the same distances, in the queries' order
        let qs: Vec<V3> = (0..3000).map(|_| [r.random::<f64>(), r.random::<f64>(), r.random::<f64>()]).collect();
        let all = bvh.nearest_all(&qs);
        for (q, n) in qs.iter().zip(&all) {
            assert_eq!(n.distance, bvh.nearest(*q).distance);
        }
    }

    #[test]
    fn raycast_finds_the_first_hit() {
        let m = random_mesh(300, 3);
        let bvh = TriangleBvh::new(&m).unwrap();
        let mut r = ChaCha8Rng::seed_from_u64(4);
        let mut hits = 0;
        for _ in 0..300 {
            let o = [r.random::<f64>(), r.random::<f64>(), -1.0];
            let d = [0.1 * (r.random::<f64>() - 0.5), 0.1 * (r.random::<f64>() - 0.5), 1.0];
            let brute = bvh.tris.iter().filter_map(|t| ray_triangle(t, o, d)).filter(|&t| t > 0.0).reduce(f64::min);
            let got = bvh.raycast(o, d, 0.0, f64::INFINITY);
            assert_eq!(got.is_some(), brute.is_some());
            if let (Some(a), Some(b)) = (got, brute) {
                assert!((a - b).abs() < 1e-12);
                hits += 1;
            }
        }
        assert!(hits > 30, "{hits}");
    }

    #[test]
    fn bad_meshes() {
        assert!(TriangleBvh::new(&Mesh::default()).is_err());
        let m = Mesh { vertices: vec![Vector3::zeros(); 2], faces: vec![[0, 1, 2]], ..Default::default() };
        assert!(TriangleBvh::new(&m).unwrap_err().to_string().contains("vertex"));
    }
}
