//! The GPU twin of [`crate::backend::cpu::composite`] over a batch of rays with the same number `n` of samples
//! each (`composite_forward.wgsl`, `composite_backward.wgsl`): one invocation per ray running the CPU's loops.

use super::{DeviceBuffer, Gpu, GpuError, check};
use crate::backend::cpu::composite::{Composited, MEDIAN_MIN_ACC};

const FORWARD: &str = include_str!("composite_forward.wgsl");
const BACKWARD: &str = include_str!("composite_backward.wgsl");

/// Values per ray in the forward's output: `[r, g, b, acc, expected, median, 0, 0]`.
pub const RAY_OUT: usize = 8;

/// The [`Composited`] of ray `ray` in a forward output read back from the device.
pub fn ray_output(out: &[f32], ray: usize) -> Composited<f32> {
    let o = &out[ray * RAY_OUT..ray * RAY_OUT + 6];
    Composited { rgb: [o[0], o[1], o[2]], acc: o[3], expected: o[4], median: o[5] }
}

fn check_rays(kernel: &'static str, rays: usize, n: usize) -> Result<(), GpuError> {
    if n == 0 || rays * (n + 1) * 3 > u32::MAX as usize {
        return Err(GpuError::Args { kernel, msg: format!("{rays} rays of {n} samples") });
    }
    Ok(())
}

/// Forward for `rays` rays of `n` samples (as [`crate::backend::cpu::composite::composite_forward`] per ray):
/// `t` rays x (n + 1) edges, `sigma` rays x n, `rgb` rays x n x 3 or `None`; writes `w` (rays x n) and `out`
/// ([`RAY_OUT`] per ray, see [`ray_output`]).
pub fn composite_forward(
    gpu: &Gpu,
    rays: usize,
    n: usize,
    t: &DeviceBuffer<f32>,
    sigma: &DeviceBuffer<f32>,
    rgb: Option<&DeviceBuffer<f32>>,
    bg: [f32; 3],
    w: &DeviceBuffer<f32>,
    out: &DeviceBuffer<f32>,
) -> Result<(), GpuError> {
    const K: &str = "composite_forward";
    check_rays(K, rays, n)?;
    check(K, t, rays * (n + 1))?;
    check(K, sigma, rays * n)?;
    check(K, w, rays * n)?;
    check(K, out, rays * RAY_OUT)?;
    let dummy = gpu.zeros::<f32>("no colours", 1)?;
    let c = match rgb {
        Some(c) => {
            check(K, c, rays * n * 3)?;
            c
        }
        None => &dummy,
    };
    let p: [u32; 8] = [
        rays as u32,
        n as u32,
        rgb.is_some() as u32,
        0,
        bg[0].to_bits(),
        bg[1].to_bits(),
        bg[2].to_bits(),
        (MEDIAN_MIN_ACC as f32).to_bits(),
    ];
    let pipe = gpu.kernel(K, || FORWARD.to_string())?;
    gpu.dispatch(K, &pipe, bytemuck::bytes_of(&p), &[&t.buf, &sigma.buf, &c.buf, &w.buf, &out.buf], rays)
}

/// Backward (as [`crate::backend::cpu::composite::composite_backward`] per ray): `g_rgb` rays x 3, `g_w`
/// rays x n extra weight gradients or `None`; writes `g_sigma` (rays x n) and, when given, `g_c` (rays x n x 3).
pub fn composite_backward(
    gpu: &Gpu,
    rays: usize,
    n: usize,
    t: &DeviceBuffer<f32>,
    sigma: &DeviceBuffer<f32>,
    rgb: Option<&DeviceBuffer<f32>>,
    bg: [f32; 3],
    w: &DeviceBuffer<f32>,
    g_rgb: &DeviceBuffer<f32>,
    g_w: Option<&DeviceBuffer<f32>>,
    g_sigma: &DeviceBuffer<f32>,
    g_c: Option<&DeviceBuffer<f32>>,
) -> Result<(), GpuError> {
    const K: &str = "composite_backward";
    check_rays(K, rays, n)?;
    check(K, t, rays * (n + 1))?;
    for b in [sigma, w, g_sigma] {
        check(K, b, rays * n)?;
    }
    check(K, g_rgb, rays * 3)?;
    for b in [rgb, g_c].into_iter().flatten() {
        check(K, b, rays * n * 3)?;
    }
    if let Some(b) = g_w {
        check(K, b, rays * n)?;
    }
    let dummy = gpu.zeros::<f32>("unused", 1)?;
    let dummy2 = gpu.zeros::<f32>("unused", 1)?;
    let p: [u32; 8] = [
        rays as u32,
        n as u32,
        rgb.is_some() as u32,
        g_w.is_some() as u32,
        g_c.is_some() as u32,
        bg[0].to_bits(),
        bg[1].to_bits(),
        bg[2].to_bits(),
    ];
    let pipe = gpu.kernel(K, || BACKWARD.to_string())?;
    let bufs = [
        &t.buf,
        &sigma.buf,
        &rgb.unwrap_or(&dummy).buf,
        &w.buf,
        &g_rgb.buf,
        &g_w.unwrap_or(&dummy).buf,
        &g_sigma.buf,
        &g_c.unwrap_or(&dummy2).buf,
    ];
    gpu.dispatch(K, &pipe, bytemuck::bytes_of(&p), &bufs, rays)
}
