// One MLP layer backward to its parameters (cpu/mlp.rs `mlp_backward`: dW += input^T g, dbias += sum_r g):
// one invocation per (input row k of W, output column c); k == din is the bias. g (rows x dout) is in the
// scratch at g_off.

struct Params {
    rows: u32,
    din: u32,
    dout: u32,
    from_x: u32,
    has_bias: u32,
    in_off: u32,
    g_off: u32,
    w_off: u32,
    b_off: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> acts: array<f32>;
@group(0) @binding(3) var<storage, read> scratch: array<f32>;
@group(0) @binding(4) var<storage, read_write> grad: array<f32>;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * 256u;
    let kin = P.din + P.has_bias;
    if (t >= kin * P.dout) {
        return;
    }
    let k = t / P.dout;
    let c = t % P.dout;
    var s = 0.0;
    for (var r = 0u; r < P.rows; r++) {
        let g = scratch[P.g_off + r * P.dout + c];
        if (k == P.din) {
            s += g;
        } else if (P.from_x != 0u) {
            s += x[r * P.din + k] * g;
        } else {
            s += acts[P.in_off + r * P.din + k] * g;
        }
    }
    if (k == P.din) {
        grad[P.b_off + c] += s;
    } else {
        grad[P.w_off + k * P.dout + c] += s;
    }
}
