// Hash-grid encode, backward to the table (cpu/encode.rs `encode_backward`): one invocation per (level, point),
// scatter-adding its 8 corners' contributions into grad with `grad_add`, which comes from
// scatter_add_native.wgsl (atomic<f32>) or scatter_add_cas.wgsl (compare-and-swap on u32 bits) in front of this
// file, after encode_cell.wgsl. The sum order is not reproducible (see the tolerance in the tests).

@group(0) @binding(4) var<storage, read> gout: array<f32>;   // level-major, as the forward's output

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = linear_index(gid, nwg);
    if (t >= P.npts * P.nl) {
        return;
    }
    let li = t / P.npts;
    let pi = t % P.npts;
    let r = pi / P.group;
    let nf = P.features;
    let gb = (li * P.rows + r) * nf;
    var go: array<f32, 8>;
    var nonzero = false;
    for (var j = 0u; j < nf; j++) {
        go[j] = gout[gb + j];
        nonzero = nonzero || go[j] != 0.0;
    }
    if (!nonzero) {
        return;
    }
    let lvl = levels[li];
    let s = point_scale(pi, li);
    let c = cell(lvl, pi);
    for (var k = 0u; k < 8u; k++) {
        let wk = c.w[k] * s;
        let base = lvl.offset + c.idx[k] * nf;
        for (var j = 0u; j < nf; j++) {
            grad_add(base + j, wk * go[j]);
        }
    }
}
