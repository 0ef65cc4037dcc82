//! The COLMAP command line across versions: what the installed binary offers, probed once per binary
//! (`colmap help`, `colmap version`, `colmap feature_extractor -h`), and the command lines built from a table keyed
//! by it.
//!
//! | capability | 3.8 - 3.12 | 3.13 and later |
//! |---|---|---|
//! | SIFT options | `--SiftExtraction.*`, `--SiftMatching.*` | `--FeatureExtraction.*`, `--FeatureMatching.*` |
//! | global mapper (GLOMAP) | absent | `global_mapper`, `--GlobalMapper.num_threads` |
//! | GPU SIFT | only in a build "with CUDA" (the header of `colmap -h`) | the same |

use super::{Mapper, Matcher, SfmConfig, SfmGpu};
use anyhow::{Context, Result, bail};
use std::collections::HashMap;
use std::path::Path;
use std::process::Command;
use std::sync::{Mutex, OnceLock};

/// The option group names of a COLMAP version.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OptionStyle {
    /// `SiftExtraction` / `SiftMatching` (COLMAP 3.8 - 3.12).
    Sift,
    /// `FeatureExtraction` / `FeatureMatching` (COLMAP 3.13 and later; the old names are gone).
    Feature,
}

impl OptionStyle {
    /// (extraction group, matching group).
    fn groups(self) -> (&'static str, &'static str) {
        match self {
            OptionStyle::Sift => ("SiftExtraction", "SiftMatching"),
            OptionStyle::Feature => ("FeatureExtraction", "FeatureMatching"),
        }
    }
}

/// What the installed COLMAP offers.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ColmapCaps {
    /// As the binary prints it (`3.8`, `3.13.0`), or `unknown`.
    pub version: String,
    pub options: OptionStyle,
    /// The `global_mapper` command (GLOMAP, built in from 3.13 on).
    pub global_mapper: bool,
    /// The `hierarchical_mapper` command.
    pub hierarchical_mapper: bool,
    /// Built with CUDA (GPU SIFT extraction and matching).
    pub cuda: bool,
}

impl ColmapCaps {
    /// The capabilities read from the text of `colmap help` (its header names the version and says "with CUDA" or
    /// "without CUDA"; its list names the commands) and of `colmap feature_extractor -h` (the option names).
    pub fn from_help(help: &str, extractor_help: &str) -> Self {
        let version = help
            .lines()
            .find_map(|l| l.trim().strip_prefix("COLMAP "))
            .and_then(|rest| rest.split_whitespace().next())
            .filter(|v| v.chars().next().is_some_and(|c| c.is_ascii_digit()))
            .unwrap_or("unknown")
            .to_string();
        let cuda = !help.contains("without CUDA") && help.contains("with CUDA");
        let has_command = |name: &str| help.lines().any(|l| l.trim() == name);
        let options = if extractor_help.contains("--FeatureExtraction.") {
            OptionStyle::Feature
        } else if extractor_help.contains("--SiftExtraction.") {
            OptionStyle::Sift
        } else if version_at_least(&version, 3, 13) {
            tracing::warn!("COLMAP {version}: `feature_extractor -h` lists no SIFT options; using FeatureExtraction.*");
            OptionStyle::Feature
        } else {
            tracing::warn!("COLMAP {version}: `feature_extractor -h` lists no SIFT options; using SiftExtraction.*");
            OptionStyle::Sift
        };
        ColmapCaps {
            version,
            options,
            global_mapper: has_command("global_mapper"),
            hierarchical_mapper: has_command("hierarchical_mapper"),
            cuda,
        }
    }
}

/// True when `version` (`3.13.0`) is at least `major.minor`.
fn version_at_least(version: &str, major: u32, minor: u32) -> bool {
    let mut it = version.split('.').map(|p| p.parse::<u32>().ok());
    match (it.next().flatten(), it.next().flatten()) {
        (Some(a), Some(b)) => (a, b) >= (major, minor),
        _ => false,
    }
}

fn output_text(colmap: &str, args: &[&str]) -> Result<String> {
    let out = Command::new(colmap)
        .args(args)
        .env("QT_QPA_PLATFORM", "offscreen")
        .output()
        .with_context(|| format!("cannot run `{colmap}` ({})", super::INSTALL_HINT))?;
    let mut s = String::from_utf8_lossy(&out.stdout).into_owned();
    s.push_str(&String::from_utf8_lossy(&out.stderr));
    Ok(s)
}

