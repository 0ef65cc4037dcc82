// One MLP layer backward to its input (cpu/mlp.rs `mlp_backward`: gin = g W^T): one invocation per (row,
// input column k < cols). Hidden inputs get the ReLU mask of the previous layer's output and go to the
// scratch at gin_off; the first layer's go to gx (rows x cols).

struct Params {
    rows: u32,
    din: u32,
    dout: u32,
    cols: u32,
    to_gx: u32,     // 1: write gx; 0: write the masked gradient into the scratch
    in_off: u32,
    g_off: u32,
    gin_off: u32,
    w_off: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> params: array<f32>;
@group(0) @binding(2) var<storage, read> acts: array<f32>;
@group(0) @binding(3) var<storage, read_write> scratch: array<f32>;
@group(0) @binding(4) var<storage, read_write> gx: array<f32>;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * 256u;
    if (t >= P.rows * P.cols) {
        return;
    }
    let r = t / P.cols;
    let k = t % P.cols;
    var s = 0.0;
    for (var c = 0u; c < P.dout; c++) {
        s += scratch[P.g_off + r * P.dout + c] * params[P.w_off + k * P.dout + c];
    }
    if (P.to_gx != 0u) {
        gx[r * P.cols + k] = s;
    } else {
        let a = acts[P.in_off + r * P.din + k];
        scratch[P.gin_off + r * P.din + k] = select(0.0, s, a > 0.0);
    }
}
