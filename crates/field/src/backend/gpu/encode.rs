//! The GPU twin of [`crate::backend::cpu::encode`]: the hash-grid encoding forward (a gather, one invocation
//! per level and row), its backward to the table (a scatter-add, one invocation per level and point) and its
//! backward to the points and per-level weights (a gather, one invocation per point), in `encode_forward.wgsl` /
//! `encode_backward.wgsl` / `encode_backward_points.wgsl` after the shared cell lookup `encode_cell.wgsl`. The
//! scatter-add uses native `atomic<f32>` adds when the device has `SHADER_FLOAT32_ATOMIC`
//! (`scatter_add_native.wgsl`) and a compare-and-swap loop on the bits otherwise (`scatter_add_cas.wgsl`).
//! Layouts are those of the CPU kernels: points `[x, y, z]`, weights `aw[point * L + level]`, outputs and
//! output gradients level-major `[(level * rows + row) * F + f]`, the table as [`GridLayout`]'s parameters.

use super::{DeviceBuffer, Gpu, GpuError};
use crate::backend::cpu::encode::GridLayout;

const CELL: &str = include_str!("encode_cell.wgsl");
const FORWARD: &str = include_str!("encode_forward.wgsl");
const BACKWARD: &str = include_str!("encode_backward.wgsl");
const BACKWARD_POINTS: &str = include_str!("encode_backward_points.wgsl");
const ADD_NATIVE: &str = include_str!("scatter_add_native.wgsl");
const ADD_CAS: &str = include_str!("scatter_add_cas.wgsl");

/// How the table backward adds into the gradient.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scatter {
    /// `atomicAdd` on `atomic<f32>` (needs `SHADER_FLOAT32_ATOMIC`).
    Native,
    /// A compare-and-swap loop on the f32 bits in `atomic<u32>` (any adapter).
    Cas,
}

impl Scatter {
    /// Native when the device has float atomics, else the CAS loop (logged once per process, as a fallback).
    pub fn auto(gpu: &Gpu) -> Self {
        if gpu.has_float_atomics() {
            Scatter::Native
        } else {
            static LOGGED: std::sync::Once = std::sync::Once::new();
            LOGGED.call_once(|| {
                tracing::info!("GPU {}: no SHADER_FLOAT32_ATOMIC; gradient scatter uses a CAS loop", gpu.info.name)
            });
            Scatter::Cas
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    rows: u32,
    group: u32,
    nl: u32,
    features: u32,
    npts: u32,
    has_aw: u32,
    inv_g: f32,
    _pad0: u32,
    primes: [u32; 3],
    _pad1: u32,
}

fn args(kernel: &'static str, msg: String) -> GpuError {
    GpuError::Args { kernel, msg }
}

/// The buffer to bind for an optional input: the input, else a one-value stand-in created into `slot` (the
/// shaders read it only when their flag says the input is bound, but every binding needs a buffer).
fn bind_or_dummy<'a>(
    gpu: &Gpu,
    buf: Option<&'a DeviceBuffer<f32>>,
    slot: &'a mut Option<DeviceBuffer<f32>>,
    name: &str,
) -> Result<&'a wgpu::Buffer, GpuError> {
    match buf {
        Some(b) => Ok(&b.buf),
        None => Ok(&slot.insert(gpu.zeros::<f32>(name, 1)?).buf),
    }
}

/// Checks that `buf` (the table or its gradient, `what`) holds the layout's parameters.
fn check_table(kernel: &'static str, layout: &GridLayout, buf: &DeviceBuffer<f32>, what: &str) -> Result<(), GpuError> {
    if buf.len != layout.params {
        return Err(args(
            kernel,
            format!("{what} `{}` holds {} values, the layout {}", buf.name, buf.len, layout.params),
        ));
    }
    Ok(())
}

/// Checks the shared arguments and returns the uniform parameters and the level table.
fn prepare(
    kernel: &'static str,
    gpu: &Gpu,
    layout: &GridLayout,
    pts: &DeviceBuffer<[f32; 3]>,
    group: usize,
    aw: Option<&DeviceBuffer<f32>>,
) -> Result<(Params, DeviceBuffer<[u32; 4]>), GpuError> {
    let nl = layout.num_levels();
    if group == 0 || !pts.len.is_multiple_of(group) {
        return Err(args(kernel, format!("{} points are not a multiple of the group {group}", pts.len)));
    }
    if let Some(a) = aw
        && a.len != pts.len * nl
    {
        return Err(args(
            kernel,
            format!("`{}` holds {} weights, want points x levels = {}", a.name, a.len, pts.len * nl),
        ));
    }
    // every index the shaders form (offsets, points x levels x features) must fit in u32
    let biggest = layout.params.max(pts.len * nl * layout.features).max(pts.len * 3);
    if biggest > u32::MAX as usize {
        return Err(args(kernel, format!("{biggest} elements exceed the shaders' 32-bit indices")));
    }
    let rows = pts.len / group;
    let p = Params {
        rows: rows as u32,
        group: group as u32,
        nl: nl as u32,
        features: layout.features as u32,
        npts: pts.len as u32,
        has_aw: aw.is_some() as u32,
        // as the CPU: R::ONE / R::from_f64(group)
        inv_g: 1.0f32 / group as f32,
        _pad0: 0,
        primes: layout.primes,
        _pad1: 0,
    };
    let lv: Vec<[u32; 4]> =
        layout.levels.iter().map(|l| [l.res, l.entries as u32, l.offset as u32, l.hashed as u32]).collect();
    Ok((p, gpu.upload("grid levels", &lv)?))
}

