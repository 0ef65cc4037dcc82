//! The CPU reference backend: plain Rust kernels with hand-written backward passes, multi-threaded with rayon
//! where a kernel is called on a whole batch, and single-threaded where the caller parallelises over chunks
//! of rays. Every kernel has an f64 finite-difference test next to it.

pub mod adam;
pub mod composite;
pub mod encode;
pub mod losses;
pub mod mip;
pub mod mlp;
pub mod pages;
pub mod resample;
pub mod sgemm;
