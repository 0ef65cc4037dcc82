//! Multi-resolution hash encoding (instant-ngp / ZipNeRF): forward, backward to the table (level-parallel,
//! deterministic, no atomics) and backward to the sample positions and per-level weights (for pose gradients).
//!
//! Positions are in the unit cube `[0, 1]^3` (the caller maps contracted space `[-2, 2]^3` there). Level `l`
//! has resolution `N_l`; its vertices sit at the integer points of `u * N_l`. Levels whose `(N_l + 1)^3`
//! vertices fit into the table are dense (one entry per vertex, when enabled), the others are hashed with
//! `(x p0) xor (y p1) xor (z p2) mod T` in wrapping u32 arithmetic. Lookup is trilinear.
//!
//! Samples come in groups of `group` points (ZipNeRF's 6 hexagonal multisamples; 1 otherwise): the output row
//! of a group is the mean over its points of the level features multiplied by the per-point, per-level weight
//! `aw` (ZipNeRF's erf down-weighting; all ones when `aw` is `None`).

use crate::real::Real;
use rayon::prelude::*;

/// ZipNeRF's hash primes.
pub const ZIPNERF_PRIMES: [u32; 3] = [1, 19_349_663, 83_492_791];
/// instant-ngp's hash primes (the canonical peer benchmark).
pub const INSTANT_NGP_PRIMES: [u32; 3] = [1, 2_654_435_761, 805_459_861];

/// One level of a grid.
#[derive(Clone, Debug, PartialEq)]
pub struct GridLevel {
    /// Resolution N_l (cells per axis).
    pub res: u32,
    /// Number of table entries of this level.
    pub entries: usize,
    /// Offset of the level's first value in the grid's parameter slice.
    pub offset: usize,
    /// Hashed (true) or dense (false).
    pub hashed: bool,
}

/// The shape of one multi-resolution grid.
#[derive(Clone, Debug, PartialEq)]
pub struct GridLayout {
    /// The levels, coarse to fine.
    pub levels: Vec<GridLevel>,
    /// Features per entry (1, 2, 4 or 8).
    pub features: usize,
    /// Hash primes.
    pub primes: [u32; 3],
    /// Total number of parameters (entries x features over all levels).
    pub params: usize,
}

impl GridLayout {
    /// Builds the layout: `levels` resolutions geometric from `min_res` to `max_res` (floor, as instant-ngp,
    /// exact powers kept exact), table `2^log2_table`, dense coarse levels when `dense_coarse`.
    pub fn new(
        levels: usize,
        features: usize,
        log2_table: u32,
        min_res: f64,
        max_res: f64,
        dense_coarse: bool,
        primes: [u32; 3],
    ) -> Self {
        assert!(matches!(features, 1 | 2 | 4 | 8), "grid features must be 1, 2, 4 or 8");
        assert!(levels >= 1 && log2_table <= 30);
        let t = 1usize << log2_table;
        let b = if levels > 1 { ((max_res.ln() - min_res.ln()) / (levels - 1) as f64).exp() } else { 1.0 };
        let mut offset = 0;
        let mut out = Vec::with_capacity(levels);
        for l in 0..levels {
            let r = min_res * b.powi(l as i32);
            let res = if (r - r.round()).abs() < 1e-6 * r.max(1.0) { r.round() } else { r.floor() };
            let res = res.max(1.0) as u32;
            let dense_n = (res as usize + 1).pow(3);
            let hashed = !dense_coarse || dense_n > t;
            let entries = if hashed { t } else { dense_n };
            out.push(GridLevel { res, entries, offset, hashed });
            offset += entries * features;
        }
        Self { levels: out, features, primes, params: offset }
    }

    /// Number of levels.
    pub fn num_levels(&self) -> usize {
        self.levels.len()
    }

    /// Output width: levels x features.
    pub fn out_dim(&self) -> usize {
        self.levels.len() * self.features
    }
}

/// The 8 corner entries and trilinear weights of one point at one level, plus the fractional position.
#[derive(Clone, Copy)]
struct Cell<R> {
    idx: [u32; 8],
    frac: [R; 3],
}

/// Per-level constants of the lookup, hoisted out of the point loops.
#[derive(Clone, Copy)]
struct LevelConsts<R> {
    res: u32,
    resf: R,
    hashed: bool,
    mask: u32,
    stride: u32,
    primes: [u32; 3],
}

impl<R: Real> LevelConsts<R> {
    #[inline(always)]
    fn new(lvl: &GridLevel, primes: &[u32; 3]) -> Self {
        Self {
            res: lvl.res,
            resf: R::from_u32(lvl.res),
            hashed: lvl.hashed,
            mask: (lvl.entries as u64).saturating_sub(1) as u32,
            stride: lvl.res + 1,
            primes: *primes,
        }
    }
}

