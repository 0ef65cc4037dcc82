//! Quick training-step timing without the CLI: `cargo run --release -p nevstereo-field --example step_bench --
//! [peer|cpu|paper|test] [steps] [max_batch]`. Prints one JSON object (the same figures as `nevstereo bench field`,
//! without the JAX peer).

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let what = args.get(1).map(String::as_str).unwrap_or("peer");
    let steps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(3);
    let max_batch: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(4096);
    let json = if what == "peer" {
        let b = nevstereo_field::bench::bench_peer(&nevstereo_field::peer::PeerConfig::default(), steps);
        serde_json::to_string(&b)
    } else {
        let text = match what {
            "cpu" => include_str!("../../../presets/cpu.toml"),
            "test" => include_str!("../../../presets/test.toml"),
            "paper" => "",
            _ => {
                eprintln!("unknown preset '{what}' (peer, cpu, paper, test)");
                std::process::exit(2);
            }
        };
        let table: toml::Table = toml::from_str(text).expect("preset TOML");
        let cfg: nevstereo_field::FieldConfig =
            table.get("field").cloned().map(|v| v.try_into().expect("[field] table")).unwrap_or_default();
        match nevstereo_field::bench::bench_preset(what, &cfg, steps, max_batch) {
            Ok(b) => serde_json::to_string(&b),
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(2);
            }
        }
    };
    match json {
        Ok(s) => println!("{s}"),
        Err(e) => eprintln!("{e}"),
    }
}
