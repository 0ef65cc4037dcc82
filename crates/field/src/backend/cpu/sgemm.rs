//! Register-blocked f32 matrix products for the MLPs' shapes (thin: k and n are 3..64, m is a chunk of
//! samples), with AVX2 + FMA micro-kernels selected at run time. Three forms cover the MLP forward and backward:
//!
//! - `C = A B` or `C += A B` with A strided (scalar broadcasts), B row-major (vector loads), C row-major:
//!   the forward `X W` and the weight gradient `X^T G` (A = X read transposed);
//! - `C = G W^T`: W is transposed into a small row-major copy first, then as above;
//! - n < 8 (the colour head's 3 outputs): dot products along k per row, or for the weight gradient the
//!   transposed product `(X^T G)^T = G^T X` computed with n = 64 lanes and added transposed.
//!
//! [`sgemm`] returns `false` when the shape or strides are not one of these or the CPU lacks AVX2 / FMA; the
//! caller then uses the general matrixmultiply path (same result up to rounding).

/// `c[i * rsc + j] = beta * c + sum_p a[i * rsa + p * csa] * b[p * rsb + j * csb]` for `beta` 0 or 1 and
/// `csc == 1`. Returns whether it was computed here (see the module docs).
#[allow(clippy::too_many_arguments)]
pub fn sgemm(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    rsa: usize,
    csa: usize,
    b: &[f32],
    rsb: usize,
    csb: usize,
    beta: f32,
    c: &mut [f32],
    rsc: usize,
    csc: usize,
) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        if csc != 1 || !(beta == 0.0 || beta == 1.0) || m == 0 || n == 0 || !has_avx2_fma() {
            return false;
        }
        let acc = beta == 1.0;
        let extent = |rows: usize, cols: usize, rs: usize, cs: usize, len: usize| {
            rows == 0 || cols == 0 || (rows - 1) * rs + (cols - 1) * cs < len
        };
        assert!(extent(m, k, rsa, csa, a.len()), "sgemm: A exceeds its slice");
        assert!(extent(k, n, rsb, csb, b.len()), "sgemm: B exceeds its slice");
        assert!(extent(m, n, rsc, 1, c.len()), "sgemm: C exceeds its slice");
        if k == 0 {
            if !acc {
                for i in 0..m {
                    c[i * rsc..i * rsc + n].iter_mut().for_each(|v| *v = 0.0);
                }
            }
            return true;
        }
        if n < 8 && csb == 1 && rsa == 1 && m >= 16 {
            // C^T (n x m) = B^T A^T: A^T is row-major with row stride csa; B^T(j, p) = b[p * rsb + j]
            let mut t = vec![0.0f32; n * m];
            // SAFETY: AVX2 and FMA were detected; the extents of A^T (k x m, strides csa, 1), B^T (n x k,
            // strides 1, rsb) and T (n x m) are those of A, B checked above and of the new buffer.
            unsafe { blocked(n, k, m, b.as_ptr(), 1, rsb, a.as_ptr(), csa, false, t.as_mut_ptr(), m) };
            for i in 0..m {
                for j in 0..n {
                    let v = t[j * m + i];
                    let cij = &mut c[i * rsc + j];
                    *cij = if acc { *cij + v } else { v };
                }
            }
            return true;
        }
        if n < 8 && csa == 1 {
            // rows of A dotted with the columns of B (B^T copied row-major)
            let mut bt = vec![0.0f32; n * k];
            for p in 0..k {
                for j in 0..n {
                    bt[j * k + p] = b[p * rsb + j * csb];
                }
            }
            // SAFETY: AVX2 and FMA were detected; A (m x k, strides rsa, 1) and C were checked above, bt is
            // n x k row-major.
            unsafe { avx2::dots(m, k, n, a.as_ptr(), rsa, bt.as_ptr(), acc, c.as_mut_ptr(), rsc) };
            return true;
        }
        if csb == 1 {
            // SAFETY: AVX2 and FMA were detected; every access lies in the extents checked above.
            unsafe { blocked(m, k, n, a.as_ptr(), rsa, csa, b.as_ptr(), rsb, acc, c.as_mut_ptr(), rsc) };
            return true;
        }
        if rsb == 1 && k <= 256 && n <= 256 {
            // B is a transposed small matrix (W^T): copy it row-major first
            let mut bt = vec![0.0f32; k * n];
            for p in 0..k {
                for j in 0..n {
                    bt[p * n + j] = b[p + j * csb];
                }
            }
            // SAFETY: AVX2 and FMA were detected; A and C were checked above, bt is k x n row-major.
            unsafe { blocked(m, k, n, a.as_ptr(), rsa, csa, bt.as_ptr(), n, acc, c.as_mut_ptr(), rsc) };
            return true;
        }
        false
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (m, k, n, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc);
        false
    }
}

