//! The configuration flags every command shares (`--preset`, `--config`, `--set`) and `nevstereo config show`.
//! They all go through the one resolver, `nevstereo_pipeline::config::resolve_with_sources`.

use anyhow::Result;
use clap::Args;
use nevstereo_pipeline::RunConfig;
use nevstereo_pipeline::config::{PRESETS, Resolved, Source, resolve_with_sources};
use std::path::PathBuf;

/// `--preset P --config FILE --set table.key=value`.
#[derive(Args, Debug, Clone, Default)]
pub struct ConfigArgs {
    /// Preset the configuration starts from: cpu (2 cores, images up to 320 px), test (tiny, for CI), paper (the
    /// paper's sizes and its learned matcher; needs a GPU to be practical), nerfacto, gpu (the paper's field on
    /// a GPU adapter in 4096-ray batches, the built-in matcher). Default: cpu for run, demo and train; none (the
    /// stages' defaults, the paper's values) for the single-stage commands.
    #[arg(long, value_parser = PRESETS)]
    pub preset: Option<String>,
    /// A TOML file with one table per stage (`[field]`, `[mvcg]`, `[matcher]`, ...) over the preset
    /// (`nevstereo config show` lists every table and key).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override one value, `--set table.key=value` (TOML value, e.g. `--set field.iters=2000`,
    /// `--set matcher.kind=onnx`); repeatable, applied last.
    #[arg(long = "set", value_name = "TABLE.KEY=VALUE")]
    pub sets: Vec<String>,
}

impl ConfigArgs {
    /// The preset in force.
    pub fn preset_or<'a>(&'a self, default: &'a str) -> &'a str {
        self.preset.as_deref().unwrap_or(default)
    }

    /// Resolves preset (`--preset`, else `default_preset`; `None`: the stages' defaults) <- file <- `extra`
    /// (flags of the command that are shorthands for a `--set`) <- `--set`.
    pub fn resolve_with(&self, default_preset: Option<&str>, extra: &[String]) -> Result<Resolved> {
        let sets: Vec<String> = extra.iter().chain(&self.sets).cloned().collect();
        resolve_with_sources(self.preset.as_deref().or(default_preset), self.config.as_deref(), &sets)
    }

    /// The resolved configuration.
    pub fn resolve(&self, default_preset: Option<&str>) -> Result<RunConfig> {
        Ok(self.resolve_with(default_preset, &[])?.config)
    }
}

/// Arguments of `nevstereo config`.
#[derive(clap::Subcommand, Debug)]
pub enum ConfigCmd {
    /// Print the resolved configuration: every table and key of every stage, with its value and where it came
    /// from (default / preset / file / --set). Without `--preset`: the stages' defaults.
    Show(ShowArgs),
}

/// Arguments of `nevstereo config show`.
#[derive(Args, Debug)]
pub struct ShowArgs {
    #[command(flatten)]
    pub cfg: ConfigArgs,
    /// Only this table (e.g. `mvcg`, `field`, `field.nerf_grid`).
    #[arg(long)]
    pub table: Option<String>,
    /// Print one JSON object: `{"preset": P, "values": {key: value}, "sources": {key: source}}`.
    #[arg(long)]
    pub json: bool,
}

/// Runs `nevstereo config`.
pub fn run(c: ConfigCmd) -> Result<()> {
    let ConfigCmd::Show(a) = c;
    let r = a.cfg.resolve_with(None, &[])?;
    let values = serde_json::to_value(&r.config)?;
    let mut rows: Vec<(String, serde_json::Value, Source)> = r
        .sources
        .iter()
        .filter(|(k, _)| k.as_str() != "preset")
        .map(|(k, s)| (k.clone(), pointer(&values, k).cloned().unwrap_or(serde_json::Value::Null), *s))
        .collect();
    // a table's own keys first, then its sub-tables
    rows.sort_by(|a, b| {
        let split = |k: &str| k.rsplit_once('.').map(|(t, k)| (t.to_string(), k.to_string())).unwrap_or_default();
        split(&a.0).cmp(&split(&b.0))
    });
    if let Some(t) = &a.table {
        let prefix = format!("{t}.");
        rows.retain(|(k, _, _)| k.starts_with(&prefix));
        if rows.is_empty() {
            let tables: std::collections::BTreeSet<&str> =
                r.sources.keys().filter_map(|k| k.split_once('.').map(|(t, _)| t)).collect();
            anyhow::bail!("no table '{t}'; the tables are: {}", tables.into_iter().collect::<Vec<_>>().join(", "));
        }
    }
    if a.json {
        let vals: serde_json::Map<String, serde_json::Value> =
            rows.iter().map(|(k, v, _)| (k.clone(), v.clone())).collect();
        let srcs: serde_json::Map<String, serde_json::Value> =
            rows.iter().map(|(k, _, s)| (k.clone(), serde_json::to_value(s).unwrap_or_default())).collect();
        println!("{}", serde_json::json!({"preset": r.config.preset, "values": vals, "sources": srcs}));
        return Ok(());
    }
    println!("# nevstereo configuration, preset '{}' (source after each value)", r.config.preset);
    let mut table = String::new();
    for (k, v, s) in &rows {
        let (t, key) = k.rsplit_once('.').unwrap_or(("", k));
        if t != table {
            println!("\n[{t}]");
            table = t.to_string();
        }
        let shown = match v {
            serde_json::Value::Null => "(unset)".to_string(),
            other => toml_value(other),
        };
        println!("{:<48} # {}", format!("{key} = {shown}"), s.label());
    }
    Ok(())
}

fn pointer<'a>(v: &'a serde_json::Value, dotted: &str) -> Option<&'a serde_json::Value> {
    v.pointer(&format!("/{}", dotted.replace('.', "/")))
}

/// A JSON value written as TOML (strings quoted, arrays inline).
fn toml_value(v: &serde_json::Value) -> String {
    match toml::Value::try_from(v) {
        Ok(t) => t.to_string(),
        Err(_) => v.to_string(),
    }
}
