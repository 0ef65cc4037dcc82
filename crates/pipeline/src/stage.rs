//! Stage folders, manifests and resume.
//!
//! Every stage writes into `OUT/<NN>_<name>.partial/`, then a `manifest.json`, then the folder is renamed to
//! `OUT/<NN>_<name>/`. A stage is finished exactly when its folder (with its manifest) exists. Its cache key is
//! the hash of its name, its resolved config and the keys of the stages it reads; a rerun skips a finished stage
//! whose key is unchanged and redoes it (and, through the keys, everything after it) otherwise.
//!
//! The manifest lists every product of the stage with its size and checksum ([`crate::products`]); a finished
//! stage is reused only when its products are still as listed. A stage folder whose product is missing,
//! truncated or changed, or whose manifest cannot be read, is re-run, and so is every stage after it (their
//! keys do not change, so the runner forces them; see [`StageRecord::rerun_reason`]).

use crate::products::{MANIFEST, Product};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Version of the stage-folder layout; a manifest of another version is not reused (3: the manifest lists the
/// products with their sizes and checksums).
pub const LAYOUT_VERSION: u32 = 3;

/// What a finished stage leaves in its folder.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Manifest {
    pub stage: String,
    pub layout_version: u32,
    pub nevstereo_version: String,
    /// Cache key: hash of stage name, config and input keys.
    pub key: String,
    /// Hash of the stage's resolved config alone.
    pub config_hash: String,
    /// Keys of the stages (or input data) this stage read, by name.
    pub inputs: BTreeMap<String, String>,
    /// The resolved config, for reproduction.
    pub config: serde_json::Value,
    pub seconds: f64,
    pub finished_unix: u64,
    /// Free-form facts the stage reports (counts, fallbacks, warnings).
    pub notes: Vec<String>,
    /// The stage had nothing to do for this data set (SfM of a posed data set).
    #[serde(default)]
    pub not_needed: bool,
    /// Every file of the stage folder but the manifest, with its size and checksum (none before layout 3).
    #[serde(default)]
    pub products: Vec<Product>,
}

/// Hex SHA-256 of bytes.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

/// The cache key of a stage.
pub fn stage_key(name: &str, config: &serde_json::Value, inputs: &BTreeMap<String, String>) -> String {
    let mut h = Sha256::new();
    h.update(name.as_bytes());
    h.update([0]);
    h.update(serde_json::to_vec(config).unwrap_or_default());
    for (k, v) in inputs {
        h.update([0]);
        h.update(k.as_bytes());
        h.update([1]);
        h.update(v.as_bytes());
    }
    hex::encode(h.finalize())
}

/// A hash that identifies input data on disk: file names (relative to `path`, so a data set that is moved
/// or copied with its times keeps its key), sizes and modification times of every file under `path`
/// (recursively, sorted), not their contents, so it is cheap on large photo sets.
pub fn data_key(path: &Path) -> String {
    data_key_excluding(path, None)
}

/// [`data_key`] without the files under `exclude`, a folder given relative to `path` (a run's output folder
/// inside its data set, whose products must not change the key of the data).
pub fn data_key_excluding(path: &Path, exclude: Option<&Path>) -> String {
    let mut entries = vec![];
    fn walk(root: &Path, p: &Path, exclude: Option<&Path>, out: &mut Vec<String>) {
        if let Ok(rd) = std::fs::read_dir(p) {
            let mut v: Vec<_> = rd.flatten().collect();
            v.sort_by_key(|e| e.file_name());
            for e in v {
                let path = e.path();
                let rel = path.strip_prefix(root).unwrap_or(&path);
                if exclude.is_some_and(|x| rel == x) {
                    continue;
                }
                if path.is_dir() {
                    walk(root, &path, exclude, out);
                } else if let Ok(m) = e.metadata() {
                    let t = m
                        .modified()
                        .ok()
                        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                        .map(|d| d.as_nanos())
                        .unwrap_or(0);
                    out.push(format!("{}|{}|{}", rel.display(), m.len(), t));
                }
            }
        } else if let Ok(m) = std::fs::metadata(p) {
            let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            out.push(format!("{name}|{}", m.len()));
        }
    }
    walk(path, path, exclude, &mut entries);
    sha256_hex(entries.join("\n").as_bytes())
}

