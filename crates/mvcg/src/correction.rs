//! Per-view depth correction: an affine map plus a coarse multiplicative bilinear control grid,
//! `D'(u, v) = (a + g(u, v)) * D(u, v) + b`.

use nevstereo_geom::DepthMap;
use serde::{Deserialize, Serialize};

/// The depth correction of one view. The grid has `grid_w x grid_h` control values spanning the image
/// (control point (k, l) at pixel position (k W / (grid_w - 1), l H / (grid_h - 1))), interpolated bilinearly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DepthCorrection {
    /// Multiplicative scale.
    pub a: f64,
    /// Additive offset (metres).
    pub b: f64,
    /// Control grid columns (0 = no grid).
    pub grid_w: usize,
    /// Control grid rows (0 = no grid).
    pub grid_h: usize,
    /// Control values, row-major, `grid_w * grid_h` of them (relative scale corrections).
    pub grid: Vec<f64>,
}

/// Up to four (parameter index within the grid, weight) pairs of the bilinear interpolation.
pub type GridWeights = [(usize, f64); 4];

impl DepthCorrection {
    /// The identity correction with a zero grid.
    pub fn identity(grid_w: usize, grid_h: usize) -> Self {
        Self { a: 1.0, b: 0.0, grid_w, grid_h, grid: vec![0.0; grid_w * grid_h] }
    }

    /// Number of parameters: a, b and the grid values (in this order).
    pub fn num_params(&self) -> usize {
        2 + self.grid.len()
    }

    /// Bilinear weights of the grid at the continuous pixel position (px, py) of an image of size w x h.
    /// All-zero weights when the grid is off.
    pub fn weights(&self, px: f64, py: f64, w: u32, h: u32) -> GridWeights {
        if self.grid_w < 2 || self.grid_h < 2 {
            return [(0, 0.0); 4];
        }
        let u = (px / w as f64 * (self.grid_w - 1) as f64).clamp(0.0, (self.grid_w - 1) as f64);
        let v = (py / h as f64 * (self.grid_h - 1) as f64).clamp(0.0, (self.grid_h - 1) as f64);
        let i0 = (u.floor() as usize).min(self.grid_w - 2);
        let j0 = (v.floor() as usize).min(self.grid_h - 2);
        let (fu, fv) = (u - i0 as f64, v - j0 as f64);
        let k = j0 * self.grid_w + i0;
        [
            (k, (1.0 - fu) * (1.0 - fv)),
            (k + 1, fu * (1.0 - fv)),
            (k + self.grid_w, (1.0 - fu) * fv),
            (k + self.grid_w + 1, fu * fv),
        ]
    }

    /// The scale factor `a + g(px, py)`.
    pub fn scale_at(&self, wts: &GridWeights) -> f64 {
        if self.grid.is_empty() {
            return self.a;
        }
        self.a + wts.iter().map(|&(k, w)| self.grid[k] * w).sum::<f64>()
    }

    /// The corrected depth of a raw depth `d` at (px, py).
    pub fn apply(&self, d: f64, px: f64, py: f64, w: u32, h: u32) -> f64 {
        self.scale_at(&self.weights(px, py, w, h)) * d + self.b
    }

    /// The corrected depth map (invalid input stays invalid; a correction that makes depth <= 0 invalidates it).
    pub fn apply_map(&self, depth: &DepthMap) -> DepthMap {
        let (w, h) = (depth.width, depth.height);
        let mut out = depth.clone();
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                let d = depth.data[i];
                if DepthMap::valid_depth(d) {
                    let v = self.apply(d as f64, x as f64 + 0.5, y as f64 + 0.5, w, h) as f32;
                    out.data[i] = if DepthMap::valid_depth(v) { v } else { f32::NAN };
                } else {
                    out.data[i] = f32::NAN;
                }
            }
        }
        out
    }

    /// Adds a parameter update (same order as [`DepthCorrection::num_params`]).
    pub fn add(&mut self, delta: &[f64]) {
        self.a += delta[0];
        self.b += delta[1];
        for (g, d) in self.grid.iter_mut().zip(&delta[2..]) {
            *g += d;
        }
    }

    /// Largest relative change of depth (at depth `d_ref`) over the grid nodes with respect to the identity.
    pub fn max_relative_change(&self, d_ref: f64) -> f64 {
        let b = self.b / d_ref.max(1e-9);
        if self.grid.is_empty() {
            return (self.a - 1.0 + b).abs();
        }
        self.grid.iter().map(|g| (self.a + g - 1.0 + b).abs()).fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_weights_partition_of_unity_and_corners() {
        let c = DepthCorrection::identity(4, 3);
        for &(px, py) in &[(0.0, 0.0), (13.3, 7.1), (160.0, 120.0), (80.0, 60.0)] {
            let w = c.weights(px, py, 160, 120);
            let s: f64 = w.iter().map(|x| x.1).sum();
            assert!((s - 1.0).abs() < 1e-12);
        }
        let mut c = DepthCorrection::identity(4, 3);
        c.grid[5] = 0.1; // node (1, 1) at (160/3, 60)
        let d = c.apply(2.0, 160.0 / 3.0, 60.0, 160, 120);
        assert!((d - 2.2).abs() < 1e-12, "{d}");
        assert!((c.apply(2.0, 0.0, 0.0, 160, 120) - 2.0).abs() < 1e-12);
    }
}
