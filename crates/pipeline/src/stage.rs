//! Stage folders, manifests and resume.
//!
//! Every stage writes into `OUT/<NN>_<name>.partial/`, then a `manifest.json`, then the folder is renamed to
//! `OUT/<NN>_<name>/`. A stage is finished exactly when its folder (with its manifest) exists. Its cache key is
//! the hash of its name, its resolved config and the keys of the stages it reads; a rerun skips a finished stage
//! whose key is unchanged and redoes it (and, through the keys, everything after it) otherwise.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Version of the stage-folder layout; a manifest of another version is not reused.
pub const LAYOUT_VERSION: u32 = 2;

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
    let bytes = std::fs::read(dir.join("manifest.json")).ok()?;
    serde_json::from_slice(&bytes).ok()
}

/// The folder of a finished stage with this spec's key, if any.
pub fn finished(out: &Path, spec: &StageSpec) -> Option<(PathBuf, Manifest)> {
    let dir = out.join(spec.dir_name());
    let m = read_manifest(&dir)?;
    (m.key == spec.key() && m.layout_version == LAYOUT_VERSION).then_some((dir, m))
}

/// Runs a stage unless it is finished with the same key. `work(dir, notes)` writes the stage's outputs into
/// `dir` (a fresh `.partial` folder) and may push notes. Returns the finished folder, the record and the key.
pub fn run_stage(
    out: &Path,
    spec: &StageSpec,
    force: bool,
    work: impl FnOnce(&Path, &mut Vec<String>) -> anyhow::Result<crate::stages::Outcome>,
) -> Result<(PathBuf, StageRecord, String), StageError> {
    let key = spec.key();
    let err = |e: anyhow::Error| StageError { stage: spec.name.to_string(), source: e };
    if !force && let Some((dir, m)) = finished(out, spec) {
        tracing::info!("stage {}: finished earlier with the same inputs and config, skipped", spec.name);
        return Ok((
            dir,
            StageRecord {
                name: spec.name.to_string(),
                seconds: m.seconds,
                skipped: true,
                not_needed: m.not_needed,
                notes: m.notes,
            },
            key,
        ));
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
    };
    let bytes = serde_json::to_vec_pretty(&manifest).map_err(|e| err(e.into()))?;
    nevstereo_io::write_atomic(&partial.join("manifest.json"), &bytes).map_err(|e| err(e.into()))?;
    if final_dir.exists() {
        std::fs::remove_dir_all(&final_dir)
            .map_err(|e| err(anyhow::anyhow!("cannot replace {}: {e}", final_dir.display())))?;
    }
    std::fs::rename(&partial, &final_dir)
        .map_err(|e| err(anyhow::anyhow!("cannot finish {}: {e}", final_dir.display())))?;
    tracing::info!("stage {}: done in {:.1} s", spec.name, seconds);
    let rec = StageRecord { name: spec.name.to_string(), seconds, skipped: not_needed, not_needed, notes };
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
}
