// Shared by encode_forward.wgsl, encode_backward.wgsl and encode_backward_points.wgsl: the bindings common to
// them and the cell lookup of cpu/encode.rs (`cell_c` and `corner_weights`), operation for operation in the same
// order.

struct Params {
    rows: u32,      // output rows (points / group)
    group: u32,     // points per row
    nl: u32,        // levels
    features: u32,  // features per entry (1, 2, 4 or 8)
    npts: u32,      // points
    has_aw: u32,    // 1 when per-point per-level weights are bound
    inv_g: f32,     // 1 / group, computed on the host as the CPU does
    _pad0: u32,
    p0: u32,        // hash primes
    p1: u32,
    p2: u32,
    _pad1: u32,
}

struct Level {
    res: u32,
    entries: u32,
    offset: u32,    // first value of the level in the table
    hashed: u32,
}

struct Cell {
    idx: array<u32, 8>,
    w: array<f32, 8>,
    fr: array<f32, 3>,  // the fractional position in the cell (cpu: `Cell::frac`)
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var<storage, read> levels: array<Level>;
@group(0) @binding(2) var<storage, read> pts: array<f32>;   // x, y, z per point
@group(0) @binding(3) var<storage, read> aw: array<f32>;    // aw[point * nl + level] (one dummy when unused)

fn linear_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 256u;
}

fn cell(lvl: Level, pi: u32) -> Cell {
    let resf = f32(lvl.res);
    var p: array<u32, 3>;
    var fr: array<f32, 3>;
    for (var a = 0u; a < 3u; a++) {
        let x = min(max(pts[pi * 3u + a], 0.0), 1.0) * resf;
        var i = u32(x);
        var w = x - f32(i);
        if (i >= lvl.res) {
            i = lvl.res - 1u;
            w = 1.0;
        }
        p[a] = i;
        fr[a] = w;
    }
    var c: Cell;
    c.fr = fr;
    if (lvl.hashed != 0u) {
        let mask = lvl.entries - 1u;
        let x0 = p[0] * P.p0;
        let y0 = p[1] * P.p1;
        let z0 = p[2] * P.p2;
        let hx = array<u32, 2>(x0, x0 + P.p0);
        let hy = array<u32, 2>(y0, y0 + P.p1);
        let hz = array<u32, 2>(z0, z0 + P.p2);
        for (var k = 0u; k < 8u; k++) {
            c.idx[k] = (hx[k & 1u] ^ hy[(k >> 1u) & 1u] ^ hz[(k >> 2u) & 1u]) & mask;
        }
    } else {
        let s = lvl.res + 1u;
        let base = p[0] + p[1] * s + p[2] * s * s;
        let off = array<u32, 8>(0u, 1u, s, s + 1u, s * s, s * s + 1u, s * s + s, s * s + s + 1u);
        for (var k = 0u; k < 8u; k++) {
            c.idx[k] = base + off[k];
        }
    }
    let x1 = fr[0];
    let y1 = fr[1];
    let z1 = fr[2];
    let x0w = 1.0 - x1;
    let y0w = 1.0 - y1;
    let z0w = 1.0 - z1;
    let xy = array<f32, 4>(x0w * y0w, x1 * y0w, x0w * y1, x1 * y1);
    for (var k = 0u; k < 4u; k++) {
        c.w[k] = xy[k] * z0w;
        c.w[k + 4u] = xy[k] * z1;
    }
    return c;
}

// The weight of point `pi` at level `li` in its row's mean (cpu: `s`).
fn point_scale(pi: u32, li: u32) -> f32 {
    if (P.has_aw != 0u) {
        return aw[pi * P.nl + li] * P.inv_g;
    }
    return P.inv_g;
}
