//! nevstereo-pipeline: the stages of docs/method.md section 1 as a table, one module each (`stages`), with
//! stage folders, manifests and resume (`stage`), the exclusive lock on a run's output folder (`lock`), the SfM
//! driver (`sfm`, COLMAP), the one run configuration and its resolver (`config`), the evaluation of a run against ground truth (`evaluate`) and the reports
//! (`report`); the built-in demo is the CLI's (`nevstereo demo`, on `nevstereo_synth`).

pub mod backbone;
pub mod camera_path;
pub mod config;
pub mod data;
pub mod evaluate;
pub mod export;
pub mod ingest;
pub mod interrupt;
pub mod lock;
pub mod outputs;
pub mod products;
pub mod report;
pub mod sfm;
pub mod stage;
pub mod stages;
pub mod validate;

pub use config::{RunConfig, resolve};
pub use stages::{RunOptions, STAGES, check_out_folder, lock_out, run, run_locked, stage_index, stage_names};
