//! AVX2 cells of the f32 level loops: 16 points at a time as two halves of 8 lanes.
//!
//! AVX2 has no unsigned conversions; the signed ones give the same values here, as `x = clamp(u, 0, 1) * N` lies
//! in `[0, N]` with `N` far below `2^31`.

use super::LevelConsts;
use super::vector::{CellKernel, Cells, L, lanes, level_loops};
use std::arch::x86_64::*;

/// The cells of `pts` (1..=16 points; missing lanes repeat the last point and are never used), as
/// `cell_c` and `corner_weights` compute them.
///
/// # Safety
/// AVX2 must be available.
#[target_feature(enable = "avx2")]
unsafe fn cells256(lc: &LevelConsts<f32>, pts: &[[f32; 3]], out: &mut Cells) {
    let xs = lanes(pts);
    let zero = _mm256_setzero_ps();
    let one = _mm256_set1_ps(1.0);
    let resf = _mm256_set1_ps(lc.resf);
    let resm1 = _mm256_set1_epi32(lc.res as i32 - 1);
    for h in (0..L).step_by(8) {
        let mut p0 = [_mm256_setzero_si256(); 3];
        let mut fr = [zero; 3];
        for a in 0..3 {
            // SAFETY: xs[a] holds 16 floats and h + 8 <= 16.
            let u = unsafe { _mm256_loadu_ps(xs[a].as_ptr().add(h)) };
            // max(u, 0) returns its second operand, 0, for NaN like f32::max; then min(., 1)
            let x = _mm256_mul_ps(_mm256_min_ps(_mm256_max_ps(u, zero), one), resf);
            let i = _mm256_cvttps_epi32(x);
            let w = _mm256_sub_ps(x, _mm256_cvtepi32_ps(i));
            // i >= N (x == N exactly): the last cell with weight 1, as `cell_c`
            let over = _mm256_cmpgt_epi32(i, resm1);
            p0[a] = _mm256_blendv_epi8(i, resm1, over);
            fr[a] = _mm256_blendv_ps(w, one, _mm256_castsi256_ps(over));
        }
        let mut idx = [_mm256_setzero_si256(); 8];
        if lc.hashed {
            let pr = lc.primes;
            let hash = |a: usize| {
                let p = _mm256_set1_epi32(pr[a] as i32);
                let v0 = _mm256_mullo_epi32(p0[a], p);
                [v0, _mm256_add_epi32(v0, p)]
            };
            let (hx, hy, hz) = (hash(0), hash(1), hash(2));
            let mask = _mm256_set1_epi32(lc.mask as i32);
            for (c, slot) in idx.iter_mut().enumerate() {
                let v = _mm256_xor_si256(_mm256_xor_si256(hx[c & 1], hy[(c >> 1) & 1]), hz[(c >> 2) & 1]);
                *slot = _mm256_and_si256(v, mask);
            }
        } else {
            let s = lc.stride;
            let base = _mm256_add_epi32(
                _mm256_add_epi32(p0[0], _mm256_mullo_epi32(p0[1], _mm256_set1_epi32(s as i32))),
                _mm256_mullo_epi32(p0[2], _mm256_set1_epi32((s * s) as i32)),
            );
            let off = [0, 1, s, s + 1, s * s, s * s + 1, s * s + s, s * s + s + 1];
            for (c, slot) in idx.iter_mut().enumerate() {
                *slot = _mm256_add_epi32(base, _mm256_set1_epi32(off[c] as i32));
            }
        }
        let (x1, y1, z1) = (fr[0], fr[1], fr[2]);
        let (x0, y0, z0) = (_mm256_sub_ps(one, x1), _mm256_sub_ps(one, y1), _mm256_sub_ps(one, z1));
        let xy = [_mm256_mul_ps(x0, y0), _mm256_mul_ps(x1, y0), _mm256_mul_ps(x0, y1), _mm256_mul_ps(x1, y1)];
        for c in 0..8 {
            let wz = if c < 4 { z0 } else { z1 };
            // SAFETY: out.idx[c] and out.w[c] hold 16 lanes each and h + 8 <= 16.
            unsafe {
                _mm256_storeu_si256(out.idx[c].as_mut_ptr().add(h) as *mut __m256i, idx[c]);
                _mm256_storeu_ps(out.w[c].as_mut_ptr().add(h), _mm256_mul_ps(xy[c & 3], wz));
            }
        }
    }
}

/// The AVX2 cell kernel.
pub(super) struct Avx2;

impl CellKernel for Avx2 {
    #[inline]
    unsafe fn cells(lc: &LevelConsts<f32>, pts: &[[f32; 3]], out: &mut Cells) {
        // SAFETY: the trait's contract (AVX2 available).
        unsafe { cells256(lc, pts, out) }
    }
}

level_loops!(Avx2, "avx2,fma,bmi1,bmi2,lzcnt,popcnt");
