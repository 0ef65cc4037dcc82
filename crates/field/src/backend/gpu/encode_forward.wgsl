// Hash-grid encode, forward (cpu/encode.rs `encode_forward`): one invocation per (level, row), writing the
// level-major output out[(level * rows + row) * F + f]. Needs encode_cell.wgsl in front.

@group(0) @binding(4) var<storage, read> table: array<f32>;
@group(0) @binding(5) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let t = linear_index(gid, nwg);
    if (t >= P.rows * P.nl) {
        return;
    }
    let li = t / P.rows;
    let r = t % P.rows;
    let lvl = levels[li];
    let nf = P.features;
    var acc: array<f32, 8>;
    for (var g = 0u; g < P.group; g++) {
        let pi = r * P.group + g;
        let c = cell(lvl, pi);
        var f: array<f32, 8>;
        for (var k = 0u; k < 8u; k++) {
            let base = lvl.offset + c.idx[k] * nf;
            for (var j = 0u; j < nf; j++) {
                f[j] += c.w[k] * table[base + j];
            }
        }
        let s = point_scale(pi, li);
        for (var j = 0u; j < nf; j++) {
            acc[j] += s * f[j];
        }
    }
    for (var j = 0u; j < nf; j++) {
        out[t * nf + j] = acc[j];
    }
}
