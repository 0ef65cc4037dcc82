// Alpha compositing forward (cpu/composite.rs `composite_forward`): one invocation per ray of n samples, the
// same loop in the same order. Writes the weights w (rays x n) and per ray [r, g, b, acc, expected, median,
// 0, 0]; expected and median are NaN where the CPU's are (stored as bits, not computed).

struct Params {
    rays: u32,
    n: u32,
    has_rgb: u32,
    _pad0: u32,
    bg0: f32,
    bg1: f32,
    bg2: f32,
    min_acc: f32,   // MEDIAN_MIN_ACC as f32
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> t: array<f32>;       // rays x (n + 1) edges
@group(0) @binding(2) var<storage, read> sigma: array<f32>;   // rays x n
@group(0) @binding(3) var<storage, read> rgb: array<f32>;     // rays x n x 3 (one dummy without colours)
@group(0) @binding(4) var<storage, read_write> w: array<f32>;
@group(0) @binding(5) var<storage, read_write> out: array<f32>;

fn nan_bits() -> f32 {
    return bitcast<f32>(0x7fc00000u);
}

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
    var acc_od = 0.0;
    var c: array<f32, 3>;
    var acc = 0.0;
    var tsum = 0.0;
    for (var i = 0u; i < n; i++) {
        let delta = t[tb + i + 1u] - t[tb + i];
        let od = sigma[sb + i] * delta;
        let trans = exp(-acc_od);
        let wi = trans * (1.0 - exp(-od));
        acc_od += od;
        w[sb + i] = wi;
        if (P.has_rgb != 0u) {
            for (var k = 0u; k < 3u; k++) {
                c[k] += wi * rgb[(sb + i) * 3u + k];
            }
        }
        acc += wi;
        tsum += wi * (t[tb + i] + t[tb + i + 1u]) * 0.5;
    }
    var median = nan_bits();
    if (acc >= P.min_acc) {
        let half_acc = 0.5 * acc;
        var cum = 0.0;
        for (var i = 0u; i < n; i++) {
            let wi = w[sb + i];
            let prev = cum;
            cum += wi;
            if (cum >= half_acc && wi > 0.0) {
                let f = max(min((half_acc - prev) / wi, 1.0), 0.0);
                median = t[tb + i] + f * (t[tb + i + 1u] - t[tb + i]);
                break;
            }
        }
    }
    for (var k = 0u; k < 3u; k++) {
        c[k] += (1.0 - acc) * bg[k];
    }
    var expected = nan_bits();
    if (acc > 0.0) {
        expected = tsum / acc;
    }
    let o = ray * 8u;
    out[o] = c[0];
    out[o + 1u] = c[1];
    out[o + 2u] = c[2];
    out[o + 3u] = acc;
    out[o + 4u] = expected;
    out[o + 5u] = median;
    out[o + 6u] = 0.0;
    out[o + 7u] = 0.0;
}
