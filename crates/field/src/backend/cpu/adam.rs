//! Adam, fused with the grid-feature L2 regulariser and with zeroing the gradient for the next step.

use rayon::prelude::*;

/// Adam hyper-parameters (the paper's: beta 0.9 / 0.99, eps 1e-15).
#[derive(Clone, Copy, Debug)]
pub struct AdamHyper {
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator epsilon.
    pub eps: f64,
}

/// A contiguous parameter range with its L2 coefficient: the regulariser adds `l2 * p` to the gradient.
#[derive(Clone, Copy, Debug)]
pub struct Segment {
    /// First index.
    pub start: usize,
    /// One past the last index.
    pub end: usize,
    /// L2 gradient coefficient.
    pub l2: f32,
}

const CHUNK: usize = 1 << 14;

/// One Adam step at 1-based `step` with learning rate `lr` over all parameters; the gradient is read, the
/// segment's L2 term added, and then set to zero. Segments must cover `0..params.len()` in order.
pub fn adam_step(
    params: &mut [f32],
    grad: &mut [f32],
    m: &mut [f32],
    v: &mut [f32],
    step: u64,
    lr: f64,
    h: &AdamHyper,
    segments: &[Segment],
) {
    let n = params.len();
    assert!(grad.len() == n && m.len() == n && v.len() == n);
    let bc1 = 1.0 - h.beta1.powf(step as f64);
    let bc2 = 1.0 - h.beta2.powf(step as f64);
    // p -= lr * (m / bc1) / (sqrt(v / bc2) + eps)  ==  p -= a * m / (sqrt(v) + eps * sqrt(bc2))
    let a = (lr / bc1 * bc2.sqrt()) as f32;
    let eps = (h.eps * bc2.sqrt()) as f32;
    let (b1, b2) = (h.beta1 as f32, h.beta2 as f32);
    let l2_of = |i: usize| -> f32 {
        for s in segments {
            if i >= s.start && i < s.end {
                return s.l2;
            }
        }
        0.0
    };
    params
        .par_chunks_mut(CHUNK)
        .zip(grad.par_chunks_mut(CHUNK))
        .zip(m.par_chunks_mut(CHUNK).zip(v.par_chunks_mut(CHUNK)))
        .enumerate()
        .for_each(|(ci, ((p, g), (m, v)))| {
            let base = ci * CHUNK;
            // segments are long; a chunk spans at most a few of them
            let mut i = 0;
            while i < p.len() {
                let gi = base + i;
                let l2 = l2_of(gi);
                let seg_end = segments.iter().find(|s| gi >= s.start && gi < s.end).map(|s| s.end).unwrap_or(n);
                let stop = (seg_end - base).min(p.len());
                let c = SpanConsts { l2, b1, b2, a, eps };
                adam_span_dispatch(&mut p[i..stop], &mut g[i..stop], &mut m[i..stop], &mut v[i..stop], &c);
                i = stop.max(i + 1);
            }
        });
}

/// The per-step constants of [`adam_span`].
struct SpanConsts {
    l2: f32,
    b1: f32,
    b2: f32,
    a: f32,
    eps: f32,
}

/// Adam over one contiguous span of one segment (zipped slices, so it vectorises without bounds checks).
#[inline(always)]
fn adam_span(p: &mut [f32], g: &mut [f32], m: &mut [f32], v: &mut [f32], c: &SpanConsts) {
    let SpanConsts { l2, b1, b2, a, eps } = *c;
    for (((p, g), m), v) in p.iter_mut().zip(g.iter_mut()).zip(m.iter_mut()).zip(v.iter_mut()) {
        let gk = *g + l2 * *p;
        let mk = b1 * *m + (1.0 - b1) * gk;
        let vk = b2 * *v + (1.0 - b2) * gk * gk;
        *m = mk;
        *v = vk;
        *p -= a * mk / (vk.sqrt() + eps);
        *g = 0.0;
    }
}

