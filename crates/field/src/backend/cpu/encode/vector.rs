//! The vector builds' shared f32 level loops: the cells (corner indexes and trilinear weights) of 16 points at a
//! time come from a [`CellKernel`] (AVX-512 or AVX2), then the same scalar gather / scatter as the generic
//! loops. Every float operation is the generic one in the same order (no FMA contraction), so the results are
//! the same bit for bit.

use super::{AHEAD, EncodeBatch, GridLevel, LevelConsts};

/// Points per batch of cells.
pub(super) const L: usize = 16;
const _: () = assert!(AHEAD == L, "the vector pipeline looks one batch of 16 points ahead");

/// Corner indexes `[corner][lane]` and weights `[corner][lane]` of up to 16 points.
#[derive(Clone, Copy)]
pub(super) struct Cells {
    pub idx: [[u32; L]; 8],
    pub w: [[f32; L]; 8],
}

const EMPTY: Cells = Cells { idx: [[0; L]; 8], w: [[0.0; L]; 8] };

/// Computes the cells of 1..=16 points as `cell_c` and `corner_weights` do (missing lanes repeat the last point
/// and are never used).
pub(super) trait CellKernel {
    /// # Safety
    /// The kernel's instruction set must be available.
    unsafe fn cells(lc: &LevelConsts<f32>, pts: &[[f32; 3]], out: &mut Cells);
}

/// The points' coordinates by axis, `[axis][lane]`, the missing lanes repeating the last point.
#[inline(always)]
pub(super) fn lanes(pts: &[[f32; 3]]) -> [[f32; L]; 3] {
    let n = pts.len();
    let mut xs = [[0f32; L]; 3];
    for q in 0..L {
        let p = pts[q.min(n - 1)];
        for a in 0..3 {
            xs[a][q] = p[a];
        }
    }
    xs
}

/// Prefetches the corner entries of `n` lanes (the x-neighbour skipped when it shares the even corner's line).
#[inline(always)]
fn prefetch(base: *const f32, c: &Cells, n: usize, f: usize) {
    for q in 0..n {
        for k in 0..8 {
            let i = c.idx[k][q] as usize * f;
            if k & 1 == 1 && (i * 4) >> 6 == (c.idx[k - 1][q] as usize * f * 4) >> 6 {
                continue;
            }
            // SAFETY: a prefetch is only a hint; it cannot fault, whatever the address (here inside the
            // table, as every index is < entries).
            unsafe {
                std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(base.wrapping_add(i) as *const i8)
            };
        }
    }
}

/// The cells of every point of `pts`, 16 at a time: while `visit(point, cells, lane)` handles the points of one
/// batch, the next batch's cells are computed and their corners prefetched from `base` (the level's table or
/// gradient, `f` values per entry), so the cache misses overlap.
///
/// # Safety
/// `K`'s instruction set must be available.
#[inline(always)]
unsafe fn for_each_cell<K: CellKernel>(
    lc: &LevelConsts<f32>,
    pts: &[[f32; 3]],
    base: *const f32,
    f: usize,
    mut visit: impl FnMut(usize, &Cells, usize),
) {
    let npts = pts.len();
    let nb = npts.div_ceil(L);
    let mut cur = EMPTY;
    let mut next = EMPTY;
    if nb > 0 {
        // SAFETY: K's instruction set is available (the caller).
        unsafe { K::cells(lc, &pts[..npts.min(L)], &mut cur) };
        prefetch(base, &cur, npts.min(L), f);
    }
    for b in 0..nb {
        let q0 = b * L;
        let n = (npts - q0).min(L);
        if b + 1 < nb {
            let q1 = q0 + L;
            let n1 = (npts - q1).min(L);
            // SAFETY: as above.
            unsafe { K::cells(lc, &pts[q1..q1 + n1], &mut next) };
            prefetch(base, &next, n1, f);
        }
        for q in 0..n {
            visit(q0 + q, &cur, q);
        }
        std::mem::swap(&mut cur, &mut next);
    }
}

