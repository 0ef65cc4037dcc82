//! `nevstereo run`'s SfM flags: shorthands for `--set sfm.KEY=VALUE` (the `[sfm]` table, `crates/pipeline/src/sfm`).

use clap::Args;
use std::path::PathBuf;

/// `--sfm-gpu`, `--mapper`, `--sfm-matcher`, `--vocab-tree`.
#[derive(Args, Debug, Clone, Default)]
pub struct SfmArgs {
    /// COLMAP's SIFT on the GPU: auto (when COLMAP was built with CUDA and an NVIDIA GPU is visible), on (an error
    /// without CUDA), off. Shorthand for `--set sfm.gpu=...`.
    #[arg(long, value_parser = ["auto", "on", "off"])]
    pub sfm_gpu: Option<String>,
    /// COLMAP mapper: incremental (`mapper`), global (`global_mapper`, GLOMAP, COLMAP 3.13 and later; much faster
    /// on large sets), hierarchical (`hierarchical_mapper`). Shorthand for `--set sfm.mapper=...`.
    #[arg(long, value_parser = ["incremental", "global", "hierarchical"])]
    pub mapper: Option<String>,
    /// COLMAP matcher: auto (sequential for video-like frame names such as frame_00001.jpg, frame_00002.jpg, ...,
    /// else exhaustive), exhaustive, sequential, vocab-tree (needs --vocab-tree). Shorthand for
    /// `--set sfm.matcher=...`.
    #[arg(long, value_parser = ["auto", "exhaustive", "sequential", "vocab-tree"])]
    pub sfm_matcher: Option<String>,
    /// Vocabulary tree file for `--sfm-matcher vocab-tree` (COLMAP's vocab_tree_*.bin). Shorthand for
    /// `--set sfm.vocab_tree=PATH`.
    #[arg(long)]
    pub vocab_tree: Option<PathBuf>,
}

impl SfmArgs {
    /// The `--set` lines these flags stand for.
    pub fn sets(&self) -> Vec<String> {
        let quoted = |s: &str| toml::Value::String(s.to_string()).to_string();
        let mut v = vec![];
        if let Some(g) = &self.sfm_gpu {
            v.push(format!("sfm.gpu={}", quoted(g)));
        }
        if let Some(m) = &self.mapper {
            v.push(format!("sfm.mapper={}", quoted(m)));
        }
        if let Some(m) = &self.sfm_matcher {
            v.push(format!("sfm.matcher={}", quoted(m)));
        }
        if let Some(p) = &self.vocab_tree {
            v.push(format!("sfm.vocab_tree={}", quoted(&p.display().to_string())));
        }
        v
    }
}
