// Colour losses (cpu/losses.rs `charbonnier` and `squared`): one invocation per ray, the same loops in the same
// order. Writes the Charbonnier gradient (scaled) into g (rays x 3) and per ray [charbonnier, squared] into
// loss (rays x 2).

struct Params {
    rays: u32,
    _pad0: u32,
    eps: f32,
    scale: f32,
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> pred: array<f32>;     // rays x 3
@group(0) @binding(2) var<storage, read> tgt: array<f32>;   // rays x 3
@group(0) @binding(3) var<storage, read_write> g: array<f32>;  // rays x 3
@group(0) @binding(4) var<storage, read_write> loss: array<f32>; // rays x 2

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let ray = gid.x + gid.y * nwg.x * 256u;
    if (ray >= P.rays) {
        return;
    }
    var l = 0.0;
    var sq = 0.0;
    for (var k = 0u; k < 3u; k++) {
        let r = pred[ray * 3u + k] - tgt[ray * 3u + k];
        let v = sqrt(r * r + P.eps * P.eps);
        l += v;
        g[ray * 3u + k] = P.scale * r / v;
        sq += r * r;
    }
    loss[ray * 2u] = l;
    loss[ray * 2u + 1u] = sq;
}
