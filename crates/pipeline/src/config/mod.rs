//! The run configuration: the one configuration of every command, a table per stage. [`resolve`] composes it
//! from the stages' defaults, a preset (`presets/*.toml`), an optional `--config FILE` (TOML) and
//! `--set table.key=value` overrides; [`resolve_with_sources`] also says where every value came from
//! (`nevstereo config show`).

mod resolve;

pub use resolve::{NO_PRESET, PRESETS, Resolved, Source, preset_text, resolve, resolve_with_sources};

use nevstereo_field::FieldConfig;
use nevstereo_fusion::{AlignConfig, CompletionConfig, MeshConfig, TsdfConfig};
use nevstereo_mvcg::MvcgConfig;
use nevstereo_stereo::rig::PairConfig;
use nevstereo_stereo::{FuseConfig, SgmConfig};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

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

/// The stereo matchers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MatcherKind {
    /// Semi-Global Matching, built in.
    Sgm,
    /// An ONNX stereo model (FoundationStereo contract) through ONNX Runtime.
    Onnx,
}

/// Which stereo matcher the R1/R2 stereo stages use.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MatcherConfig {
    /// `sgm` (built in) or `onnx` (a learned model such as FoundationStereo through ONNX Runtime).
    pub kind: MatcherKind,
    /// The `.onnx` model for `kind = "onnx"`.
    pub model: Option<PathBuf>,
    /// Semi-Global Matching settings.
    pub sgm: SgmConfig,
    /// Use pixels that the matcher filled by post-processing (marked apart from matched pixels) as depth.
    pub use_filled: bool,
    /// How the depths of a camera's pairs are fused when `[pairs] views > 1` (multi-baseline stereo).
    pub fuse: FuseConfig,
}

impl Default for MatcherConfig {
    fn default() -> Self {
        Self {
            kind: MatcherKind::Sgm,
            model: None,
            sgm: SgmConfig::default(),
            use_filled: false,
            fuse: FuseConfig::default(),
        }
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

/// The run's point cloud `points.ply` **[defined here]**: the confident pixels of the final depth (the mesh's
/// pixels) back-projected, coloured and voxel-downsampled (`nevstereo_fusion::depth_points`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PointsConfig {
    /// Voxel size of the downsampling = scene extent (as the mesh's) / this (0 = keep every pixel). 384, the
    /// mesh's default, gives about one point per mesh voxel.
    pub voxels_per_extent: f64,
    /// Neighbours whose depth differs by more than this fraction of a pixel's depth are across a depth edge and
    /// not used for its normal.
    pub normal_max_rel_step: f64,
}

impl Default for PointsConfig {
    fn default() -> Self {
        Self { voxels_per_extent: 384.0, normal_max_rel_step: 0.05 }
    }
}

/// How `poses/images/` (and `poses/depth/`) get the files they hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkMode {
    /// Copies (a folder that stands alone; the default).
    Copy,
    /// Hard links (no extra space; the same file system as the stage folders).
    Hardlink,
    /// Relative symbolic links into the stage folders (they survive moving the whole output folder).
    Symlink,
}

/// The products in the output folder's top level (not a stage: changing it re-runs no stage).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutputsConfig {
    /// How `poses/images/` and `poses/depth/` are filled: `copy`, `hardlink` or `symlink`.
    pub images: LinkMode,
    /// Frames of `orbit.gif`, the refined field along an orbit fitted to the cameras (shown in the report);
    /// 0 = none.
    pub orbit_frames: usize,
    /// Width in pixels of `orbit.gif` (the height follows the first camera's aspect).
    pub orbit_width: u32,
}

impl Default for OutputsConfig {
    fn default() -> Self {
        Self { images: LinkMode::Copy, orbit_frames: 24, orbit_width: 160 }
    }
}

/// Multi-view confidence of the final depth maps and which pixels the mesh fuses **[defined here]**: the
/// voting of Mv-CG (docs/method.md section 7) run once on the R2 stereo depth with the refined poses, with its
/// own thresholds (Mv-CG's type; the final depth of a 2-core run is a few pixels of disparity at the far
/// surfaces, its noise a few percent, so Mv-CG's final thresholds (1%, 1 px) would reject most of it).
pub type FinalConfidenceConfig = nevstereo_mvcg::VoteThresholds;

