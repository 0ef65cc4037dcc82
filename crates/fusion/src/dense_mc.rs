//! Marching cubes on a dense grid (the comparison with scikit-image's `marching_cubes`).
//!
//! The grid is split into slabs of slices along axis 0, meshed in parallel. A vertex lies on a grid edge and
//! belongs to the slab of the edge's lower end; the cells of a slab's last slice use the in-slice edges of the
//! next slab's first slice, which both slabs enumerate in the same order, so the slabs are stitched without
//! duplicate vertices. Same case table as the sparse mesher ([`crate::mc_table`]).

use crate::mc_table::{EDGE_AXIS, EDGE_LO, table};
use crate::{FusionError, Result};
use nalgebra::Vector3;
use nevstereo_io::Mesh;
use rayon::prelude::*;

/// A dense scalar grid; value (i, j, k) is at `data[(i * dims[1] + j) * dims[2] + k]` (C order, like numpy).
#[derive(Clone, Debug, PartialEq)]
pub struct DenseGrid {
    /// Sizes along axes 0, 1, 2.
    pub dims: [usize; 3],
    /// Values.
    pub data: Vec<f32>,
}

impl DenseGrid {
    /// Wraps values; fails when the length does not match.
    pub fn new(dims: [usize; 3], data: Vec<f32>) -> Result<Self> {
        if dims.iter().product::<usize>() != data.len() {
            return Err(FusionError::Size(format!(
                "grid {dims:?} needs {} values, got {}",
                dims.iter().product::<usize>(),
                data.len()
            )));
        }
        Ok(Self { dims, data })
    }
    /// A grid filled by a function of the index.
    pub fn from_fn(dims: [usize; 3], f: impl Fn(usize, usize, usize) -> f32 + Sync) -> Self {
        let n12 = dims[1] * dims[2];
        let mut data = vec![0.0f32; dims[0] * n12];
        data.par_chunks_mut(n12.max(1)).enumerate().for_each(|(i, s)| {
            for j in 0..dims[1] {
                for k in 0..dims[2] {
                    s[j * dims[2] + k] = f(i, j, k);
                }
            }
        });
        Self { dims, data }
    }
}

const BORROWED: u32 = 1 << 31;

struct Slab {
    verts: Vec<Vector3<f32>>,
    /// Local indices of the axis-1/axis-2 vertices of the first slice, in enumeration order.
    first_in_slice: Vec<u32>,
    faces: Vec<[u32; 3]>,
}

/// Marching cubes of the `level` set of `grid`; vertices in index coordinates (axis 0, 1, 2), triangles oriented
/// with their normals towards increasing values. Deterministic for any number of threads.
pub fn marching_cubes_dense(grid: &DenseGrid, level: f32) -> Mesh {
    let [n0, n1, n2] = grid.dims;
    if n0 < 2 || n1 < 2 || n2 < 2 {
        return Mesh::default();
    }
    let slab_len = (n0 / (4 * rayon::current_num_threads().max(1))).clamp(2, 16);
    let n_slabs = n0.div_ceil(slab_len);
    let slabs: Vec<Slab> =
        (0..n_slabs).into_par_iter().map(|s| slab(grid, level, s * slab_len, ((s + 1) * slab_len).min(n0))).collect();
    let mut offsets = Vec::with_capacity(n_slabs + 1);
    let mut acc = 0u32;
    for s in &slabs {
        offsets.push(acc);
        acc += s.verts.len() as u32;
    }
    let mut vertices = Vec::with_capacity(acc as usize);
    for s in &slabs {
        vertices.extend_from_slice(&s.verts);
    }
    let faces: Vec<Vec<[u32; 3]>> = slabs
        .par_iter()
        .enumerate()
        .map(|(si, s)| {
            let off = offsets[si];
            s.faces
                .iter()
                .map(|f| {
                    f.map(|v| {
                        if v & BORROWED != 0 {
                            offsets[si + 1] + slabs[si + 1].first_in_slice[(v & !BORROWED) as usize]
                        } else {
                            off + v
                        }
                    })
                })
                .collect()
        })
        .collect();
    Mesh { vertices, faces: faces.concat(), colors: Vec::new(), normals: Vec::new() }
}

