//! nevstereo-bench: the benchmarks behind `nevstereo bench field|stereo|mvcg|fusion` (each prints one JSON
//! object, with the peers of `../shared/PEERS.md` measured in the same run), the peers' runners, and the fixtures
//! the benchmarks and the tests share. The libraries do not depend on this crate; the CLI does, and tests use
//! [`fixtures`] as a dev-dependency.
//!
//! - [`field`]: training throughput of the radiance field; [`field_step`] times the steps, [`peer_step`] is the
//!   canonical hash-grid NeRF step of PEERS.md built from `nevstereo_field::backend::cpu`'s kernels.
//! - [`stereo`]: SGM against OpenCV's StereoSGBM.
//! - [`backbones`]: the NVS-stereo depth of each backbone against the SfM depth (the paper's Tables 9/10).
//! - [`gs_render`]: the render time of trained Gaussians against a preset's field.
//! - [`fidelity`]: the whole pipeline on a matrix of scenes, sizes and pose states, against their GT.
//! - [`mvcg`]: Mv-CG on the synthetic room with exact ground truth ([`fixtures`]); [`mvcg_matrix`] its robustness
//!   matrix and its scaling in the number of views.
//! - [`nvs`]: multi-baseline NVS stereo against one pair, and the final depth rule, with exact GT.
//! - [`fusion`]: TSDF and marching cubes against Open3D and scikit-image.
//! - [`peers`]: the peers' Python (`--python`, `$NEVSTEREO_PYTHON`, `python3`), install checks, runners.

// The canonical step indexes several parallel arrays by the same loop variable and takes many slices (as
// nevstereo-field's kernels, which it is built from).
#![allow(clippy::needless_range_loop, clippy::too_many_arguments)]

pub mod backbones;
pub mod fidelity;
pub mod field;
pub mod field_step;
pub mod fixtures;
pub mod fusion;
pub mod gs_render;
pub mod mvcg;
pub mod mvcg_matrix;
pub mod nvs;
pub mod peer_seam;
pub mod peer_step;
pub mod peers;
pub mod stereo;
