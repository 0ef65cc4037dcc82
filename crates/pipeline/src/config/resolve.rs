//! The one resolver: defaults <- preset <- `--config FILE` (TOML) <- `--set table.key=value`.
//!
//! Every layer is checked against the schema of [`RunConfig`] (its default value) before it is applied: an
//! unknown table or key names itself and lists the valid ones, a value of the wrong type names the key and the
//! expected type. The resolved configuration is validated by the stages' own `validate`.

use super::RunConfig;
use anyhow::{Context, Result, bail};
use serde::Serialize;
use serde_json::Value as Json;
use std::collections::BTreeMap;
use std::path::Path;

/// The built-in presets, in the order `--help` lists them.
pub const PRESETS: [&str; 5] = ["cpu", "test", "paper", "nerfacto", "gpu"];

/// The `preset` of a configuration resolved without one (the stages' defaults).
pub const NO_PRESET: &str = "none";

/// Where a resolved value came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// The stage's default (its config type's `Default`).
    Default,
    /// The preset.
    Preset,
    /// The `--config` file.
    File,
    /// A `--set` override.
    Set,
}

impl Source {
    /// The name `config show` prints.
    pub fn label(self) -> &'static str {
        match self {
            Source::Default => "default",
            Source::Preset => "preset",
            Source::File => "file",
            Source::Set => "--set",
        }
    }
}

/// A resolved configuration with the source of every value (dotted keys; arrays are single values).
#[derive(Clone, Debug)]
pub struct Resolved {
    pub config: RunConfig,
    pub sources: BTreeMap<String, Source>,
}

/// The text of a built-in preset.
pub fn preset_text(name: &str) -> Result<&'static str> {
    Ok(match name {
        "paper" => include_str!("../../../../presets/paper.toml"),
        "nerfacto" => include_str!("../../../../presets/nerfacto.toml"),
        "cpu" => include_str!("../../../../presets/cpu.toml"),
        "test" => include_str!("../../../../presets/test.toml"),
        "gpu" => include_str!("../../../../presets/gpu.toml"),
        _ => bail!("unknown preset '{name}' (valid: {})", PRESETS.join(", ")),
    })
}

/// Resolves the configuration: defaults <- preset <- `config` file <- `sets` (`table.key=value`, TOML values).
pub fn resolve(preset: &str, config: Option<&Path>, sets: &[String]) -> Result<RunConfig> {
    Ok(resolve_with_sources(Some(preset), config, sets)?.config)
}

/// [`resolve`], with the source of every value; without a preset the stages' defaults are the base.
pub fn resolve_with_sources(preset: Option<&str>, config: Option<&Path>, sets: &[String]) -> Result<Resolved> {
    let schema = serde_json::to_value(RunConfig::default()).context("serialising the default configuration")?;
    let mut merged = toml::Table::new();
    let mut layers: Vec<(Source, BTreeMap<String, ()>)> = vec![];

    if let Some(preset) = preset {
        let p: toml::Table =
            toml::from_str(preset_text(preset)?).with_context(|| format!("preset {preset}: invalid TOML"))?;
        check(&p, &schema, "", &format!("preset {preset}"))?;
        layers.push((Source::Preset, leaves(&p)));
        merge(&mut merged, p);
    }

    if let Some(path) = config {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading config {}", path.display()))?;
        let f: toml::Table = toml::from_str(&text).with_context(|| format!("{}: invalid TOML", path.display()))?;
        check(&f, &schema, "", &path.display().to_string())?;
        layers.push((Source::File, leaves(&f)));
        merge(&mut merged, f);
    }

    let mut s = toml::Table::new();
    for set in sets {
        let one = parse_set(set, &schema)?;
        merge(&mut s, one);
    }
    layers.push((Source::Set, leaves(&s)));
    merge(&mut merged, s);

    merged.insert("preset".into(), toml::Value::String(preset.unwrap_or(NO_PRESET).into()));
    let config: RunConfig = serde_path_to_error::deserialize(toml::Value::Table(merged)).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner().to_string();
        let first = inner.lines().find(|l| !l.trim().is_empty()).unwrap_or("").trim().to_string();
        anyhow::anyhow!("invalid configuration value at '{path}': {first}")
    })?;
    config.validate()?;

    let resolved = serde_json::to_value(&config)?;
    let mut sources = BTreeMap::new();
    for key in json_leaves(&resolved, "") {
        let src = layers.iter().rev().find(|(_, keys)| covered(keys, &key)).map(|(s, _)| *s).unwrap_or(Source::Default);
        sources.insert(key, src);
    }
    sources.insert("preset".into(), Source::Preset);
    Ok(Resolved { config, sources })
}

