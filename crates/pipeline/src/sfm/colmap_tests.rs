//! The command lines built for the capabilities of COLMAP 3.8 (Debian 12, no CUDA) and 3.13 (CUDA, GLOMAP).

use super::colmap::*;
use super::{Mapper, Matcher, SfmConfig, SfmGpu};
use std::path::PathBuf;

/// The head of `colmap help` of Debian's 3.8 and its command list (abridged).
const HELP_38: &str = "COLMAP 3.8 -- Structure-from-Motion and Multi-View Stereo
              (Commit Unknown on Unknown without CUDA)

Usage:
  colmap [command] [options]

Available commands:
  help
  gui
  exhaustive_matcher
  feature_extractor
  hierarchical_mapper
  mapper
  sequential_matcher
  vocab_tree_matcher
";
const EXTRACT_38: &str = "  --SiftExtraction.num_threads arg (=-1)\n  --SiftExtraction.use_gpu arg (=1)\n";

/// The same for a CUDA build of 3.13.
const HELP_313: &str = "COLMAP 3.13.0 -- Structure-from-Motion and Multi-View Stereo
              (Commit 6e3b2f1 on 2025-11-20 with CUDA)

Available commands:
  help
  exhaustive_matcher
  feature_extractor
  global_mapper
  hierarchical_mapper
  mapper
  sequential_matcher
  vocab_tree_matcher
";
const EXTRACT_313: &str = "  --FeatureExtraction.num_threads arg (=-1)\n  --FeatureExtraction.use_gpu arg (=1)\n  \
                           --SiftExtraction.max_num_features arg (=8192)\n";

fn caps38() -> ColmapCaps {
    ColmapCaps::from_help(HELP_38, EXTRACT_38)
}

fn caps313() -> ColmapCaps {
    ColmapCaps::from_help(HELP_313, EXTRACT_313)
}

fn paths() -> (PathBuf, PathBuf, PathBuf) {
    (PathBuf::from("/w/db.db"), PathBuf::from("/w/images"), PathBuf::from("/w/sparse"))
}

/// The value after `flag` in `args`.
fn value<'a>(args: &'a [String], flag: &str) -> Option<&'a str> {
    args.iter().position(|a| a == flag).map(|i| args[i + 1].as_str())
}

#[test]
fn the_help_texts_give_the_capabilities() {
    assert_eq!(
        caps38(),
        ColmapCaps {
            version: "3.8".into(),
            options: OptionStyle::Sift,
            global_mapper: false,
            hierarchical_mapper: true,
            cuda: false
        }
    );
    assert_eq!(
        caps313(),
        ColmapCaps {
            version: "3.13.0".into(),
            options: OptionStyle::Feature,
            global_mapper: true,
            hierarchical_mapper: true,
            cuda: true
        }
    );
    // the option names decide, not the version: a 3.12 prints SiftExtraction
    let c = ColmapCaps::from_help(&HELP_313.replace("3.13.0", "3.12.4"), EXTRACT_38);
    assert_eq!((c.version.as_str(), c.options), ("3.12.4", OptionStyle::Sift));
    // without option names the version decides
    assert_eq!(ColmapCaps::from_help(HELP_313, "").options, OptionStyle::Feature);
    assert_eq!(ColmapCaps::from_help(HELP_38, "").options, OptionStyle::Sift);
}

#[test]
fn the_installed_colmap_is_probed() {
    if !super::colmap_available("colmap") {
        eprintln!("COLMAP not installed: skipping (CI installs it)");
        return;
    }
    let c = probe("colmap").unwrap();
    // Debian 12's package, which CI installs
    if c.version == "3.8" {
        assert_eq!(c.options, OptionStyle::Sift);
        assert!(!c.global_mapper && c.hierarchical_mapper && !c.cuda, "{c:?}");
    }
    assert_eq!(probe("colmap").unwrap(), c, "the second probe is the cached first");
}

#[test]
fn extractor_option_names_follow_the_version() {
    let (db, img, _) = paths();
    let cfg = SfmConfig::default();
    let a = extractor_args(&caps38(), &cfg, false, &db, &img, 2);
    assert_eq!(
        a,
        [
            "feature_extractor",
            "--database_path",
            "/w/db.db",
            "--image_path",
            "/w/images",
            "--ImageReader.camera_model",
            "SIMPLE_RADIAL",
            "--ImageReader.single_camera",
            "1",
            "--SiftExtraction.use_gpu",
            "0",
            "--SiftExtraction.num_threads",
            "2"
        ]
    );
    let a = extractor_args(&caps313(), &cfg, true, &db, &img, 16);
    assert_eq!(value(&a, "--FeatureExtraction.use_gpu"), Some("1"));
    assert_eq!(value(&a, "--FeatureExtraction.num_threads"), Some("16"));
    assert!(!a.iter().any(|s| s.starts_with("--SiftExtraction")), "{a:?}");
}

