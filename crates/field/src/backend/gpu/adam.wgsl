// Adam fused with the L2 regulariser and zeroing the gradient (cpu/adam.rs `adam_span`): one invocation per
// parameter, the same operations in the same order.

struct Params {
    n: u32,
    nseg: u32,
    a: f32,     // lr / bc1 * sqrt(bc2), computed on the host in f64 as the CPU does
    eps: f32,   // eps * sqrt(bc2)
    b1: f32,
    b2: f32,
    _pad0: u32,
    _pad1: u32,
}

struct Segment {
    start: u32,
    end: u32,
    l2: f32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> segs: array<Segment>;
@group(0) @binding(2) var<storage, read_write> params: array<f32>;
@group(0) @binding(3) var<storage, read_write> grad: array<f32>;
@group(0) @binding(4) var<storage, read_write> m: array<f32>;
@group(0) @binding(5) var<storage, read_write> v: array<f32>;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 256u;
    if (i >= P.n) {
        return;
    }
    var l2 = 0.0;
    for (var s = 0u; s < P.nseg; s++) {
        if (i >= segs[s].start && i < segs[s].end) {
            l2 = segs[s].l2;
            break;
        }
    }
    let p = params[i];
    let gk = grad[i] + l2 * p;
    let mk = P.b1 * m[i] + (1.0 - P.b1) * gk;
    let vk = P.b2 * v[i] + (1.0 - P.b2) * gk * gk;
    m[i] = mk;
    v[i] = vk;
    params[i] = p - P.a * mk / (sqrt(vk) + P.eps);
    grad[i] = 0.0;
}
