//! The GPU twins of [`crate::backend::cpu::losses`] over a batch of rays (`losses_rgb.wgsl`,
//! `losses_distortion.wgsl`, `losses_interlevel.wgsl`): one invocation per ray running the CPU's loops.

use super::{DeviceBuffer, Gpu, GpuError, check};

fn check_rays(kernel: &'static str, rays: usize, per_ray: usize) -> Result<(), GpuError> {
    if rays.checked_mul(per_ray + 1).is_none_or(|v| v > u32::MAX as usize) {
        return Err(GpuError::Args { kernel, msg: format!("{rays} rays of {per_ray} values exceed 32-bit indices") });
    }
    Ok(())
}

/// Colour losses of `rays` rays (as [`crate::backend::cpu::losses::charbonnier`] and
/// [`crate::backend::cpu::losses::squared`] per ray): `pred` and `target` rays x 3; writes the Charbonnier
/// gradient times `scale` into `g` (rays x 3) and per ray `[charbonnier, squared error]` into `loss` (rays x 2).
pub fn rgb_losses(
    gpu: &Gpu,
    rays: usize,
    pred: &DeviceBuffer<f32>,
    target: &DeviceBuffer<f32>,
    eps: f32,
    scale: f32,
    g: &DeviceBuffer<f32>,
    loss: &DeviceBuffer<f32>,
) -> Result<(), GpuError> {
    const K: &str = "rgb_losses";
    check_rays(K, rays, 3)?;
    for b in [pred, target, g] {
        check(K, b, rays * 3)?;
    }
    check(K, loss, rays * 2)?;
    let p: [u32; 4] = [rays as u32, 0, eps.to_bits(), scale.to_bits()];
    let pipe = gpu.kernel(K, || include_str!("losses_rgb.wgsl").to_string())?;
    gpu.dispatch(K, &pipe, bytemuck::bytes_of(&p), &[&pred.buf, &target.buf, &g.buf, &loss.buf], rays)
}

/// Distortion loss of `rays` rays of `n` intervals (as [`crate::backend::cpu::losses::distortion`] per ray):
/// `s` rays x (n + 1) sorted edges, `w` rays x n; adds `scale * d/d w` into `g` (rays x n), the loss per ray
/// into `loss` (rays).
pub fn distortion(
    gpu: &Gpu,
    rays: usize,
    n: usize,
    s: &DeviceBuffer<f32>,
    w: &DeviceBuffer<f32>,
    scale: f32,
    g: &DeviceBuffer<f32>,
    loss: &DeviceBuffer<f32>,
) -> Result<(), GpuError> {
    const K: &str = "distortion";
    check_rays(K, rays, n + 1)?;
    if n == 0 {
        return Err(GpuError::Args { kernel: K, msg: "rays of 0 intervals".into() });
    }
    check(K, s, rays * (n + 1))?;
    check(K, w, rays * n)?;
    check(K, g, rays * n)?;
    check(K, loss, rays)?;
    let p: [u32; 8] = [
        rays as u32,
        n as u32,
        scale.to_bits(),
        ((1.0f64 / 3.0) as f32).to_bits(),
        ((2.0f64 / 3.0) as f32).to_bits(),
        0,
        0,
        0,
    ];
    let pipe = gpu.kernel(K, || include_str!("losses_distortion.wgsl").to_string())?;
    gpu.dispatch(K, &pipe, bytemuck::bytes_of(&p), &[&s.buf, &w.buf, &g.buf, &loss.buf], rays)
}

/// ZipNeRF's interlevel loss of `rays` rays for one proposal level (as
/// [`crate::backend::cpu::losses::interlevel`] per ray): the NeRF step functions `s_nerf` (rays x (n + 1)),
/// `w_nerf` (rays x n) against the proposal's `s_prop` (rays x (m + 1)), `w_prop` (rays x m); adds
/// `scale * d/d w_prop` into `g` (rays x m), the loss per ray into `loss` (rays).
pub fn interlevel(
    gpu: &Gpu,
    rays: usize,
    n: usize,
    m: usize,
    s_nerf: &DeviceBuffer<f32>,
    w_nerf: &DeviceBuffer<f32>,
    s_prop: &DeviceBuffer<f32>,
    w_prop: &DeviceBuffer<f32>,
    radius: f32,
    eps: f32,
    scale: f32,
    g: &DeviceBuffer<f32>,
    loss: &DeviceBuffer<f32>,
) -> Result<(), GpuError> {
    const K: &str = "interlevel";
    check_rays(K, rays, 2 * (n.max(m) + 1))?;
    if n == 0 || m == 0 {
        return Err(GpuError::Args { kernel: K, msg: format!("rays of {n} NeRF and {m} proposal intervals") });
    }
    check(K, s_nerf, rays * (n + 1))?;
    check(K, w_nerf, rays * n)?;
    check(K, s_prop, rays * (m + 1))?;
    check(K, w_prop, rays * m)?;
    check(K, g, rays * m)?;
    check(K, loss, rays)?;
    let tmp = gpu.zeros::<f32>("interlevel scratch (CDFs)", rays * 2 * (n + 1))?;
    let p: [u32; 8] = [rays as u32, n as u32, m as u32, 0, radius.to_bits(), eps.to_bits(), scale.to_bits(), 0];
    let pipe = gpu.kernel(K, || include_str!("losses_interlevel.wgsl").to_string())?;
    let bufs = [&s_nerf.buf, &w_nerf.buf, &s_prop.buf, &w_prop.buf, &g.buf, &loss.buf, &tmp.buf];
    gpu.dispatch(K, &pipe, bytemuck::bytes_of(&p), &bufs, rays)
}
