//! Depth completion (docs/method.md section 8, Eqs. 22-23): the supervisory depth `d^` is the ray-cast TSDF depth
//! where valid, else the affinely aligned dense depth; `sigma = 0.05 d^` where the ray-cast depth is valid and
//! `0.25 d^` elsewhere. Small holes left by both are filled from their borders (sigma as for the dense depth).

use crate::align::{AffineAlignment, AlignConfig, align_affine};
use crate::raycast::RaycastConfig;
use crate::tsdf::{DepthFrame, TsdfConfig, TsdfVolume};
use crate::{FusionError, Result};
use nevstereo_geom::{DepthMap, Image, Pinhole, Pose};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Configuration of depth completion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CompletionConfig {
    /// Relative standard deviation where the ray-cast depth is used (Eq. 23: 0.05).
    pub sigma_tsdf: f32,
    /// Relative standard deviation where the aligned dense depth is used (Eq. 23: 0.25).
    pub sigma_dense: f32,
    /// Holes (4-connected invalid regions) up to this many pixels are filled; 0 = none.
    pub max_hole_pixels: usize,
    /// Robust alignment settings.
    pub align: AlignConfig,
}

impl Default for CompletionConfig {
    fn default() -> Self {
        Self { sigma_tsdf: 0.05, sigma_dense: 0.25, max_hole_pixels: 64, align: AlignConfig::default() }
    }
}

/// Where a supervisory depth came from (the values of the source mask).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum DepthSource {
    /// No depth (a hole too large to fill).
    None = 0,
    /// The ray-cast TSDF depth.
    Tsdf = 1,
    /// The aligned dense depth.
    Dense = 2,
    /// Filled from the hole's border.
    Filled = 3,
}

/// The completed depth of one view.
#[derive(Clone, Debug)]
pub struct Completion {
    /// Supervisory depth d^ (metres; 0 = none).
    pub depth: DepthMap,
    /// Standard deviation sigma (metres; 0 where d^ is none).
    pub sigma: Image<f32>,
    /// [`DepthSource`] per pixel as u8.
    pub source: Image<u8>,
    /// The alignment of the dense depth, or `None` when it was refused (then the dense depth is used as is).
    pub alignment: Option<AffineAlignment>,
    /// Why the alignment was refused.
    pub alignment_refused: Option<String>,
    /// Pixel counts per source: none, tsdf, dense, filled.
    pub counts: [u64; 4],
}

/// Completes one view from its ray-cast TSDF depth and its dense depth (same size).
pub fn complete_depth(raycast: &DepthMap, dense: &DepthMap, cfg: &CompletionConfig) -> Result<Completion> {
    if !raycast.same_size(dense) {
        return Err(FusionError::Size(format!(
            "ray-cast depth {}x{} vs dense depth {}x{}",
            raycast.width, raycast.height, dense.width, dense.height
        )));
    }
    let (alignment, alignment_refused) = match align_affine(raycast, dense, &cfg.align) {
        Ok(a) => (Some(a), None),
        Err(e) => {
            tracing::warn!("{e}; the dense depth is used without alignment for this view");
            (None, Some(e.to_string()))
        }
    };
    let aligned = match &alignment {
        Some(a) => a.apply(dense),
        None => dense.clone(),
    };
    let (w, h) = (raycast.width, raycast.height);
    let mut depth = DepthMap::new(w, h, 1);
    let mut sigma = Image::<f32>::new(w, h, 1);
    let mut source = Image::<u8>::new(w, h, 1);
    for i in 0..depth.data.len() {
        let (r, d) = (raycast.data[i], aligned.data[i]);
        if DepthMap::valid_depth(r) {
            depth.data[i] = r;
            sigma.data[i] = cfg.sigma_tsdf * r;
            source.data[i] = DepthSource::Tsdf as u8;
        } else if DepthMap::valid_depth(d) {
            depth.data[i] = d;
            sigma.data[i] = cfg.sigma_dense * d;
            source.data[i] = DepthSource::Dense as u8;
        }
    }
    fill_small_holes(&mut depth, &mut source, cfg.max_hole_pixels);
    for i in 0..depth.data.len() {
        if source.data[i] == DepthSource::Filled as u8 {
            sigma.data[i] = cfg.sigma_dense * depth.data[i];
        }
    }
    let mut counts = [0u64; 4];
    for &s in &source.data {
        counts[s as usize] += 1;
    }
    Ok(Completion { depth, sigma, source, alignment, alignment_refused, counts })
}