/// Where the output folder `out` lies inside the data set `input`, relative to `input` (both resolved through
/// the file system, so `data` and `./data/../data` are the same folder); `None` when it lies outside. `Some("")`
/// means `out` is `input` itself.
pub fn out_inside_data(input: &Path, out: &Path) -> Option<PathBuf> {
    let input = std::fs::canonicalize(input).ok()?;
    let out = std::fs::canonicalize(out).ok()?;
    out.strip_prefix(&input).ok().map(Path::to_path_buf)
}

/// Removes what an interrupted run leaves in `out`: every `NN_name.partial` stage folder in its top level and
/// every temporary file of `nevstereo_io::write_atomic` (`.<name>.<pid>.tmp`) under it. Only to be called with
/// the folder's lock held. Returns the number of folders and of files removed.
pub fn remove_leftovers(out: &Path) -> std::io::Result<(usize, usize)> {
    fn walk(dir: &Path, top: bool, removed: &mut (usize, usize)) -> std::io::Result<()> {
        for e in std::fs::read_dir(dir)?.flatten() {
            let path = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            let ty = e.file_type()?;
            if ty.is_dir() {
                if top && name.ends_with(".partial") {
                    std::fs::remove_dir_all(&path)?;
                    removed.0 += 1;
                } else {
                    walk(&path, false, removed)?;
                }
            } else if ty.is_file() && nevstereo_io::atomic::is_temp_name(&name) {
                std::fs::remove_file(&path)?;
                removed.1 += 1;
            }
        }
        Ok(())
    }
    let mut removed = (0, 0);
    walk(out, true, &mut removed)?;
    Ok(removed)
}

/// What happened to a stage in this run.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StageRecord {
    pub name: String,
    /// Seconds of the stage's work (from its manifest when it was skipped).
    pub seconds: f64,
    /// True when a finished stage with the same key was reused, or when the stage had nothing to do.
    pub skipped: bool,
    /// True when the stage had nothing to do for this data set (SfM of a posed data set).
    #[serde(default)]
    pub not_needed: bool,
    pub notes: Vec<String>,
    /// Why a finished stage with the same key was not reused: its folder was damaged (a product missing,
    /// truncated or changed, or the manifest unreadable), which also re-runs every later stage.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rerun_reason: Option<String>,
}

/// Errors of a stage, with the stage's name.
#[derive(Debug, thiserror::Error)]
#[error("stage '{stage}' failed")]
pub struct StageError {
    pub stage: String,
    pub source: anyhow::Error,
}

/// One stage of a run: where it lives and how it is keyed.
pub struct StageSpec<'a> {
    /// Position in the pipeline, for the folder name.
    pub index: usize,
    pub name: &'a str,
    pub config: serde_json::Value,
    pub inputs: BTreeMap<String, String>,
}

impl StageSpec<'_> {
    pub fn dir_name(&self) -> String {
        format!("{:02}_{}", self.index, self.name)
    }
    pub fn key(&self) -> String {
        stage_key(self.name, &self.config, &self.inputs)
    }
}

/// Reads a stage folder's manifest.
pub fn read_manifest(dir: &Path) -> Option<Manifest> {
    let bytes = std::fs::read(dir.join(MANIFEST)).ok()?;
    serde_json::from_slice(&bytes).ok()
}

/// What a rerun finds of a stage in the output folder.
#[derive(Debug)]
pub enum Found {
    /// No finished folder of this stage with this key and layout: the stage runs.
    NotFinished,
    /// Finished with this key, every product as the manifest lists it: the stage is reused.
    Finished(PathBuf, Box<Manifest>),
    /// Finished with this key, but damaged (the first problem, naming the file): the stage and every later one
    /// re-run.
    Damaged(String),
}

/// Looks for a finished folder of the stage `spec` in `out` and verifies its products.
pub fn find_finished(out: &Path, spec: &StageSpec) -> Found {
    let dir = out.join(spec.dir_name());
    let path = dir.join(MANIFEST);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Found::NotFinished,
        Err(e) => return Found::Damaged(format!("{}/{MANIFEST}: cannot be read: {e}", spec.dir_name())),
    };
    let m: Manifest = match serde_json::from_slice(&bytes) {
        Ok(m) => m,
        Err(e) => return Found::Damaged(format!("{}/{MANIFEST}: cannot be read: {e}", spec.dir_name())),
    };
    if m.layout_version != LAYOUT_VERSION {
        tracing::info!(
            "{}: written with stage-folder layout {}, this version writes layout {LAYOUT_VERSION}: re-running it",
            dir.display(),
            m.layout_version
        );
        return Found::NotFinished;
    }
    if m.key != spec.key() {
        return Found::NotFinished;
    }
    match crate::products::verify(&dir, &m.products) {
        Ok(()) => Found::Finished(dir, Box::new(m)),
        Err(why) => Found::Damaged(why),
    }
}

