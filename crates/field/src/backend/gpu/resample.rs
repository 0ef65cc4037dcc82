//! The GPU twin of [`crate::backend::cpu::resample::sample_intervals`] over a batch of rays (`resample.wgsl`):
//! one invocation per ray running the CPU's inverse-CDF loops.

use super::{DeviceBuffer, Gpu, GpuError, check};

/// Proposal resampling of `rays` rays (as [`crate::backend::cpu::resample::sample_intervals`] per ray): from
/// the step functions `s` (rays x (m + 1)) and `w` (rays x m) annealed by `anneal`, `n` intervals per ray with
/// the ray's `jitter` (rays), written as `n + 1` edges per ray into `out` (rays x (n + 1)).
pub fn sample_intervals(
    gpu: &Gpu,
    rays: usize,
    m: usize,
    n: usize,
    s: &DeviceBuffer<f32>,
    w: &DeviceBuffer<f32>,
    anneal: f32,
    jitter: &DeviceBuffer<f32>,
    out: &DeviceBuffer<f32>,
) -> Result<(), GpuError> {
    const K: &str = "sample_intervals";
    let args = |msg: String| GpuError::Args { kernel: K, msg };
    if m == 0 || n == 0 {
        return Err(args(format!("{m} intervals in, {n} out")));
    }
    if rays.checked_mul(m + n + 2).is_none_or(|v| v > u32::MAX as usize) {
        return Err(args(format!("{rays} rays of {m} + {n} intervals exceed 32-bit indices")));
    }
    for (b, need) in [(s, rays * (m + 1)), (w, rays * m), (jitter, rays), (out, rays * (n + 1))] {
        check(K, b, need)?;
    }
    let tmp = gpu.zeros::<f32>("resampling scratch (CDFs, centres)", rays * (m + 1 + n))?;
    let p: [u32; 8] = [rays as u32, m as u32, n as u32, 0, anneal.to_bits(), (1.0f32 - 1e-7).to_bits(), 0, 0];
    let pipe = gpu.kernel(K, || include_str!("resample.wgsl").to_string())?;
    gpu.dispatch(K, &pipe, bytemuck::bytes_of(&p), &[&s.buf, &w.buf, &jitter.buf, &out.buf, &tmp.buf], rays)
}
