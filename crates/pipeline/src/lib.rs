//! nevstereo-pipeline: the stages of docs/method.md section 1 in order (`run`), with stage folders, manifests and
//! resume (`stage`), the SfM driver (`sfm`, COLMAP), the run configuration (`config`), the evaluation of a
//! run against ground truth (`evaluate`), the reports (`report`) and the built-in demo (`demo`).

pub mod config;
pub mod data;
pub mod demo;
pub mod evaluate;
pub mod ingest;
pub mod report;
pub mod run;
pub mod sfm;
pub mod stage;

pub use config::{RunConfig, resolve};
pub use run::{RunOptions, STAGES, run};
