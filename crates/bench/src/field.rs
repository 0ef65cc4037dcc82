//! `nevstereo bench field`: training throughput of the radiance field, with the JAX peer in the same run.

use crate::field_step::{StepBench, bench_peer, bench_preset};
use crate::peer_seam::bench_peer_seam;
use crate::peer_step::PeerConfig;
use crate::peers;
use anyhow::{Context, Result};
use nevstereo_field::backend::gpu::select::{Chosen, choose, is_software};
use nevstereo_field::backend::gpu::{Gpu, GpuError};
use std::path::PathBuf;

/// Options of `bench field` (the CLI's `BenchFieldArgs` documents each).
#[derive(Clone, Debug)]
pub struct Options {
    /// `peer` (the canonical step of PEERS.md, with the JAX peer), a preset of the run configuration (`cpu`,
    /// `paper`, `nerfacto`, `test`: its `[field]` table through `nevstereo_pipeline::config::resolve`), or `all`
    /// (peer + cpu + paper).
    pub preset: String,
    /// Timed steps per workload.
    pub steps: usize,
    /// The peers' Python (`None`: `$NEVSTEREO_PYTHON`, else `python3`; see [`crate::peers::python`]).
    pub python: Option<PathBuf>,
    /// The peer script (default: `<shared>/peers/nerf_jax.py`).
    pub peer_script: Option<PathBuf>,
    /// Skip the JAX peer.
    pub no_peer: bool,
    /// Largest batch timed for a preset.
    pub max_batch: usize,
    /// Runs of the peer workload, each followed by a JAX run.
    pub repeats: usize,
    /// Print one JSON object on the last line.
    pub json: bool,
    /// Rays per step of the peer workload (the canonical step's 4096 unless set; a multiple of 32).
    pub peer_rays: usize,
    /// Where the step runs (`[field] backend` of the presets; the peer workload on the seam for a GPU).
    pub backend: nevstereo_field::config::BackendChoice,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            preset: "peer".into(),
            steps: 5,
            python: None,
            peer_script: None,
            no_peer: false,
            max_batch: 4096,
            repeats: 1,
            json: false,
            backend: nevstereo_field::config::BackendChoice::Cpu,
            peer_rays: PeerConfig::default().rays,
        }
    }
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

/// The JAX peer's JSON, or why it was not run (`Err`, not installed: the sentence for the JSON); `Ok(None)`
/// with `--no-peer`.
fn run_jax_peer(o: &Options, steps: usize) -> Result<Result<Option<serde_json::Value>, String>> {
    if o.no_peer {
        return Ok(Ok(None));
    }
    let python = peers::python(o.python.as_deref());
    let script = o.peer_script.clone().unwrap_or_else(|| peers::scripts_dir(None).join("nerf_jax.py"));
    if let Err(e) = peers::check_and_warn("JAX", &python, &script, peers::modules::JAX) {
        return Ok(Err(e));
    }
    Ok(Ok(Some(peers::run_jax(&python, &script, steps).context("the JAX peer")?)))
}

fn print_bench(b: &StepBench) {
    eprintln!(
        "{:>8}: {:.3} s/step, {:.0} rays/s, {:.0} samples/s ({} params, {} threads)",
        b.workload, b.median_step_s, b.rays_per_s, b.samples_per_s, b.params, b.threads
    );
}

/// The adapter's name and type.
fn adapter(g: &Gpu) -> String {
    format!("{} ({:?})", g.info.name, g.info.device_type)
}

/// Runs the benchmark.
pub fn run(args: &Options) -> Result<()> {
    let mut out = serde_json::Map::new();
    let presets: Vec<&str> =
        if args.preset == "all" { vec!["peer", "cpu", "paper"] } else { vec![args.preset.as_str()] };
    for p in presets {
        anyhow::ensure!(
            args.peer_rays > 0 && args.peer_rays.is_multiple_of(32),
            "--peer-rays must be a positive multiple of 32, got {}",
            args.peer_rays
        );
        if p == "peer"
            && let Chosen::Gpu(g) = choose(args.backend)?
        {
            // the canonical step on the GPU: a figure of its own, without the JAX peer (a CPU figure)
            let load = loadavg();
            // a batch whose buffers exceed the adapter's limits is refused before allocating: halve it (said, and
            // recorded) so that the bench runs on any adapter, a software one's 128 MiB bindings included
            let mut rays = args.peer_rays;
            let b = loop {
                let pc = PeerConfig { rays, ..Default::default() };
                match bench_peer_seam(g, &pc, args.steps, adapter(g)) {
                    Err(e @ GpuError::TooLarge { .. }) if rays >= 64 && rays.is_multiple_of(64) => {
                        eprintln!("     {e}: the peer batch halved from {rays} to {} rays", rays / 2);
                        rays /= 2;
                    }
                    r => break r?,
                }
            };
            print_bench(&b);
            let mut entry = serde_json::to_value(&b)?;
            entry["rays_asked"] = serde_json::json!(args.peer_rays);
            entry["backend"] = serde_json::json!(Chosen::Gpu(g).describe());
            entry["adapter"] = serde_json::json!(g.info.name);
            entry["software_device"] = serde_json::json!(is_software(&g.info));
            entry["loadavg_before"] = serde_json::json!(load);
            entry["loadavg_after"] = serde_json::json!(loadavg());
            if is_software(&g.info) {
                eprintln!("     {} is a software device: a correctness run, not a speed figure", g.info.name);
            }
            out.insert("peer".into(), entry);
        } else if p == "peer" {
            anyhow::ensure!(args.repeats >= 1, "--repeats must be at least 1");
            let mut runs = vec![];
            let mut benches = vec![];
            let mut jax_error = None;
            for _ in 0..args.repeats {
                let load = loadavg();
                let b = bench_peer(&PeerConfig { rays: args.peer_rays, ..Default::default() }, args.steps);
                print_bench(&b);
                let jax = match run_jax_peer(args, args.steps.max(3))? {
                    Ok(j) => j,
                    Err(e) => {
                        jax_error = Some(e);
                        None
                    }
                };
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
            if let Some(e) = jax_error {
                entry["jax_peer_error"] = serde_json::json!(e);
            }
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
            entry["backend"] = serde_json::json!("cpu");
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
            let mut cfg = nevstereo_pipeline::config::resolve(p, None, &[])?.field;
            cfg.backend = args.backend;
            let b = bench_preset(p, &cfg, args.steps, args.max_batch)?;
            print_bench(&b.step);
            eprintln!("          on {}", b.backend);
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
