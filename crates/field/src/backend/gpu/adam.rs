//! The GPU twin of [`crate::backend::cpu::adam`] (`adam.wgsl`): one Adam step over device buffers, fused with
//! the segments' L2 term and zeroing the gradient, with the step constants computed on the host exactly as the
//! CPU kernel computes them.

use super::{DeviceBuffer, Gpu, GpuError};
use crate::backend::cpu::adam::{AdamHyper, Segment};

const SOURCE: &str = include_str!("adam.wgsl");

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n: u32,
    nseg: u32,
    a: f32,
    eps: f32,
    b1: f32,
    b2: f32,
    _pad: [u32; 2],
}

/// One Adam step at 1-based `step` (as [`crate::backend::cpu::adam::adam_step`]): `params` updated, `m` and
/// `v` advanced, `grad` read (plus the segment's L2 term) and set to zero. Segments must cover the parameters
/// in order.
pub fn adam_step(
    gpu: &Gpu,
    params: &DeviceBuffer<f32>,
    grad: &DeviceBuffer<f32>,
    m: &DeviceBuffer<f32>,
    v: &DeviceBuffer<f32>,
    step: u64,
    lr: f64,
    h: &AdamHyper,
    segments: &[Segment],
) -> Result<(), GpuError> {
    const K: &str = "adam";
    let n = params.len;
    for b in [grad, m, v] {
        if b.len != n {
            return Err(GpuError::Args { kernel: K, msg: format!("`{}` holds {} values, params {n}", b.name, b.len) });
        }
    }
    if n > u32::MAX as usize || segments.iter().any(|s| s.start > s.end || s.end > n) {
        return Err(GpuError::Args { kernel: K, msg: format!("segments {segments:?} do not fit {n} parameters") });
    }
    let bc1 = 1.0 - h.beta1.powf(step as f64);
    let bc2 = 1.0 - h.beta2.powf(step as f64);
    let p = Params {
        n: n as u32,
        nseg: segments.len() as u32,
        a: (lr / bc1 * bc2.sqrt()) as f32,
        eps: (h.eps * bc2.sqrt()) as f32,
        b1: h.beta1 as f32,
        b2: h.beta2 as f32,
        _pad: [0; 2],
    };
    let segs: Vec<[u32; 4]> = segments.iter().map(|s| [s.start as u32, s.end as u32, s.l2.to_bits(), 0]).collect();
    let segs = gpu.upload("adam segments", &segs)?;
    let pipe = gpu.kernel(K, || SOURCE.to_string())?;
    gpu.dispatch(K, &pipe, bytemuck::bytes_of(&p), &[&segs.buf, &params.buf, &grad.buf, &m.buf, &v.buf], n)
}