/// Which depth is the run's final depth (`depth/` of the output folder, `final_depth` of the report)
/// **[defined here]**.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FinalDepthRule {
    /// The R2 stereo depth as it is (the paper's final depth): a pixel without a checked match has no depth.
    Stereo,
    /// Per pixel, where the R2 stereo depth's multi-view confidence supports it and it agrees with the refined
    /// field's own depth (its median depth, rendered without the prior, as the refined field stage writes it)
    /// within `max_rel_diff`, the blend `w z_stereo + (1 - w) z_field` (`w` = `stereo_weight`), and the field's
    /// depth everywhere else. "Supports" is the mesh's rule: at least `[final_confidence] min_votes` of the
    /// `[mvcg] num_neighbors` neighbouring R2 stereo depths agree within `[final_confidence] tau_depth` (relative
    /// depth) and `tau_reproj` (pixels, forward-backward). A stereo depth that fails those votes is unmatched or
    /// inconsistent with the other views, and the field's depth (fitted to every view) is the estimate there.
    /// The agreement test is what keeps the final depth from being worse than the field's: on the fidelity
    /// matrix the few confident stereo depths that differ from the field's by more than 15-20% are outliers on
    /// some scenes (room, turntable: AbsRel 0.44-0.47 against the field's 0.13-0.18 there) and better on others
    /// (tabletop, facade), and averaging them in made the room's final depth 4% worse than the field's; below
    /// that the two estimates are of about the same accuracy and their mean is better than either (BENCHMARKS.md,
    /// History, Final depth).
    ConfidentStereo,
}

/// The final depth's rule (the r2_stereo stage): the R2 stereo depth is written to `09_r2_stereo/stereo/`, the
/// final depth to `09_r2_stereo/` (the mesh and the point cloud fuse only its confident pixels, which are the
/// stereo ones under either rule).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FinalDepthConfig {
    /// `confident_stereo` (the default; BENCHMARKS.md, NVS stereo) or `stereo` (the paper's).
    pub rule: FinalDepthRule,
    /// `w` of `confident_stereo`, in [0, 1] (1: the confident stereo depth as it is). 0.5: at the sizes of the
    /// `cpu` and `test` presets the confident stereo depth and the refined field's depth are of about the same
    /// accuracy (BENCHMARKS.md, NVS stereo), and the mean of two such estimates is the safe choice.
    pub stereo_weight: f64,
    /// `confident_stereo`: a confident stereo depth `s` enters only where it agrees with the refined field's depth
    /// `f` within `|s - f| <= max_rel_diff f` (a large value such as 1e9: no such test, the rule before 18 Dec).
    /// 0.15: the middle of the range 0.1-0.2 in which every cell of the reduced fidelity matrix has a final depth
    /// better than the refined field's (worst cell 0.994x at 0.15; 1.043x without the test; BENCHMARKS.md,
    /// History, Final depth).
    pub max_rel_diff: Option<f64>,
}

impl Default for FinalDepthConfig {
    fn default() -> Self {
        Self { rule: FinalDepthRule::ConfidentStereo, stereo_weight: 0.5, max_rel_diff: Some(0.15) }
    }
}

/// The whole run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// Preset the config started from.
    pub preset: String,
    pub ingest: IngestConfig,
    pub sfm: crate::sfm::SfmConfig,
    /// The radiance field (coarse and refined fields use the same configuration, docs/method.md section 9).
    pub field: FieldConfig,
    /// Which backbone the coarse and refined field stages train (`zipnerf`, `nerfacto`, `3dgs`).
    pub backbone: crate::backbone::BackboneConfig,
    pub pairs: PairConfig,
    pub matcher: MatcherConfig,
    pub mvcg: MvcgConfig,
    /// Completion (docs/method.md section 8): TSDF of the Mv-CG depth, ray casting, alignment, d^ and sigma.
    pub completion: FusionStageConfig,
    pub completion_depth: CompletionConfig,
    /// Multi-view confidence of the final depth (which pixels the mesh fuses).
    pub final_confidence: FinalConfidenceConfig,
    /// Which depth is the final depth.
    pub final_depth: FinalDepthConfig,
    /// The final TSDF mesh (docs/method.md section 10).
    pub mesh: FusionStageConfig,
    /// The point cloud of the confident final depth (made with the mesh).
    pub points: PointsConfig,
    /// The top-level products (`poses/`, `depth/`, ...).
    pub outputs: OutputsConfig,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            preset: "paper".into(),
            ingest: IngestConfig::default(),
            sfm: Default::default(),
            field: FieldConfig::default(),
            backbone: Default::default(),
            pairs: PairConfig::default(),
            matcher: MatcherConfig::default(),
            mvcg: MvcgConfig::default(),
            completion: FusionStageConfig::default(),
            completion_depth: CompletionConfig { align: AlignConfig::default(), ..Default::default() },
            final_confidence: FinalConfidenceConfig::default(),
            final_depth: FinalDepthConfig::default(),
            mesh: FusionStageConfig::default(),
            points: PointsConfig::default(),
            outputs: OutputsConfig::default(),
        }
    }
}

