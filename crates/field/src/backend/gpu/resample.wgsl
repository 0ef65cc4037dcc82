// Proposal resampling (cpu/resample.rs `sample_intervals`): one invocation per ray, the CPU's inverse-CDF loops
// in the same order. From the step function s (rays x (m + 1)), w (rays x m) annealed as w^anneal, n centres at
// u_k = (k + jitter) / n, written as n + 1 edges into out (rays x (n + 1)). Scratch: rays x (m + 1 + n).

struct Params {
    rays: u32,
    m: u32,
    n: u32,
    _pad0: u32,
    anneal: f32,
    umax: f32,     // the CPU's 1 - 1e-7 in f32
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> s: array<f32>;        // rays x (m + 1)
@group(0) @binding(2) var<storage, read> w: array<f32>;        // rays x m
@group(0) @binding(3) var<storage, read> jitter: array<f32>;   // rays
@group(0) @binding(4) var<storage, read_write> out: array<f32>; // rays x (n + 1)
@group(0) @binding(5) var<storage, read_write> tmp: array<f32>; // rays x (m + 1 + n): CDF, centres

fn finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let ray = gid.x + gid.y * nwg.x * 256u;
    if (ray >= P.rays) {
        return;
    }
    let m = P.m;
    let n = P.n;
    let sb = ray * (m + 1u);
    let wb = ray * m;
    let cb = ray * (m + 1u + n);   // CDF, m + 1 values
    let kb = cb + m + 1u;          // centres, n values
    let ob = ray * (n + 1u);
    var tot = 0.0;
    tmp[cb] = 0.0;
    for (var i = 0u; i < m; i++) {
        let width = s[sb + i + 1u] - s[sb + i];
        var p = 0.0;
        if (width <= 0.0) {
            p = 0.0;
        } else if (P.anneal == 0.0) {
            p = 1.0;
        } else if (w[wb + i] > 0.0) {
            if (P.anneal == 1.0) {
                p = w[wb + i];   // powf(x, 1) is x on the CPU; pow on a GPU need not be exact
            } else {
                p = pow(w[wb + i], P.anneal);
            }
        }
        tot += p;
        tmp[cb + i + 1u] = tot;
    }
    if (tot <= 0.0 || !finite(tot)) {
        for (var i = 0u; i <= m; i++) {
            tmp[cb + i] = s[sb + i] - s[sb];
        }
        tot = s[sb + m] - s[sb];
    }
    let inv = 1.0 / tot;
    for (var i = 0u; i <= m; i++) {
        tmp[cb + i] = tmp[cb + i] * inv;
    }
    tmp[cb + m] = 1.0;
    var i = 0u;
    for (var k = 0u; k < n; k++) {
        let u = min((f32(k) + jitter[ray]) / f32(n), P.umax);
        while (i + 1u < m && tmp[cb + i + 1u] <= u) {
            i++;
        }
        let dc = tmp[cb + i + 1u] - tmp[cb + i];
        var f = 0.0;
        if (dc > 0.0) {
            f = clamp((u - tmp[cb + i]) / dc, 0.0, 1.0);
        }
        tmp[kb + k] = s[sb + i] + f * (s[sb + i + 1u] - s[sb + i]);
    }
    for (var k = 1u; k < n; k++) {
        out[ob + k] = 0.5 * (tmp[kb + k - 1u] + tmp[kb + k]);
    }
    if (n == 1u) {
        out[ob] = s[sb];
        out[ob + 1u] = s[sb + m];
    } else {
        out[ob] = clamp(2.0 * tmp[kb] - out[ob + 1u], 0.0, 1.0);
        out[ob + n] = clamp(2.0 * tmp[kb + n - 1u] - out[ob + n - 1u], 0.0, 1.0);
    }
    for (var k = 1u; k <= n; k++) {
        if (out[ob + k] < out[ob + k - 1u]) {
            out[ob + k] = out[ob + k - 1u];
        }
    }
}