#[inline(always)]
fn cell<R: Real>(lvl: &GridLevel, primes: &[u32; 3], u: &[R; 3]) -> Cell<R> {
    cell_c(&LevelConsts::new(lvl, primes), u)
}

/// The cell of `u` at a level. Every returned index is `< entries` of the level: hashed indices are masked
/// with `entries - 1` (entries is a power of two), dense ones have `p0 <= res - 1` per axis, so the largest is
/// `res + res * s + res * s^2 = s^3 - 1` with `s = res + 1` and `entries = s^3`.
#[inline(always)]
fn cell_c<R: Real>(lc: &LevelConsts<R>, u: &[R; 3]) -> Cell<R> {
    let mut p0 = [0u32; 3];
    let mut frac = [R::ZERO; 3];
    for a in 0..3 {
        let x = u[a].max(R::ZERO).min(R::ONE) * lc.resf;
        // x >= 0, so truncation is the floor (NaN became 0 or 1 in max/min above)
        let mut i = x.trunc_u32();
        let mut w = x - R::from_u32(i);
        if i >= lc.res {
            i = lc.res - 1;
            w = R::ONE;
        }
        p0[a] = i;
        frac[a] = w;
    }
    let mut idx = [0u32; 8];
    if lc.hashed {
        let p = &lc.primes;
        // (i + 1) * p = i * p + p in wrapping arithmetic
        let x0 = p0[0].wrapping_mul(p[0]);
        let y0 = p0[1].wrapping_mul(p[1]);
        let z0 = p0[2].wrapping_mul(p[2]);
        let hx = [x0, x0.wrapping_add(p[0])];
        let hy = [y0, y0.wrapping_add(p[1])];
        let hz = [z0, z0.wrapping_add(p[2])];
        for (c, slot) in idx.iter_mut().enumerate() {
            *slot = (hx[c & 1] ^ hy[(c >> 1) & 1] ^ hz[(c >> 2) & 1]) & lc.mask;
        }
    } else {
        let s = lc.stride;
        let base = p0[0] + p0[1] * s + p0[2] * s * s;
        let off = [0, 1, s, s + 1, s * s, s * s + 1, s * s + s, s * s + s + 1];
        for (c, slot) in idx.iter_mut().enumerate() {
            *slot = base + off[c];
        }
    }
    Cell { idx, frac }
}

#[inline(always)]
fn corner_weights<R: Real>(f: &[R; 3]) -> [R; 8] {
    let (x1, y1, z1) = (f[0], f[1], f[2]);
    let (x0, y0, z0) = (R::ONE - x1, R::ONE - y1, R::ONE - z1);
    let xy = [x0 * y0, x1 * y0, x0 * y1, x1 * y1];
    [xy[0] * z0, xy[1] * z0, xy[2] * z0, xy[3] * z0, xy[0] * z1, xy[1] * z1, xy[2] * z1, xy[3] * z1]
}

#[inline(always)]
fn fwd_level<R: Real, const F: usize>(
    lvl: &GridLevel,
    li: usize,
    nl: usize,
    primes: &[u32; 3],
    table: &[R],
    pts: &[[R; 3]],
    group: usize,
    aw: Option<&[R]>,
    out: &mut [R],
) {
    let tab = &table[lvl.offset..lvl.offset + lvl.entries * F];
    let lc = LevelConsts::<R>::new(lvl, primes);
    let inv_g = R::ONE / R::from_f64(group as f64);
    let rows = pts.len() / group;
    assert!(out.len() >= rows * F);
    if let Some(a) = aw {
        assert!(a.len() >= pts.len() * nl);
    }
    #[cfg(target_arch = "x86_64")]
    if let (Some(tab), Some(pts), Some(out)) = (same_type(tab), same_type(pts), same_type_mut(out))
        && let Some(simd) = simd_build()
    {
        let lc = LevelConsts::<f32>::new(lvl, primes);
        let aw = aw.and_then(same_type);
        // SAFETY: the build's instruction set was detected; tab is the level's entries * F values, out holds
        // rows * F and aw pts.len() * nl (asserted above).
        return unsafe {
            match simd {
                vector::Simd::Avx512 => simd512::fwd::<F>(&lc, li, nl, tab, pts, group, aw, out),
                vector::Simd::Avx2 => simd256::fwd::<F>(&lc, li, nl, tab, pts, group, aw, out),
            }
        };
    }
    let npts = rows * group;
    // Software pipeline: the cell of point pi + AHEAD is computed (and its corners prefetched) while point pi
    // is gathered, so the table's cache misses overlap instead of stalling one after another.
    let mut ring = [Cell { idx: [0u32; 8], frac: [R::ZERO; 3] }; AHEAD];
    for (q, slot) in ring.iter_mut().enumerate().take(npts) {
        *slot = cell_c(&lc, &pts[q]);
        prefetch_cell(tab, &slot.idx, F);
    }
    for r in 0..rows {
        let mut acc = [R::ZERO; F];
        for g in 0..group {
            let pi = r * group + g;
            let c = ring[pi % AHEAD];
            if pi + AHEAD < npts {
                let nc = cell_c(&lc, &pts[pi + AHEAD]);
                prefetch_cell(tab, &nc.idx, F);
                ring[pi % AHEAD] = nc;
            }
            let w = corner_weights(&c.frac);
            let mut f = [R::ZERO; F];
            for k in 0..8 {
                let base = c.idx[k] as usize * F;
                for j in 0..F {
                    // SAFETY: idx < entries (see `cell_c`) and tab.len() == entries * F, so base + j < tab.len().
                    f[j] += w[k] * unsafe { *tab.get_unchecked(base + j) };
                }
            }
            let s = match aw {
                Some(a) => a[pi * nl + li] * inv_g,
                None => inv_g,
            };
            for j in 0..F {
                acc[j] += s * f[j];
            }
        }
        out[r * F..r * F + F].copy_from_slice(&acc);
    }
}