impl RunConfig {
    /// Checks every stage's values (sizes, ranges, combinations); run before any stage starts.
    pub fn validate(&self) -> anyhow::Result<()> {
        self.field.validate().map_err(|e| anyhow::anyhow!("[field]: {}", e.0))?;
        self.mvcg.validate().map_err(|e| anyhow::anyhow!("[mvcg]: {e}"))?;
        self.backbone.validate().map_err(|e| anyhow::anyhow!("[backbone]: {e}"))?;
        let w = self.final_depth.stereo_weight;
        if !(0.0..=1.0).contains(&w) {
            anyhow::bail!("[final_depth]: stereo_weight {w} must be in [0, 1]");
        }
        if let Some(t) = self.final_depth.max_rel_diff
            && !(t.is_finite() && t >= 0.0)
        {
            anyhow::bail!("[final_depth]: max_rel_diff {t} must be a finite value >= 0");
        }
        let e = self.pairs.extra_sample_scale;
        if !(e > 0.0 && e <= 1.0) {
            anyhow::bail!("[pairs]: extra_sample_scale {e} must be in (0, 1]");
        }
        if self.pairs.views == 0 {
            anyhow::bail!("[pairs]: views must be at least 1 (1 = the paper's single pair)");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(preset: Option<&str>, sets: &[&str]) -> String {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        format!("{:#}", resolve_with_sources(preset, None, &sets).unwrap_err())
    }

    #[test]
    fn presets_resolve_and_overrides_apply() {
        for p in PRESETS {
            resolve(p, None, &[]).unwrap_or_else(|e| panic!("preset {p}: {e:#}"));
        }
        let c = resolve("test", None, &["field.iters=7".into(), "ingest.max_width=99".into()]).unwrap();
        assert_eq!(c.field.iters, 7);
        assert_eq!(c.ingest.max_width, 99);
        assert!(resolve("nope", None, &[]).is_err());
        // without a preset: every stage's defaults
        let d = resolve_with_sources(None, None, &[]).unwrap();
        assert_eq!(d.config, RunConfig { preset: NO_PRESET.into(), ..RunConfig::default() });
        assert!(d.sources.iter().all(|(k, s)| k == "preset" || *s == Source::Default));
    }

    /// Each default is written once, in its stage's config type: a preset sets only what it changes (a grid table
    /// is given whole, its type has no defaults of its own).
    #[test]
    fn presets_set_only_what_differs_from_the_defaults() {
        let defaults = serde_json::to_value(RunConfig::default()).unwrap();
        for p in PRESETS {
            let r = resolve_with_sources(Some(p), None, &[]).unwrap();
            let values = serde_json::to_value(&r.config).unwrap();
            for (k, s) in &r.sources {
                let ptr = format!("/{}", k.replace('.', "/"));
                if *s == Source::Preset && k != "preset" && !k.contains("_grid") {
                    assert_ne!(values.pointer(&ptr), defaults.pointer(&ptr), "preset {p} repeats the default of {k}");
                }
            }
        }
    }

    /// The `gpu` preset asks for a GPU and its step's buffers fit the storage bindings of common adapters (each
    /// at most 1 GiB, 4 GiB in all), where the paper's own batch would not fit one 4 GiB binding.
    #[test]
    fn the_gpu_preset_fits_common_adapters() {
        use nevstereo_field::model::{Model, step::buffer_plan};
        let c = resolve("gpu", None, &[]).unwrap();
        assert_eq!(c.field.backend, nevstereo_field::config::BackendChoice::Gpu);
        let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
        let model = Model::new(&c.field);
        let plan = buffer_plan(&model, c.field.batch_rays);
        let (largest, total) = (plan.iter().map(|p| p.1).max().unwrap(), plan.iter().map(|p| p.1).sum::<u64>());
        eprintln!("gpu preset: largest buffer {:.2} GiB, {:.2} GiB in all", gib(largest), gib(total));
        assert!(
            gib(largest) <= 1.0 && gib(total) <= 4.0,
            "largest {:.2} GiB, total {:.2} GiB",
            gib(largest),
            gib(total)
        );
        let paper = resolve("paper", None, &[]).unwrap().field;
        let largest_paper = buffer_plan(&Model::new(&paper), paper.batch_rays).iter().map(|p| p.1).max().unwrap();
        assert!(gib(largest_paper) > 4.0, "the paper's batch: largest buffer {:.2} GiB", gib(largest_paper));
        // the rest is the paper's: its field and schedule
        let d = nevstereo_field::FieldConfig::default();
        assert_eq!((c.field.iters, c.field.nerf_samples, &c.field.nerf_grid), (d.iters, d.nerf_samples, &d.nerf_grid));
    }

    #[test]
    fn every_value_has_its_source() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("c.toml");
        std::fs::write(&f, "[mvcg]\ntotal_steps = 33\nwarmup_steps = 3\n").unwrap();
        let r = resolve_with_sources(Some("cpu"), Some(&f), &["mvcg.warmup_steps=4".into()]).unwrap();
        assert_eq!((r.config.mvcg.total_steps, r.config.mvcg.warmup_steps), (33, 4));
        assert_eq!(r.sources["mvcg.total_steps"], Source::File);
        assert_eq!(r.sources["mvcg.warmup_steps"], Source::Set);
        assert_eq!(r.sources["field.iters"], Source::Preset);
        assert_eq!(r.sources["field.seed"], Source::Default);
        // an array of tables set by the preset is one value
        assert_eq!(r.sources["field.proposal_grids"], Source::Preset);
        // every key of the schema is listed
        let all = resolve::json_leaves(&serde_json::to_value(RunConfig::default()).unwrap(), "");
        for k in all {
            assert!(r.sources.contains_key(&k), "{k} has no source");
        }
    }

    #[test]
    fn bad_keys_and_values_name_themselves() {
        let e = err(Some("test"), &["nonsense.key=1"]);
        assert!(e.contains("unknown key 'nonsense'") && e.contains("mvcg") && e.contains("field"), "{e}");
        let e = err(None, &["mvcg.foo=1"]);
        assert!(e.contains("unknown key 'mvcg.foo'") && e.contains("total_steps"), "{e}");
        let e = err(None, &["mvcg.total_steps=99999999999999999999999"]);
        assert!(e.contains("'mvcg.total_steps' expects an integer") && e.contains("out of range"), "{e}");
        let e = err(None, &["field.iters=1.5"]);
        assert!(e.contains("'field.iters' expects an integer, got number 1.5"), "{e}");
        let e = err(None, &["matcher.kind=foo"]);
        assert!(e.contains("matcher.kind") && e.contains("sgm") && e.contains("onnx"), "{e}");
        let e = err(None, &["mvcg=3"]);
        assert!(e.contains("is a table"), "{e}");
        let e = err(None, &["field.batch_rays=10"]);
        assert!(e.contains("batch_rays"), "{e}");
        // optional keys (default unset) accept a value
        let c = resolve_with_sources(None, None, &["matcher.model=\"m.onnx\"".into(), "mvcg.gauge_view=2".into()])
            .unwrap()
            .config;
        assert_eq!(c.matcher.model.as_deref(), Some(std::path::Path::new("m.onnx")));
        assert_eq!(c.mvcg.gauge_view, Some(2));
    }

    #[test]
    fn a_config_file_with_a_wrong_key_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("bad.toml");
        std::fs::write(&f, "[field]\niterz = 3\n").unwrap();
        let e = format!("{:#}", resolve("cpu", Some(&f), &[]).unwrap_err());
        assert!(e.contains("bad.toml") && e.contains("unknown key 'field.iterz'") && e.contains("iters"), "{e}");
    }
}
