// One MLP layer forward (cpu/mlp.rs `mlp_forward`, one layer of it): one invocation per (row, output column),
// out = bias + input . W[:, c], then the ReLU on hidden layers. Layer 0 reads x; later layers read the
// previous layer's block of the activation scratch, laid out as the CPU's.

struct Params {
    rows: u32,
    din: u32,
    dout: u32,
    from_x: u32,    // 1: the input is x; 0: acts[in_off..]
    relu: u32,
    has_bias: u32,
    in_off: u32,
    out_off: u32,
    w_off: u32,
    b_off: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> params: array<f32>;
@group(0) @binding(3) var<storage, read_write> acts: array<f32>;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = gid.x + gid.y * nwg.x * 256u;
    if (t >= P.rows * P.dout) {
        return;
    }
    let r = t / P.dout;
    let c = t % P.dout;
    var s = 0.0;
    for (var k = 0u; k < P.din; k++) {
        var a: f32;
        if (P.from_x != 0u) {
            a = x[r * P.din + k];
        } else {
            a = acts[P.in_off + r * P.din + k];
        }
        s += a * params[P.w_off + k * P.dout + c];
    }
    if (P.has_bias != 0u) {
        s += params[P.b_off + c];
    }
    if (P.relu != 0u) {
        s = max(s, 0.0);
    }
    acts[P.out_off + r * P.dout + c] = s;
}