#[test]
fn matcher_command_lines_for_each_matcher_and_version() {
    let (db, _, _) = paths();
    let tree = tempfile::NamedTempFile::new().unwrap();
    let cfg = SfmConfig { vocab_tree: Some(tree.path().to_path_buf()), sequential_overlap: 7, ..Default::default() };
    for (caps, group) in [(caps38(), "SiftMatching"), (caps313(), "FeatureMatching")] {
        for gpu in [false, true] {
            let a = matcher_args(&caps, &cfg, Matcher::Exhaustive, gpu, &db, 3).unwrap();
            assert_eq!(a[0], "exhaustive_matcher");
            assert_eq!(value(&a, "--database_path"), Some("/w/db.db"));
            assert_eq!(value(&a, &format!("--{group}.use_gpu")), Some(if gpu { "1" } else { "0" }));
            assert_eq!(value(&a, &format!("--{group}.num_threads")), Some("3"));
            let other = if group == "SiftMatching" { "--FeatureMatching" } else { "--SiftMatching" };
            assert!(!a.iter().any(|s| s.starts_with(other)), "{a:?}");
        }
        let a = matcher_args(&caps, &cfg, Matcher::Sequential, false, &db, 3).unwrap();
        assert_eq!(a[0], "sequential_matcher");
        assert_eq!(value(&a, "--SequentialMatching.overlap"), Some("7"));
        let a = matcher_args(&caps, &cfg, Matcher::VocabTree, false, &db, 3).unwrap();
        assert_eq!(a[0], "vocab_tree_matcher");
        assert_eq!(value(&a, "--VocabTreeMatching.vocab_tree_path"), tree.path().to_str());
    }
    let e = matcher_args(&caps38(), &SfmConfig::default(), Matcher::VocabTree, false, &db, 1).unwrap_err();
    assert!(e.to_string().contains("pass --vocab-tree PATH"), "{e}");
    let missing = SfmConfig { vocab_tree: Some("/nonexistent/tree.bin".into()), ..Default::default() };
    let e = matcher_args(&caps38(), &missing, Matcher::VocabTree, false, &db, 1).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/tree.bin") && e.to_string().contains("does not exist"), "{e}");
}

#[test]
fn mapper_command_lines_and_the_missing_global_mapper() {
    let (db, img, sparse) = paths();
    for caps in [caps38(), caps313()] {
        let a = mapper_args(&caps, Mapper::Incremental, &db, &img, &sparse, 4).unwrap();
        assert_eq!(a[0], "mapper");
        assert_eq!(value(&a, "--Mapper.num_threads"), Some("4"));
        assert_eq!(value(&a, "--output_path"), Some("/w/sparse"));
        let a = mapper_args(&caps, Mapper::Hierarchical, &db, &img, &sparse, 4).unwrap();
        assert_eq!(a[0], "hierarchical_mapper");
        assert_eq!(value(&a, "--image_path"), Some("/w/images"));
    }
    let a = mapper_args(&caps313(), Mapper::Global, &db, &img, &sparse, 4).unwrap();
    assert_eq!(a[0], "global_mapper");
    assert_eq!(value(&a, "--GlobalMapper.num_threads"), Some("4"));
    let e = mapper_args(&caps38(), Mapper::Global, &db, &img, &sparse, 4).unwrap_err().to_string();
    assert!(e.contains("COLMAP 3.8 has none") && e.contains("--mapper incremental"), "{e}");
}

#[test]
fn gpu_auto_needs_cuda_and_a_gpu_and_on_without_cuda_is_an_error() {
    let (c38, c313) = (caps38(), caps313());
    assert!(!resolve_gpu(SfmGpu::Auto, &c38, true).unwrap());
    assert!(!resolve_gpu(SfmGpu::Auto, &c313, false).unwrap());
    assert!(resolve_gpu(SfmGpu::Auto, &c313, true).unwrap());
    assert!(!resolve_gpu(SfmGpu::Off, &c313, true).unwrap());
    assert!(resolve_gpu(SfmGpu::On, &c313, true).unwrap());
    let e = resolve_gpu(SfmGpu::On, &c38, true).unwrap_err().to_string();
    assert!(e.contains("COLMAP 3.8 was built without CUDA"), "{e}");
}

#[test]
fn video_like_names_choose_the_sequential_matcher() {
    let names = |f: &dyn Fn(usize) -> String, n: usize| (0..n).map(f).collect::<Vec<String>>();
    let video = names(&|k| format!("frame_{:05}.jpg", k + 1), 40);
    assert!(looks_like_video(&video));
    let cfg = SfmConfig::default();
    assert_eq!(cfg.matcher, Matcher::Auto);
    assert_eq!(resolve_matcher(&cfg, &video), Matcher::Sequential);
    // a gap, two prefixes, or unnumbered names are photo sets
    let mut gap = video.clone();
    gap.remove(10);
    assert!(!looks_like_video(&gap));
    let mut mixed = video.clone();
    mixed[3] = "other_00004.jpg".into();
    assert!(!looks_like_video(&mixed));
    assert!(!looks_like_video(&["door.jpg".into(), "wall.jpg".into(), "roof.jpg".into()]));
    assert_eq!(resolve_matcher(&cfg, &gap), Matcher::Exhaustive);
    // within the sequential window exhaustive matching gives the same pairs: it stays exhaustive
    let short = names(&|k| format!("DSC_{:04}.JPG", k + 1), 11);
    assert!(looks_like_video(&short));
    assert_eq!(resolve_matcher(&cfg, &short), Matcher::Exhaustive);
    // an explicit choice is kept
    let seq = SfmConfig { matcher: Matcher::Sequential, ..Default::default() };
    assert_eq!(resolve_matcher(&seq, &gap), Matcher::Sequential);
}