/// True when `key` or one of its parents is in `keys`.
fn covered(keys: &BTreeMap<String, ()>, key: &str) -> bool {
    let mut k = key;
    loop {
        if keys.contains_key(k) {
            return true;
        }
        match k.rfind('.') {
            Some(i) => k = &k[..i],
            None => return false,
        }
    }
}

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// The dotted keys of a layer's leaves (arrays are leaves).
fn leaves(t: &toml::Table) -> BTreeMap<String, ()> {
    let v = serde_json::to_value(t).expect("a TOML table is JSON");
    json_leaves(&v, "").into_iter().map(|k| (k, ())).collect()
}

/// The dotted keys of a JSON object's leaves (arrays and nulls are leaves).
pub(crate) fn json_leaves(v: &Json, prefix: &str) -> Vec<String> {
    match v {
        Json::Object(m) => m
            .iter()
            .flat_map(|(k, v)| json_leaves(v, &if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") }))
            .collect(),
        _ => vec![prefix.to_string()],
    }
}

fn kind_of_json(v: &Json) -> &'static str {
    match v {
        Json::Null => "optional value",
        Json::Bool(_) => "boolean",
        Json::Number(n) if n.is_f64() => "number",
        Json::Number(_) => "integer",
        Json::String(_) => "string",
        Json::Array(_) => "array",
        Json::Object(_) => "table",
    }
}

fn kind_of_toml(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::String(_) => "string",
        toml::Value::Integer(_) => "integer",
        toml::Value::Float(_) => "number",
        toml::Value::Boolean(_) => "boolean",
        toml::Value::Datetime(_) => "date",
        toml::Value::Array(_) => "array",
        toml::Value::Table(_) => "table",
    }
}

/// Checks a layer's keys and value types against the schema; `origin` names the layer in errors.
fn check(t: &toml::Table, schema: &Json, prefix: &str, origin: &str) -> Result<()> {
    let Json::Object(fields) = schema else { return Ok(()) };
    for (k, v) in t {
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        if k == "preset" && prefix.is_empty() {
            bail!("{origin}: 'preset' is chosen with --preset, not inside a configuration");
        }
        let Some(s) = fields.get(k) else {
            let table = if prefix.is_empty() { "the configuration".to_string() } else { format!("[{prefix}]") };
            let valid: Vec<&str> = fields.keys().map(String::as_str).filter(|n| *n != "preset").collect();
            bail!("{origin}: unknown key '{key}'; the valid keys of {table} are: {}", valid.join(", "));
        };
        check_value(v, s, &key, origin)?;
    }
    Ok(())
}

fn check_value(v: &toml::Value, s: &Json, key: &str, origin: &str) -> Result<()> {
    let ok = match (s, v) {
        (Json::Null, _) => true,
        (Json::Object(_), toml::Value::Table(sub)) => return check(sub, s, key, origin),
        (Json::Bool(_), toml::Value::Boolean(_)) => true,
        (Json::Number(_), toml::Value::Integer(_)) => true,
        (Json::Number(n), toml::Value::Float(_)) => n.is_f64(),
        (Json::String(_), toml::Value::String(_)) => true,
        (Json::Array(_), toml::Value::Array(_)) => true,
        _ => false,
    };
    if !ok {
        let shown = match v {
            toml::Value::String(s) => format!("'{s}'"),
            other => other.to_string(),
        };
        let hint = match (s, v) {
            (Json::Number(_), toml::Value::String(_)) => " (not a valid TOML number: out of range or mistyped?)",
            _ => "",
        };
        bail!("{origin}: '{key}' expects {} {}, got {} {shown}{hint}", article(s), kind_of_json(s), kind_of_toml(v));
    }
    Ok(())
}

fn article(s: &Json) -> &'static str {
    match s {
        Json::Array(_) | Json::Object(_) => "an",
        Json::Number(n) if !n.is_f64() => "an",
        Json::Null => "an",
        _ => "a",
    }
}

/// One `--set table.key=value` as a nested TOML table (the value is TOML; a bare word is a string).
fn parse_set(set: &str, schema: &Json) -> Result<toml::Table> {
    let (k, v) = set.split_once('=').with_context(|| format!("--set '{set}': expected table.key=value"))?;
    let k = k.trim();
    if k.is_empty() || k.split('.').any(str::is_empty) {
        bail!("--set '{set}': expected table.key=value");
    }
    if !k.contains('.') && schema.get(k).is_some_and(Json::is_object) {
        bail!("--set '{set}': '{k}' is a table; set one of its keys, e.g. {k}.KEY=VALUE");
    }
    let value: toml::Value = toml::from_str::<toml::Table>(&format!("x = {v}"))
        .ok()
        .and_then(|mut tb| tb.remove("x"))
        .unwrap_or_else(|| toml::Value::String(v.to_string()));
    let mut t = toml::Table::new();
    let parts: Vec<&str> = k.split('.').collect();
    let mut cur = &mut t;
    for p in &parts[..parts.len() - 1] {
        cur = cur
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()))
            .as_table_mut()
            .expect("just inserted a table");
    }
    cur.insert(parts[parts.len() - 1].to_string(), value);
    check(&t, schema, "", &format!("--set '{set}'"))?;
    Ok(t)
}
