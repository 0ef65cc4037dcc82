//! The seam through which stereo pair synthesis and Mv-CG use a radiance field (or any renderer with
//! exact geometry, such as the synthetic ray tracer) without depending on its internals.

use crate::{DepthMap, Image, Pinhole, Pose};
use nalgebra::Vector6;

/// One rendered view.
#[derive(Clone, Debug)]
pub struct RenderedView {
    /// RGB in [0, 1], 3 channels.
    pub rgb: Image<f32>,
    /// Median depth (where the accumulated weight crosses 0.5), metres along the optical axis; invalid = NaN or <= 0.
    pub depth: DepthMap,
    /// Expected depth `sum w t / sum w`, when the renderer has it.
    pub expected_depth: Option<DepthMap>,
    /// Accumulated opacity in [0, 1], when the renderer has it.
    pub accumulation: Option<Image<f32>>,
}

/// A per-pixel depth prior on a camera's pixel grid: supervisory depth d^ and its sigma (both metres along the
/// optical axis; a pixel without a prior has a non-finite or non-positive value in either map).
#[derive(Clone, Debug)]
pub struct DepthPrior {
    /// d^.
    pub depth: DepthMap,
    /// sigma.
    pub sigma: DepthMap,
}

/// Photometric loss of a batch of pixels and its gradient with respect to a camera pose.
#[derive(Clone, Debug)]
pub struct PoseGradient {
    /// Mean loss over the pixels.
    pub loss: f64,
    /// d loss / d xi for the left increment `exp(xi) * pose` (xi = (rho, phi), see [`Pose::retract`]).
    pub grad: Vector6<f64>,
}

/// The render of one pixel and its Jacobian with respect to the camera pose, for a Gauss-Newton photometric term.
#[derive(Clone, Debug)]
pub struct PixelPoseJacobian {
    /// Rendered RGB in [0, 1].
    pub rgb: [f64; 3],
    /// `d rgb_c / d xi` for the left increment `exp(xi) * pose` (xi = (rho, phi)), one row per channel.
    pub jac: [[f64; 6]; 3],
    /// Accumulated opacity in [0, 1], when the renderer has it.
    pub acc: Option<f64>,
}

/// One pixel's render: RGB in [0, 1] and the accumulated opacity when the renderer has it.
pub type PixelColour = ([f64; 3], Option<f64>);

/// Something that renders a pinhole camera at a pose, in the scene's own frame and units.
pub trait ViewRenderer: Sync {
    /// Renders the full image of `cam` at camera-to-world `pose`.
    fn render(&self, cam: &Pinhole, pose: &Pose) -> Result<RenderedView, String>;

    /// Renders with a per-pixel depth prior `(depth, sigma)` (metres along the optical axis, invalid = not
    /// finite or <= 0 in either map) that a depth-guided renderer samples around (docs/method.md section 9); pixels
    /// without a prior are rendered as by [`ViewRenderer::render`]. Renderers without depth guidance ignore it.
    fn render_with_prior(
        &self,
        cam: &Pinhole,
        pose: &Pose,
        prior: Option<&DepthPrior>,
    ) -> Result<RenderedView, String> {
        let _ = prior;
        self.render(cam, pose)
    }

    /// The render of the given continuous pixel positions at `pose` with each pixel's colour Jacobian with
    /// respect to the pose (the photometric term's Gauss-Newton linearisation). `None` when the renderer cannot
    /// differentiate with respect to the pose.
    fn photometric_pose_jacobians(
        &self,
        _cam: &Pinhole,
        _pose: &Pose,
        _pixels: &[[f64; 2]],
    ) -> Option<Result<Vec<PixelPoseJacobian>, String>> {
        None
    }

    /// The render (RGB, accumulated opacity when the renderer has it) of the given continuous pixel positions at
    /// `pose`, without Jacobians. `None` when the renderer has no per-pixel rendering; the default takes it from
    /// [`ViewRenderer::photometric_pose_jacobians`] (a renderer that can render pixels more cheaply overrides it).
    fn render_pixels(
        &self,
        cam: &Pinhole,
        pose: &Pose,
        pixels: &[[f64; 2]],
    ) -> Option<Result<Vec<PixelColour>, String>> {
        self.photometric_pose_jacobians(cam, pose, pixels)
            .map(|r| r.map(|v| v.into_iter().map(|p| (p.rgb, p.acc)).collect()))
    }
}
