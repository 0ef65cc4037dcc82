//! The kernel seam. Every hot operation of the field (hash encoding, MLP, compositing, proposal resampling,
//! losses, Adam) is a kernel of [`cpu`], the reference implementation, with the same loop structure a GPU
//! kernel would have (one ray or one level per work item). A CUDA backend is to provide the same functions
//! over device buffers and be checked against these kernel by kernel.

pub mod cpu;
