// Alpha compositing backward (cpu/composite.rs `composite_backward`): one invocation per ray, the same loops
// in the same order (the optical depth summed forwards into g_sigma as scratch, then the suffix sums).

struct Params {
    rays: u32,
    n: u32,
    has_rgb: u32,
    has_gw: u32,
    has_gc: u32,
    bg0: f32,
    bg1: f32,
    bg2: f32,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> t: array<f32>;       // rays x (n + 1)
@group(0) @binding(2) var<storage, read> sigma: array<f32>;   // rays x n
@group(0) @binding(3) var<storage, read> rgb: array<f32>;     // rays x n x 3 (dummy without colours)
@group(0) @binding(4) var<storage, read> w: array<f32>;       // the forward's weights
@group(0) @binding(5) var<storage, read> g_rgb: array<f32>;   // rays x 3
@group(0) @binding(6) var<storage, read> g_w: array<f32>;     // rays x n extra weight gradients (or dummy)
@group(0) @binding(7) var<storage, read_write> g_sigma: array<f32>;
@group(0) @binding(8) var<storage, read_write> g_c: array<f32>; // rays x n x 3 (or dummy)

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let ray = gid.x + gid.y * nwg.x * 256u;
    if (ray >= P.rays) {
        return;
    }
    let n = P.n;
    let tb = ray * (n + 1u);
    let sb = ray * n;
    let bg = array<f32, 3>(P.bg0, P.bg1, P.bg2);
    let gr = array<f32, 3>(g_rgb[ray * 3u], g_rgb[ray * 3u + 1u], g_rgb[ray * 3u + 2u]);
    if (P.has_gc != 0u) {
        for (var i = 0u; i < n; i++) {
            for (var k = 0u; k < 3u; k++) {
                g_c[(sb + i) * 3u + k] = gr[k] * w[sb + i];
            }
        }
    }
    var od = 0.0;
    for (var k = 0u; k < n; k++) {
        od += sigma[sb + k] * (t[tb + k + 1u] - t[tb + k]);
        g_sigma[sb + k] = od;
    }
    var suffix = 0.0;
    for (var kk = n; kk > 0u; kk--) {
        let k = kk - 1u;
        let delta = t[tb + k + 1u] - t[tb + k];
        let tnext = exp(-g_sigma[sb + k]);
        var gk = 0.0;
        if (P.has_gw != 0u) {
            gk = g_w[sb + k];
        }
        if (P.has_rgb != 0u) {
            for (var j = 0u; j < 3u; j++) {
                gk += gr[j] * (rgb[(sb + k) * 3u + j] - bg[j]);
            }
        } else {
            for (var j = 0u; j < 3u; j++) {
                gk -= gr[j] * bg[j];
            }
        }
        g_sigma[sb + k] = delta * (gk * tnext - suffix);
        suffix += gk * w[sb + k];
    }
}
