//! nevstereo-pipeline: the stages of SPEC.md section 1 in order (`run`), with stage folders, manifests and
//! resume (`stage`), the SfM driver (`sfm`, COLMAP), the run configuration (`config`), the evaluation of a
//! run against ground truth (`evaluate`) and the reports (`report`); the built-in demo is the CLI's
//! (`nevstereo demo`, on `nevstereo_synth`).

pub mod config;
pub mod data;
pub mod evaluate;
pub mod ingest;
pub mod report;
pub mod run;
pub mod sfm;
pub mod stage;

pub use config::{RunConfig, resolve};
pub use run::{RunOptions, STAGES, run};
