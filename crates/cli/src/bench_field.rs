//! `nevstereo bench field`: training throughput of the radiance field, with the JAX peer in the same run.

use anyhow::{Context, Result};
use clap::Args;
use nevstereo_field::bench::{StepBench, bench_peer};
use nevstereo_field::peer::PeerConfig;
use std::path::PathBuf;
use std::process::Command;

/// Arguments of `bench field`.
#[derive(Args, Debug)]
pub struct BenchFieldArgs {
    /// Preset to benchmark: `peer` (the canonical step of PEERS.md, with the JAX peer), `cpu`, `paper`,
    /// `nerfacto`, `test`, or `all` (peer + cpu + paper).
    #[arg(long, default_value = "peer")]
    pub preset: String,
    /// Timed steps per workload.
    #[arg(long, default_value_t = 5)]
    pub steps: usize,
    /// Python interpreter with JAX for the peer.
    #[arg(long, default_value = "/tmp/peers-venv/bin/python")]
    pub python: PathBuf,
    /// The peer script (default: <shared>/peers/nerf_jax.py).
    #[arg(long)]
    pub peer_script: Option<PathBuf>,
    /// Skip the JAX peer.
    #[arg(long)]
    pub no_peer: bool,
    /// Largest batch timed for a preset (the paper's 65536-ray batch needs many GiB of activations).
    #[arg(long, default_value_t = 4096)]
    pub max_batch: usize,
    /// Runs of the peer workload, each followed by a JAX run (alternating, so both see the same load); the
    /// median of each and the median of the per-pair ratios are reported, with every run's figures.
    #[arg(long, default_value_t = 1)]
    pub repeats: usize,
    /// Print one JSON object on the last line.
    #[arg(long)]
    pub json: bool,
}

/// The 1-, 5- and 15-minute load averages (Linux `/proc/loadavg`), or `None` elsewhere.
fn loadavg() -> Option<[f64; 3]> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    let v: Vec<f64> = text.split_whitespace().take(3).filter_map(|t| t.parse().ok()).collect();
    (v.len() == 3).then(|| [v[0], v[1], v[2]])
}

fn median_of(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() { f64::NAN } else { v[v.len() / 2] }
}

fn run_jax_peer(args: &BenchFieldArgs, steps: usize) -> Result<Option<serde_json::Value>> {
    if args.no_peer {
        return Ok(None);
    }
    let has_jax =
        Command::new(&args.python).args(["-c", "import jax"]).output().map(|o| o.status.success()).unwrap_or(false);
    if !has_jax {
        tracing::warn!(
            "JAX peer not run: `{} -c 'import jax'` failed (install with /tmp/peers-venv/bin/pip install \"jax[cpu]\")",
            args.python.display()
        );
        return Ok(None);
    }
    let script =
        args.peer_script.clone().unwrap_or_else(|| nevstereo_io::shared::shared_dir().join("peers/nerf_jax.py"));
    anyhow::ensure!(
        script.exists(),
        "peer script {} not found (set NEVSTEREO_SHARED or --peer-script)",
        script.display()
    );
    let out = Command::new(&args.python)
        .arg(&script)
        .args(["--steps", &steps.to_string()])
        .output()
        .with_context(|| format!("running {}", script.display()))?;
    anyhow::ensure!(out.status.success(), "JAX peer failed: {}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().rev().find(|l| l.trim_start().starts_with('{')).context("JAX peer printed no JSON")?;
    Ok(Some(serde_json::from_str(line).context("parsing the JAX peer's JSON")?))
}

fn print_bench(b: &StepBench) {
    eprintln!(
        "{:>8}: {:.3} s/step, {:.0} rays/s, {:.0} samples/s ({} params, {} threads)",
        b.workload, b.median_step_s, b.rays_per_s, b.samples_per_s, b.params, b.threads
    );
}

/// Runs the benchmark.
pub fn run(args: BenchFieldArgs) -> Result<()> {
    let mut out = serde_json::Map::new();
    let presets: Vec<&str> =
        if args.preset == "all" { vec!["peer", "cpu", "paper"] } else { vec![args.preset.as_str()] };
    for p in presets {
        if p == "peer" {
            anyhow::ensure!(args.repeats >= 1, "--repeats must be at least 1");
            let mut runs = vec![];
            let mut benches = vec![];
            for _ in 0..args.repeats {
                let load = loadavg();
                let b = bench_peer(&PeerConfig::default(), args.steps);
                print_bench(&b);
                let jax = run_jax_peer(&args, args.steps.max(3))?;
                let js = jax.as_ref().and_then(|j| j.get("samples_per_s")).and_then(|v| v.as_f64());
                if let (Some(j), Some(js)) = (&jax, js) {
                    eprintln!(
                        "     jax: {:.3} s/step, {:.0} samples/s; ratio {:.2}x (load {:?})",
                        j["median_step_s"].as_f64().unwrap_or(f64::NAN),
                        js,
                        b.samples_per_s / js,
                        load
                    );
                }
                runs.push(serde_json::json!({
                    "samples_per_s": b.samples_per_s,
                    "median_step_s": b.median_step_s,
                    "jax_samples_per_s": js,
                    "ratio_vs_jax": js.map(|j| b.samples_per_s / j),
                    "loadavg_before": load,
                }));
                benches.push((b, jax));
            }
            // the run with the median own throughput carries the detailed figures
            let mut order: Vec<usize> = (0..benches.len()).collect();
            order.sort_by(|&a, &b| benches[a].0.samples_per_s.total_cmp(&benches[b].0.samples_per_s));
            let (b, jax) = &benches[order[order.len() / 2]];
            let mut entry = serde_json::to_value(b)?;
            entry["jax_peer"] = jax.clone().unwrap_or(serde_json::Value::Null);
            if jax.is_some() {
                let ratios: Vec<f64> = runs.iter().filter_map(|r| r["ratio_vs_jax"].as_f64()).collect();
                let jaxs: Vec<f64> = runs.iter().filter_map(|r| r["jax_samples_per_s"].as_f64()).collect();
                entry["ratio_vs_jax"] = serde_json::json!(median_of(ratios));
                entry["jax_median_samples_per_s"] = serde_json::json!(median_of(jaxs));
            }
            entry["median_samples_per_s"] =
                serde_json::json!(median_of(benches.iter().map(|(b, _)| b.samples_per_s).collect()));
            entry["runs"] = serde_json::Value::Array(runs);
            entry["loadavg_after"] = serde_json::json!(loadavg());
            if args.repeats > 1 {
                eprintln!(
                    "  median of {} runs: {:.0} samples/s, ratio {:.2}x",
                    args.repeats,
                    entry["median_samples_per_s"].as_f64().unwrap_or(f64::NAN),
                    entry["ratio_vs_jax"].as_f64().unwrap_or(f64::NAN)
                );
            }
            out.insert("peer".into(), entry);
        } else {
            let cfg = nevstereo_pipeline::resolve(p, None, &[])?.field;
            let b = nevstereo_field::bench::bench_preset(p, &cfg, args.steps, args.max_batch)?;
            print_bench(&b.step);
            eprintln!(
                "          render {:.0} rays/s; params+grad+Adam {:.1} MiB (fits 2 GiB: {})",
                b.render_rays_per_s,
                b.training_state_bytes as f64 / (1 << 20) as f64,
                b.fits_2gib
            );
            out.insert(p.to_string(), serde_json::to_value(&b)?);
        }
    }
    if args.json {
        println!("{}", serde_json::Value::Object(out));
    }
    Ok(())
}
