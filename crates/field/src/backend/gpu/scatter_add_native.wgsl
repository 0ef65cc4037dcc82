// grad_add with native float atomics (needs Features::SHADER_FLOAT32_ATOMIC; no `enable` directive in naga).

@group(0) @binding(5) var<storage, read_write> grad: array<atomic<f32>>;

fn grad_add(i: u32, v: f32) {
    atomicAdd(&grad[i], v);
}
