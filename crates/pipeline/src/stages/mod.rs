//! The stage table: the pipeline of docs/method.md section 1 (the paper's Table 8), one module per stage.
//!
//! A stage declares its name, the earlier stages whose products it reads, the part of the configuration it
//! reads (its cache key is derived from exactly that value, see [`crate::stage`]) and its body. [`run`] walks
//! the table: a finished stage whose key is unchanged is skipped, a changed one is re-run, and through the
//! keys of their inputs so is every stage after it.

mod coarse_field;
mod completion;
pub(crate) mod context;
mod final_rule;
mod ingest;
mod mvcg;
mod r1_pairs;
mod r1_stereo;
mod r2_pairs;
mod r2_stereo;
mod refined_field;
mod sfm;
mod tsdf_mesh;

pub use coarse_field::{coarse_config as coarse_field_config, write_view_products};
pub use context::StageCtx;
pub use final_rule::final_depth;
pub use r1_pairs::{PairInfo, extra_field, render_pairs};
pub use r1_stereo::matcher;

use crate::config::RunConfig;
use crate::interrupt::RunInterrupted;
use crate::lock::OutLock;
use crate::report::Report;
use crate::stage::{StageSpec, data_key_excluding, out_inside_data, remove_leftovers, run_stage};
use anyhow::{Context, Result, bail};
use std::collections::BTreeMap;
use std::path::Path;

/// What a stage's body tells the runner.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The stage did its work.
    Done,
    /// The stage had nothing to do for this data set (SfM of a data set with poses).
    NotNeeded,
}

/// One stage of the pipeline.
pub struct StageDef {
    /// Its name (`--from`, `--until`, the folder `NN_name`).
    pub name: &'static str,
    /// The earlier stages (or `input`, the data set) whose products it reads.
    pub inputs: &'static [&'static str],
    /// The configuration it reads, as one value: the stage's key is derived from it.
    pub config: fn(&RunConfig) -> serde_json::Value,
    /// The work: writes its products into the folder, may push notes (a note starting with `warning` is a
    /// warning of the run).
    pub body: fn(&StageCtx, &Path, &mut Vec<String>) -> Result<Outcome>,
}

/// The stages, in order.
pub const STAGES: [StageDef; 11] = [
    ingest::STAGE,
    sfm::STAGE,
    coarse_field::STAGE,
    r1_pairs::STAGE,
    r1_stereo::STAGE,
    mvcg::STAGE,
    completion::STAGE,
    refined_field::STAGE,
    r2_pairs::STAGE,
    r2_stereo::STAGE,
    tsdf_mesh::STAGE,
];

/// The names of the stages, in order.
pub fn stage_names() -> Vec<&'static str> {
    STAGES.iter().map(|s| s.name).collect()
}

/// The position of a stage in the table.
pub fn stage_index(name: &str) -> Option<usize> {
    STAGES.iter().position(|s| s.name == name)
}

/// Serialises a stage's configuration value.
pub(crate) fn json<T: serde::Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).expect("configuration types serialise to JSON")
}

/// Options of a run that are not part of the configuration.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Rerun this stage and every later one even when finished.
    pub from: Option<String>,
    /// Stop after this stage.
    pub until: Option<String>,
    /// Progress bars.
    pub progress: bool,
    /// The memory budget in GiB (`--memory-gib`); `None`: the machine's available memory.
    pub memory_gib: Option<f64>,
}

impl RunOptions {
    /// Checks the stage names and their order.
    pub fn validate(&self) -> Result<()> {
        let index = |s: &str| {
            stage_index(s).with_context(|| format!("unknown stage '{s}'; the stages are: {}", stage_names().join(", ")))
        };
        let from = self.from.as_deref().map(index).transpose()?;
        let until = self.until.as_deref().map(index).transpose()?;
        if let (Some(f), Some(u)) = (from, until)
            && u < f
        {
            bail!(
                "--until {} comes before --from {}: nothing would run (the stages are: {})",
                STAGES[u].name,
                STAGES[f].name,
                stage_names().join(", ")
            );
        }
        Ok(())
    }
}

/// Runs the pipeline on the data set `input` into `out`, holding the exclusive lock on `out` (see
/// [`crate::lock`]) until it returns; fails at once when another run holds it.
pub fn run(input: &Path, out: &Path, cfg: &RunConfig, opts: &RunOptions) -> Result<Report> {
    let lock = lock_out(out)?;
    run_locked(input, out, cfg, opts, &lock)
}

/// Creates the output folder and takes its exclusive lock, for a caller that does more in `out` after
/// [`run_locked`] (an evaluation) and keeps the lock until then.
pub fn lock_out(out: &Path) -> Result<OutLock> {
    check_out_folder(out)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    OutLock::acquire(out)
}