/// Whether AVX-512F (with AVX2 / FMA) is available and not disabled with `NEVSTEREO_NO_AVX512`.
#[cfg(target_arch = "x86_64")]
pub(crate) fn has_avx512() -> bool {
    use std::sync::OnceLock;
    static HAS: OnceLock<bool> = OnceLock::new();
    *HAS.get_or_init(|| {
        std::env::var_os("NEVSTEREO_NO_AVX512").is_none() && has_avx2_fma() && is_x86_feature_detected!("avx512f")
    })
}

/// The blocked product `C (+)= A B` (B row-major) on the widest available kernel.
///
/// # Safety
/// AVX2 and FMA must be available, and the contract of [`avx2::kernel`] must hold.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
unsafe fn blocked(
    m: usize,
    k: usize,
    n: usize,
    a: *const f32,
    rsa: usize,
    csa: usize,
    b: *const f32,
    rsb: usize,
    acc: bool,
    c: *mut f32,
    rsc: usize,
) {
    // SAFETY: the caller guarantees the extents; the AVX-512 kernels are only entered when avx512f was detected.
    unsafe {
        if has_avx512() {
            if n > 32 {
                avx512::kernel::<4, 6>(m, k, n, a, rsa, csa, b, rsb, acc, c, rsc)
            } else if n > 16 {
                avx512::kernel::<2, 12>(m, k, n, a, rsa, csa, b, rsb, acc, c, rsc)
            } else {
                avx512::kernel::<1, 12>(m, k, n, a, rsa, csa, b, rsb, acc, c, rsc)
            }
        } else {
            avx2::kernel(m, k, n, a, rsa, csa, b, rsb, acc, c, rsc)
        }
    }
}