#[cfg(test)]
thread_local! {
    /// Tests switch the AVX-512 loops off on their own thread to compare them with the generic ones.
    static FORCE_GENERIC: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// The vector build the f32 level loops take: AVX-512 where detected, else AVX2 (`None` with neither, or
/// when disabled by `NEVSTEREO_NO_AVX512` / `NEVSTEREO_NO_SIMD`).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn simd_build() -> Option<vector::Simd> {
    #[cfg(test)]
    if FORCE_GENERIC.with(|c| c.get()) {
        return None;
    }
    if crate::backend::cpu::sgemm::has_avx512() {
        Some(vector::Simd::Avx512)
    } else if crate::backend::cpu::sgemm::has_avx2_fma() {
        Some(vector::Simd::Avx2)
    } else {
        None
    }
}

/// `s` reinterpreted as `&[U]` when `T` and `U` are the same type (the f32 fast paths of generic code).
#[inline(always)]
fn same_type<T: 'static, U: 'static>(s: &[T]) -> Option<&[U]> {
    if std::any::TypeId::of::<T>() == std::any::TypeId::of::<U>() {
        // SAFETY: T and U are the same type (equal TypeIds), so the slice is reinterpreted as itself.
        Some(unsafe { std::slice::from_raw_parts(s.as_ptr() as *const U, s.len()) })
    } else {
        None
    }
}

/// [`same_type`] for a mutable slice.
#[inline(always)]
fn same_type_mut<T: 'static, U: 'static>(s: &mut [T]) -> Option<&mut [U]> {
    if std::any::TypeId::of::<T>() == std::any::TypeId::of::<U>() {
        // SAFETY: as in `same_type`; the exclusive borrow moves into the result.
        Some(unsafe { std::slice::from_raw_parts_mut(s.as_mut_ptr() as *mut U, s.len()) })
    } else {
        None
    }
}

/// Points looked ahead by the gather / scatter pipelines.
const AHEAD: usize = 16;

