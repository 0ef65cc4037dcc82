//! The scalar type of the kernels: `f32` in the hot loops, `f64` for the finite-difference gradient tests.

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// A floating-point scalar the CPU kernels are generic over (`f32` and `f64`).
pub trait Real:
    Copy
    + Send
    + Sync
    + Default
    + PartialOrd
    + Debug
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// Conversion from f64 (rounding for f32).
    fn from_f64(v: f64) -> Self;
    /// Conversion to f64.
    fn to_f64(self) -> f64;
    /// e^x.
    fn exp(self) -> Self;
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Largest integer <= x.
    fn floor(self) -> Self;
    /// Truncation toward zero to `u32` (saturating; equals `floor` for x >= 0). A single conversion
    /// instruction, unlike `floor`, which is a libm call on the baseline x86-64 target.
    fn trunc_u32(self) -> u32;
    /// Conversion from `u32`.
    fn from_u32(v: u32) -> Self;
    /// |x|.
    fn abs(self) -> Self;
    /// Sine.
    fn sin(self) -> Self;
    /// Cosine.
    fn cos(self) -> Self;
    /// x^p.
    fn powf(self, p: Self) -> Self;
    /// Cube root.
    fn cbrt(self) -> Self;
    /// The error function.
    fn erf(self) -> Self;
    /// Maximum (the other operand when one is NaN).
    fn max(self, o: Self) -> Self;
    /// Minimum.
    fn min(self, o: Self) -> Self;
    /// Whether the value is finite.
    fn is_finite(self) -> bool;
    /// `C = alpha * A B + beta * C` for row/column-strided matrices (matrixmultiply's sgemm/dgemm).
    /// A is m x k, B is k x n, C is m x n; strides are in elements.
    #[allow(clippy::too_many_arguments)]
    fn gemm(
        m: usize,
        k: usize,
        n: usize,
        alpha: Self,
        a: &[Self],
        rsa: usize,
        csa: usize,
        b: &[Self],
        rsb: usize,
        csb: usize,
        beta: Self,
        c: &mut [Self],
        rsc: usize,
        csc: usize,
    );
}

/// Checks that the largest index of a strided m x n matrix lies inside a slice of length `len`.
fn check_extent(rows: usize, cols: usize, rs: usize, cs: usize, len: usize, what: &str) {
    if rows == 0 || cols == 0 {
        return;
    }
    let last = (rows - 1) * rs + (cols - 1) * cs;
    assert!(last < len, "gemm: matrix {what} ({rows}x{cols}, strides {rs},{cs}) exceeds its slice of {len}");
}

macro_rules! impl_real {
    ($t:ty, $gemm:ident, $erf:path, $fast:path) => {
        impl Real for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            #[inline(always)]
            fn from_f64(v: f64) -> Self {
                v as $t
            }
            #[inline(always)]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline(always)]
            fn exp(self) -> Self {
                <$t>::exp(self)
            }
            #[inline(always)]
            fn ln(self) -> Self {
                <$t>::ln(self)
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline(always)]
            fn floor(self) -> Self {
                <$t>::floor(self)
            }
            #[inline(always)]
            fn trunc_u32(self) -> u32 {
                self as u32
            }
            #[inline(always)]
            fn from_u32(v: u32) -> Self {
                v as $t
            }
            #[inline(always)]
            fn abs(self) -> Self {
                <$t>::abs(self)
            }
            #[inline(always)]
            fn sin(self) -> Self {
                <$t>::sin(self)
            }
            #[inline(always)]
            fn cos(self) -> Self {
                <$t>::cos(self)
            }
            #[inline(always)]
            fn powf(self, p: Self) -> Self {
                <$t>::powf(self, p)
            }
            #[inline(always)]
            fn cbrt(self) -> Self {
                <$t>::cbrt(self)
            }
            #[inline(always)]
            fn erf(self) -> Self {
                $erf(self)
            }
            #[inline(always)]
            fn max(self, o: Self) -> Self {
                <$t>::max(self, o)
            }
            #[inline(always)]
            fn min(self, o: Self) -> Self {
                <$t>::min(self, o)
            }
            #[inline(always)]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
            fn gemm(
                m: usize,
                k: usize,
                n: usize,
                alpha: Self,
                a: &[Self],
                rsa: usize,
                csa: usize,
                b: &[Self],
                rsb: usize,
                csb: usize,
                beta: Self,
                c: &mut [Self],
                rsc: usize,
                csc: usize,
            ) {
                check_extent(m, k, rsa, csa, a.len(), "A");
                check_extent(k, n, rsb, csb, b.len(), "B");
                check_extent(m, n, rsc, csc, c.len(), "C");
                if m == 0 || n == 0 {
                    return;
                }
                if alpha == Self::ONE && $fast(m, k, n, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc) {
                    return;
                }
                // SAFETY: the three extent checks above guarantee that every element matrixmultiply reads
                // (A, B) or writes (C) lies inside the given slices; C is borrowed mutably and so cannot alias
                // A or B. Strides fit in isize because they index inside existing slices.
                unsafe {
                    matrixmultiply::$gemm(
                        m,
                        k,
                        n,
                        alpha,
                        a.as_ptr(),
                        rsa as isize,
                        csa as isize,
                        b.as_ptr(),
                        rsb as isize,
                        csb as isize,
                        beta,
                        c.as_mut_ptr(),
                        rsc as isize,
                        csc as isize,
                    );
                }
            }
        }
    };
}

impl_real!(f32, sgemm, libm::erff, crate::backend::cpu::sgemm::sgemm);
impl_real!(f64, dgemm, libm::erf, no_fast_gemm);

/// f64 (the finite-difference tests) always uses matrixmultiply.
#[allow(clippy::too_many_arguments)]
fn no_fast_gemm(
    _m: usize,
    _k: usize,
    _n: usize,
    _a: &[f64],
    _rsa: usize,
    _csa: usize,
    _b: &[f64],
    _rsb: usize,
    _csb: usize,
    _beta: f64,
    _c: &mut [f64],
    _rsc: usize,
    _csc: usize,
) -> bool {
    false
}
