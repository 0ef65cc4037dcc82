// Hash-grid encode, backward to the points and the per-level weights (cpu/encode.rs `encode_backward_points`):
// one invocation per point, over the levels in order, writing its own gpts[point] (x, y, z) and
// gaw[point * nl + level]; a gather, so no atomics and the CPU's sum order. Needs encode_cell.wgsl in front.

@group(0) @binding(4) var<storage, read> table: array<f32>;
@group(0) @binding(5) var<storage, read> gout: array<f32>;        // level-major, as the forward's output
@group(0) @binding(6) var<storage, read_write> gpts: array<f32>;  // x, y, z per point
@group(0) @binding(7) var<storage, read_write> gaw: array<f32>;   // gaw[point * nl + level] (one dummy when unused)

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let pi = linear_index(gid, nwg);
    if (pi >= P.npts) {
        return;
    }
    let r = pi / P.group;
    let nf = P.features;
    var gp = array<f32, 3>(0.0, 0.0, 0.0);
    for (var li = 0u; li < P.nl; li++) {
        let lvl = levels[li];
        let gb = (li * P.rows + r) * nf;
        let s = point_scale(pi, li);
        let c = cell(lvl, pi);
        // the feature value (for the weight gradient) and its derivative with respect to the fractional position
        var dot = 0.0;
        var dfrac = array<f32, 3>(0.0, 0.0, 0.0);
        for (var k = 0u; k < 8u; k++) {
            let base = lvl.offset + c.idx[k] * nf;
            var eg = 0.0;
            for (var j = 0u; j < nf; j++) {
                eg += table[base + j] * gout[gb + j];
            }
            dot += c.w[k] * eg;
            for (var a = 0u; a < 3u; a++) {
                // d w_k / d frac_a: the product of the other two factors, times +-1
                var prod = 1.0;
                for (var b = 0u; b < 3u; b++) {
                    if (b != a) {
                        if (((k >> b) & 1u) == 1u) {
                            prod *= c.fr[b];
                        } else {
                            prod *= 1.0 - c.fr[b];
                        }
                    }
                }
                var sign = -1.0;
                if (((k >> a) & 1u) == 1u) {
                    sign = 1.0;
                }
                dfrac[a] += sign * prod * eg;
            }
        }
        let resf = f32(lvl.res);
        for (var a = 0u; a < 3u; a++) {
            // frac = clamp(u) * res - floor: derivative res inside (0, 1), zero where clamped
            let u = pts[pi * 3u + a];
            if (u > 0.0 && u < 1.0) {
                gp[a] += s * dfrac[a] * resf;
            }
        }
        if (P.has_aw != 0u) {
            gaw[pi * P.nl + li] = dot * P.inv_g;
        }
    }
    for (var a = 0u; a < 3u; a++) {
        gpts[pi * 3u + a] = gp[a];
    }
}
