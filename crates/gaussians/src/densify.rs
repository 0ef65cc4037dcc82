//! Adaptive density control (Kerbl et al. 2023, gsplat's `DefaultStrategy` defaults): the view-space
//! positional gradient (in NDC units, as gsplat and the Inria code measure it) is accumulated over visible
//! Gaussians; every `refine_every` steps, Gaussians whose mean gradient exceeds `grow_grad2d` are cloned when
//! small (max scale <= `grow_scale3d` x scene scale) or split in two when large (samples from the Gaussian,
//! scales / 1.6); then low-opacity (and, after the first opacity reset, too large) Gaussians are pruned.
//! Every `reset_every` steps the opacities are clamped to `2 x prune_opa`.

use crate::adam::Adam;
use crate::model::{Gaussians, logit, sigmoid};
use crate::project::{normalize_quat, rotation};
use nalgebra::Vector3;
use rand::Rng;
use rand_distr::StandardNormal;

/// Densification settings (gsplat defaults).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DensifyConfig {
    pub prune_opa: f64,
    pub grow_grad2d: f64,
    pub grow_scale3d: f64,
    pub prune_scale3d: f64,
    pub refine_start_iter: usize,
    pub refine_stop_iter: usize,
    pub refine_every: usize,
    /// The opacity reset's period while densifying, and the step after which too-big Gaussians are pruned (as
    /// gsplat: only after the first reset); 0: never either.
    pub reset_every: usize,
    /// No growth beyond this many Gaussians (0: no limit); pruning still runs.
    pub max_gaussians: usize,
}

impl Default for DensifyConfig {
    fn default() -> Self {
        DensifyConfig {
            prune_opa: 0.005,
            grow_grad2d: 0.0002,
            grow_scale3d: 0.01,
            prune_scale3d: 0.1,
            refine_start_iter: 500,
            refine_stop_iter: 15_000,
            refine_every: 100,
            reset_every: 3000,
            max_gaussians: 0,
        }
    }
}

/// The accumulated statistics.
#[derive(Clone, Debug, Default)]
pub struct DensifyState {
    pub grad2d: Vec<f64>,
    pub count: Vec<u32>,
}

/// What one refinement did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RefineCounts {
    pub cloned: usize,
    pub split: usize,
    pub pruned: usize,
}

impl DensifyState {
    /// Adds one view's pixel-mean gradients (`visible[i]` where Gaussian i was rendered) of a `w` x `h` image.
    pub fn accumulate(&mut self, g2d: &[[f64; 2]], visible: impl Iterator<Item = bool>, w: u32, h: u32) {
        self.grad2d.resize(g2d.len(), 0.0);
        self.count.resize(g2d.len(), 0);
        for (i, vis) in visible.enumerate() {
            if vis {
                let gx = g2d[i][0] * w as f64 * 0.5;
                let gy = g2d[i][1] * h as f64 * 0.5;
                self.grad2d[i] += (gx * gx + gy * gy).sqrt();
                self.count[i] += 1;
            }
        }
    }
}

fn max_scale(g: &Gaussians, i: usize) -> f64 {
    g.scale(i).into_iter().fold(0.0, f64::max)
}

/// Clone, split and prune (one refinement step); resets the statistics.
pub fn refine(
    g: &mut Gaussians,
    adam: &mut Adam,
    st: &mut DensifyState,
    cfg: &DensifyConfig,
    scene_scale: f64,
    step: usize,
    rng: &mut impl Rng,
) -> RefineCounts {
    let n = g.len();
    st.grad2d.resize(n, 0.0);
    st.count.resize(n, 0);
    let high: Vec<bool> = (0..n).map(|i| st.grad2d[i] / st.count[i].max(1) as f64 > cfg.grow_grad2d).collect();
    let small: Vec<bool> = (0..n).map(|i| max_scale(g, i) <= cfg.grow_scale3d * scene_scale).collect();
    let mut clone: Vec<usize> = (0..n).filter(|&i| high[i] && small[i]).collect();
    let mut split: Vec<usize> = (0..n).filter(|&i| high[i] && !small[i]).collect();
    if cfg.max_gaussians > 0 {
        let room = cfg.max_gaussians.saturating_sub(n);
        clone.truncate(room);
        split.truncate(room.saturating_sub(clone.len()));
    }
    let mut counts = RefineCounts { cloned: clone.len(), split: split.len(), pruned: 0 };
    // clone: copies (zero optimiser state)
    g.extend_from(&g.clone(), &clone);
    adam.m.extend_zeros(clone.len());
    adam.v.extend_zeros(clone.len());
    // split: two samples replace each original
    let src = g.clone();
    for &i in &split {
        let (q, _) = normalize_quat(src.quat(i));
        let r = rotation(q);
        let s = src.scale(i);
        for _ in 0..2 {
            let z: Vector3<f64> = Vector3::from_fn(|_, _| rng.sample(StandardNormal));
            let p: Vector3<f64> = r * Vector3::new(s[0] * z.x, s[1] * z.y, s[2] * z.z) + src.mean(i);
            g.extend_from(&src, &[i]);
            let j = g.len() - 1;
            g.means[3 * j..3 * j + 3].copy_from_slice(p.as_slice());
            for a in 0..3 {
                g.log_scales[3 * j + a] = (s[a] / 1.6).ln();
            }
        }
    }
    adam.m.extend_zeros(2 * split.len());
    adam.v.extend_zeros(2 * split.len());
    let mut keep = vec![true; g.len()];
    for &i in &split {
        keep[i] = false;
    }
    // prune
    for (i, k) in keep.iter_mut().enumerate() {
        let too_big =
            cfg.reset_every > 0 && step > cfg.reset_every && max_scale(g, i) > cfg.prune_scale3d * scene_scale;
        if *k && (g.opacity(i) < cfg.prune_opa || too_big) {
            *k = false;
            counts.pruned += 1;
        }
    }
    g.retain(&keep);
    adam.m.retain(&keep);
    adam.v.retain(&keep);
    st.grad2d = vec![0.0; g.len()];
    st.count = vec![0; g.len()];
    counts
}

/// The opacity reset: every opacity clamped to at most `2 x prune_opa`.
pub fn reset_opacity(g: &mut Gaussians, cfg: &DensifyConfig) {
    let cap = logit(2.0 * cfg.prune_opa);
    for o in g.opacities.iter_mut() {
        if sigmoid(*o) > 2.0 * cfg.prune_opa {
            *o = cap;
        }
    }
}