/// Probes the COLMAP binary `colmap` once per process (later calls return the first answer).
pub fn probe(colmap: &str) -> Result<ColmapCaps> {
    static CACHE: OnceLock<Mutex<HashMap<String, ColmapCaps>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    if let Some(c) = cache.lock().unwrap_or_else(|e| e.into_inner()).get(colmap) {
        return Ok(c.clone());
    }
    let mut help = output_text(colmap, &["help"])?;
    if !help.lines().any(|l| l.trim().starts_with("COLMAP ")) {
        // newer builds also answer `colmap version`
        help.push_str(&output_text(colmap, &["version"])?);
    }
    let extractor = output_text(colmap, &["feature_extractor", "-h"])?;
    let caps = ColmapCaps::from_help(&help, &extractor);
    tracing::info!(
        "COLMAP {} ({} options, {}, global_mapper {})",
        caps.version,
        caps.options.groups().0,
        if caps.cuda { "with CUDA" } else { "without CUDA" },
        if caps.global_mapper { "present" } else { "absent" }
    );
    cache.lock().unwrap_or_else(|e| e.into_inner()).insert(colmap.to_string(), caps.clone());
    Ok(caps)
}

/// True when an NVIDIA GPU is visible: `/dev/nvidia0` exists or `nvidia-smi -L` lists one.
pub fn nvidia_gpu_visible() -> bool {
    Path::new("/dev/nvidia0").exists()
        || Command::new("nvidia-smi")
            .arg("-L")
            .output()
            .map(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).contains("GPU"))
            .unwrap_or(false)
}

/// Whether SIFT runs on the GPU: `off` never, `on` always (an error when COLMAP has no CUDA), `auto` when COLMAP
/// was built with CUDA and `gpu_visible`.
pub fn resolve_gpu(mode: SfmGpu, caps: &ColmapCaps, gpu_visible: bool) -> Result<bool> {
    match mode {
        SfmGpu::Off => Ok(false),
        SfmGpu::On if !caps.cuda => bail!(
            "--sfm-gpu on (sfm.gpu = \"on\"): the installed COLMAP {} was built without CUDA, so it has no GPU SIFT; \
             install a CUDA build of COLMAP or use --sfm-gpu auto|off",
            caps.version
        ),
        SfmGpu::On => {
            if !gpu_visible {
                tracing::warn!("--sfm-gpu on: no NVIDIA GPU is visible (/dev/nvidia0, nvidia-smi); COLMAP may fail");
            }
            Ok(true)
        }
        SfmGpu::Auto => Ok(caps.cuda && gpu_visible),
    }
}

/// `(prefix, number, digits, extension)` of a name that ends in a number before its extension
/// (`frame_00012.jpg` -> `("frame_", 12, 5, "jpg")`).
fn numbered(name: &str) -> Option<(&str, u64, usize, &str)> {
    let (stem, ext) = name.rsplit_once('.')?;
    let digits = stem.len() - stem.trim_end_matches(|c: char| c.is_ascii_digit()).len();
    if digits == 0 {
        return None;
    }
    let (prefix, num) = stem.split_at(stem.len() - digits);
    Some((prefix, num.parse().ok()?, digits, ext))
}

/// True when the (sorted) names look like the frames of a video: one prefix and extension, numbered consecutively
/// (`frame_00001.jpg`, `frame_00002.jpg`, ...), at least 3 of them.
pub fn looks_like_video(names: &[String]) -> bool {
    if names.len() < 3 {
        return false;
    }
    let Some(parts) = names.iter().map(|n| numbered(n)).collect::<Option<Vec<_>>>() else {
        return false;
    };
    let (p0, n0, d0, e0) = parts[0];
    parts.iter().enumerate().all(|(k, &(p, n, d, e))| p == p0 && e == e0 && d == d0 && n == n0 + k as u64)
}

