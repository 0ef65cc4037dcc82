//! nevstereo-pipeline: the stages of SPEC.md section 1 in order, with stage folders, manifests and resume,
//! the SfM driver (COLMAP) and the reports.

pub mod data;
pub mod ingest;
pub mod report;
pub mod sfm;
pub mod stage;