/// Fills 4-connected regions of pixels without depth of at most `max_pixels` pixels, layer by layer from the
/// border inwards, each pixel with the mean of its valid 8-neighbours. Regions touching the image border are
/// filled too when small.
pub fn fill_small_holes(depth: &mut DepthMap, source: &mut Image<u8>, max_pixels: usize) {
    if max_pixels == 0 {
        return;
    }
    let (w, h) = (depth.width as usize, depth.height as usize);
    let mut label = vec![u32::MAX; w * h];
    let mut stack = Vec::new();
    let mut region = Vec::new();
    for start in 0..w * h {
        if source.data[start] != DepthSource::None as u8 || label[start] != u32::MAX {
            continue;
        }
        region.clear();
        stack.push(start);
        label[start] = start as u32;
        while let Some(p) = stack.pop() {
            region.push(p);
            let (x, y) = (p % w, p / w);
            let mut push = |q: usize| {
                if source.data[q] == DepthSource::None as u8 && label[q] == u32::MAX {
                    label[q] = start as u32;
                    stack.push(q);
                }
            };
            if x > 0 {
                push(p - 1);
            }
            if x + 1 < w {
                push(p + 1);
            }
            if y > 0 {
                push(p - w);
            }
            if y + 1 < h {
                push(p + w);
            }
        }
        if region.len() > max_pixels {
            continue;
        }
        // Onion-peel filling.
        let mut todo = region.clone();
        while !todo.is_empty() {
            let mut filled = Vec::new();
            for &p in &todo {
                let (x, y) = ((p % w) as i64, (p / w) as i64);
                let (mut sum, mut cnt) = (0.0f64, 0u32);
                for dy in -1..=1i64 {
                    for dx in -1..=1i64 {
                        let (qx, qy) = (x + dx, y + dy);
                        if (dx, dy) == (0, 0) || qx < 0 || qy < 0 || qx >= w as i64 || qy >= h as i64 {
                            continue;
                        }
                        let q = qy as usize * w + qx as usize;
                        if source.data[q] != DepthSource::None as u8 {
                            sum += depth.data[q] as f64;
                            cnt += 1;
                        }
                    }
                }
                if cnt > 0 {
                    filled.push((p, (sum / cnt as f64) as f32));
                }
            }
            if filled.is_empty() {
                break; // a region with no valid neighbour at all (the whole image is empty)
            }
            for &(p, v) in &filled {
                depth.data[p] = v;
                source.data[p] = DepthSource::Filled as u8;
            }
            todo.retain(|&p| source.data[p] == DepthSource::None as u8);
        }
    }
}

/// One view of the completion stage: its camera, refined pose, filtered (Mv-CG) depth and dense stereo depth.
#[derive(Clone, Copy, Debug)]
pub struct CompletionView<'a> {
    /// Pinhole camera.
    pub cam: &'a Pinhole,
    /// Camera-to-world pose (refined).
    pub pose: &'a Pose,
    /// Filtered depth D^st (invalid where rejected).
    pub filtered: &'a DepthMap,
    /// Dense stereo depth D^zip.
    pub dense: &'a DepthMap,
}

/// The whole completion stage: TSDF of the filtered depths (Eq. 19), ray casting of every view (Eq. 20),
/// alignment (Eq. 21) and completion (Eqs. 22-23). Returns the volume too (for a mesh or the memory figure).
pub fn complete_views(
    views: &[CompletionView],
    tsdf: &TsdfConfig,
    cfg: &CompletionConfig,
) -> Result<(Vec<Completion>, TsdfVolume)> {
    let mut c = tsdf.clone();
    c.color = false;
    let mut vol = TsdfVolume::new(c)?;
    let frames: Vec<DepthFrame> =
        views.iter().map(|v| DepthFrame { cam: v.cam, pose: v.pose, depth: v.filtered, color: None }).collect();
    vol.check_memory(&frames)?;
    for f in &frames {
        vol.integrate(f)?;
    }
    let rc = RaycastConfig { normals: false, ..Default::default() };
    let out: Result<Vec<Completion>> = views
        .par_iter()
        .map(|v| {
            if v.dense.width != v.cam.width || v.dense.height != v.cam.height {
                return Err(FusionError::DepthSize {
                    got_w: v.dense.width,
                    got_h: v.dense.height,
                    want_w: v.cam.width,
                    want_h: v.cam.height,
                });
            }
            let r = vol.raycast(v.cam, v.pose, &rc);
            complete_depth(&r.depth, v.dense, cfg)
        })
        .collect();
    Ok((out?, vol))
}