/// Fails when the output folder `out`, or a folder above it, exists as something other than a folder.
pub fn check_out_folder(out: &Path) -> Result<()> {
    for p in out.ancestors().filter(|p| !p.as_os_str().is_empty()) {
        if std::fs::metadata(p).is_ok_and(|m| !m.is_dir()) {
            if p == out {
                bail!("--out {} is a file, not a folder", out.display());
            }
            bail!("--out {}: {} is a file, not a folder", out.display(), p.display());
        }
    }
    Ok(())
}

/// [`run`] with the lock on `out` already held by the caller (from [`lock_out`]).
pub fn run_locked(input: &Path, out: &Path, cfg: &RunConfig, opts: &RunOptions, lock: &OutLock) -> Result<Report> {
    debug_assert!(lock.path().parent() == Some(out), "the lock of another folder");
    opts.validate()?;
    cfg.validate()?;
    if cfg.matcher.kind == crate::config::MatcherKind::Onnx && cfg.matcher.model.is_none() {
        bail!(
            "[matcher]: kind = \"onnx\" needs model = \"path/to/model.onnx\" (for example an exported \
             FoundationStereo; `--set matcher.model=\"fs.onnx\"`), or `--set matcher.kind=sgm` for the built-in matcher"
        );
    }
    if cfg.field.backend != nevstereo_field::config::BackendChoice::Cpu {
        tracing::info!(
            "[field] backend = {}: the field stages train on it (the adapter is named when training starts); \
             the field renders there too (pairs, depth, held-out views, Mv-CG's photometric Jacobians); the \
             3DGS rasteriser, stereo and Mv-CG's solver run on the CPU",
            cfg.field.backend
        );
    }
    // the views, the cameras and the memory, before anything is written
    let budget = crate::validate::MemoryBudget::resolve(opts.memory_gib)?;
    crate::validate::validate_run(input, cfg, &budget)?;
    // the output folder inside the data set: its products must not change the data's key
    let out_in_data = out_inside_data(input, out);
    if out_in_data.as_deref() == Some(Path::new("")) {
        bail!(
            "--out {} is the data set's own folder: the run's products (poses/, depth/, ...) would mix with and \
             overwrite the data; choose another folder (a sub-folder such as {} is fine)",
            out.display(),
            input.join("out").display()
        );
    }
    if out_in_data.is_some() {
        tracing::info!(
            "the output folder {} lies inside the data set {}: its files are left out of the data's key",
            out.display(),
            input.display()
        );
    }
    let (folders, files) = remove_leftovers(out)
        .with_context(|| format!("removing an interrupted run's leftovers in {}", out.display()))?;
    if folders + files > 0 {
        tracing::info!(
            "removed what an interrupted run left in {}: {folders} unfinished stage folder(s) (*.partial), {files} \
             temporary file(s) (*.tmp)",
            out.display()
        );
    }
    let t0 = std::time::Instant::now();
    let mut cx = StageCtx::new(input, out, cfg, opts.progress);
    let mut keys: BTreeMap<String, String> = BTreeMap::new();
    keys.insert("input".into(), data_key_excluding(input, out_in_data.as_deref()));
    let mut report = Report {
        nevstereo_version: env!("CARGO_PKG_VERSION").into(),
        input: input.display().to_string(),
        preset: cfg.preset.clone(),
        ..Default::default()
    };
    let mut force = false;
    let mut finished_all = true;
    for (index, def) in STAGES.iter().enumerate() {
        if opts.from.as_deref() == Some(def.name) {
            force = true;
        }
        let inputs = def.inputs.iter().map(|i| (i.to_string(), keys.get(*i).cloned().unwrap_or_default())).collect();
        let spec = StageSpec { index, name: def.name, config: (def.config)(cfg), inputs };
        let interrupted =
            |running| RunInterrupted { stage: def.name.to_string(), running, finished: index, total: STAGES.len() };
        if crate::interrupt::requested() {
            return Err(interrupted(false).into());
        }
        let (dir, rec, key) = match run_stage(out, &spec, force, |dir, notes| (def.body)(&cx, dir, notes)) {
            Ok(done) => done,
            Err(e) if crate::interrupt::requested() => {
                // the stage stopped at a safe point (or failed while stopping): its unfinished folder is abandoned
                tracing::debug!("stage {} stopped: {:#}", def.name, anyhow::Error::new(e));
                let partial = out.join(format!("{}.partial", spec.dir_name()));
                if let Err(e) = std::fs::remove_dir_all(&partial)
                    && e.kind() != std::io::ErrorKind::NotFound
                {
                    tracing::warn!("cannot remove {} (the next run removes it): {e}", partial.display());
                }
                return Err(interrupted(true).into());
            }
            Err(e) => return Err(e.into()),
        };
        // a damaged folder re-runs its stage; the later stages' keys are unchanged, so they are forced
        force |= rec.rerun_reason.is_some();
        report.stages.push(rec);
        keys.insert(def.name.to_string(), key);
        cx.finished(def.name, dir);
        if opts.until.as_deref() == Some(def.name) {
            finished_all = index + 1 == STAGES.len();
            break;
        }
    }
    if finished_all {
        // the products, in the output folder's top level (docs/method.md section 0)
        crate::outputs::collect_outputs(&cx)?;
    }
    report.total_seconds = t0.elapsed().as_secs_f64();
    for st in &report.stages {
        for n in &st.notes {
            if let Some(w) = n.strip_prefix("warning") {
                report.warnings.push(format!("{}: {}", st.name, w.trim_start_matches(':').trim_start()));
            }
        }
    }
    report.write(out)?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;

    /// The keys of every stage for a configuration, chained through the inputs as `run` chains them.
    fn keys(cfg: &RunConfig) -> Vec<String> {
        let mut keys: BTreeMap<String, String> = BTreeMap::new();
        keys.insert("input".into(), "data".into());
        STAGES
            .iter()
            .enumerate()
            .map(|(index, def)| {
                let inputs =
                    def.inputs.iter().map(|i| (i.to_string(), keys.get(*i).cloned().unwrap_or_default())).collect();
                let k = StageSpec { index, name: def.name, config: (def.config)(cfg), inputs }.key();
                keys.insert(def.name.to_string(), k.clone());
                k
            })
            .collect()
    }

    #[test]
    fn a_stage_config_change_reruns_that_stage_and_the_later_ones_only() {
        let base = resolve("test", None, &[]).unwrap();
        let k0 = keys(&base);
        for (set, first) in [
            ("ingest.max_width=100", "ingest"),
            ("sfm.camera_model=\"PINHOLE\"", "sfm"),
            ("field.iters=7", "coarse_field"),
            ("field.guided_share=0.5", "refined_field"),
            ("backbone.kind=\"3dgs\"", "coarse_field"),
            ("backbone.kind=\"nerfacto\"", "coarse_field"),
            ("pairs.disparity_frac=0.2", "r1_pairs"),
            ("pairs.views=3", "r1_pairs"),
            ("pairs.baseline_scales=[1.0, 3.0]", "r1_pairs"),
            ("matcher.use_filled=true", "r1_stereo"),
            ("matcher.fuse.tol_px=2.0", "r1_stereo"),
            ("mvcg.total_steps=7", "mvcg"),
            ("completion.voxels_per_extent=99.0", "completion"),
            ("completion_depth.align.max_iters=3", "completion"),
            ("final_confidence.min_votes=3", "r2_stereo"),
            ("final_depth.rule=\"stereo\"", "r2_stereo"),
            ("mesh.voxels_per_extent=99.0", "tsdf_mesh"),
        ] {
            let k1 = keys(&resolve("test", None, &[set.to_string()]).unwrap());
            let i = stage_index(first).unwrap();
            for (j, def) in STAGES.iter().enumerate() {
                if j < i {
                    assert_eq!(k0[j], k1[j], "{set}: {} must not re-run", def.name);
                } else {
                    assert_ne!(k0[j], k1[j], "{set}: {} must re-run", def.name);
                }
            }
        }
    }

    #[test]
    fn the_field_backend_is_not_part_of_any_key() {
        let k0 = keys(&resolve("test", None, &[]).unwrap());
        for b in ["cpu", "gpu"] {
            for kind in ["zipnerf", "nerfacto"] {
                let sets = [format!("field.backend=\"{b}\""), format!("backbone.kind=\"{kind}\"")];
                let k1 = keys(&resolve("test", None, &sets).unwrap());
                let k2 = keys(&resolve("test", None, &sets[1..]).unwrap());
                assert_eq!(k1, k2, "field.backend={b} changed a key ({kind})");
            }
        }
        let k3 = keys(&resolve("test", None, &["field.backend=\"cpu\"".to_string()]).unwrap());
        assert_eq!(k0, k3);
        let e = resolve("test", None, &["field.backend=\"cuda\"".to_string()]).unwrap_err();
        assert!(format!("{e:#}").contains("cuda"), "{e:#}");
    }

    #[test]
    fn stage_names_and_order_are_checked() {
        let o = |f: Option<&str>, u: Option<&str>| RunOptions {
            from: f.map(String::from),
            until: u.map(String::from),
            ..Default::default()
        };
        assert!(o(Some("mvcg"), Some("tsdf_mesh")).validate().is_ok());
        let e = o(Some("tsdf_mesh"), Some("ingest")).validate().unwrap_err().to_string();
        assert!(e.contains("comes before"), "{e}");
        let e = o(Some("nope"), None).validate().unwrap_err().to_string();
        assert!(e.contains("unknown stage 'nope'") && e.contains("r2_stereo"), "{e}");
    }
}
