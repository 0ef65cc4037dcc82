//! Hand-written backward passes: blending ([`raster`]), conic / 2D covariance / EWA projection
//! ([`project`]), 3D covariance from scale and rotation and the activations ([`covariance`]). The SH
//! backward is in [`crate::sh`]. Each is tested against f64 finite differences in `tests/`.

pub mod covariance;
pub mod project;
pub mod raster;

use crate::model::Gaussians;
use crate::project::View;
use crate::render::Forward;

/// Per-pixel gradients of the loss with respect to the blended outputs.
#[derive(Clone, Debug)]
pub struct PixelGrads {
    /// dL/d colour (row-major pixels).
    pub color: Vec<[f64; 3]>,
    /// dL/d blended depth sum (empty: none).
    pub depth: Vec<f64>,
    /// dL/d accumulated opacity (empty: none).
    pub alpha: Vec<f64>,
}

/// The whole backward pass: parameter gradients are added to `grad` (same shape as `g`); returns per
/// Gaussian dL/d(pixel mean) (zero for culled Gaussians), which densification accumulates.
pub fn backward(g: &Gaussians, view: &View, fwd: &Forward, pg: &PixelGrads, grad: &mut Gaussians) -> Vec<[f64; 2]> {
    let sg = raster::blend_backward(&fwd.splats, &fwd.tiles, &fwd.blended, fwd.bg, pg);
    project::project_backward(g, view, &fwd.splats, &sg, grad);
    sg.iter().map(|s| s.mean).collect()
}