/// The forward loop of `fwd_level` for f32.
///
/// # Safety
/// `K`'s instruction set must be available; `tab` must be the level's table (`entries * F` values), `out` at
/// least `rows * F` long and `aw` (when given) at least `pts.len() * nl`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn fwd<K: CellKernel, const F: usize>(
    lc: &LevelConsts<f32>,
    li: usize,
    nl: usize,
    tab: &[f32],
    pts: &[[f32; 3]],
    group: usize,
    aw: Option<&[f32]>,
    out: &mut [f32],
) {
    let inv_g = 1.0 / group as f32;
    let mut acc = [0.0f32; F];
    let visit = |pi: usize, cur: &Cells, q: usize| {
        let mut f = [0.0f32; F];
        for k in 0..8 {
            let base = cur.idx[k][q] as usize * F;
            let w = cur.w[k][q];
            for j in 0..F {
                // SAFETY: idx < entries (as `cell_c`) and tab.len() == entries * F.
                f[j] += w * unsafe { *tab.get_unchecked(base + j) };
            }
        }
        let s = match aw {
            Some(a) => a[pi * nl + li] * inv_g,
            None => inv_g,
        };
        for j in 0..F {
            acc[j] += s * f[j];
        }
        if (pi + 1).is_multiple_of(group) {
            let r = pi / group;
            out[r * F..r * F + F].copy_from_slice(&acc);
            acc = [0.0; F];
        }
    };
    // SAFETY: K's instruction set is available (the caller).
    unsafe { for_each_cell::<K>(lc, pts, tab.as_ptr(), F, visit) }
}

/// The backward loop of `bwd_level` for f32, one part.
///
/// # Safety
/// `K`'s instruction set must be available; `grad` must hold the level's `entries * F` values.
#[inline(always)]
pub(super) unsafe fn bwd<K: CellKernel, const F: usize>(
    lc: &LevelConsts<f32>,
    li: usize,
    nl: usize,
    part: &EncodeBatch<'_, f32>,
    grad: &mut [f32],
    lvl: &GridLevel,
) {
    assert!(grad.len() >= lvl.entries * F);
    let inv_g = 1.0 / part.group as f32;
    let rows = part.pts.len() / part.group;
    let gl = &part.gout[li * rows * F..(li + 1) * rows * F];
    let base = grad.as_ptr();
    let visit = |pi: usize, cur: &Cells, q: usize| {
        let r = pi / part.group;
        let go = &gl[r * F..r * F + F];
        if go.iter().all(|v| *v == 0.0) {
            return;
        }
        let s = match part.aw {
            Some(a) => a[pi * nl + li] * inv_g,
            None => inv_g,
        };
        for k in 0..8 {
            let wk = cur.w[k][q] * s;
            let base = cur.idx[k][q] as usize * F;
            for j in 0..F {
                // SAFETY: idx < entries (as `cell_c`) and grad.len() >= entries * F (asserted above).
                unsafe { *grad.get_unchecked_mut(base + j) += wk * go[j] };
            }
        }
    };
    // SAFETY: K's instruction set is available (the caller); `base` is only prefetched from.
    unsafe { for_each_cell::<K>(lc, part.pts, base, F, visit) }
}

/// Which vector build the f32 level loops take.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Simd {
    Avx512,
    Avx2,
}

/// The level loops of a vector build, monomorphised for its instruction set.
macro_rules! level_loops {
    ($kernel:ty, $features:literal) => {
        /// The forward level loop of this build ([`super::vector::fwd`]).
        ///
        /// # Safety
        /// As [`super::vector::fwd`], with this build's instruction set.
        #[target_feature(enable = $features)]
        #[allow(clippy::too_many_arguments)]
        pub(super) unsafe fn fwd<const F: usize>(
            lc: &super::LevelConsts<f32>,
            li: usize,
            nl: usize,
            tab: &[f32],
            pts: &[[f32; 3]],
            group: usize,
            aw: Option<&[f32]>,
            out: &mut [f32],
        ) {
            // SAFETY: the caller's contract.
            unsafe { super::vector::fwd::<$kernel, F>(lc, li, nl, tab, pts, group, aw, out) }
        }

        /// The backward level loop of this build ([`super::vector::bwd`]).
        ///
        /// # Safety
        /// As [`super::vector::bwd`], with this build's instruction set.
        #[target_feature(enable = $features)]
        pub(super) unsafe fn bwd<const F: usize>(
            lc: &super::LevelConsts<f32>,
            li: usize,
            nl: usize,
            part: &super::EncodeBatch<'_, f32>,
            grad: &mut [f32],
            lvl: &super::GridLevel,
        ) {
            // SAFETY: the caller's contract.
            unsafe { super::vector::bwd::<$kernel, F>(lc, li, nl, part, grad, lvl) }
        }
    };
}
pub(super) use level_loops;
