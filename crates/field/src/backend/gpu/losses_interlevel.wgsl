// ZipNeRF's spline interlevel loss (cpu/losses.rs `interlevel`): one invocation per ray for one proposal level,
// the CPU's loops in the same order (the NeRF CDF and its integral in a scratch buffer, rays x 2 (n + 1)).
// Adds scale * d loss / d w_prop into g (rays x m), writes the loss per ray.

struct Params {
    rays: u32,
    n: u32,        // NeRF intervals
    m: u32,        // proposal intervals
    _pad0: u32,
    radius: f32,
    eps: f32,
    scale: f32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> s_nerf: array<f32>;   // rays x (n + 1)
@group(0) @binding(2) var<storage, read> w_nerf: array<f32>;   // rays x n
@group(0) @binding(3) var<storage, read> s_prop: array<f32>;   // rays x (m + 1)
@group(0) @binding(4) var<storage, read> w_prop: array<f32>;   // rays x m
@group(0) @binding(5) var<storage, read_write> g: array<f32>;  // rays x m (added into)
@group(0) @binding(6) var<storage, read_write> loss: array<f32>; // rays
@group(0) @binding(7) var<storage, read_write> tmp: array<f32>;  // rays x 2 (n + 1): CDF, its integral

// Integral of the piecewise-linear CDF from s[0] to x (cpu `int_cdf`); sb: the ray's edges, cb: its CDF.
fn int_cdf(sb: u32, cb: u32, x: f32) -> f32 {
    let n = P.n;
    let ib = cb + n + 1u;
    if (x <= s_nerf[sb]) {
        return 0.0;
    }
    if (x >= s_nerf[sb + n]) {
        return tmp[ib + n] + (x - s_nerf[sb + n]) * tmp[cb + n];
    }
    var lo = 0u;
    var hi = n;
    while (hi - lo > 1u) {
        let mid = (lo + hi) / 2u;
        if (s_nerf[sb + mid] <= x) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let d = s_nerf[sb + lo + 1u] - s_nerf[sb + lo];
    var f = 0.0;
    if (d > 0.0) {
        f = (x - s_nerf[sb + lo]) / d;
    }
    let cx = tmp[cb + lo] + f * (tmp[cb + lo + 1u] - tmp[cb + lo]);
    return tmp[ib + lo] + (x - s_nerf[sb + lo]) * (tmp[cb + lo] + cx) * 0.5;
}

fn q(sb: u32, cb: u32, x: f32, inv: f32) -> f32 {
    return (int_cdf(sb, cb, x + P.radius) - int_cdf(sb, cb, x - P.radius)) * inv;
}

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let ray = gid.x + gid.y * nwg.x * 256u;
    if (ray >= P.rays) {
        return;
    }
    let n = P.n;
    let m = P.m;
    let sb = ray * (n + 1u);
    let wb = ray * n;
    let cb = ray * 2u * (n + 1u);
    let ib = cb + n + 1u;
    tmp[cb] = 0.0;
    tmp[ib] = 0.0;
    for (var i = 0u; i < n; i++) {
        tmp[cb + i + 1u] = tmp[cb + i] + w_nerf[wb + i];
        tmp[ib + i + 1u] = tmp[ib + i] + (s_nerf[sb + i + 1u] - s_nerf[sb + i]) * (tmp[cb + i] + tmp[cb + i + 1u]) * 0.5;
    }
    let inv = 1.0 / (P.radius + P.radius);
    let pb = ray * (m + 1u);
    let gb = ray * m;
    var l = 0.0;
    var qprev = q(sb, cb, s_prop[pb], inv);
    for (var j = 0u; j < m; j++) {
        let qn = q(sb, cb, s_prop[pb + j + 1u], inv);
        let wt = qn - qprev;
        qprev = qn;
        let r = wt - w_prop[gb + j];
        if (r > 0.0) {
            let den = w_prop[gb + j] + P.eps;
            l += r * r / den;
            g[gb + j] += P.scale * (-(r + r) / den - r * r / (den * den));
        }
    }
    loss[ray] = l;
}
