//! Times the canonical peer step and prints the phase breakdown (development aid: `cargo run --release -p
//! nevstereo-bench --example peer_step -- [steps]`; the benchmark is
//! `nevstereo bench field`). `PEER_LOG2T` overrides the table size (footprint experiments).
fn main() {
    let steps = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(3);
    let mut cfg = nevstereo_bench::peer_step::PeerConfig::default();
    if let Some(t) = std::env::var("PEER_LOG2T").ok().and_then(|s| s.parse().ok()) {
        cfg.log2_table = t;
    }
    let b = nevstereo_bench::field_step::bench_peer(&cfg, steps);
    println!("{}", serde_json::to_string(&b).unwrap_or_default());
}
