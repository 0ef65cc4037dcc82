//! Small dense MLPs (ReLU between layers, linear output) on row-major batches, forward and backward, with
//! the matrix products done by matrixmultiply's register-blocked SIMD sgemm/dgemm.
//!
//! Parameters of one MLP are one flat slice: for every layer the weight `W` (in x out, row-major) followed by
//! the bias (out) when the MLP has biases.

use crate::real::Real;

/// The shape of one MLP.
#[derive(Clone, Debug, PartialEq)]
pub struct MlpLayout {
    /// Widths: input, hidden..., output.
    pub dims: Vec<usize>,
    /// Whether the layers have biases.
    pub bias: bool,
    w_off: Vec<usize>,
    b_off: Vec<usize>,
    /// Total parameter count.
    pub params: usize,
}

impl MlpLayout {
    /// An MLP with the given widths (at least input and output).
    pub fn new(dims: &[usize], bias: bool) -> Self {
        assert!(dims.len() >= 2);
        let mut off = 0;
        let mut w_off = vec![];
        let mut b_off = vec![];
        for w in dims.windows(2) {
            w_off.push(off);
            off += w[0] * w[1];
            b_off.push(off);
            if bias {
                off += w[1];
            }
        }
        Self { dims: dims.to_vec(), bias, w_off, b_off, params: off }
    }
    /// Number of layers.
    pub fn num_layers(&self) -> usize {
        self.dims.len() - 1
    }
    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.dims[0]
    }
    /// Output width.
    pub fn out_dim(&self) -> usize {
        *self.dims.last().unwrap_or(&0)
    }
    /// Initialises like JAX's he-uniform in the peer: `W ~ U(-sqrt(6 / in), sqrt(6 / in))`, biases 0.
    pub fn init<R: Real>(&self, params: &mut [R], rng: &mut impl rand::Rng) {
        for l in 0..self.num_layers() {
            let (i, o) = (self.dims[l], self.dims[l + 1]);
            let a = (6.0 / i as f64).sqrt();
            for v in &mut params[self.w_off[l]..self.w_off[l] + i * o] {
                *v = R::from_f64(rng.random_range(-a..a));
            }
            if self.bias {
                for v in &mut params[self.b_off[l]..self.b_off[l] + o] {
                    *v = R::ZERO;
                }
            }
        }
    }
    /// Offset of layer `l`'s weight `W` (in x out, row-major) in the parameters.
    pub fn weight_offset(&self, l: usize) -> usize {
        self.w_off[l]
    }
    /// Offset of layer `l`'s bias in the parameters (meaningful when the MLP has biases).
    pub fn bias_offset(&self, l: usize) -> usize {
        self.b_off[l]
    }
    /// Offset of layer `l`'s output block in the activation scratch for `rows` rows.
    pub fn act_offset(&self, rows: usize, l: usize) -> usize {
        self.dims[1..l + 1].iter().sum::<usize>() * rows
    }
    /// Size of the activation scratch for `rows` rows: sum over layers of rows x out width.
    pub fn act_len(&self, rows: usize) -> usize {
        self.dims[1..].iter().sum::<usize>() * rows
    }
    fn act_offsets(&self, rows: usize) -> Vec<usize> {
        let mut o = vec![0];
        for d in &self.dims[1..] {
            let last = *o.last().unwrap_or(&0);
            o.push(last + d * rows);
        }
        o
    }
}

/// Forward for `rows` rows of `x` (rows x in). `acts` receives every layer's output (hidden layers after the
/// ReLU), layer after layer; the last block (rows x out) is the raw network output. Returns its offset.
pub fn mlp_forward<R: Real>(mlp: &MlpLayout, params: &[R], x: &[R], rows: usize, acts: &mut [R]) -> usize {
    #[cfg(target_arch = "x86_64")]
    if crate::backend::cpu::sgemm::has_avx2_fma() {
        // SAFETY: AVX2 was detected at run time.
        return unsafe { mlp_forward_avx2(mlp, params, x, rows, acts) };
    }
    mlp_forward_impl(mlp, params, x, rows, acts)
}

