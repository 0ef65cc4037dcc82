//! The forward pass end to end: project, bin, blend; and the images it gives.

use crate::model::Gaussians;
use crate::project::{self, Splat, View};
use crate::raster::{self, Blended, Tiles};
use nevstereo_geom::{DepthMap, Image};

/// Everything the forward pass computed (the backward pass reads it).
#[derive(Clone, Debug)]
pub struct Forward {
    pub splats: Vec<Splat>,
    pub tiles: Tiles,
    pub blended: Blended,
    pub bg: [f64; 3],
}

/// Runs the forward pass of `g` in `view` over the background `bg`.
pub fn forward(g: &Gaussians, view: &View, bg: [f64; 3]) -> Forward {
    let splats = project::project(g, view);
    let tiles = raster::bin(&splats, view.cam.width, view.cam.height);
    let blended = raster::blend(&splats, &tiles, bg);
    Forward { splats, tiles, blended, bg }
}

/// A rendered view.
#[derive(Clone, Debug)]
pub struct Rendered {
    /// RGB (not clamped).
    pub rgb: Image<f32>,
    /// Expected depth: the blended depth divided by the accumulated opacity (0 where nothing was blended).
    pub depth: DepthMap,
    /// Median depth: where the accumulated opacity crosses 0.5 (0 where it never does).
    pub median_depth: DepthMap,
    /// Accumulated opacity.
    pub alpha: Image<f32>,
}

impl Forward {
    /// The images of this forward pass.
    pub fn images(&self) -> Rendered {
        let b = &self.blended;
        let (w, h) = (b.width, b.height);
        let rgb = b.color.iter().flat_map(|c| c.map(|v| v as f32)).collect();
        let acc: Vec<f64> = b.final_t.iter().map(|t| 1.0 - t).collect();
        let depth = b.depth.iter().zip(&acc).map(|(d, a)| if *a > 0.0 { (d / a) as f32 } else { 0.0 }).collect();
        Rendered {
            rgb: Image::from_vec(w, h, 3, rgb).expect("rgb size"),
            depth: Image::from_vec(w, h, 1, depth).expect("depth size"),
            median_depth: Image::from_vec(w, h, 1, b.median_depth.iter().map(|&v| v as f32).collect())
                .expect("median size"),
            alpha: Image::from_vec(w, h, 1, acc.iter().map(|&v| v as f32).collect()).expect("alpha size"),
        }
    }
}

/// Renders `g` in `view` over the background `bg`.
pub fn render(g: &Gaussians, view: &View, bg: [f64; 3]) -> Rendered {
    forward(g, view, bg).images()
}