/// Row state: every value outside, every value inside, or mixed.
const ROW_OUT: u8 = 0;
const ROW_IN: u8 = 1;
const ROW_MIXED: u8 = 2;

/// The triangles of the cells of slice `si` of a slab (see [`slab`]).
#[allow(clippy::too_many_arguments)]
fn cells(
    si: usize,
    dims: [usize; 3],
    sign: &[u8],
    row_state: &[u8],
    idx: &[Vec<u32>; 2],
    q0: &mut [u8],
    q1: &mut [u8],
    faces: &mut Vec<[u32; 3]>,
) {
    let [_, n1, n2] = dims;
    let n12 = n1 * n2;
    let tab = table();
    let uniform_as = |a: u8, b: u8| a != ROW_MIXED && a == b;
    // Offsets of the cell corners inside their slice (the slice is chosen by bit 0).
    let corner_off: [usize; 8] = std::array::from_fn(|c| ((c >> 1) & 1) * n2 + ((c >> 2) & 1));
    for j in 0..n1 - 1 {
        let r00 = row_state[si * n1 + j];
        if uniform_as(r00, row_state[(si + 1) * n1 + j])
            && uniform_as(r00, row_state[si * n1 + j + 1])
            && uniform_as(r00, row_state[(si + 1) * n1 + j + 1])
        {
            continue;
        }
        let row = si * n12 + j * n2;
        for k in 0..n2 {
            q0[k] = sign[row + k] | (sign[row + n12 + k] << 1);
            q1[k] = sign[row + n2 + k] | (sign[row + n12 + n2 + k] << 1);
        }
        let mut k = 0;
        while k < n2 - 1 {
            // Skip 8 cells at once when their 16 corner pairs are all outside or all inside.
            if k + 9 <= n2 {
                let a = u64::from_le_bytes(q0[k..k + 8].try_into().expect("8 bytes"));
                let b = u64::from_le_bytes(q1[k..k + 8].try_into().expect("8 bytes"));
                if a == b && (a == 0 || a == 0x0303_0303_0303_0303) && q0[k + 8] == a as u8 && q1[k + 8] == a as u8 {
                    k += 8;
                    continue;
                }
            }
            let case = (q0[k] | (q1[k] << 2) | (q0[k + 1] << 4) | (q1[k + 1] << 6)) as usize;
            k += 1;
            if case == 0 || case == 255 {
                continue;
            }
            let p = j * n2 + k - 1;
            for tri in tab.case(case) {
                faces.push(tri.map(|e| {
                    let lo = EDGE_LO[e as usize] as usize;
                    idx[(si + (lo & 1)) & 1][(p + corner_off[lo]) * 3 + EDGE_AXIS[e as usize] as usize]
                }));
            }
        }
    }
}

