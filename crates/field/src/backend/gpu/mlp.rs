//! The GPU twin of [`crate::backend::cpu::mlp`]: MLP forward and backward over device buffers with the CPU's
//! layouts (parameters, activation scratch, the 2 x rows x max-width gradient scratch), one dispatch per layer
//! and pass (`mlp_forward.wgsl`, `mlp_backward_params.wgsl`, `mlp_backward_input.wgsl`). Not fused across
//! layers yet: each layer is a plain dot-product kernel, one invocation per output value.

use super::{DeviceBuffer, Gpu, GpuError, check};
use crate::backend::cpu::mlp::MlpLayout;

const FORWARD: &str = include_str!("mlp_forward.wgsl");
const BACKWARD_PARAMS: &str = include_str!("mlp_backward_params.wgsl");
const BACKWARD_INPUT: &str = include_str!("mlp_backward_input.wgsl");

fn u(v: usize) -> u32 {
    v as u32
}

fn check_common(
    kernel: &'static str,
    mlp: &MlpLayout,
    params: &DeviceBuffer<f32>,
    x: &DeviceBuffer<f32>,
    rows: usize,
    acts: &DeviceBuffer<f32>,
) -> Result<(), GpuError> {
    if params.len != mlp.params {
        let msg = format!("parameters `{}` hold {} values, the layout {}", params.name, params.len, mlp.params);
        return Err(GpuError::Args { kernel, msg });
    }
    check(kernel, x, rows * mlp.in_dim())?;
    check(kernel, acts, mlp.act_len(rows))?;
    let maxw = *mlp.dims.iter().max().unwrap_or(&1);
    if mlp.act_len(rows).max(2 * rows * maxw) > u32::MAX as usize {
        return Err(GpuError::Args { kernel, msg: format!("{rows} rows exceed the shaders' 32-bit indices") });
    }
    Ok(())
}

/// Forward for `rows` rows of `x` (as [`crate::backend::cpu::mlp::mlp_forward`]): every layer's output into
/// `acts`; returns the offset of the raw network output.
pub fn mlp_forward(
    gpu: &Gpu,
    mlp: &MlpLayout,
    params: &DeviceBuffer<f32>,
    x: &DeviceBuffer<f32>,
    rows: usize,
    acts: &DeviceBuffer<f32>,
) -> Result<usize, GpuError> {
    const K: &str = "mlp_forward";
    check_common(K, mlp, params, x, rows, acts)?;
    let pipe = gpu.kernel(K, || FORWARD.to_string())?;
    let nl = mlp.num_layers();
    for l in 0..nl {
        let (i, o) = (mlp.dims[l], mlp.dims[l + 1]);
        let p: [u32; 12] = [
            u(rows),
            u(i),
            u(o),
            (l == 0) as u32,
            (l + 1 < nl) as u32,
            mlp.bias as u32,
            u(if l == 0 { 0 } else { mlp.act_offset(rows, l - 1) }),
            u(mlp.act_offset(rows, l)),
            u(mlp.weight_offset(l)),
            u(mlp.bias_offset(l)),
            0,
            0,
        ];
        gpu.dispatch(K, &pipe, bytemuck::bytes_of(&p), &[&x.buf, &params.buf, &acts.buf], rows * o)?;
    }
    Ok(mlp.act_offset(rows, nl - 1))
}

/// Backward (as [`crate::backend::cpu::mlp::mlp_backward`]): `gout` (rows x out) is d loss / d raw output,
/// `acts` as left by [`mlp_forward`], `scratch` at least `2 * rows * max width`. Adds the parameter gradients
/// into `grad` and, with `gx`, writes d loss / d x for the first `cols` input columns (rows x cols).
pub fn mlp_backward(
    gpu: &Gpu,
    mlp: &MlpLayout,
    params: &DeviceBuffer<f32>,
    x: &DeviceBuffer<f32>,
    rows: usize,
    acts: &DeviceBuffer<f32>,
    gout: &DeviceBuffer<f32>,
    grad: &DeviceBuffer<f32>,
    gx: Option<(&DeviceBuffer<f32>, usize)>,
    scratch: &DeviceBuffer<f32>,
) -> Result<(), GpuError> {
    const K: &str = "mlp_backward";
    check_common(K, mlp, params, x, rows, acts)?;
    let maxw = *mlp.dims.iter().max().unwrap_or(&1);
    let od = mlp.out_dim();
    check(K, gout, rows * od)?;
    check(K, grad, mlp.params)?;
    check(K, scratch, 2 * rows * maxw)?;
    if let Some((g, cols)) = gx {
        if cols > mlp.in_dim() {
            return Err(GpuError::Args { kernel: K, msg: format!("{cols} input columns of {}", mlp.in_dim()) });
        }
        check(K, g, rows * cols)?;
    }
    let pparams = gpu.kernel("mlp_backward_params", || BACKWARD_PARAMS.to_string())?;
    let pinput = gpu.kernel("mlp_backward_input", || BACKWARD_INPUT.to_string())?;
    let dummy = gpu.zeros::<f32>("no input gradient", 1)?;
    // the gradient wrt layer l's output lives in one half of the scratch, its input's in the other (as the CPU)
    gpu.copy(gout, 0, scratch, 0, rows * od)?;
    let mut cur = 0usize;
    for l in (0..mlp.num_layers()).rev() {
        let (i, o) = (mlp.dims[l], mlp.dims[l + 1]);
        let in_off = if l == 0 { 0 } else { mlp.act_offset(rows, l - 1) };
        let (g_off, gin_off) = (cur * rows * maxw, (1 - cur) * rows * maxw);
        let p: [u32; 12] = [
            u(rows),
            u(i),
            u(o),
            (l == 0) as u32,
            mlp.bias as u32,
            u(in_off),
            u(g_off),
            u(mlp.weight_offset(l)),
            u(mlp.bias_offset(l)),
            0,
            0,
            0,
        ];
        let n = (i + mlp.bias as usize) * o;
        gpu.dispatch(
            "mlp_backward_params",
            &pparams,
            bytemuck::bytes_of(&p),
            &[&x.buf, &acts.buf, &scratch.buf, &grad.buf],
            n,
        )?;
        let (cols, to_gx, target) = if l > 0 {
            (i, 0, &dummy)
        } else if let Some((g, cols)) = gx {
            (cols, 1, g)
        } else {
            break;
        };
        let p: [u32; 12] =
            [u(rows), u(i), u(o), u(cols), to_gx, u(in_off), u(g_off), u(gin_off), u(mlp.weight_offset(l)), 0, 0, 0];
        let bufs = [&params.buf, &acts.buf, &scratch.buf, &target.buf];
        gpu.dispatch("mlp_backward_input", &pinput, bytemuck::bytes_of(&p), &bufs, rows * cols)?;
        cur = 1 - cur;
    }
    Ok(())
}
