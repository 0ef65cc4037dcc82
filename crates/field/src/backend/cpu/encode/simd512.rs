use super::{AHEAD, EncodeBatch, GridLevel, LevelConsts};
use std::arch::x86_64::*;

const L: usize = 16;
const _: () = assert!(AHEAD == L, "the vector pipeline looks one batch of 16 points ahead");

/// Corner indexes `[corner][lane]` and weights `[corner][lane]` of up to 16 points.
#[derive(Clone, Copy)]
struct Cells {
    idx: [[u32; L]; 8],
    w: [[f32; L]; 8],
}

const EMPTY: Cells = Cells { idx: [[0; L]; 8], w: [[0.0; L]; 8] };

/// The cells of `pts` (1..=16 points; missing lanes repeat the last point and are never used), as
/// `cell_c` and `corner_weights` compute them.
///
/// # Safety
/// AVX-512F must be available.
#[target_feature(enable = "avx512f")]
unsafe fn cells(lc: &LevelConsts<f32>, pts: &[[f32; 3]], out: &mut Cells) {
    let n = pts.len();
    let mut xs = [[0f32; L]; 3];
    for q in 0..L {
        let p = pts[q.min(n - 1)];
        for a in 0..3 {
            xs[a][q] = p[a];
        }
    }
    let zero = _mm512_setzero_ps();
    let one = _mm512_set1_ps(1.0);
    let resf = _mm512_set1_ps(lc.resf);
    let resu = _mm512_set1_epi32(lc.res as i32);
    let resm1 = _mm512_set1_epi32(lc.res as i32 - 1);
    let mut p0 = [_mm512_setzero_si512(); 3];
    let mut fr = [zero; 3];
    for a in 0..3 {
        // SAFETY: xs[a] holds 16 floats.
        let u = unsafe { _mm512_loadu_ps(xs[a].as_ptr()) };
        // max(u, 0) returns 0 for NaN like f32::max; then min(., 1)
        let x = _mm512_mul_ps(_mm512_min_ps(_mm512_max_ps(u, zero), one), resf);
        let i = _mm512_cvttps_epu32(x);
        let w = _mm512_sub_ps(x, _mm512_cvtepu32_ps(i));
        let over = _mm512_cmpge_epu32_mask(i, resu);
        p0[a] = _mm512_mask_mov_epi32(i, over, resm1);
        fr[a] = _mm512_mask_mov_ps(w, over, one);
    }
    let mut idx = [_mm512_setzero_si512(); 8];
    if lc.hashed {
        let pr = lc.primes;
        let h = |a: usize| {
            let p = _mm512_set1_epi32(pr[a] as i32);
            let v0 = _mm512_mullo_epi32(p0[a], p);
            [v0, _mm512_add_epi32(v0, p)]
        };
        let (hx, hy, hz) = (h(0), h(1), h(2));
        let mask = _mm512_set1_epi32(lc.mask as i32);
        for (c, slot) in idx.iter_mut().enumerate() {
            let v = _mm512_xor_si512(_mm512_xor_si512(hx[c & 1], hy[(c >> 1) & 1]), hz[(c >> 2) & 1]);
            *slot = _mm512_and_si512(v, mask);
        }
    } else {
        let s = lc.stride;
        let base = _mm512_add_epi32(
            _mm512_add_epi32(p0[0], _mm512_mullo_epi32(p0[1], _mm512_set1_epi32(s as i32))),
            _mm512_mullo_epi32(p0[2], _mm512_set1_epi32((s * s) as i32)),
        );
        let off = [0, 1, s, s + 1, s * s, s * s + 1, s * s + s, s * s + s + 1];
        for (c, slot) in idx.iter_mut().enumerate() {
            *slot = _mm512_add_epi32(base, _mm512_set1_epi32(off[c] as i32));
        }
    }
    let (x1, y1, z1) = (fr[0], fr[1], fr[2]);
    let (x0, y0, z0) = (_mm512_sub_ps(one, x1), _mm512_sub_ps(one, y1), _mm512_sub_ps(one, z1));
    let xy = [_mm512_mul_ps(x0, y0), _mm512_mul_ps(x1, y0), _mm512_mul_ps(x0, y1), _mm512_mul_ps(x1, y1)];
    for c in 0..8 {
        let wz = if c < 4 { z0 } else { z1 };
        // SAFETY: out.idx[c] and out.w[c] hold 16 lanes each.
        unsafe {
            _mm512_storeu_si512(out.idx[c].as_mut_ptr() as *mut _, idx[c]);
            _mm512_storeu_ps(out.w[c].as_mut_ptr(), _mm512_mul_ps(xy[c & 3], wz));
        }
    }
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
            unsafe { _mm_prefetch::<{ _MM_HINT_T0 }>(base.wrapping_add(i) as *const i8) };
        }
    }
}

/// The forward loop of `fwd_level` for f32.
///
/// # Safety
/// AVX-512F must be available; `tab` must be the level's table (`entries * F` values), `out` at least
/// `rows * F` long and `aw` (when given) at least `pts.len() * nl`.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn fwd<const F: usize>(
    lc: &LevelConsts<f32>,
    li: usize,
    nl: usize,
    tab: &[f32],
    pts: &[[f32; 3]],
    group: usize,
    aw: Option<&[f32]>,
    out: &mut [f32],
) {
    let npts = pts.len();
    let inv_g = 1.0 / group as f32;
    let nb = npts.div_ceil(L);
    let mut cur = EMPTY;
    let mut next = EMPTY;
    if nb > 0 {
        // SAFETY: AVX-512F (the caller).
        unsafe { cells(lc, &pts[..npts.min(L)], &mut cur) };
        prefetch(tab.as_ptr(), &cur, npts.min(L), F);
    }
    let mut acc = [0.0f32; F];
    for b in 0..nb {
        let q0 = b * L;
        let n = (npts - q0).min(L);
        if b + 1 < nb {
            let q1 = q0 + L;
            let n1 = (npts - q1).min(L);
            // SAFETY: as above.
            unsafe { cells(lc, &pts[q1..q1 + n1], &mut next) };
            prefetch(tab.as_ptr(), &next, n1, F);
        }
        for q in 0..n {
            let pi = q0 + q;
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
        }
        std::mem::swap(&mut cur, &mut next);
    }
}

/// The backward loop of `bwd_level` for f32, one part.
///
/// # Safety
/// AVX-512F must be available; `grad` must hold the level's `entries * F` values.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn bwd<const F: usize>(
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
    let npts = part.pts.len();
    let gl = &part.gout[li * rows * F..(li + 1) * rows * F];
    let nb = npts.div_ceil(L);
    let mut cur = EMPTY;
    let mut next = EMPTY;
    if nb > 0 {
        // SAFETY: AVX-512F (the caller).
        unsafe { cells(lc, &part.pts[..npts.min(L)], &mut cur) };
        prefetch(grad.as_ptr(), &cur, npts.min(L), F);
    }
    for b in 0..nb {
        let q0 = b * L;
        let n = (npts - q0).min(L);
        if b + 1 < nb {
            let q1 = q0 + L;
            let n1 = (npts - q1).min(L);
            // SAFETY: as above.
            unsafe { cells(lc, &part.pts[q1..q1 + n1], &mut next) };
            prefetch(grad.as_ptr(), &next, n1, F);
        }
        for q in 0..n {
            let pi = q0 + q;
            let r = pi / part.group;
            let go = &gl[r * F..r * F + F];
            if go.iter().all(|v| *v == 0.0) {
                continue;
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
        }
        std::mem::swap(&mut cur, &mut next);
    }
}
