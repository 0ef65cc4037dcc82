//! AVX-512 cells of the f32 level loops: 16 points at a time in 16-lane vectors.

use super::LevelConsts;
use super::vector::{CellKernel, Cells, lanes, level_loops};
use std::arch::x86_64::*;

/// The cells of `pts` (1..=16 points; missing lanes repeat the last point and are never used), as
/// `cell_c` and `corner_weights` compute them.
///
/// # Safety
/// AVX-512F must be available.
#[target_feature(enable = "avx512f")]
unsafe fn cells512(lc: &LevelConsts<f32>, pts: &[[f32; 3]], out: &mut Cells) {
    let xs = lanes(pts);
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

/// The AVX-512 cell kernel.
pub(super) struct Avx512;

impl CellKernel for Avx512 {
    #[inline]
    unsafe fn cells(lc: &LevelConsts<f32>, pts: &[[f32; 3]], out: &mut Cells) {
        // SAFETY: the trait's contract (AVX-512F available).
        unsafe { cells512(lc, pts, out) }
    }
}

level_loops!(Avx512, "avx512f");
