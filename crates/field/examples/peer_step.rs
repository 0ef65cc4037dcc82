//! Times the canonical peer step and prints the phase breakdown (development aid; the benchmark is
//! `nevstereo bench field`).
fn main() {
    let steps = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(3);
    let b = nevstereo_field::bench::bench_peer(&nevstereo_field::peer::PeerConfig::default(), steps);
    println!("{}", serde_json::to_string(&b).unwrap_or_default());
}
