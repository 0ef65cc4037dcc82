//! Marching cubes over the sparse volume (docs/method.md section 10), and the fused point cloud.
//!
//! Cells are the cubes between 8 neighbouring voxel centres; a cell belongs to the block of its lowest corner,
//! so the cells on a block's upper faces read voxels of the neighbouring blocks and no gap opens between
//! blocks. Every vertex sits on a voxel edge and is owned by the block of the edge's lower voxel: it is made
//! exactly once (pass 1), and every cell that uses it looks it up there (pass 2), so there are no duplicate
//! vertices and no cracks. A cell is meshed only when its 8 voxels are observed (weight above `min_weight`).

use crate::hash::BlockKey;
use crate::mc_table::{EDGE_AXIS, EDGE_LO, table};
use crate::tsdf::{BLOCK, BLOCK_VOXELS, Block, TsdfVolume};
use nalgebra::Vector3;
use nevstereo_io::{Mesh, PointCloud};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Configuration of mesh extraction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MeshConfig {
    /// Voxels with a weight <= this are treated as unobserved (2.5 = at least 3 observations, as Open3D's
    /// default `weight_threshold` of 3; poorly observed surface is the least accurate).
    pub min_weight: f32,
    /// Connected components with fewer faces than this are removed (0 = keep all).
    pub min_fragment_faces: usize,
    /// Compute per-vertex normals (area-weighted face normals, pointing to the free side).
    pub normals: bool,
    /// Vertex colours from the fused colour (when the volume has colour).
    pub colors: bool,
}

impl Default for MeshConfig {
    fn default() -> Self {
        Self { min_weight: 2.5, min_fragment_faces: 0, normals: true, colors: true }
    }
}

/// Vertices owned by one block: sorted local edge ids (`voxel * 3 + axis`), positions, colours.
#[derive(Default)]
struct BlockVerts {
    edges: Vec<u16>,
    pos: Vec<[f32; 3]>,
    col: Vec<[f32; 3]>,
}

/// The block and its 7 upper neighbours; `nb[dx + 2 dy + 4 dz]`.
struct Neighbourhood<'a> {
    nb: [Option<&'a Block>; 8],
}

impl<'a> Neighbourhood<'a> {
    /// Voxel at local coordinates 0..=8 of the block.
    #[inline]
    fn voxel(&self, x: usize, y: usize, z: usize) -> Option<(&'a Block, usize)> {
        let n = (x >> 3) + 2 * (y >> 3) + 4 * (z >> 3);
        let b = self.nb[n]?;
        Some((b, (x & 7) + 8 * ((y & 7) + 8 * (z & 7))))
    }
}

fn neighbours<'a>(vol: &'a TsdfVolume, key: BlockKey) -> (Neighbourhood<'a>, [Option<u32>; 8]) {
    let mut nb = [None; 8];
    let mut idx = [None; 8];
    for (c, (slot, islot)) in nb.iter_mut().zip(idx.iter_mut()).enumerate() {
        let k =
            BlockKey([key.0[0] + (c & 1) as i32, key.0[1] + ((c >> 1) & 1) as i32, key.0[2] + ((c >> 2) & 1) as i32]);
        if let Some(i) = vol.find(k) {
            *slot = Some(&vol.blocks()[i as usize]);
            *islot = Some(i);
        }
    }
    (Neighbourhood { nb }, idx)
}