/// [`adam_span`] on the widest vectors available: the AVX-512 / AVX2 builds do the same IEEE operations
/// (add, mul, div and sqrt are exact-rounded, no FMA contraction), so the result is the same bit for bit.
fn adam_span_dispatch(p: &mut [f32], g: &mut [f32], m: &mut [f32], v: &mut [f32], c: &SpanConsts) {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::backend::cpu::sgemm::has_avx512() {
            // SAFETY: AVX-512F was detected at run time.
            return unsafe { adam_span_avx512(p, g, m, v, c) };
        }
        if crate::backend::cpu::sgemm::has_avx2_fma() {
            // SAFETY: AVX2 was detected at run time.
            return unsafe { adam_span_avx2(p, g, m, v, c) };
        }
    }
    adam_span(p, g, m, v, c)
}

/// # Safety
/// AVX-512F must be available.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn adam_span_avx512(p: &mut [f32], g: &mut [f32], m: &mut [f32], v: &mut [f32], c: &SpanConsts) {
    adam_span(p, g, m, v, c)
}

/// # Safety
/// AVX2 must be available.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn adam_span_avx2(p: &mut [f32], g: &mut [f32], m: &mut [f32], v: &mut [f32], c: &SpanConsts) {
    adam_span(p, g, m, v, c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn vector_builds_match_the_generic_build() {
        let n = 1000;
        let init = |k: u32| -> Vec<f32> {
            (0..n).map(|i| (((i as u32).wrapping_mul(2654435761u32) ^ k) % 1000) as f32 * 1e-3 - 0.4).collect()
        };
        let c = SpanConsts { l2: 0.1, b1: 0.9, b2: 0.99, a: 1e-2, eps: 1e-15 };
        let (mut p0, mut g0, mut m0, mut v0) =
            (init(1), init(2), init(3), init(4).iter().map(|x| x.abs()).collect::<Vec<f32>>());
        adam_span(&mut p0, &mut g0, &mut m0, &mut v0, &c);
        let variants: [(bool, unsafe fn(&mut [f32], &mut [f32], &mut [f32], &mut [f32], &SpanConsts)); 2] = [
            (crate::backend::cpu::sgemm::has_avx512(), adam_span_avx512),
            (crate::backend::cpu::sgemm::has_avx2_fma(), adam_span_avx2),
        ];
        for (ok, f) in variants {
            if !ok {
                continue;
            }
            let (mut p, mut g, mut m, mut v) =
                (init(1), init(2), init(3), init(4).iter().map(|x| x.abs()).collect::<Vec<_>>());
            // SAFETY: the feature was detected (`ok`).
            unsafe { f(&mut p, &mut g, &mut m, &mut v, &c) };
            assert!(p == p0 && g == g0 && m == m0 && v == v0);
        }
    }

    #[test]
    fn matches_textbook_adam_and_minimises_quadratic() {
        let h = AdamHyper { beta1: 0.9, beta2: 0.99, eps: 1e-15 };
        let n = 40000;
        let mut p: Vec<f32> = (0..n).map(|i| (i % 7) as f32 - 3.0).collect();
        let mut m = vec![0.0; n];
        let mut v = vec![0.0; n];
        let segs = [Segment { start: 0, end: 20000, l2: 0.0 }, Segment { start: 20000, end: n, l2: 0.5 }];
        // reference for element 3 (no L2) and 30001 (L2), in f64
        let (mut pr, mut mr, mut vr) = ([p[3] as f64, p[30001] as f64], [0.0f64; 2], [0.0f64; 2]);
        for step in 1..=200u64 {
            let mut g: Vec<f32> = p.iter().map(|x| 2.0 * x).collect();
            adam_step(&mut p, &mut g, &mut m, &mut v, step, 0.05, &h, &segs);
            assert!(g.iter().all(|x| *x == 0.0));
            for (k, l2) in [(0, 0.0), (1, 0.5)] {
                let gk = 2.0 * pr[k] + l2 * pr[k];
                mr[k] = 0.9 * mr[k] + 0.1 * gk;
                vr[k] = 0.99 * vr[k] + 0.01 * gk * gk;
                let mh = mr[k] / (1.0 - 0.9f64.powi(step as i32));
                let vh = vr[k] / (1.0 - 0.99f64.powi(step as i32));
                pr[k] -= 0.05 * mh / (vh.sqrt() + 1e-15);
            }
        }
        assert!((p[3] as f64 - pr[0]).abs() < 1e-4, "{} vs {}", p[3], pr[0]);
        assert!((p[30001] as f64 - pr[1]).abs() < 1e-4);
        assert!(p.iter().all(|x| x.abs() < 0.1));
    }
}