fn slab(grid: &DenseGrid, level: f32, s0: usize, s1: usize) -> Slab {
    let [n0, n1, n2] = grid.dims;
    let n12 = n1 * n2;
    let g = &grid.data;
    let has_next = s1 < n0;
    // Slices s0..s1 own vertices; slice s1 (when it exists) is read for the cells of slice s1 - 1.
    let n_slices = s1 - s0 + usize::from(has_next);
    // Signs of one more slice than the slab reads, for the axis-0 edges of the last owned slice.
    let n_sign = (n_slices + usize::from(s0 + n_slices < n0)).min(n0 - s0);
    let mut sign = vec![0u8; n_sign * n12];
    let mut row_state = vec![ROW_OUT; n_sign * n1];
    for si in 0..n_sign {
        let i = s0 + si;
        let sl = &g[i * n12..(i + 1) * n12];
        for j in 0..n1 {
            let src = &sl[j * n2..(j + 1) * n2];
            let dst = &mut sign[si * n12 + j * n2..si * n12 + (j + 1) * n2];
            let mut cnt = 0usize;
            for (d, &v) in dst.iter_mut().zip(src) {
                let b = u8::from(v < level);
                *d = b;
                cnt += b as usize;
            }
            row_state[si * n1 + j] = if cnt == 0 {
                ROW_OUT
            } else if cnt == n2 {
                ROW_IN
            } else {
                ROW_MIXED
            };
        }
    }
    // Vertex index of each (slice, j, k, axis) edge with a crossing; other entries are never read.
    // Two slices of edge indices (the cells of slice i read slices i and i + 1), reused in turn.
    let mut idx = [vec![0u32; n12 * 3], vec![0u32; n12 * 3]];
    let mut faces = Vec::new();
    let cell_end = s1.min(n0 - 1);
    let mut q0 = vec![0u8; n2];
    let mut q1 = vec![0u8; n2];
    let mut verts = Vec::new();
    let mut first_in_slice = Vec::new();
    let mut borrowed = 0u32;
    for si in 0..n_slices {
        let i = s0 + si;
        let own = i < s1;
        let sl = &g[i * n12..(i + 1) * n12];
        let next = (own && i + 1 < n0).then(|| &g[(i + 1) * n12..(i + 2) * n12]);
        for j in 0..n1 {
            let rs = row_state[si * n1 + j];
            if rs != ROW_MIXED
                && (next.is_none() || row_state[(si + 1) * n1 + j] == rs)
                && (j + 1 == n1 || row_state[si * n1 + j + 1] == rs)
            {
                continue;
            }
            let cur = si * n12 + j * n2;
            let mut k = 0;
            while k < n2 {
                // Skip 8 voxels at once when they, their +1 neighbours along axis 2 and their neighbours in the
                // next row and slice all have the same sign.
                if k + 9 <= n2 {
                    let c = u64::from_le_bytes(sign[cur + k..cur + k + 8].try_into().expect("8 bytes"));
                    if (c == 0 || c == 0x0101_0101_0101_0101)
                        && sign[cur + k + 8] == c as u8
                        && (next.is_none()
                            || u64::from_le_bytes(sign[cur + n12 + k..cur + n12 + k + 8].try_into().expect("8 bytes"))
                                == c)
                        && (j + 1 == n1
                            || u64::from_le_bytes(sign[cur + n2 + k..cur + n2 + k + 8].try_into().expect("8 bytes"))
                                == c)
                    {
                        k += 8;
                        continue;
                    }
                }
                let p = j * n2 + k;
                k += 1;
                let k = k - 1;
                let a = sl[p];
                let sa = sign[si * n12 + p];
                let base = p * 3;
                let buf = &mut idx[si & 1];
                if let Some(nx) = next
                    && sign[(si + 1) * n12 + p] != sa
                {
                    let t = (level - a) / (nx[p] - a);
                    buf[base] = verts.len() as u32;
                    verts.push(Vector3::new(i as f32 + t, j as f32, k as f32));
                }
                if j + 1 < n1 && sign[si * n12 + p + n2] != sa {
                    if own {
                        let t = (level - a) / (sl[p + n2] - a);
                        buf[base + 1] = verts.len() as u32;
                        if i == s0 {
                            first_in_slice.push(verts.len() as u32);
                        }
                        verts.push(Vector3::new(i as f32, j as f32 + t, k as f32));
                    } else {
                        buf[base + 1] = BORROWED | borrowed;
                        borrowed += 1;
                    }
                }
                if k + 1 < n2 && sign[si * n12 + p + 1] != sa {
                    if own {
                        let t = (level - a) / (sl[p + 1] - a);
                        buf[base + 2] = verts.len() as u32;
                        if i == s0 {
                            first_in_slice.push(verts.len() as u32);
                        }
                        verts.push(Vector3::new(i as f32, j as f32, k as f32 + t));
                    } else {
                        buf[base + 2] = BORROWED | borrowed;
                        borrowed += 1;
                    }
                }
            }
        }
        if si >= 1 && s0 + si - 1 < cell_end {
            cells(si - 1, grid.dims, &sign, &row_state, &idx, &mut q0, &mut q1, &mut faces);
        }
    }
    Slab { verts, first_in_slice, faces }
}