/// Whether AVX2 and FMA (and so BMI1/2, which every AVX2 CPU has) are available and not disabled with
/// `NEVSTEREO_NO_SIMD`.
#[cfg(target_arch = "x86_64")]
pub(crate) fn has_avx2_fma() -> bool {
    use std::sync::OnceLock;
    static HAS: OnceLock<bool> = OnceLock::new();
    *HAS.get_or_init(|| {
        std::env::var_os("NEVSTEREO_NO_SIMD").is_none()
            && is_x86_feature_detected!("avx2")
            && is_x86_feature_detected!("fma")
            && is_x86_feature_detected!("bmi1")
            && is_x86_feature_detected!("bmi2")
            && is_x86_feature_detected!("lzcnt")
            && is_x86_feature_detected!("popcnt")
    })
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    const MR: usize = 6;
    const NR: usize = 16;

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    fn lane_mask(valid: usize) -> (__m256i, __m256i) {
        let lanes = |base: i32| {
            let v = valid as i32 - base;
            _mm256_setr_epi32(
                -((v > 0) as i32),
                -((v > 1) as i32),
                -((v > 2) as i32),
                -((v > 3) as i32),
                -((v > 4) as i32),
                -((v > 5) as i32),
                -((v > 6) as i32),
                -((v > 7) as i32),
            )
        };
        (lanes(0), lanes(8))
    }

    /// `C (m x n, row stride rsc) (+)= A B`, A(i, p) at `a + i * rsa + p * csa`, B(p, j) at `b + p * rsb + j`.
    ///
    /// # Safety
    /// AVX2 and FMA must be available and every element named above (i < m, p < k, j < n) must be inside
    /// its allocation; C must not overlap A or B.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn kernel(
        m: usize,
        k: usize,
        n: usize,
        a: *const f32,
        rsa: usize,
        csa: usize,
        b: *const f32,
        rsb: usize,
        acc: bool,
        c: *mut f32,
        rsc: usize,
    ) {
        let mut i0 = 0;
        while i0 < m {
            let mr = (m - i0).min(MR);
            // rows past the end repeat the last valid row (read, never stored)
            let mut ap = [a; MR];
            for (r, p) in ap.iter_mut().enumerate() {
                // SAFETY: i0 + min(r, mr - 1) < m, inside A.
                *p = unsafe { a.add((i0 + r.min(mr - 1)) * rsa) };
            }
            let mut j0 = 0;
            while j0 < n {
                let nr = (n - j0).min(NR);
                let (m0, m1) = lane_mask(nr);
                let mut cr = [[_mm256_setzero_ps(); 2]; MR];
                // SAFETY (whole loop): p < k and the masked lanes j0 + l < n are inside B; ap[r] + p * csa is
                // inside A as above.
                unsafe {
                    let bp = b.add(j0);
                    if nr == NR {
                        for p in 0..k {
                            let b0 = _mm256_loadu_ps(bp.add(p * rsb));
                            let b1 = _mm256_loadu_ps(bp.add(p * rsb + 8));
                            for r in 0..MR {
                                let av = _mm256_broadcast_ss(&*ap[r].add(p * csa));
                                cr[r][0] = _mm256_fmadd_ps(av, b0, cr[r][0]);
                                cr[r][1] = _mm256_fmadd_ps(av, b1, cr[r][1]);
                            }
                        }
                    } else {
                        for p in 0..k {
                            let b0 = _mm256_maskload_ps(bp.add(p * rsb), m0);
                            let b1 = _mm256_maskload_ps(bp.add(p * rsb + 8), m1);
                            for r in 0..MR {
                                let av = _mm256_broadcast_ss(&*ap[r].add(p * csa));
                                cr[r][0] = _mm256_fmadd_ps(av, b0, cr[r][0]);
                                cr[r][1] = _mm256_fmadd_ps(av, b1, cr[r][1]);
                            }
                        }
                    }
                    for (r, row) in cr.iter().enumerate().take(mr) {
                        let cp = c.add((i0 + r) * rsc + j0);
                        let (mut v0, mut v1) = (row[0], row[1]);
                        if nr == NR {
                            if acc {
                                v0 = _mm256_add_ps(v0, _mm256_loadu_ps(cp));
                                v1 = _mm256_add_ps(v1, _mm256_loadu_ps(cp.add(8)));
                            }
                            _mm256_storeu_ps(cp, v0);
                            _mm256_storeu_ps(cp.add(8), v1);
                        } else {
                            if acc {
                                v0 = _mm256_add_ps(v0, _mm256_maskload_ps(cp, m0));
                                v1 = _mm256_add_ps(v1, _mm256_maskload_ps(cp.add(8), m1));
                            }
                            _mm256_maskstore_ps(cp, m0, v0);
                            _mm256_maskstore_ps(cp.add(8), m1, v1);
                        }
                    }
                }
                j0 += NR;
            }
            i0 += MR;
        }
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    fn hsum(v: __m256) -> f32 {
        let lo = _mm256_castps256_ps128(v);
        let hi = _mm256_extractf128_ps::<1>(v);
        let s = _mm_add_ps(lo, hi);
        let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
        let s = _mm_add_ss(s, _mm_shuffle_ps::<0b01>(s, s));
        _mm_cvtss_f32(s)
    }

    /// `C (m x n) (+)= A Bt^T` for n < 8: A(i, p) at `a + i * rsa + p` (rows contiguous), Bt(j, p) at
    /// `bt + j * k + p`.
    ///
    /// # Safety
    /// AVX2 and FMA must be available; A's rows (m x k), Bt (n x k) and C (m x n, row stride rsc) must be inside
    /// their allocations; n < 8.
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn dots(
        m: usize,
        k: usize,
        n: usize,
        a: *const f32,
        rsa: usize,
        bt: *const f32,
        acc: bool,
        c: *mut f32,
        rsc: usize,
    ) {
        let k8 = k / 8 * 8;
        for i in 0..m {
            // SAFETY: row i < m of A, rows j < n of Bt, element (i, j) of C, all in bounds by the contract.
            unsafe {
                let ar = a.add(i * rsa);
                let mut s = [_mm256_setzero_ps(); 8];
                let mut p = 0;
                while p < k8 {
                    let av = _mm256_loadu_ps(ar.add(p));
                    for (j, sj) in s.iter_mut().enumerate().take(n) {
                        *sj = _mm256_fmadd_ps(av, _mm256_loadu_ps(bt.add(j * k + p)), *sj);
                    }
                    p += 8;
                }
                for j in 0..n {
                    let mut t = hsum(s[j]);
                    for q in k8..k {
                        t += *ar.add(q) * *bt.add(j * k + q);
                    }
                    let cp = c.add(i * rsc + j);
                    *cp = if acc { *cp + t } else { t };
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    /// `C (m x n, row stride rsc) (+)= A B` with MR rows x NV 16-lane vectors per block.
    ///
    /// # Safety
    /// AVX-512F must be available and every element (i < m, p < k, j < n) of A(i, p) at `a + i * rsa + p * csa`,
    /// B(p, j) at `b + p * rsb + j` and C(i, j) at `c + i * rsc + j` must be inside its allocation; C must not
    /// overlap A or B.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn kernel<const NV: usize, const MR: usize>(
        m: usize,
        k: usize,
        n: usize,
        a: *const f32,
        rsa: usize,
        csa: usize,
        b: *const f32,
        rsb: usize,
        acc: bool,
        c: *mut f32,
        rsc: usize,
    ) {
        let nr_full = 16 * NV;
        let mut i0 = 0;
        while i0 < m {
            let mr = (m - i0).min(MR);
            let mut ap = [a; MR];
            for (r, p) in ap.iter_mut().enumerate() {
                // SAFETY: i0 + min(r, mr - 1) < m, inside A (rows past the end repeat the last one, never stored).
                *p = unsafe { a.add((i0 + r.min(mr - 1)) * rsa) };
            }
            let mut j0 = 0;
            while j0 < n {
                let nr = (n - j0).min(nr_full);
                let mut mk = [0u16; NV];
                for (v, mv) in mk.iter_mut().enumerate() {
                    let valid = nr.saturating_sub(16 * v).min(16);
                    *mv = ((1u32 << valid) - 1) as u16;
                }
                let mut cr = [[_mm512_setzero_ps(); NV]; MR];
                // SAFETY (whole block): p < k and the unmasked lanes j0 + l < n are inside B; ap[r] + p * csa is
                // inside A; C rows i0 + r < m with unmasked lanes j < n are inside C.
                unsafe {
                    let bp = b.add(j0);
                    if nr == nr_full {
                        for p in 0..k {
                            let mut bv = [_mm512_setzero_ps(); NV];
                            for (v, x) in bv.iter_mut().enumerate() {
                                *x = _mm512_loadu_ps(bp.add(p * rsb + 16 * v));
                            }
                            for r in 0..MR {
                                let av = _mm512_set1_ps(*ap[r].add(p * csa));
                                for v in 0..NV {
                                    cr[r][v] = _mm512_fmadd_ps(av, bv[v], cr[r][v]);
                                }
                            }
                        }
                    } else {
                        for p in 0..k {
                            let mut bv = [_mm512_setzero_ps(); NV];
                            for (v, x) in bv.iter_mut().enumerate() {
                                *x = _mm512_maskz_loadu_ps(mk[v], bp.add(p * rsb + 16 * v));
                            }
                            for r in 0..MR {
                                let av = _mm512_set1_ps(*ap[r].add(p * csa));
                                for v in 0..NV {
                                    cr[r][v] = _mm512_fmadd_ps(av, bv[v], cr[r][v]);
                                }
                            }
                        }
                    }
                    for (r, row) in cr.iter().enumerate().take(mr) {
                        let cp = c.add((i0 + r) * rsc + j0);
                        for v in 0..NV {
                            let mut x = row[v];
                            if acc {
                                x = _mm512_add_ps(x, _mm512_maskz_loadu_ps(mk[v], cp.add(16 * v)));
                            }
                            _mm512_mask_storeu_ps(cp.add(16 * v), mk[v], x);
                        }
                    }
                }
                j0 += nr_full;
            }
            i0 += MR;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Every form against a plain f64 triple loop, on the MLP shapes and odd edges.
    #[test]
    fn matches_reference_products() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut computed = 0;
        for &(m, k, n) in
            &[(37, 32, 64), (2048, 64, 64), (13, 64, 3), (64, 300, 3), (31, 29, 15), (7, 5, 17), (64, 2048, 16)]
        {
            // forms: (transpose A, transpose B)
            for &(ta, tb) in &[(false, false), (true, false), (false, true)] {
                for &beta in &[0.0f32, 1.0] {
                    let a: Vec<f32> = (0..m * k).map(|_| rng.random_range(-1.0..1.0)).collect();
                    let b: Vec<f32> = (0..k * n).map(|_| rng.random_range(-1.0..1.0)).collect();
                    let c0: Vec<f32> = (0..m * n).map(|_| rng.random_range(-1.0..1.0)).collect();
                    let (rsa, csa) = if ta { (1, m) } else { (k, 1) };
                    let (rsb, csb) = if tb { (1, k) } else { (n, 1) };
                    let mut c = c0.clone();
                    if !sgemm(m, k, n, &a, rsa, csa, &b, rsb, csb, beta, &mut c, n, 1) {
                        continue;
                    }
                    computed += 1;
                    let mut worst = 0.0f64;
                    for i in 0..m {
                        for j in 0..n {
                            let mut s = beta as f64 * c0[i * n + j] as f64;
                            for p in 0..k {
                                s += a[i * rsa + p * csa] as f64 * b[p * rsb + j * csb] as f64;
                            }
                            worst = worst.max((s - c[i * n + j] as f64).abs() / (1.0 + (k as f64).sqrt()));
                        }
                    }
                    assert!(worst < 1e-5, "m {m} k {k} n {n} ta {ta} tb {tb} beta {beta}: error {worst}");
                }
            }
        }
        #[cfg(target_arch = "x86_64")]
        if has_avx2_fma() {
            assert!(computed >= 30, "only {computed} forms computed by the SIMD path");
        }
    }

    /// The AVX2 and every AVX-512 blocking directly (the dispatcher picks only one of them on a given CPU).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn every_kernel_matches_reference() {
        if !has_avx2_fma() {
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let avx512 = is_x86_feature_detected!("avx512f");
        for &(m, k, n) in &[(37, 32, 64), (13, 64, 16), (25, 17, 40), (7, 300, 3)] {
            let a: Vec<f32> = (0..m * k).map(|_| rng.random_range(-1.0..1.0)).collect();
            let b: Vec<f32> = (0..k * n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let c0: Vec<f32> = (0..m * n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let want: Vec<f64> = (0..m * n)
                .map(|e| {
                    let (i, j) = (e / n, e % n);
                    c0[e] as f64 + (0..k).map(|p| a[i * k + p] as f64 * b[p * n + j] as f64).sum::<f64>()
                })
                .collect();
            for kind in 0..4 {
                if kind > 0 && !avx512 {
                    continue;
                }
                let mut c = c0.clone();
                let (ap, bp, cp) = (a.as_ptr(), b.as_ptr(), c.as_mut_ptr());
                // SAFETY: the features were detected above; A is m x k, B k x n, C m x n, all row-major.
                unsafe {
                    match kind {
                        0 => avx2::kernel(m, k, n, ap, k, 1, bp, n, true, cp, n),
                        1 => avx512::kernel::<1, 12>(m, k, n, ap, k, 1, bp, n, true, cp, n),
                        2 => avx512::kernel::<2, 12>(m, k, n, ap, k, 1, bp, n, true, cp, n),
                        _ => avx512::kernel::<4, 6>(m, k, n, ap, k, 1, bp, n, true, cp, n),
                    }
                }
                let worst = c.iter().zip(&want).map(|(x, y)| (*x as f64 - y).abs()).fold(0.0, f64::max);
                assert!(worst < 1e-4, "kernel {kind}, m {m} k {k} n {n}: error {worst}");
            }
        }
    }
}
