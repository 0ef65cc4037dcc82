//! The Gaussians' raw (unactivated) parameters, stored flat per group as the optimiser sees them.
//!
//! Per Gaussian: mean (3), log-scale (3, activated by `exp`), quaternion `(w, x, y, z)` (normalised when
//! used), opacity logit (1, activated by the sigmoid), SH coefficients: DC (3) and the 15 higher-order
//! coefficients per channel (45), stored coefficient-major (`sh_rest[i * 45 + (k - 1) * 3 + c]`).

use nalgebra::Vector3;

/// Number of SH coefficients per channel up to degree 3.
pub const SH_COEFFS: usize = 16;
/// Higher-order SH values per Gaussian (15 coefficients x 3 channels).
pub const SH_REST: usize = 45;

/// A set of 3D Gaussians. The same type holds gradients and Adam moments (same shapes).
#[derive(Clone, Debug, PartialEq)]
pub struct Gaussians {
    pub means: Vec<f64>,
    pub log_scales: Vec<f64>,
    pub quats: Vec<f64>,
    pub opacities: Vec<f64>,
    pub sh_dc: Vec<f64>,
    pub sh_rest: Vec<f64>,
    /// The SH degree in use (0..=3); coefficients above it are ignored by the renderer.
    pub sh_degree: usize,
}

/// The parameter groups, in the order of [`Gaussians::groups_mut`].
pub const GROUPS: [&str; 6] = ["means", "scales", "quats", "opacities", "sh0", "shN"];

/// Logistic sigmoid.
pub fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Inverse of [`sigmoid`].
pub fn logit(p: f64) -> f64 {
    (p / (1.0 - p)).ln()
}

impl Gaussians {
    /// No Gaussians, SH degree `sh_degree`.
    pub fn empty(sh_degree: usize) -> Self {
        Gaussians {
            means: vec![],
            log_scales: vec![],
            quats: vec![],
            opacities: vec![],
            sh_dc: vec![],
            sh_rest: vec![],
            sh_degree,
        }
    }
    /// Number of Gaussians.
    pub fn len(&self) -> usize {
        self.opacities.len()
    }
    pub fn is_empty(&self) -> bool {
        self.opacities.is_empty()
    }
    /// The same shape, all values zero.
    pub fn zeros_like(&self) -> Self {
        let n = self.len();
        Gaussians {
            means: vec![0.0; 3 * n],
            log_scales: vec![0.0; 3 * n],
            quats: vec![0.0; 4 * n],
            opacities: vec![0.0; n],
            sh_dc: vec![0.0; 3 * n],
            sh_rest: vec![0.0; SH_REST * n],
            sh_degree: self.sh_degree,
        }
    }
    /// Sets every value to zero (keeps the shape).
    pub fn fill_zero(&mut self) {
        for g in self.groups_mut() {
            g.iter_mut().for_each(|v| *v = 0.0);
        }
    }
    /// The parameter groups, in the order of [`GROUPS`].
    pub fn groups_mut(&mut self) -> [&mut Vec<f64>; 6] {
        [
            &mut self.means,
            &mut self.log_scales,
            &mut self.quats,
            &mut self.opacities,
            &mut self.sh_dc,
            &mut self.sh_rest,
        ]
    }
    /// The parameter groups (read-only), in the order of [`GROUPS`].
    pub fn groups(&self) -> [&Vec<f64>; 6] {
        [&self.means, &self.log_scales, &self.quats, &self.opacities, &self.sh_dc, &self.sh_rest]
    }
    /// Values per Gaussian of each group.
    pub const WIDTHS: [usize; 6] = [3, 3, 4, 1, 3, SH_REST];

    /// Mean of Gaussian `i`.
    pub fn mean(&self, i: usize) -> Vector3<f64> {
        Vector3::new(self.means[3 * i], self.means[3 * i + 1], self.means[3 * i + 2])
    }
    /// Activated scale of Gaussian `i`.
    pub fn scale(&self, i: usize) -> [f64; 3] {
        [self.log_scales[3 * i].exp(), self.log_scales[3 * i + 1].exp(), self.log_scales[3 * i + 2].exp()]
    }
    /// Raw quaternion `(w, x, y, z)` of Gaussian `i`.
    pub fn quat(&self, i: usize) -> [f64; 4] {
        [self.quats[4 * i], self.quats[4 * i + 1], self.quats[4 * i + 2], self.quats[4 * i + 3]]
    }
    /// Activated opacity of Gaussian `i`.
    pub fn opacity(&self, i: usize) -> f64 {
        sigmoid(self.opacities[i])
    }
    /// All 16 SH coefficients of Gaussian `i` (`[k][channel]`).
    pub fn sh(&self, i: usize) -> [[f64; 3]; SH_COEFFS] {
        let mut c = [[0.0; 3]; SH_COEFFS];
        c[0].copy_from_slice(&self.sh_dc[3 * i..3 * i + 3]);
        for k in 1..SH_COEFFS {
            let o = i * SH_REST + (k - 1) * 3;
            c[k].copy_from_slice(&self.sh_rest[o..o + 3]);
        }
        c
    }
    /// Keeps the Gaussians whose `keep` entry is true (in order).
    pub fn retain(&mut self, keep: &[bool]) {
        assert_eq!(keep.len(), self.len(), "retain: mask length");
        for (g, w) in self.groups_mut().into_iter().zip(Self::WIDTHS) {
            let mut j = 0;
            for (i, &k) in keep.iter().enumerate() {
                if k {
                    g.copy_within(i * w..(i + 1) * w, j * w);
                    j += 1;
                }
            }
            g.truncate(j * w);
        }
    }
    /// Appends copies of Gaussians `idx` of `src`.
    pub fn extend_from(&mut self, src: &Gaussians, idx: &[usize]) {
        for ((g, s), w) in self.groups_mut().into_iter().zip(src.groups()).zip(Self::WIDTHS) {
            for &i in idx {
                g.extend_from_slice(&s[i * w..(i + 1) * w]);
            }
        }
    }
    /// Appends `n` Gaussians with every value zero (new optimiser state).
    pub fn extend_zeros(&mut self, n: usize) {
        for (g, w) in self.groups_mut().into_iter().zip(Self::WIDTHS) {
            g.resize(g.len() + n * w, 0.0);
        }
    }
    /// Checks that the groups have consistent lengths and finite values; the message names the group.
    pub fn check(&self) -> Result<(), String> {
        let n = self.len();
        for ((g, w), name) in self.groups().into_iter().zip(Self::WIDTHS).zip(GROUPS) {
            if g.len() != n * w {
                return Err(format!("group {name} has {} values, expected {} for {n} Gaussians", g.len(), n * w));
            }
            if let Some(p) = g.iter().position(|v| !v.is_finite()) {
                return Err(format!("group {name}: value {} of Gaussian {} is not finite", g[p], p / w));
            }
        }
        if self.sh_degree > 3 {
            return Err(format!("SH degree {} is above 3", self.sh_degree));
        }
        Ok(())
    }
}