/// Extracts the zero level set of the volume as a triangle mesh (world coordinates), deterministic for any
/// number of threads.
pub fn extract_mesh(vol: &TsdfVolume, cfg: &MeshConfig) -> Mesh {
    let keys = vol.keys();
    let voxel = vol.config().voxel_size as f32;
    let min_w = cfg.min_weight;
    let want_col = cfg.colors && vol.config().color;
    // Pass 1: vertices on the owned edges.
    let verts: Vec<BlockVerts> = keys
        .par_iter()
        .map(|&key| {
            let (nh, _) = neighbours(vol, key);
            let own = nh.nb[0].expect("own block");
            let mut out = BlockVerts::default();
            let g0 = [key.0[0] * 8, key.0[1] * 8, key.0[2] * 8];
            for z in 0..BLOCK {
                for y in 0..BLOCK {
                    for x in 0..BLOCK {
                        let i = x + 8 * (y + 8 * z);
                        let (fa, wa) = (own.tsdf[i], own.weight[i]);
                        if wa <= min_w {
                            continue;
                        }
                        for axis in 0..3 {
                            let (nx, ny, nz) = match axis {
                                0 => (x + 1, y, z),
                                1 => (x, y + 1, z),
                                _ => (x, y, z + 1),
                            };
                            let Some((nb, j)) = nh.voxel(nx, ny, nz) else { continue };
                            let (fb, wb) = (nb.tsdf[j], nb.weight[j]);
                            if wb <= min_w || (fa < 0.0) == (fb < 0.0) {
                                continue;
                            }
                            let t = fa / (fa - fb);
                            let mut p =
                                [(g0[0] + x as i32) as f32, (g0[1] + y as i32) as f32, (g0[2] + z as i32) as f32];
                            p[axis] += t;
                            out.edges.push((i * 3 + axis) as u16);
                            out.pos.push([p[0] * voxel, p[1] * voxel, p[2] * voxel]);
                            if want_col && let (Some(ca), Some(cb)) = (own.color.as_ref(), nb.color.as_ref()) {
                                let (a, b) = (ca[i], cb[j]);
                                out.col.push([
                                    a[0] + (b[0] - a[0]) * t,
                                    a[1] + (b[1] - a[1]) * t,
                                    a[2] + (b[2] - a[2]) * t,
                                ]);
                            }
                        }
                    }
                }
            }
            out
        })
        .collect();
    let mut offsets = Vec::with_capacity(verts.len() + 1);
    let mut acc = 0u32;
    for v in &verts {
        offsets.push(acc);
        acc += v.pos.len() as u32;
    }
    offsets.push(acc);
    let tab = table();
    // Pass 2: triangles.
    let tris: Vec<Vec<[u32; 3]>> = keys
        .par_iter()
        .enumerate()
        .map(|(bi, &key)| {
            let (nh, nidx) = neighbours(vol, key);
            let mut own_table = [u32::MAX; BLOCK_VOXELS * 3];
            for (k, &e) in verts[bi].edges.iter().enumerate() {
                own_table[e as usize] = k as u32;
            }
            let mut out = Vec::new();
            let mut corner = [0.0f32; 8];
            for z in 0..BLOCK {
                for y in 0..BLOCK {
                    'cell: for x in 0..BLOCK {
                        let mut case = 0usize;
                        for (c, cv) in corner.iter_mut().enumerate() {
                            let Some((b, j)) = nh.voxel(x + (c & 1), y + ((c >> 1) & 1), z + ((c >> 2) & 1)) else {
                                continue 'cell;
                            };
                            if b.weight[j] <= min_w {
                                continue 'cell;
                            }
                            *cv = b.tsdf[j];
                            if b.tsdf[j] < 0.0 {
                                case |= 1 << c;
                            }
                        }
                        if case == 0 || case == 255 {
                            continue;
                        }
                        for tri in tab.case(case) {
                            let mut t = [0u32; 3];
                            for (k, &e) in tri.iter().enumerate() {
                                let lo = EDGE_LO[e as usize] as usize;
                                let (vx, vy, vz) = (x + (lo & 1), y + ((lo >> 1) & 1), z + ((lo >> 2) & 1));
                                let nbi = (vx >> 3) + 2 * (vy >> 3) + 4 * (vz >> 3);
                                let local =
                                    ((vx & 7) + 8 * ((vy & 7) + 8 * (vz & 7))) * 3 + EDGE_AXIS[e as usize] as usize;
                                let v = if nbi == 0 {
                                    if own_table[local] == u32::MAX {
                                        continue 'cell;
                                    }
                                    offsets[bi] + own_table[local]
                                } else {
                                    let ob = nidx[nbi].expect("neighbour block exists") as usize;
                                    match verts[ob].edges.binary_search(&(local as u16)) {
                                        Ok(p) => offsets[ob] + p as u32,
                                        Err(_) => continue 'cell,
                                    }
                                };
                                t[k] = v;
                            }
                            out.push(t);
                        }
                    }
                }
            }
            out
        })
        .collect();
    let mut mesh = Mesh::default();
    mesh.vertices.reserve(acc as usize);
    for v in &verts {
        mesh.vertices.extend(v.pos.iter().map(|p| Vector3::new(p[0], p[1], p[2])));
    }
    if want_col {
        mesh.colors.reserve(acc as usize);
        for v in &verts {
            mesh.colors.extend(v.col.iter().map(|c| c.map(|x| (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u8)));
        }
    }
    mesh.faces = tris.concat();
    if cfg.min_fragment_faces > 0 {
        remove_small_fragments(&mut mesh, cfg.min_fragment_faces);
    }
    compact_vertices(&mut mesh);
    if cfg.normals {
        mesh.normals = vertex_normals(&mesh);
    }
    mesh
}

