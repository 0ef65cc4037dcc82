//! Trained Gaussians as a [`ViewRenderer`]: the stereo pairs, Mv-CG's photometric term and the held-out
//! renders of the pipeline use a 3DGS backbone through the same seam as the radiance field.

use crate::model::Gaussians;
use crate::pose::{pose_jacobians, render_points};
use crate::project::View;
use crate::render::{Forward, forward};
use nevstereo_geom::{Pinhole, PixelColour, PixelPoseJacobian, Pose, RenderedView, ViewRenderer};

/// Gaussians and the background they were trained over.
#[derive(Clone, Debug)]
pub struct GsRenderer {
    pub gaussians: Gaussians,
    pub background: [f64; 3],
}

impl GsRenderer {
    pub fn new(gaussians: Gaussians, background: [f64; 3]) -> Self {
        GsRenderer { gaussians, background }
    }
    fn view(cam: &Pinhole, pose: &Pose) -> Result<View, String> {
        if cam.width == 0 || cam.height == 0 {
            return Err(format!("camera of {}x{} pixels", cam.width, cam.height));
        }
        Ok(View { cam: *cam, pose: *pose })
    }
    /// The view of `cam` at `pose` and the forward pass there.
    fn forward_at(&self, cam: &Pinhole, pose: &Pose) -> Result<(View, Forward), String> {
        let view = Self::view(cam, pose)?;
        let fwd = forward(&self.gaussians, &view, self.background);
        Ok((view, fwd))
    }
}

impl ViewRenderer for GsRenderer {
    /// RGB clamped to [0, 1]; `depth` is the median depth (0 where the accumulated opacity never reaches 0.5),
    /// `expected_depth` the blended depth over the accumulated opacity (0 where nothing was blended).
    fn render(&self, cam: &Pinhole, pose: &Pose) -> Result<RenderedView, String> {
        let r = self.forward_at(cam, pose)?.1.images();
        let mut rgb = r.rgb;
        rgb.data.iter_mut().for_each(|v| *v = v.clamp(0.0, 1.0));
        Ok(RenderedView { rgb, depth: r.median_depth, expected_depth: Some(r.depth), accumulation: Some(r.alpha) })
    }

    fn photometric_pose_jacobians(
        &self,
        cam: &Pinhole,
        pose: &Pose,
        pixels: &[[f64; 2]],
    ) -> Option<Result<Vec<PixelPoseJacobian>, String>> {
        Some(self.forward_at(cam, pose).map(|(view, fwd)| {
            let j = pose_jacobians(&self.gaussians, &view, &fwd, pixels);
            j.into_iter().map(|p| PixelPoseJacobian { rgb: p.rgb, jac: p.jac, acc: Some(p.acc) }).collect()
        }))
    }

    fn render_pixels(
        &self,
        cam: &Pinhole,
        pose: &Pose,
        pixels: &[[f64; 2]],
    ) -> Option<Result<Vec<PixelColour>, String>> {
        Some(
            self.forward_at(cam, pose)
                .map(|(_, fwd)| render_points(&fwd, pixels).into_iter().map(|(c, a)| (c, Some(a))).collect()),
        )
    }
}
