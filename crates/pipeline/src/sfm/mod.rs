//! Stage 1a: Structure from Motion with the COLMAP command line (docs/method.md section 3).
//!
//! The installed COLMAP is probed once (`colmap.rs`: its version, option names, mappers and CUDA) and the command
//! lines follow that version (3.8 through current). GPU SIFT is used only when COLMAP was built with CUDA and a GPU
//! is visible (`gpu = "auto"`; the Debian package has no CUDA). The result is a folder in COLMAP-text layout:
//! `images/` (undistorted to PINHOLE by COLMAP's `image_undistorter`) and `sparse/0/{cameras,images,points3D}.txt`.

pub mod colmap;
#[cfg(test)]
mod colmap_tests;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::Command;

/// How images are matched.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Matcher {
    /// `sequential` when the file names look like video frames (one prefix, numbered consecutively, more of them
    /// than the sequential window), else `exhaustive`.
    Auto,
    /// Every pair (photo sets).
    Exhaustive,
    /// Neighbours in file-name order (video-like sets).
    Sequential,
    /// Image retrieval with a vocabulary tree (`vocab_tree`; large photo sets).
    VocabTree,
}

/// Which COLMAP mapper builds the model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mapper {
    /// `mapper`, COLMAP's incremental SfM.
    Incremental,
    /// `global_mapper` (GLOMAP, built into COLMAP 3.13 and later): much faster on large sets.
    Global,
    /// `hierarchical_mapper`: incremental SfM on overlapping clusters, merged.
    Hierarchical,
}

/// Whether COLMAP's SIFT extraction and matching run on the GPU.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SfmGpu {
    /// When COLMAP was built with CUDA and an NVIDIA GPU is visible.
    Auto,
    /// Always (an error when COLMAP has no CUDA).
    On,
    /// Never.
    Off,
}

/// SfM configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SfmConfig {
    /// Path or name of the COLMAP binary.
    pub colmap: String,
    pub matcher: Matcher,
    pub mapper: Mapper,
    pub gpu: SfmGpu,
    /// The vocabulary tree file for `matcher = "vocab-tree"`.
    pub vocab_tree: Option<PathBuf>,
    /// COLMAP camera model for feature extraction (one camera shared by all images).
    pub camera_model: String,
    pub single_camera: bool,
    /// Worker threads for COLMAP (0 = all cores).
    pub threads: usize,
    /// Sequential matcher overlap (images on each side).
    pub sequential_overlap: usize,
}

impl Default for SfmConfig {
    fn default() -> Self {
        Self {
            colmap: "colmap".into(),
            matcher: Matcher::Auto,
            mapper: Mapper::Incremental,
            gpu: SfmGpu::Auto,
            vocab_tree: None,
            camera_model: "SIMPLE_RADIAL".into(),
            single_camera: true,
            threads: 0,
            sequential_overlap: 10,
        }
    }
}

/// What SfM produced.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SfmReport {
    pub images: usize,
    pub registered: usize,
    pub unregistered: Vec<String>,
    pub points: usize,
    pub seconds_extract: f64,
    pub seconds_match: f64,
    pub seconds_map: f64,
}

/// The message shown when COLMAP cannot be started.
pub const INSTALL_HINT: &str = "COLMAP is needed for SfM on images without poses: install it with `sudo apt-get install colmap` (Debian/Ubuntu), or pass a data set that has poses";

/// True when the COLMAP binary can be run.
pub fn colmap_available(colmap: &str) -> bool {
    Command::new(colmap).arg("help").output().map(|o| o.status.success() || !o.stdout.is_empty()).unwrap_or(false)
}

fn run(colmap: &str, args: &[String], log: &Path, step: &str) -> Result<f64> {
    let t0 = std::time::Instant::now();
    let out = Command::new(colmap)
        .args(args)
        .env("QT_QPA_PLATFORM", "offscreen")
        .output()
        .with_context(|| format!("cannot run `{colmap}` ({INSTALL_HINT})"))?;
    let mut text = String::from_utf8_lossy(&out.stdout).into_owned();
    text.push_str(&String::from_utf8_lossy(&out.stderr));
    std::fs::write(log, &text).with_context(|| format!("writing {}", log.display()))?;
    if !out.status.success() {
        let tail: Vec<&str> = text.lines().rev().take(40).collect();
        let tail: Vec<&str> = tail.into_iter().rev().collect();
        bail!("COLMAP {step} failed ({}); log {}:\n{}", out.status, log.display(), tail.join("\n"));
    }
    Ok(t0.elapsed().as_secs_f64())
}

/// Number of registered images and their names in a COLMAP text model.
fn text_model_images(dir: &Path) -> Result<Vec<String>> {
    let s = std::fs::read_to_string(dir.join("images.txt"))
        .with_context(|| format!("reading {}/images.txt", dir.display()))?;
    let mut names = vec![];
    let mut header = true;
    for line in s.lines() {
        let t = line.trim();
        if t.starts_with('#') {
            continue;
        }
        if header {
            if t.is_empty() {
                continue;
            }
            if let Some(n) = t.split_whitespace().nth(9) {
                names.push(n.to_string());
            }
        }
        header = !header;
    }
    Ok(names)
}