/// The folder of a finished, undamaged stage with this spec's key, if any.
pub fn finished(out: &Path, spec: &StageSpec) -> Option<(PathBuf, Manifest)> {
    match find_finished(out, spec) {
        Found::Finished(dir, m) => Some((dir, *m)),
        _ => None,
    }
}

/// Runs a stage unless it is finished with the same key and its products are intact. `work(dir, notes)` writes
/// the stage's outputs into `dir` (a fresh `.partial` folder) and may push notes; the manifest then lists every
/// file `work` wrote. Returns the finished folder, the record (whose `rerun_reason` says when a damaged folder was
/// re-run: the caller re-runs the later stages too) and the key.
pub fn run_stage(
    out: &Path,
    spec: &StageSpec,
    force: bool,
    work: impl FnOnce(&Path, &mut Vec<String>) -> anyhow::Result<crate::stages::Outcome>,
) -> Result<(PathBuf, StageRecord, String), StageError> {
    let key = spec.key();
    let err = |e: anyhow::Error| StageError { stage: spec.name.to_string(), source: e };
    let mut rerun_reason = None;
    if !force {
        match find_finished(out, spec) {
            Found::Finished(dir, m) => {
                tracing::info!("stage {}: finished earlier with the same inputs and config, skipped", spec.name);
                return Ok((
                    dir,
                    StageRecord {
                        name: spec.name.to_string(),
                        seconds: m.seconds,
                        skipped: true,
                        not_needed: m.not_needed,
                        notes: m.notes,
                        rerun_reason: None,
                    },
                    key,
                ));
            }
            Found::Damaged(why) => {
                tracing::warn!("{why}: re-running {} and later stages", spec.name);
                rerun_reason = Some(why);
            }
            Found::NotFinished => {}
        }
    }
    let final_dir = out.join(spec.dir_name());
    let partial = out.join(format!("{}.partial", spec.dir_name()));
    if partial.exists() {
        std::fs::remove_dir_all(&partial)
            .map_err(|e| err(anyhow::anyhow!("cannot clear {}: {e}", partial.display())))?;
    }
    std::fs::create_dir_all(&partial).map_err(|e| err(anyhow::anyhow!("cannot create {}: {e}", partial.display())))?;
    let t0 = Instant::now();
    let mut notes = vec![];
    tracing::info!("stage {}: running", spec.name);
    let not_needed = work(&partial, &mut notes).map_err(err)? == crate::stages::Outcome::NotNeeded;
    let seconds = t0.elapsed().as_secs_f64();
    let products = crate::products::list_products(&partial)
        .map_err(|e| err(anyhow::anyhow!("listing the products of {}: {e}", partial.display())))?;
    let manifest = Manifest {
        stage: spec.name.to_string(),
        layout_version: LAYOUT_VERSION,
        nevstereo_version: env!("CARGO_PKG_VERSION").to_string(),
        key: key.clone(),
        config_hash: sha256_hex(&serde_json::to_vec(&spec.config).unwrap_or_default()),
        inputs: spec.inputs.clone(),
        config: spec.config.clone(),
        seconds,
        finished_unix: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0),
        notes: notes.clone(),
        not_needed,
        products,
    };
    let bytes = serde_json::to_vec_pretty(&manifest).map_err(|e| err(e.into()))?;
    nevstereo_io::write_atomic(&partial.join(MANIFEST), &bytes).map_err(|e| err(e.into()))?;
    if final_dir.exists() {
        std::fs::remove_dir_all(&final_dir)
            .map_err(|e| err(anyhow::anyhow!("cannot replace {}: {e}", final_dir.display())))?;
    }
    std::fs::rename(&partial, &final_dir)
        .map_err(|e| err(anyhow::anyhow!("cannot finish {}: {e}", final_dir.display())))?;
    tracing::info!("stage {}: done in {:.1} s", spec.name, seconds);
    let rec =
        StageRecord { name: spec.name.to_string(), seconds, skipped: not_needed, not_needed, notes, rerun_reason };
    Ok((final_dir, rec, key))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stages::Outcome;

    #[test]
    fn a_moved_data_set_keeps_its_key_and_a_changed_file_changes_it() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("moved/b"));
        std::fs::create_dir_all(a.join("images")).unwrap();
        std::fs::create_dir_all(b.join("images")).unwrap();
        let t = std::time::SystemTime::UNIX_EPOCH + std::time::Duration::from_secs(1_700_000_000);
        for root in [&a, &b] {
            let p = root.join("images/0.png");
            std::fs::write(&p, b"abc").unwrap();
            std::fs::File::options().write(true).open(&p).unwrap().set_modified(t).unwrap();
        }
        assert_eq!(data_key(&a), data_key(&b));
        std::fs::write(b.join("images/0.png"), b"abcd").unwrap();
        assert_ne!(data_key(&a), data_key(&b));
    }

    #[test]
    fn an_excluded_sub_folder_does_not_change_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path();
        std::fs::create_dir_all(data.join("images")).unwrap();
        std::fs::write(data.join("images/0.png"), b"abc").unwrap();
        let out = Path::new("out");
        let k0 = data_key_excluding(data, Some(out));
        assert_eq!(k0, data_key(data), "a missing excluded folder changes nothing");
        std::fs::create_dir_all(data.join("out/01_sfm")).unwrap();
        std::fs::write(data.join("out/01_sfm/manifest.json"), b"{}").unwrap();
        std::fs::write(data.join("out/mesh.ply"), b"ply").unwrap();
        assert_eq!(data_key_excluding(data, Some(out)), k0);
        assert_ne!(data_key(data), k0, "without the exclusion the outputs change the key");
        // only that folder: a sibling with a name that starts the same still counts
        std::fs::create_dir_all(data.join("outer")).unwrap();
        std::fs::write(data.join("outer/x"), b"x").unwrap();
        assert_ne!(data_key_excluding(data, Some(out)), k0);
        assert_eq!(out_inside_data(data, &data.join("out")).as_deref(), Some(out));
        assert_eq!(out_inside_data(&data.join("images"), &data.join("out")), None);
    }

    #[test]
    fn leftovers_of_an_interrupted_run_are_removed_and_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path();
        for d in ["03_r1_pairs.partial/pairs", "07_refined_field.partial", "02_coarse_field", "depth/preview"] {
            std::fs::create_dir_all(out.join(d)).unwrap();
        }
        for f in [
            "03_r1_pairs.partial/pairs/a.png",
            "02_coarse_field/manifest.json",
            "02_coarse_field/.manifest.json.4242.tmp",
            "depth/preview/.0.png.17.tmp",
            ".report.json.99.tmp",
            "depth/0.exr",
            "keep.tmp",
            ".x.tmp",
            ".nevstereo.lock",
        ] {
            std::fs::write(out.join(f), b"x").unwrap();
        }
        assert_eq!(remove_leftovers(out).unwrap(), (2, 3));
        for gone in ["03_r1_pairs.partial", "07_refined_field.partial", "02_coarse_field/.manifest.json.4242.tmp"] {
            assert!(!out.join(gone).exists(), "{gone}");
        }
        assert!(!out.join("depth/preview/.0.png.17.tmp").exists() && !out.join(".report.json.99.tmp").exists());
        for kept in ["02_coarse_field/manifest.json", "depth/0.exr", "keep.tmp", ".x.tmp", ".nevstereo.lock"] {
            assert!(out.join(kept).exists(), "{kept}");
        }
        assert_eq!(remove_leftovers(out).unwrap(), (0, 0));
    }

    #[test]
    fn finished_stage_is_skipped_and_a_changed_config_reruns() {
        let dir = tempfile::tempdir().unwrap();
        let mut spec = StageSpec { index: 1, name: "a", config: serde_json::json!({"x": 1}), inputs: BTreeMap::new() };
        let mut runs = 0;
        let (d, r, k1) = run_stage(dir.path(), &spec, false, |p, _| {
            runs += 1;
            std::fs::write(p.join("out.txt"), "1")?;
            Ok(Outcome::Done)
        })
        .unwrap();
        assert!(!r.skipped && d.join("out.txt").exists() && d.join("manifest.json").exists());
        let (_, r, k2) = run_stage(dir.path(), &spec, false, |_, _| {
            runs += 1;
            Ok(Outcome::Done)
        })
        .unwrap();
        assert!(r.skipped);
        assert_eq!(k1, k2);
        spec.config = serde_json::json!({"x": 2});
        let (_, r, k3) = run_stage(dir.path(), &spec, false, |_, _| {
            runs += 1;
            Ok(Outcome::Done)
        })
        .unwrap();
        assert!(!r.skipped);
        assert_ne!(k1, k3);
        assert_eq!(runs, 2);
    }

    #[test]
    fn failed_stage_leaves_no_finished_folder_and_keeps_the_old_one() {
        let dir = tempfile::tempdir().unwrap();
        let spec = StageSpec { index: 2, name: "b", config: serde_json::json!(1), inputs: BTreeMap::new() };
        run_stage(dir.path(), &spec, false, |p, _| {
            std::fs::write(p.join("o"), "ok")?;
            Ok(Outcome::Done)
        })
        .unwrap();
        let e = run_stage(dir.path(), &spec, true, |_, _| anyhow::bail!("disk full (simulated)")).unwrap_err();
        let msg = format!("{:#}", anyhow::Error::new(e));
        assert!(msg.starts_with("stage 'b' failed: ") && msg.contains("disk full"), "{msg}");
        assert_eq!(msg.matches("disk full").count(), 1, "the cause is printed twice: {msg}");
        assert_eq!(std::fs::read_to_string(dir.path().join("02_b/o")).unwrap(), "ok");
    }

    #[test]
    fn a_damaged_product_or_manifest_reruns_the_stage_naming_the_file_and_an_old_layout_reruns() {
        let dir = tempfile::tempdir().unwrap();
        let spec = StageSpec { index: 4, name: "r1_stereo", config: serde_json::json!(1), inputs: BTreeMap::new() };
        let mut runs = 0;
        let run = |runs: &mut usize| {
            run_stage(dir.path(), &spec, false, |p, _| {
                *runs += 1;
                std::fs::write(p.join("0003.exr"), vec![1u8; 5678])?;
                std::fs::create_dir_all(p.join("preview"))?;
                std::fs::write(p.join("preview/0003.png"), "png")?;
                Ok(Outcome::Done)
            })
            .unwrap()
            .1
        };
        assert_eq!(run(&mut runs).rerun_reason, None);
        let m = read_manifest(&dir.path().join("04_r1_stereo")).unwrap();
        assert_eq!(m.layout_version, LAYOUT_VERSION);
        let listed: Vec<_> = m.products.iter().map(|p| (p.path.as_str(), p.size)).collect();
        assert_eq!(listed, [("0003.exr", 5678), ("preview/0003.png", 3)]);
        assert!(run(&mut runs).skipped);
        assert_eq!(runs, 1);

        let product = dir.path().join("04_r1_stereo/0003.exr");
        std::fs::write(&product, vec![1u8; 1234]).unwrap();
        let r = run(&mut runs);
        assert!(!r.skipped && runs == 2);
        assert_eq!(r.rerun_reason.as_deref(), Some("04_r1_stereo/0003.exr: size 1234, manifest says 5678"));
        assert_eq!(std::fs::metadata(&product).unwrap().len(), 5678);

        std::fs::remove_file(dir.path().join("04_r1_stereo/preview/0003.png")).unwrap();
        assert_eq!(run(&mut runs).rerun_reason.as_deref(), Some("04_r1_stereo/preview/0003.png: missing"));
        std::fs::write(dir.path().join("04_r1_stereo/manifest.json"), "{\"stage\": ").unwrap();
        let why = run(&mut runs).rerun_reason.unwrap();
        assert!(why.starts_with("04_r1_stereo/manifest.json: cannot be read: "), "{why}");
        assert_eq!(runs, 4);

        // the manifest of layout 2 (no product list) is not reused, and the folder is replaced cleanly
        let path = dir.path().join("04_r1_stereo/manifest.json");
        let mut old: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        old["layout_version"] = 2.into();
        old.as_object_mut().unwrap().remove("products");
        std::fs::write(&path, serde_json::to_vec(&old).unwrap()).unwrap();
        std::fs::write(dir.path().join("04_r1_stereo/stale.txt"), "of the old layout").unwrap();
        let r = run(&mut runs);
        assert!(!r.skipped && r.rerun_reason.is_none() && runs == 5);
        assert!(!dir.path().join("04_r1_stereo/stale.txt").exists());
        assert!(run(&mut runs).skipped);
    }
}