/// [`mlp_forward_impl`] compiled for AVX2 (the ReLU passes on 8-lane vectors; the products run on their own
/// run-time-selected kernels either way). Same results bit for bit.
///
/// # Safety
/// AVX2 must be available.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn mlp_forward_avx2<R: Real>(mlp: &MlpLayout, params: &[R], x: &[R], rows: usize, acts: &mut [R]) -> usize {
    mlp_forward_impl(mlp, params, x, rows, acts)
}

#[inline(always)]
fn mlp_forward_impl<R: Real>(mlp: &MlpLayout, params: &[R], x: &[R], rows: usize, acts: &mut [R]) -> usize {
    assert_eq!(params.len(), mlp.params);
    let ao = mlp.act_offsets(rows);
    assert!(acts.len() >= ao[mlp.num_layers()]);
    for l in 0..mlp.num_layers() {
        let (i, o) = (mlp.dims[l], mlp.dims[l + 1]);
        let (prev, cur) = acts.split_at_mut(ao[l]);
        let input: &[R] = if l == 0 { &x[..rows * i] } else { &prev[ao[l - 1]..ao[l]] };
        let out = &mut cur[..rows * o];
        let w = &params[mlp.w_off[l]..mlp.w_off[l] + i * o];
        let beta = if mlp.bias {
            let b = &params[mlp.b_off[l]..mlp.b_off[l] + o];
            for r in 0..rows {
                out[r * o..(r + 1) * o].copy_from_slice(b);
            }
            R::ONE
        } else {
            R::ZERO
        };
        R::gemm(rows, i, o, R::ONE, input, i, 1, w, o, 1, beta, out, o, 1);
        if l + 1 < mlp.num_layers() {
            for v in out.iter_mut() {
                *v = v.max(R::ZERO);
            }
        }
    }
    ao[mlp.num_layers() - 1]
}

/// Backward. `gout` (rows x out) is d loss / d raw output; `acts` as left by [`mlp_forward`]; `scratch` needs
/// `2 * rows * max width`. Adds the parameter gradients into `grad` (same layout as the parameters) and, when
/// `gx` is given, writes d loss / d x for the first `gx_cols` input columns into `gx` (rows x gx_cols).
#[allow(clippy::too_many_arguments)]
pub fn mlp_backward<R: Real>(
    mlp: &MlpLayout,
    params: &[R],
    x: &[R],
    rows: usize,
    acts: &[R],
    gout: &[R],
    grad: &mut [R],
    gx: Option<(&mut [R], usize)>,
    scratch: &mut [R],
) {
    #[cfg(target_arch = "x86_64")]
    if crate::backend::cpu::sgemm::has_avx2_fma() {
        // SAFETY: AVX2 was detected at run time.
        return unsafe { mlp_backward_avx2(mlp, params, x, rows, acts, gout, grad, gx, scratch) };
    }
    mlp_backward_impl(mlp, params, x, rows, acts, gout, grad, gx, scratch)
}

