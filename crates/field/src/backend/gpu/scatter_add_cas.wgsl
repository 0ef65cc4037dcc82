// grad_add without float atomics: the f32 bits in an atomic<u32>, added in a compare-and-swap loop.

@group(0) @binding(5) var<storage, read_write> grad: array<atomic<u32>>;

fn grad_add(i: u32, v: f32) {
    var old = atomicLoad(&grad[i]);
    loop {
        let r = atomicCompareExchangeWeak(&grad[i], old, bitcast<u32>(bitcast<f32>(old) + v));
        if (r.exchanged) {
            break;
        }
        old = r.old_value;
    }
}