/// The matcher for `names`: `auto` is `sequential` for video-like names (more of them than the sequential
/// window, which would match every pair anyway) and `exhaustive` otherwise; the choice is logged.
pub fn resolve_matcher(cfg: &SfmConfig, names: &[String]) -> Matcher {
    match cfg.matcher {
        Matcher::Auto if looks_like_video(names) && names.len() > cfg.sequential_overlap + 1 => {
            tracing::info!(
                "SfM matcher: sequential ({} .. {} are numbered consecutively, like video frames; \
                 pass --sfm-matcher exhaustive for an unordered photo set)",
                names[0],
                names[names.len() - 1]
            );
            Matcher::Sequential
        }
        Matcher::Auto => Matcher::Exhaustive,
        m => m,
    }
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

fn bit(b: bool) -> &'static str {
    if b { "1" } else { "0" }
}

/// `colmap feature_extractor ...`.
pub fn extractor_args(
    caps: &ColmapCaps,
    cfg: &SfmConfig,
    gpu: bool,
    db: &Path,
    images: &Path,
    threads: usize,
) -> Vec<String> {
    let (ext, _) = caps.options.groups();
    let mut a = strings(&["feature_extractor", "--database_path"]);
    a.extend([db.display().to_string(), "--image_path".into(), images.display().to_string()]);
    a.extend(strings(&[
        "--ImageReader.camera_model",
        &cfg.camera_model,
        "--ImageReader.single_camera",
        bit(cfg.single_camera),
    ]));
    a.extend([format!("--{ext}.use_gpu"), bit(gpu).into(), format!("--{ext}.num_threads"), threads.to_string()]);
    a
}

/// `colmap exhaustive_matcher|sequential_matcher|vocab_tree_matcher ...` for a resolved matcher (not `auto`).
pub fn matcher_args(
    caps: &ColmapCaps,
    cfg: &SfmConfig,
    matcher: Matcher,
    gpu: bool,
    db: &Path,
    threads: usize,
) -> Result<Vec<String>> {
    let (_, m) = caps.options.groups();
    let mut a = match matcher {
        Matcher::Exhaustive | Matcher::Auto => strings(&["exhaustive_matcher"]),
        Matcher::Sequential => {
            strings(&["sequential_matcher", "--SequentialMatching.overlap", &cfg.sequential_overlap.to_string()])
        }
        Matcher::VocabTree => {
            let Some(tree) = &cfg.vocab_tree else {
                bail!(
                    "--sfm-matcher vocab-tree needs a vocabulary tree file: pass --vocab-tree PATH (sfm.vocab_tree), \
                     e.g. one of COLMAP's published vocab_tree_flickr100K_words*.bin"
                );
            };
            if !tree.is_file() {
                bail!("the vocabulary tree {} (--vocab-tree, sfm.vocab_tree) does not exist", tree.display());
            }
            let mut a = strings(&["vocab_tree_matcher", "--VocabTreeMatching.vocab_tree_path"]);
            a.push(tree.display().to_string());
            a
        }
    };
    a.extend(["--database_path".into(), db.display().to_string()]);
    a.extend([format!("--{m}.use_gpu"), bit(gpu).into(), format!("--{m}.num_threads"), threads.to_string()]);
    Ok(a)
}

/// `colmap mapper|global_mapper|hierarchical_mapper ...`; a clear error when the installed COLMAP lacks the mapper.
pub fn mapper_args(
    caps: &ColmapCaps,
    mapper: Mapper,
    db: &Path,
    images: &Path,
    sparse: &Path,
    threads: usize,
) -> Result<Vec<String>> {
    let (cmd, threads_opt) = match mapper {
        Mapper::Incremental => ("mapper", "--Mapper.num_threads"),
        Mapper::Global if !caps.global_mapper => bail!(
            "--mapper global (sfm.mapper = \"global\") needs COLMAP's global_mapper (GLOMAP, in COLMAP 3.13 and later); \
             the installed COLMAP {} has none: upgrade COLMAP or use --mapper incremental",
            caps.version
        ),
        Mapper::Global => ("global_mapper", "--GlobalMapper.num_threads"),
        Mapper::Hierarchical if !caps.hierarchical_mapper => bail!(
            "--mapper hierarchical (sfm.mapper = \"hierarchical\"): the installed COLMAP {} has no hierarchical_mapper",
            caps.version
        ),
        Mapper::Hierarchical => ("hierarchical_mapper", "--Mapper.num_threads"),
    };
    let mut a = strings(&[cmd, "--database_path"]);
    a.extend([db.display().to_string(), "--image_path".into(), images.display().to_string()]);
    a.extend(["--output_path".into(), sparse.display().to_string(), threads_opt.into(), threads.to_string()]);
    Ok(a)
}
