//! nevstereo-field: a ZipNeRF-style radiance field trained on the CPU with hand-derived gradients.
//!
//! Public surface: [`FieldConfig`] (every size and weight, serde), [`train()`] (views in, [`TrainedField`] out),
//! [`TrainedField`] (`save` / `load` / `render` / [`nevstereo_geom::ViewRenderer`]). The kernels live behind the
//! seam in [`backend`] (public: the benchmarks of `nevstereo-bench` build the canonical peer step from them).

// Numerical kernels index several parallel arrays by the same loop variable and take many slices; these
// lints would make them harder to compare with their formulas (and with a future GPU kernel).
#![allow(clippy::needless_range_loop, clippy::too_many_arguments, clippy::excessive_precision, clippy::type_complexity)]

pub mod backend;
pub mod config;
pub mod device_render;
pub mod field;
pub mod memory;
pub mod model;
pub mod real;
pub mod stepper;
pub mod train;

pub use config::{FieldConfig, GridConfig};
pub use field::{FieldError, Normalization, TrainedField};
pub use real::Real;
pub use train::{Callbacks, NoCallbacks, StepInfo, TrainOptions, TrainView, train};