/// Forward over a batch (as [`crate::backend::cpu::encode::encode_forward`] on the whole batch): writes the
/// level-major encoding of `pts.len / group` rows into `out`.
pub fn encode_forward(
    gpu: &Gpu,
    layout: &GridLayout,
    table: &DeviceBuffer<f32>,
    pts: &DeviceBuffer<[f32; 3]>,
    group: usize,
    aw: Option<&DeviceBuffer<f32>>,
    out: &DeviceBuffer<f32>,
) -> Result<(), GpuError> {
    const K: &str = "encode_forward";
    check_table(K, layout, table, "table")?;
    let (p, levels) = prepare(K, gpu, layout, pts, group, aw)?;
    let need = p.rows as usize * layout.out_dim();
    if out.len < need {
        return Err(args(K, format!("output `{}` holds {} values, want rows x L x F = {need}", out.name, out.len)));
    }
    let mut dummy = None;
    let aw_buf = bind_or_dummy(gpu, aw, &mut dummy, "no weights")?;
    let pipe = gpu.kernel(K, || format!("{CELL}\n{FORWARD}"))?;
    let n = p.rows as usize * layout.num_levels();
    gpu.dispatch(K, &pipe, bytemuck::bytes_of(&p), &[&levels.buf, &pts.buf, aw_buf, &table.buf, &out.buf], n)
}

/// Backward to the table (as [`crate::backend::cpu::encode::encode_backward`] with one part):
/// `grad += d loss / d table` for the level-major output gradient `gout`.
pub fn encode_backward(
    gpu: &Gpu,
    layout: &GridLayout,
    pts: &DeviceBuffer<[f32; 3]>,
    group: usize,
    aw: Option<&DeviceBuffer<f32>>,
    gout: &DeviceBuffer<f32>,
    grad: &DeviceBuffer<f32>,
    scatter: Scatter,
) -> Result<(), GpuError> {
    const K: &str = "encode_backward";
    check_table(K, layout, grad, "gradient")?;
    let (p, levels) = prepare(K, gpu, layout, pts, group, aw)?;
    let need = p.rows as usize * layout.out_dim();
    if gout.len < need {
        return Err(args(K, format!("output gradient `{}` holds {} values, want {need}", gout.name, gout.len)));
    }
    if scatter == Scatter::Native && !gpu.has_float_atomics() {
        return Err(args(
            K,
            format!("native float atomics asked for, but {} lacks SHADER_FLOAT32_ATOMIC", gpu.info.name),
        ));
    }
    let mut dummy = None;
    let aw_buf = bind_or_dummy(gpu, aw, &mut dummy, "no weights")?;
    let pipe = match scatter {
        Scatter::Native => gpu.kernel("encode_backward_native", || format!("{CELL}\n{ADD_NATIVE}\n{BACKWARD}"))?,
        Scatter::Cas => gpu.kernel("encode_backward_cas", || format!("{CELL}\n{ADD_CAS}\n{BACKWARD}"))?,
    };
    let n = pts.len * layout.num_levels();
    gpu.dispatch(K, &pipe, bytemuck::bytes_of(&p), &[&levels.buf, &pts.buf, aw_buf, &gout.buf, &grad.buf], n)
}

/// Backward to the points and the per-level weights (as [`crate::backend::cpu::encode::encode_backward_points`]
/// into zeroed outputs): writes `gpts` (one per point) and, with weights, `gaw` (`point * L + level`) for the
/// level-major output gradient `gout`.
#[allow(clippy::too_many_arguments)]
pub fn encode_backward_points(
    gpu: &Gpu,
    layout: &GridLayout,
    table: &DeviceBuffer<f32>,
    pts: &DeviceBuffer<[f32; 3]>,
    group: usize,
    aw: Option<&DeviceBuffer<f32>>,
    gout: &DeviceBuffer<f32>,
    gpts: &DeviceBuffer<[f32; 3]>,
    gaw: Option<&DeviceBuffer<f32>>,
) -> Result<(), GpuError> {
    const K: &str = "encode_backward_points";
    check_table(K, layout, table, "table")?;
    let (p, levels) = prepare(K, gpu, layout, pts, group, aw)?;
    let need = p.rows as usize * layout.out_dim();
    if gout.len < need {
        return Err(args(K, format!("output gradient `{}` holds {} values, want {need}", gout.name, gout.len)));
    }
    if gpts.len != pts.len {
        return Err(args(K, format!("point gradient `{}` holds {}, want {} points", gpts.name, gpts.len, pts.len)));
    }
    match (aw, gaw) {
        (Some(a), Some(g)) if g.len != a.len => {
            return Err(args(K, format!("weight gradient `{}` holds {}, want {}", g.name, g.len, a.len)));
        }
        (None, Some(_)) | (Some(_), None) => {
            return Err(args(K, "a weight gradient goes with weights, and only with them".into()));
        }
        _ => {}
    }
    // two dummies without weights: one buffer may not be bound read-only and writable in one dispatch
    let (mut dummy_aw, mut dummy_gaw) = (None, None);
    let aw_buf = bind_or_dummy(gpu, aw, &mut dummy_aw, "no weights")?;
    let gaw_buf = bind_or_dummy(gpu, gaw, &mut dummy_gaw, "no weight gradient")?;
    let pipe = gpu.kernel(K, || format!("{CELL}\n{BACKWARD_POINTS}"))?;
    let bufs = [&levels.buf, &pts.buf, aw_buf, &table.buf, &gout.buf, &gpts.buf, gaw_buf];
    gpu.dispatch(K, &pipe, bytemuck::bytes_of(&p), &bufs, pts.len)
}