fn text_model_points(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("points3D.txt"))
        .map(|s| s.lines().filter(|l| !l.trim().is_empty() && !l.starts_with('#')).count())
        .unwrap_or(0)
}

/// Runs SfM on the images in `images` and writes a COLMAP-text data set into `out`
/// (`out/images/`, `out/sparse/0/*.txt`, logs and the database in `out/colmap/`).
pub fn run_sfm(images: &Path, out: &Path, cfg: &SfmConfig) -> Result<SfmReport> {
    if !colmap_available(&cfg.colmap) {
        bail!("`{}` not found or not runnable. {INSTALL_HINT}", cfg.colmap);
    }
    let mut names: Vec<String> = std::fs::read_dir(images)
        .with_context(|| format!("reading {}", images.display()))?
        .flatten()
        .filter(|e| e.path().is_file())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| {
            let l = n.to_ascii_lowercase();
            [".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".webp"].iter().any(|e| l.ends_with(e))
        })
        .collect();
    names.sort();
    if names.is_empty() {
        bail!("{}: no images (jpg, png, tif, bmp, webp) found", images.display());
    }
    let work = out.join("colmap");
    std::fs::create_dir_all(&work)?;
    let db = work.join("database.db");
    if db.exists() {
        std::fs::remove_file(&db)?;
    }
    let caps = colmap::probe(&cfg.colmap)?;
    let gpu = colmap::resolve_gpu(cfg.gpu, &caps, colmap::nvidia_gpu_visible())?;
    let matcher = colmap::resolve_matcher(cfg, &names);
    let threads = if cfg.threads == 0 { rayon::current_num_threads() } else { cfg.threads };
    tracing::info!(
        "SfM: COLMAP {}, SIFT on the {}, {:?} matcher, {:?} mapper",
        caps.version,
        if gpu { "GPU" } else { "CPU" },
        matcher,
        cfg.mapper
    );
    let s = |p: &Path| p.display().to_string();
    let a = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    let sparse = work.join("sparse");
    // every command line is built (and checked) before COLMAP runs
    let extract = colmap::extractor_args(&caps, cfg, gpu, &db, images, threads);
    let matching = colmap::matcher_args(&caps, cfg, matcher, gpu, &db, threads)?;
    let mapping = colmap::mapper_args(&caps, cfg.mapper, &db, images, &sparse, threads)?;
    let seconds_extract = run(&cfg.colmap, &extract, &work.join("feature_extractor.log"), "feature extraction")?;
    let seconds_match = run(&cfg.colmap, &matching, &work.join("matcher.log"), "matching")?;
    if sparse.exists() {
        std::fs::remove_dir_all(&sparse)?;
    }
    std::fs::create_dir_all(&sparse)?;
    let seconds_map = match run(&cfg.colmap, &mapping, &work.join("mapper.log"), "mapping") {
        Ok(t) => t,
        Err(e) => {
            let log = std::fs::read_to_string(work.join("mapper.log")).unwrap_or_default();
            if log.contains("No good initial image pair") || log.contains("failed to create sparse model") {
                bail!(
                    "SfM failed: COLMAP registered none of the {} images in {} (no good initial image pair: too little overlap or texture; see {}). nevstereo needs poses: try more overlapping views, larger images, or pass posed data",
                    names.len(),
                    images.display(),
                    work.join("mapper.log").display()
                );
            }
            return Err(e);
        }
    };
    // pick the model with the most registered images
    let mut best: Option<(usize, PathBuf)> = None;
    let mut models: Vec<PathBuf> =
        std::fs::read_dir(&sparse)?.flatten().map(|e| e.path()).filter(|p| p.is_dir()).collect();
    models.sort();
    for m in models {
        let txt = work.join(format!("txt_{}", m.file_name().unwrap_or_default().to_string_lossy()));
        std::fs::create_dir_all(&txt)?;
        let mut args = a(&["model_converter", "--input_path"]);
        args.extend([s(&m), "--output_path".into(), s(&txt), "--output_type".into(), "TXT".into()]);
        run(&cfg.colmap, &args, &work.join("model_converter.log"), "model conversion")?;
        let n = text_model_images(&txt)?.len();
        if best.as_ref().is_none_or(|(b, _)| n > *b) {
            best = Some((n, m));
        }
    }
    let registered_best = best.as_ref().map_or(0, |(n, _)| *n);
    let Some((_, model)) = best.filter(|(n, _)| *n >= 2) else {
        bail!(
            "SfM failed: COLMAP registered {registered_best} of {} images in {} (see {}); nevstereo needs poses of at least 2 images (the paper's first stated limitation). Try more overlapping views or pass posed data",
            names.len(),
            images.display(),
            work.join("mapper.log").display()
        );
    };
    // undistort to PINHOLE
    let dense = work.join("undistorted");
    if dense.exists() {
        std::fs::remove_dir_all(&dense)?;
    }
    let mut args = a(&["image_undistorter", "--image_path"]);
    args.extend([s(images), "--input_path".into(), s(&model), "--output_path".into(), s(&dense)]);
    args.extend(a(&["--output_type", "COLMAP"]));
    run(&cfg.colmap, &args, &work.join("image_undistorter.log"), "undistortion")?;
    let sparse0 = out.join("sparse/0");
    std::fs::create_dir_all(&sparse0)?;
    let mut args = a(&["model_converter", "--input_path"]);
    args.extend([s(&dense.join("sparse")), "--output_path".into(), s(&sparse0), "--output_type".into(), "TXT".into()]);
    run(&cfg.colmap, &args, &work.join("model_converter.log"), "model conversion")?;
    let out_images = out.join("images");
    if out_images.exists() {
        std::fs::remove_dir_all(&out_images)?;
    }
    std::fs::rename(dense.join("images"), &out_images).context("moving the undistorted images")?;
    let registered = text_model_images(&sparse0)?;
    let unregistered: Vec<String> = names.iter().filter(|n| !registered.contains(n)).cloned().collect();
    tracing::info!("COLMAP registered {} of {} images", registered.len(), names.len());
    if !unregistered.is_empty() {
        tracing::warn!(
            "COLMAP registered {} of {} images; not registered: {}",
            registered.len(),
            names.len(),
            unregistered.join(", ")
        );
    }
    Ok(SfmReport {
        images: names.len(),
        registered: registered.len(),
        unregistered,
        points: text_model_points(&sparse0),
        seconds_extract,
        seconds_match,
        seconds_map,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_colmap_says_what_to_install() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = SfmConfig { colmap: "/nonexistent/colmap".into(), ..Default::default() };
        let e = run_sfm(dir.path(), &dir.path().join("o"), &cfg).unwrap_err().to_string();
        assert!(e.contains("apt-get install colmap"), "{e}");
    }

    #[test]
    fn empty_folder_is_a_clear_error() {
        if !colmap_available("colmap") {
            eprintln!("COLMAP not installed: skipping (CI installs it)");
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("imgs")).unwrap();
        let e =
            run_sfm(&dir.path().join("imgs"), &dir.path().join("o"), &SfmConfig::default()).unwrap_err().to_string();
        assert!(e.contains("no images"), "{e}");
    }
}

#[cfg(test)]
mod real_tests {
    use super::*;

    /// SfM from scratch on the real photos of `multiview/kermit` (11 photos, 640x480; at 320 px COLMAP finds no
    /// initial pair, which the next test checks gives the clear error).
    #[test]
    fn registers_the_real_kermit_photos() {
        if !colmap_available("colmap") {
            eprintln!("COLMAP not installed: skipping (CI installs it)");
            return;
        }
        let src = nevstereo_io::shared::shared_data("multiview/kermit");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&src)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
            .collect();
        files.sort();
        assert_eq!(files.len(), 11);
        let dir = tempfile::tempdir().unwrap();
        let ing = crate::ingest::ingest_images(
            &files,
            &dir.path().join("images"),
            640,
            nevstereo_io::photo::Orientation::Apply,
        )
        .unwrap();
        assert!(ing.iter().all(|i| i.width == 640 && i.height == 480));
        let cfg = SfmConfig { camera_model: "SIMPLE_RADIAL".into(), ..Default::default() };
        let r = run_sfm(&dir.path().join("images"), &dir.path().join("sfm"), &cfg).unwrap();
        assert!(r.registered >= 10, "{r:?}");
        assert!(r.points > 100, "{r:?}");
        assert!(dir.path().join("sfm/sparse/0/cameras.txt").exists());
        let cams = std::fs::read_to_string(dir.path().join("sfm/sparse/0/cameras.txt")).unwrap();
        assert!(cams.contains("PINHOLE"), "undistorted model must be PINHOLE: {cams}");
        assert_eq!(std::fs::read_dir(dir.path().join("sfm/images")).unwrap().count(), r.registered);
    }

    /// Two unrelated images: SfM must stop with a clear error.
    #[test]
    fn unrelated_images_fail_clearly() {
        if !colmap_available("colmap") {
            eprintln!("COLMAP not installed: skipping (CI installs it)");
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let imgs = dir.path().join("images");
        std::fs::create_dir_all(&imgs).unwrap();
        for (k, seed) in [(0u32, 7u32), (1, 99)] {
            let img = image::RgbImage::from_fn(200, 150, |x, y| {
                let v = (x.wrapping_mul(2654435761u32 ^ seed).wrapping_add(y.wrapping_mul(40503 + seed)) >> 7) as u8;
                image::Rgb([v, v.wrapping_mul(3), v ^ 0x55])
            });
            img.save(imgs.join(format!("noise{k}.png"))).unwrap();
        }
        let e = run_sfm(&imgs, &dir.path().join("o"), &SfmConfig::default()).unwrap_err().to_string();
        assert!(e.contains("SfM failed") || e.contains("registered none"), "{e}");
    }
}
