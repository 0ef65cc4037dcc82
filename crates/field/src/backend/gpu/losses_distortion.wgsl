// Distortion loss (cpu/losses.rs `distortion`): one invocation per ray of n intervals, the CPU's O(n) loops in
// the same order. Adds scale * d loss / d w into g (rays x n), writes the loss per ray.

struct Params {
    rays: u32,
    n: u32,
    scale: f32,
    third: f32,        // f32 of 1/3, as the CPU's R::from_f64
    two_thirds: f32,   // f32 of 2/3
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> s: array<f32>;         // rays x (n + 1), sorted
@group(0) @binding(2) var<storage, read> w: array<f32>;         // rays x n
@group(0) @binding(3) var<storage, read_write> g: array<f32>;   // rays x n (added into)
@group(0) @binding(4) var<storage, read_write> loss: array<f32>; // rays

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let ray = gid.x + gid.y * nwg.x * 256u;
    if (ray >= P.rays) {
        return;
    }
    let n = P.n;
    let sb = ray * (n + 1u);
    let wb = ray * n;
    var tot_w = 0.0;
    var tot_wm = 0.0;
    for (var i = 0u; i < n; i++) {
        tot_w += w[wb + i];
        tot_wm += w[wb + i] * (s[sb + i] + s[sb + i + 1u]) * 0.5;
    }
    var wsum = 0.0;
    var wmsum = 0.0;
    var l = 0.0;
    for (var i = 0u; i < n; i++) {
        let wi = w[wb + i];
        let m = (s[sb + i] + s[sb + i + 1u]) * 0.5;
        let d = s[sb + i + 1u] - s[sb + i];
        let below = m * wsum - wmsum;
        let after_w = tot_w - wsum - wi;
        let after_wm = tot_wm - wmsum - wi * m;
        let above = after_wm - m * after_w;
        let inter = below + above;
        l += wi * inter + P.third * wi * wi * d;
        g[wb + i] += P.scale * (2.0 * inter + P.two_thirds * wi * d);
        wsum += wi;
        wmsum += wi * m;
    }
    loss[ray] = l;
}