/// Prefetches the 8 corner entries of a cell (a hint: it never faults and never changes results).
#[inline(always)]
fn prefetch_cell<R>(tab: &[R], idx: &[u32; 8], f: usize) {
    #[cfg(target_arch = "x86_64")]
    for (c, &i) in idx.iter().enumerate() {
        // the x-neighbour (odd corner) usually shares the even corner's cache line: skip it then
        let line = |j: u32| (j as usize * f * std::mem::size_of::<R>()) >> 6;
        if c & 1 == 1 && line(i) == line(idx[c - 1]) {
            continue;
        }
        let p = tab.as_ptr().wrapping_add(i as usize * f) as *const i8;
        // SAFETY: a prefetch is only a hint to the cache; it does not access memory architecturally and cannot
        // fault, whatever the address (here always inside `tab`, as idx < entries).
        unsafe { std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (tab, idx, f);
}

fn fwd_level_dispatch<R: Real>(
    layout: &GridLayout,
    li: usize,
    table: &[R],
    pts: &[[R; 3]],
    group: usize,
    aw: Option<&[R]>,
    out: &mut [R],
) {
    #[cfg(target_arch = "x86_64")]
    if crate::backend::cpu::sgemm::has_avx2_fma() {
        // SAFETY: AVX2, FMA and BMI2 were detected at run time.
        return unsafe { fwd_level_avx2(layout, li, table, pts, group, aw, out) };
    }
    fwd_level_features(layout, li, table, pts, group, aw, out)
}

/// [`fwd_level_features`] compiled for AVX2 (wider integer and float vectors for the cell and weight
/// arithmetic; no FMA contraction, so the results are the same bit for bit).
///
/// # Safety
/// AVX2, FMA and BMI2 must be available.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
unsafe fn fwd_level_avx2<R: Real>(
    layout: &GridLayout,
    li: usize,
    table: &[R],
    pts: &[[R; 3]],
    group: usize,
    aw: Option<&[R]>,
    out: &mut [R],
) {
    fwd_level_features(layout, li, table, pts, group, aw, out)
}

#[inline(always)]
fn fwd_level_features<R: Real>(
    layout: &GridLayout,
    li: usize,
    table: &[R],
    pts: &[[R; 3]],
    group: usize,
    aw: Option<&[R]>,
    out: &mut [R],
) {
    let nl = layout.num_levels();
    let lvl = &layout.levels[li];
    let p = &layout.primes;
    match layout.features {
        1 => fwd_level::<R, 1>(lvl, li, nl, p, table, pts, group, aw, out),
        2 => fwd_level::<R, 2>(lvl, li, nl, p, table, pts, group, aw, out),
        4 => fwd_level::<R, 4>(lvl, li, nl, p, table, pts, group, aw, out),
        _ => fwd_level::<R, 8>(lvl, li, nl, p, table, pts, group, aw, out),
    }
}

fn check_args<R: Real>(layout: &GridLayout, table: &[R], pts: &[[R; 3]], group: usize, aw: Option<&[R]>) -> usize {
    assert_eq!(table.len(), layout.params, "grid table size");
    assert!(group >= 1 && pts.len().is_multiple_of(group));
    if let Some(a) = aw {
        assert_eq!(a.len(), pts.len() * layout.num_levels(), "per-level weights");
    }
    pts.len() / group
}

/// Forward, single-threaded: writes the encoding of `pts.len() / group` rows **level-major** into
/// `out[(l * rows + row) * F + f]`. `aw` holds one weight per point and level (`aw[point * L + l]`).
pub fn encode_forward<R: Real>(
    layout: &GridLayout,
    table: &[R],
    pts: &[[R; 3]],
    group: usize,
    aw: Option<&[R]>,
    out: &mut [R],
) {
    let rows = check_args(layout, table, pts, group, aw);
    let f = layout.features;
    assert!(out.len() >= rows * layout.out_dim());
    for li in 0..layout.num_levels() {
        fwd_level_dispatch(layout, li, table, pts, group, aw, &mut out[li * rows * f..(li + 1) * rows * f]);
    }
}

/// Forward over a whole batch, multi-threaded and level-major. The batch is cut into chunks of `chunk_rows`
/// rows; the output of chunk c is the level-major block `out[c * chunk_rows * L * F..]` (as [`encode_forward`]
/// on the chunk). One parallel region: the chunks are grouped into a few blocks per worker thread and each
/// block runs level by level over its chunks, so one level's table stays hot in cache and TLB while all the
/// block's points are looked up in it, without a fork-join per level (a descheduled worker then delays the
/// batch once, not at every level). The result does not depend on the blocking or the thread count.
pub fn encode_forward_par<R: Real>(
    layout: &GridLayout,
    table: &[R],
    pts: &[[R; 3]],
    group: usize,
    aw: Option<&[R]>,
    out: &mut [R],
    chunk_rows: usize,
) {
    let rows = check_args(layout, table, pts, group, aw);
    let f = layout.features;
    let nl = layout.num_levels();
    let od = layout.out_dim();
    assert!(out.len() >= rows * od && chunk_rows > 0);
    let nchunks = rows.div_ceil(chunk_rows);
    let per_block = nchunks.div_ceil(BLOCKS_PER_THREAD * rayon::current_num_threads()).max(1);
    out[..rows * od].par_chunks_mut(per_block * chunk_rows * od).enumerate().with_max_len(1).for_each(|(bi, ob)| {
        for li in 0..nl {
            for (cj, o) in ob.chunks_mut(chunk_rows * od).enumerate() {
                let r0 = (bi * per_block + cj) * chunk_rows;
                let n = o.len() / od;
                let p = &pts[r0 * group..(r0 + n) * group];
                let a = aw.map(|a| &a[r0 * group * nl..(r0 + n) * group * nl]);
                fwd_level_dispatch(layout, li, table, p, group, a, &mut o[li * n * f..(li + 1) * n * f]);
            }
        }
    });
}

/// Blocks of chunks per worker thread in [`encode_forward_par`] (more than one, so an idle worker can steal).
const BLOCKS_PER_THREAD: usize = 2;

#[inline(always)]
fn bwd_level<R: Real, const F: usize>(
    lvl: &GridLevel,
    li: usize,
    nl: usize,
    primes: &[u32; 3],
    parts: &[EncodeBatch<'_, R>],
    grad: &mut [R],
) {
    let lc = LevelConsts::<R>::new(lvl, primes);
    assert!(grad.len() >= lvl.entries * F);
    #[cfg(target_arch = "x86_64")]
    if let Some(g32) = same_type_mut(grad)
        && let Some(simd) = simd_build()
    {
        let lc = LevelConsts::<f32>::new(lvl, primes);
        for part in parts {
            let (Some(pts), Some(gout)) = (same_type(part.pts), same_type(part.gout)) else { unreachable!("R is f32") };
            let p32 = EncodeBatch { pts, group: part.group, aw: part.aw.and_then(same_type), gout };
            // SAFETY: the build's instruction set was detected; g32 holds the level's entries * F values
            // (asserted above).
            unsafe {
                match simd {
                    vector::Simd::Avx512 => simd512::bwd::<F>(&lc, li, nl, &p32, g32, lvl),
                    vector::Simd::Avx2 => simd256::bwd::<F>(&lc, li, nl, &p32, g32, lvl),
                }
            }
        }
        return;
    }
    for part in parts {
        let inv_g = R::ONE / R::from_f64(part.group as f64);
        let rows = part.pts.len() / part.group;
        let npts = part.pts.len();
        let gl = &part.gout[li * rows * F..(li + 1) * rows * F];
        // as in the forward: cells computed AHEAD points early, their corners prefetched
        let mut ring = [Cell { idx: [0u32; 8], frac: [R::ZERO; 3] }; AHEAD];
        for (q, slot) in ring.iter_mut().enumerate().take(npts) {
            *slot = cell_c(&lc, &part.pts[q]);
            prefetch_cell(grad, &slot.idx, F);
        }
        for r in 0..rows {
            let go = &gl[r * F..r * F + F];
            let skip = go.iter().all(|v| *v == R::ZERO);
            for g in 0..part.group {
                let pi = r * part.group + g;
                let c = ring[pi % AHEAD];
                if pi + AHEAD < npts {
                    let nc = cell_c(&lc, &part.pts[pi + AHEAD]);
                    prefetch_cell(grad, &nc.idx, F);
                    ring[pi % AHEAD] = nc;
                }
                if skip {
                    continue;
                }
                let s = match part.aw {
                    Some(a) => a[pi * nl + li] * inv_g,
                    None => inv_g,
                };
                let w = corner_weights(&c.frac);
                for k in 0..8 {
                    let wk = w[k] * s;
                    let base = c.idx[k] as usize * F;
                    for j in 0..F {
                        // SAFETY: idx < entries (see `cell_c`) and grad.len() >= entries * F (asserted above).
                        unsafe { *grad.get_unchecked_mut(base + j) += wk * go[j] };
                    }
                }
            }
        }
    }
}

/// One slice of a batch for the table backward: points, weights and level-major output gradients laid out
/// as the output of [`encode_forward`].
#[derive(Clone, Copy)]
pub struct EncodeBatch<'a, R> {
    /// Points (rows x group).
    pub pts: &'a [[R; 3]],
    /// Points per row.
    pub group: usize,
    /// Per-point per-level weights or `None` (ones).
    pub aw: Option<&'a [R]>,
    /// Gradient of the loss with respect to the outputs, level-major `[(l * rows + row) * F + f]`.
    pub gout: &'a [R],
}

/// Backward to the table: `grad += d loss / d table` over all parts, in part order. Parallel over levels
/// (each thread owns whole levels), so it needs no atomics and is deterministic for any thread count.
pub fn encode_backward<R: Real>(layout: &GridLayout, parts: &[EncodeBatch<'_, R>], grad: &mut [R]) {
    assert_eq!(grad.len(), layout.params, "grid gradient size");
    let nl = layout.num_levels();
    let f = layout.features;
    let mut slices: Vec<(usize, &GridLevel, &mut [R])> = Vec::with_capacity(nl);
    let mut rest = grad;
    for (li, lvl) in layout.levels.iter().enumerate() {
        let (a, b) = rest.split_at_mut(lvl.entries * f);
        slices.push((li, lvl, a));
        rest = b;
    }
    // finest (hashed, most expensive) levels first for a better balance
    slices.reverse();
    slices.par_iter_mut().with_max_len(1).for_each(|(li, lvl, g)| {
        // The level's slice starts at offset 0 here; shift the level so indices land in it.
        let local = GridLevel { offset: 0, ..(*lvl).clone() };
        #[cfg(target_arch = "x86_64")]
        if crate::backend::cpu::sgemm::has_avx2_fma() {
            // SAFETY: AVX2, FMA and BMI2 were detected at run time.
            return unsafe { bwd_level_avx2(&local, *li, nl, &layout.primes, f, parts, g) };
        }
        bwd_level_features(&local, *li, nl, &layout.primes, f, parts, g)
    });
}

#[inline(always)]
fn bwd_level_features<R: Real>(
    lvl: &GridLevel,
    li: usize,
    nl: usize,
    primes: &[u32; 3],
    f: usize,
    parts: &[EncodeBatch<'_, R>],
    g: &mut [R],
) {
    match f {
        1 => bwd_level::<R, 1>(lvl, li, nl, primes, parts, g),
        2 => bwd_level::<R, 2>(lvl, li, nl, primes, parts, g),
        4 => bwd_level::<R, 4>(lvl, li, nl, primes, parts, g),
        _ => bwd_level::<R, 8>(lvl, li, nl, primes, parts, g),
    }
}

/// [`bwd_level_features`] compiled for AVX2 (as [`fwd_level_avx2`]; same results bit for bit).
///
/// # Safety
/// AVX2, FMA and BMI2 must be available.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
unsafe fn bwd_level_avx2<R: Real>(
    lvl: &GridLevel,
    li: usize,
    nl: usize,
    primes: &[u32; 3],
    f: usize,
    parts: &[EncodeBatch<'_, R>],
    g: &mut [R],
) {
    bwd_level_features(lvl, li, nl, primes, f, parts, g)
}

/// Backward to the points and weights: `gpts[p] += d loss / d pts[p]`, `gaw[p * L + l] += d loss / d aw`,
/// from level-major output gradients `gout`. Single-threaded (used for pose gradients on small batches).
#[allow(clippy::too_many_arguments)]
pub fn encode_backward_points<R: Real>(
    layout: &GridLayout,
    table: &[R],
    pts: &[[R; 3]],
    group: usize,
    aw: Option<&[R]>,
    gout: &[R],
    gpts: &mut [[R; 3]],
    mut gaw: Option<&mut [R]>,
) {
    let nl = layout.num_levels();
    let f = layout.features;
    let inv_g = R::ONE / R::from_f64(group as f64);
    let rows = pts.len() / group;
    for (li, lvl) in layout.levels.iter().enumerate() {
        let tab = &table[lvl.offset..lvl.offset + lvl.entries * f];
        let resf = R::from_f64(lvl.res as f64);
        for r in 0..rows {
            let go = &gout[(li * rows + r) * f..(li * rows + r) * f + f];
            for g in 0..group {
                let pi = r * group + g;
                let s = match aw {
                    Some(a) => a[pi * nl + li] * inv_g,
                    None => inv_g,
                };
                let u = &pts[pi];
                let c = cell(lvl, &layout.primes, u);
                let w = corner_weights(&c.frac);
                // feature value (for the weight gradient) and its derivative wrt the fractional position
                let mut dot = R::ZERO;
                let mut dfrac = [R::ZERO; 3];
                for k in 0..8 {
                    let e = &tab[c.idx[k] as usize * f..c.idx[k] as usize * f + f];
                    let mut eg = R::ZERO;
                    for j in 0..f {
                        eg += e[j] * go[j];
                    }
                    dot += w[k] * eg;
                    for (a, df) in dfrac.iter_mut().enumerate() {
                        // d w_k / d frac_a = product of the other two factors times +-1
                        let mut prod = R::ONE;
                        for b in 0..3 {
                            if b != a {
                                let bit = (k >> b) & 1;
                                prod *= if bit == 1 { c.frac[b] } else { R::ONE - c.frac[b] };
                            }
                        }
                        let sign = if (k >> a) & 1 == 1 { R::ONE } else { -R::ONE };
                        *df += sign * prod * eg;
                    }
                }
                for a in 0..3 {
                    // frac = clamp(u) * res - floor: derivative res inside (0, 1), zero where clamped
                    let inside = u[a] > R::ZERO && u[a] < R::ONE;
                    if inside {
                        gpts[pi][a] += s * dfrac[a] * resf;
                    }
                }
                if let Some(ga) = gaw.as_deref_mut() {
                    ga[pi * nl + li] += dot * inv_g;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn setup(dense: bool) -> (GridLayout, Vec<f64>, Vec<[f64; 3]>, Vec<f64>) {
        let layout = GridLayout::new(3, 2, 6, 2.0, 8.0, dense, ZIPNERF_PRIMES);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let table: Vec<f64> = (0..layout.params).map(|_| rng.random_range(-1.0..1.0)).collect();
        let pts: Vec<[f64; 3]> = (0..12)
            .map(|_| [rng.random_range(0.02..0.98), rng.random_range(0.02..0.98), rng.random_range(0.02..0.98)])
            .collect();
        let aw: Vec<f64> = (0..12 * 3).map(|_| rng.random_range(0.2..1.0)).collect();
        (layout, table, pts, aw)
    }

    fn loss(layout: &GridLayout, table: &[f64], pts: &[[f64; 3]], aw: &[f64], gvec: &[f64]) -> f64 {
        let mut out = vec![0.0; 4 * 6];
        encode_forward(layout, table, pts, 3, Some(aw), &mut out);
        // the parallel forward: every chunk's block as `encode_forward` on the chunk, for several blockings
        for chunk_rows in [1, 3, 4] {
            let mut par = vec![0.0; 4 * 6];
            encode_forward_par(layout, table, pts, 3, Some(aw), &mut par, chunk_rows);
            let mut want = vec![0.0; 4 * 6];
            for r0 in (0..4).step_by(chunk_rows) {
                let n = chunk_rows.min(4 - r0);
                let (p, a) = (&pts[r0 * 3..(r0 + n) * 3], &aw[r0 * 3 * 3..(r0 + n) * 3 * 3]);
                encode_forward(layout, table, p, 3, Some(a), &mut want[r0 * 6..(r0 + n) * 6]);
            }
            assert_eq!(want, par, "chunk_rows {chunk_rows}");
        }
        out.iter().zip(gvec).map(|(a, b)| a * b).sum()
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn vector_builds_match_the_generic_build() {
        if !crate::backend::cpu::sgemm::has_avx2_fma() {
            eprintln!("AVX2 not available: nothing to compare");
            return;
        }
        // two dense and two hashed levels; 601 points (not a multiple of 16) in groups of 1 and of 6 (600)
        let layout = GridLayout::new(4, 2, 13, 4.0, 256.0, true, ZIPNERF_PRIMES);
        assert!(!layout.levels[1].hashed && layout.levels[2].hashed);
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let table: Vec<f32> = (0..layout.params).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut pts: Vec<[f32; 3]> = (0..601).map(|_| [rng.random(), rng.random(), rng.random()]).collect();
        // the edges of the clamp: on the far face (the last cell, weight 1), outside the cube and NaN
        pts[3] = [1.0, 0.0, 1.0];
        pts[10] = [f32::NAN, -0.5, 1.5];
        pts[17] = [0.999_999_9, 1.0, 0.5];
        let aw: Vec<f32> = (0..601 * 4).map(|_| rng.random_range(0.2..1.0)).collect();
        let gout: Vec<f32> = (0..601 * 8).map(|v| if v % 7 == 0 { 0.0 } else { rng.random_range(-1.0..1.0) }).collect();
        let simd = simd_build().expect("AVX2 was detected above");
        for (group, np) in [(1usize, 601usize), (6, 600)] {
            let (pts, aw) = (&pts[..np], &aw[..np * 4]);
            let rows = np / group;
            let gout = &gout[..rows * 8];
            for li in 0..4 {
                let run = |generic: bool| {
                    FORCE_GENERIC.with(|c| c.set(generic));
                    let mut fwd = vec![0.0f32; rows * 2];
                    let mut fwd2 = vec![0.0f32; rows * 2];
                    fwd_level_features(&layout, li, &table, pts, group, Some(aw), &mut fwd);
                    // SAFETY: AVX2 / FMA / BMI were detected above.
                    unsafe { fwd_level_avx2(&layout, li, &table, pts, group, Some(aw), &mut fwd2) };
                    assert!(fwd == fwd2, "forward level {li}: generic and AVX2 builds");
                    let parts = [EncodeBatch { pts, group, aw: Some(aw), gout }];
                    let lvl = &layout.levels[li];
                    let local = GridLevel { offset: 0, ..lvl.clone() };
                    let (mut ga, mut gb) = (vec![0.0f32; lvl.entries * 2], vec![0.0f32; lvl.entries * 2]);
                    bwd_level_features(&local, li, 4, &layout.primes, 2, &parts, &mut ga);
                    // SAFETY: as above.
                    unsafe { bwd_level_avx2(&local, li, 4, &layout.primes, 2, &parts, &mut gb) };
                    assert!(ga == gb && ga.iter().any(|v| *v != 0.0), "backward level {li}");
                    FORCE_GENERIC.with(|c| c.set(false));
                    (fwd, ga)
                };
                let generic = run(true);
                assert!(run(false) == generic, "{simd:?} loops, level {li}, group {group}");
            }
        }
    }

    #[test]
    fn layout_dense_and_hashed() {
        let l = GridLayout::new(10, 4, 19, 16.0, 8192.0, true, ZIPNERF_PRIMES);
        let res: Vec<u32> = l.levels.iter().map(|v| v.res).collect();
        assert_eq!(res, vec![16, 32, 64, 128, 256, 512, 1024, 2048, 4096, 8192]);
        assert!(!l.levels[2].hashed && l.levels[3].hashed);
        let p = GridLayout::new(16, 2, 19, 16.0, 2048.0, false, INSTANT_NGP_PRIMES);
        assert_eq!(p.params, 16 * (1 << 19) * 2);
        assert_eq!(p.levels[15].res, 2048);
    }

    #[test]
    fn trilinear_reproduces_linear_function_on_dense_level() {
        // A dense level whose vertex values are a linear function must interpolate it exactly.
        let layout = GridLayout::new(1, 1, 12, 4.0, 4.0, true, ZIPNERF_PRIMES);
        assert!(!layout.levels[0].hashed);
        let s = 5usize;
        let mut table = vec![0.0f64; layout.params];
        for z in 0..s {
            for y in 0..s {
                for x in 0..s {
                    table[x + y * s + z * s * s] = 0.3 * x as f64 - 0.2 * y as f64 + 0.7 * z as f64;
                }
            }
        }
        let p = [[0.31, 0.77, 0.12]];
        let mut out = [0.0];
        encode_forward(&layout, &table, &p, 1, None, &mut out);
        let want = 4.0 * (0.3 * 0.31 - 0.2 * 0.77 + 0.7 * 0.12);
        assert!((out[0] - want).abs() < 1e-12, "{} vs {}", out[0], want);
    }

    #[test]
    fn fd_gradients_table_points_weights() {
        for dense in [false, true] {
            let (layout, table, pts, aw) = setup(dense);
            let mut rng = ChaCha8Rng::seed_from_u64(2);
            let gvec: Vec<f64> = (0..24).map(|_| rng.random_range(-1.0..1.0)).collect();
            // table gradient
            let mut grad = vec![0.0; layout.params];
            let parts = [EncodeBatch { pts: &pts, group: 3, aw: Some(&aw), gout: &gvec }];
            encode_backward(&layout, &parts, &mut grad);
            let h = 1e-6;
            let mut checked = 0;
            for i in (0..layout.params).step_by(7) {
                let mut tp = table.clone();
                tp[i] += h;
                let mut tm = table.clone();
                tm[i] -= h;
                let fd = (loss(&layout, &tp, &pts, &aw, &gvec) - loss(&layout, &tm, &pts, &aw, &gvec)) / (2.0 * h);
                assert!((fd - grad[i]).abs() < 1e-7, "table {i}: fd {fd} an {}", grad[i]);
                checked += (grad[i] != 0.0) as usize;
            }
            assert!(checked > 5);
            // points and weights
            let mut gp = vec![[0.0; 3]; pts.len()];
            let mut ga = vec![0.0; aw.len()];
            encode_backward_points(&layout, &table, &pts, 3, Some(&aw), &gvec, &mut gp, Some(&mut ga));
            for p in 0..pts.len() {
                for a in 0..3 {
                    let mut pp = pts.clone();
                    pp[p][a] += h;
                    let mut pm = pts.clone();
                    pm[p][a] -= h;
                    let fd =
                        (loss(&layout, &table, &pp, &aw, &gvec) - loss(&layout, &table, &pm, &aw, &gvec)) / (2.0 * h);
                    assert!((fd - gp[p][a]).abs() < 1e-5 * (1.0 + fd.abs()), "pt {p},{a}: fd {fd} an {}", gp[p][a]);
                }
            }
            for i in 0..aw.len() {
                let mut ap = aw.clone();
                ap[i] += h;
                let mut am = aw.clone();
                am[i] -= h;
                let fd =
                    (loss(&layout, &table, &pts, &ap, &gvec) - loss(&layout, &table, &pts, &am, &gvec)) / (2.0 * h);
                assert!((fd - ga[i]).abs() < 1e-7, "aw {i}: fd {fd} an {}", ga[i]);
            }
        }
    }
}

/// The vector builds of the f32 level loops (cells of 16 points at a time in vectors, then the generic loops'
/// gather / scatter; the same results bit for bit): AVX-512 and AVX2.
#[cfg(target_arch = "x86_64")]
mod simd256;
#[cfg(target_arch = "x86_64")]
mod simd512;
#[cfg(target_arch = "x86_64")]
mod vector;