/// The fused point cloud: the surface points of the volume (the mesh vertices) with colours and normals.
pub fn extract_points(vol: &TsdfVolume, cfg: &MeshConfig) -> PointCloud {
    let mut c = cfg.clone();
    c.normals = true;
    let m = extract_mesh(vol, &c);
    PointCloud { points: m.vertices, colors: m.colors, normals: m.normals }
}

/// Removes vertices that no face uses (keeps the order of the others).
pub fn compact_vertices(mesh: &mut Mesh) {
    let n = mesh.vertices.len();
    let mut used = vec![false; n];
    for f in &mesh.faces {
        for &v in f {
            used[v as usize] = true;
        }
    }
    if used.iter().all(|&u| u) {
        return;
    }
    let mut remap = vec![u32::MAX; n];
    let mut k = 0u32;
    for i in 0..n {
        if used[i] {
            remap[i] = k;
            k += 1;
        }
    }
    let keep = |v: &mut Vec<_>| {
        let mut j = 0;
        v.retain(|_| {
            j += 1;
            used[j - 1]
        });
    };
    keep(&mut mesh.vertices);
    if mesh.colors.len() == n {
        let mut j = 0;
        mesh.colors.retain(|_| {
            j += 1;
            used[j - 1]
        });
    }
    if mesh.normals.len() == n {
        let mut j = 0;
        mesh.normals.retain(|_| {
            j += 1;
            used[j - 1]
        });
    }
    for f in &mut mesh.faces {
        for v in f.iter_mut() {
            *v = remap[*v as usize];
        }
    }
}

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let p = parent[parent[i as usize] as usize];
        parent[i as usize] = p;
        i = p;
    }
    i
}

/// Removes the faces of connected components (through shared vertices) with fewer than `min_faces` faces.
/// Returns the number of faces removed.
pub fn remove_small_fragments(mesh: &mut Mesh, min_faces: usize) -> usize {
    let n = mesh.vertices.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    for f in &mesh.faces {
        for &v in &f[1..] {
            let a = find(&mut parent, f[0]);
            let b = find(&mut parent, v);
            if a != b {
                let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                parent[hi as usize] = lo;
            }
        }
    }
    let mut count = vec![0u32; n];
    let roots: Vec<u32> = mesh.faces.iter().map(|f| find(&mut parent, f[0])).collect();
    for &r in &roots {
        count[r as usize] += 1;
    }
    let before = mesh.faces.len();
    let mut k = 0;
    mesh.faces.retain(|_| {
        k += 1;
        count[roots[k - 1] as usize] as usize >= min_faces
    });
    before - mesh.faces.len()
}

/// Area-weighted vertex normals of a mesh (in face order, so deterministic).
pub fn vertex_normals(mesh: &Mesh) -> Vec<Vector3<f32>> {
    let mut n = vec![Vector3::<f32>::zeros(); mesh.vertices.len()];
    for f in &mesh.faces {
        let [a, b, c] = f.map(|i| mesh.vertices[i as usize]);
        let fn_ = (b - a).cross(&(c - a));
        for &v in f {
            n[v as usize] += fn_;
        }
    }
    for v in &mut n {
        let l = v.norm();
        if l > 0.0 {
            *v /= l;
        }
    }
    n
}
