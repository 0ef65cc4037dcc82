//! The kernel seam. Every hot operation of the field (hash encoding, MLP, compositing, proposal resampling,
//! losses, Adam) is a kernel of [`cpu`], the reference implementation, with the same loop structure a GPU
//! kernel has (one ray or one level per work item). [`gpu`] holds the WGSL twins of the kernels ported so far
//! (encode, MLP and compositing forward / backward, proposal resampling, losses, Adam), each checked against its
//! CPU twin.

pub mod cpu;
pub mod gpu;
pub mod seam;

pub use seam::{Backend, Cpu};
