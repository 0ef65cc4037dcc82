//! The run configuration: one table per stage, composed from a preset (`presets/*.toml`), an optional
//! `--config FILE` and `--set stage.key=value` overrides.

use anyhow::{Context, Result, bail};
use nevstereo_field::FieldConfig;
use nevstereo_fusion::{AlignConfig, CompletionConfig, MeshConfig, TsdfConfig};
use nevstereo_mvcg::MvcgConfig;
use nevstereo_stereo::SgmConfig;
use nevstereo_stereo::rig::PairConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Stage 0: ingest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IngestConfig {
    /// Images wider than this are downscaled (0 = keep the size).
    pub max_width: u32,
    /// Every `holdout`-th frame is held out for novel-view evaluation when the data set has no split (0 = none).
    pub holdout: usize,
}

impl Default for IngestConfig {
    fn default() -> Self {
        Self { max_width: 640, holdout: 8 }
    }
}

/// Which stereo matcher the R1/R2 stereo stages use.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MatcherConfig {
    /// `sgm` (built in) or `onnx` (a learned model such as FoundationStereo through ONNX Runtime).
    pub kind: String,
    /// The `.onnx` model for `kind = "onnx"`.
    pub model: Option<PathBuf>,
    /// Semi-Global Matching settings.
    pub sgm: SgmConfig,
    /// Use pixels that the matcher filled by post-processing (marked apart from matched pixels) as depth.
    pub use_filled: bool,
}

impl Default for MatcherConfig {
    fn default() -> Self {
        Self { kind: "sgm".into(), model: None, sgm: SgmConfig::default(), use_filled: false }
    }
}

/// TSDF settings whose voxel size is relative to the scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FusionStageConfig {
    /// Voxel size = scene extent (robust bounding-box diagonal of the fused depth points) / this.
    pub voxels_per_extent: f64,
    /// The volume settings (its `voxel_size`, `min_depth` and `max_depth` are set from the scene).
    pub tsdf: TsdfConfig,
    /// Mesh extraction.
    pub mesh: MeshConfig,
}

impl Default for FusionStageConfig {
    fn default() -> Self {
        Self { voxels_per_extent: 384.0, tsdf: TsdfConfig::default(), mesh: MeshConfig::default() }
    }
}

/// Multi-view confidence of the final depth maps and which pixels the mesh fuses **[defined here]**: the
/// voting of Mv-CG (SPEC.md section 7) run once on the R2 stereo depth with the refined poses, with its own
/// thresholds. The final depth of a 2-core run is a few pixels of disparity at the far surfaces, its noise is a
/// few percent; Mv-CG's final thresholds (1%, 1 px) would reject most of it. The `[final_confidence]` table is
/// Mv-CG's stage-level vote thresholds and `min_votes` rule ([`nevstereo_mvcg::confidence()`]).
pub type FinalConfidenceConfig = nevstereo_mvcg::VoteThresholds;

/// The whole run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// Preset the config started from.
    pub preset: String,
    pub ingest: IngestConfig,
    pub sfm: crate::sfm::SfmConfig,
    /// The radiance field (coarse and refined fields use the same configuration, SPEC.md section 9).
    pub field: FieldConfig,
    pub pairs: PairConfig,
    pub matcher: MatcherConfig,
    pub mvcg: MvcgConfig,
    /// Completion (SPEC.md section 8): TSDF of the Mv-CG depth, ray casting, alignment, d^ and sigma.
    pub completion: FusionStageConfig,
    pub completion_depth: CompletionConfig,
    /// Multi-view confidence of the final depth (which pixels the mesh fuses).
    pub final_confidence: FinalConfidenceConfig,
    /// The final TSDF mesh (SPEC.md section 10).
    pub mesh: FusionStageConfig,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            preset: "paper".into(),
            ingest: IngestConfig::default(),
            sfm: Default::default(),
            field: FieldConfig::default(),
            pairs: PairConfig::default(),
            matcher: MatcherConfig::default(),
            mvcg: MvcgConfig::default(),
            completion: FusionStageConfig::default(),
            completion_depth: CompletionConfig { align: AlignConfig::default(), ..Default::default() },
            final_confidence: FinalConfidenceConfig::default(),
            mesh: FusionStageConfig::default(),
        }
    }
}

/// The text of a built-in preset.
pub fn preset_text(name: &str) -> Result<&'static str> {
    Ok(match name {
        "paper" => include_str!("../../../presets/paper.toml"),
        "nerfacto" => include_str!("../../../presets/nerfacto.toml"),
        "cpu" => include_str!("../../../presets/cpu.toml"),
        "test" => include_str!("../../../presets/test.toml"),
        _ => bail!("unknown preset '{name}' (paper, nerfacto, cpu, test)"),
    })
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

/// Resolves the configuration: defaults <- preset <- `config` file <- `sets` (`stage.key=value`, TOML values).
pub fn resolve(preset: &str, config: Option<&Path>, sets: &[String]) -> Result<RunConfig> {
    let mut t: toml::Table = toml::from_str(preset_text(preset)?).with_context(|| format!("preset {preset}"))?;
    if let Some(p) = config {
        let text = std::fs::read_to_string(p).with_context(|| format!("reading config {}", p.display()))?;
        let o: toml::Table = toml::from_str(&text).with_context(|| format!("{}: invalid TOML", p.display()))?;
        merge(&mut t, o);
    }
    for s in sets {
        let (k, v) = s.split_once('=').with_context(|| format!("--set '{s}': expected stage.key=value"))?;
        let value: toml::Value = toml::from_str::<toml::Table>(&format!("x = {v}"))
            .ok()
            .and_then(|mut tb| tb.remove("x"))
            .unwrap_or_else(|| toml::Value::String(v.to_string()));
        let mut parts: Vec<&str> = k.trim().split('.').collect();
        let last = parts.pop().context("empty key")?;
        let mut cur = &mut t;
        for p in parts {
            cur = cur
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(Default::default()))
                .as_table_mut()
                .with_context(|| format!("--set '{s}': '{p}' is not a table"))?;
        }
        cur.insert(last.to_string(), value);
    }
    t.insert("preset".into(), toml::Value::String(preset.into()));
    let cfg: RunConfig = toml::Value::Table(t).try_into().context("invalid run configuration")?;
    cfg.field.validate().map_err(|e| anyhow::anyhow!("field: {}", e.0))?;
    cfg.mvcg.validate()?;
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_resolve_and_overrides_apply() {
        for p in ["paper", "cpu", "test", "nerfacto"] {
            resolve(p, None, &[]).unwrap_or_else(|e| panic!("preset {p}: {e:#}"));
        }
        let c = resolve("test", None, &["field.iters=7".into(), "ingest.max_width=99".into()]).unwrap();
        assert_eq!(c.field.iters, 7);
        assert_eq!(c.ingest.max_width, 99);
        assert!(resolve("test", None, &["nonsense.key=1".into()]).is_err());
        assert!(resolve("nope", None, &[]).is_err());
    }
}