/// [`mlp_backward_impl`] compiled for AVX2 (as [`mlp_forward_avx2`]).
///
/// # Safety
/// AVX2 must be available.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn mlp_backward_avx2<R: Real>(
    mlp: &MlpLayout,
    params: &[R],
    x: &[R],
    rows: usize,
    acts: &[R],
    gout: &[R],
    grad: &mut [R],
    gx: Option<(&mut [R], usize)>,
    scratch: &mut [R],
) {
    mlp_backward_impl(mlp, params, x, rows, acts, gout, grad, gx, scratch)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn mlp_backward_impl<R: Real>(
    mlp: &MlpLayout,
    params: &[R],
    x: &[R],
    rows: usize,
    acts: &[R],
    gout: &[R],
    grad: &mut [R],
    gx: Option<(&mut [R], usize)>,
    scratch: &mut [R],
) {
    let ao = mlp.act_offsets(rows);
    let maxw = *mlp.dims.iter().max().unwrap_or(&1);
    assert!(scratch.len() >= 2 * rows * maxw);
    let (ga, gb) = scratch.split_at_mut(rows * maxw);
    let nl = mlp.num_layers();
    // current gradient wrt layer l's output lives in `cur`
    let od = mlp.out_dim();
    ga[..rows * od].copy_from_slice(&gout[..rows * od]);
    let mut cur_is_a = true;
    let mut gx = gx;
    for l in (0..nl).rev() {
        let (i, o) = (mlp.dims[l], mlp.dims[l + 1]);
        let (cur, next): (&mut [R], &mut [R]) = if cur_is_a { (&mut *ga, &mut *gb) } else { (&mut *gb, &mut *ga) };
        let g = &cur[..rows * o];
        let input: &[R] = if l == 0 { &x[..rows * i] } else { &acts[ao[l - 1]..ao[l]] };
        // dW += input^T g
        R::gemm(i, rows, o, R::ONE, input, 1, i, g, o, 1, R::ONE, &mut grad[mlp.w_off[l]..mlp.w_off[l] + i * o], o, 1);
        if mlp.bias {
            let gbias = &mut grad[mlp.b_off[l]..mlp.b_off[l] + o];
            for r in 0..rows {
                for (b, v) in gbias.iter_mut().zip(&g[r * o..(r + 1) * o]) {
                    *b += *v;
                }
            }
        }
        let w = &params[mlp.w_off[l]..mlp.w_off[l] + i * o];
        if l > 0 {
            let gin = &mut next[..rows * i];
            R::gemm(rows, o, i, R::ONE, g, o, 1, w, 1, o, R::ZERO, gin, i, 1);
            // ReLU mask of the input (the previous layer's post-activation output)
            for (gv, av) in gin.iter_mut().zip(input) {
                // a select, not a branch, so it vectorises
                *gv = if *av > R::ZERO { *gv } else { R::ZERO };
            }
            cur_is_a = !cur_is_a;
        } else if let Some((gxs, cols)) = gx.take() {
            assert!(cols <= i && gxs.len() >= rows * cols);
            R::gemm(rows, o, cols, R::ONE, g, o, 1, w, 1, o, R::ZERO, &mut gxs[..rows * cols], cols, 1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn fd_gradients() {
        for bias in [false, true] {
            let mlp = MlpLayout::new(&[5, 7, 6, 3], bias);
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            let mut p = vec![0.0f64; mlp.params];
            mlp.init(&mut p, &mut rng);
            for v in p.iter_mut() {
                *v += rng.random_range(-0.1..0.1);
            }
            let rows = 9;
            let x: Vec<f64> = (0..rows * 5).map(|_| rng.random_range(-1.0..1.0)).collect();
            let gvec: Vec<f64> = (0..rows * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
            let f = |p: &[f64], x: &[f64]| {
                let mut acts = vec![0.0; mlp.act_len(rows)];
                let o = mlp_forward(&mlp, p, x, rows, &mut acts);
                acts[o..o + rows * 3].iter().zip(&gvec).map(|(a, b)| a * b).sum::<f64>()
            };
            let mut acts = vec![0.0; mlp.act_len(rows)];
            mlp_forward(&mlp, &p, &x, rows, &mut acts);
            let mut grad = vec![0.0; mlp.params];
            let mut gx = vec![0.0; rows * 4];
            let mut scratch = vec![0.0; 2 * rows * 7];
            mlp_backward(&mlp, &p, &x, rows, &acts, &gvec, &mut grad, Some((&mut gx, 4)), &mut scratch);
            let h = 1e-6;
            for i in 0..mlp.params {
                let mut pp = p.clone();
                pp[i] += h;
                let mut pm = p.clone();
                pm[i] -= h;
                let fd = (f(&pp, &x) - f(&pm, &x)) / (2.0 * h);
                assert!((fd - grad[i]).abs() < 1e-6, "param {i}: fd {fd} an {}", grad[i]);
            }
            for r in 0..rows {
                for c in 0..4 {
                    let mut xp = x.clone();
                    xp[r * 5 + c] += h;
                    let mut xm = x.clone();
                    xm[r * 5 + c] -= h;
                    let fd = (f(&p, &xp) - f(&p, &xm)) / (2.0 * h);
                    assert!((fd - gx[r * 4 + c]).abs() < 1e-6, "x {r},{c}: fd {fd} an {}", gx[r * 4 + c]);
                }
            }
        }
    }
}
