//! The sparse TSDF volume (docs/method.md section 8, Eq. 19): voxel hashing over blocks of 8^3 voxels.
//!
//! Voxel `g = (i, j, k)` (integers) has its centre at `g * voxel_size` in world coordinates; it belongs to block
//! `floor(g / 8)`. Each voxel holds a truncated signed distance in units of the truncation distance (in [-1, 1],
//! positive in front of the surface), a weight (0 = never observed) and, optionally, a colour.
//!
//! Integration of one depth map (projective TSDF, as KinectFusion and Open3D):
//! 1. every valid pixel marks the blocks that its ray crosses within `depth +- truncation` (allocation), so the
//!    memory grows with the observed surface only;
//! 2. every voxel of the marked blocks is projected into the camera; with `sdf = D(pixel) - z` (z = the voxel's
//!    depth along the optical axis), voxels with `sdf >= -truncation` take the running weighted average of
//!    `min(1, sdf / truncation)` with weight 1 per observation.
//!
//! Blocks are updated in parallel (each voxel by exactly one thread per frame), frames in order, so the result
//! does not depend on the number of threads.

use crate::hash::{BlockKey, KeyMap};
use crate::{FusionError, Result};
use nevstereo_geom::{DepthMap, Image, Pinhole, Pose};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Voxels along one side of a block.
pub const BLOCK: usize = 8;
/// Voxels in a block.
pub const BLOCK_VOXELS: usize = BLOCK * BLOCK * BLOCK;

/// Configuration of the TSDF volume.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TsdfConfig {
    /// Voxel edge length in metres (scene units).
    pub voxel_size: f64,
    /// Truncation distance in voxels (truncation = `trunc_voxels * voxel_size`).
    pub trunc_voxels: f64,
    /// Depths below this (metres) are ignored.
    pub min_depth: f64,
    /// Depths above this (metres) are ignored (counted as out of range).
    pub max_depth: f64,
    /// Cap on the per-voxel weight (a moving average once reached).
    pub max_weight: f32,
    /// Fuse colour when frames carry an image.
    pub color: bool,
    /// Refuse to grow the volume beyond this many bytes (checked before allocating).
    pub memory_limit_bytes: u64,
}

impl Default for TsdfConfig {
    fn default() -> Self {
        Self {
            voxel_size: 0.01,
            trunc_voxels: 4.0,
            min_depth: 0.05,
            max_depth: 6.0,
            max_weight: 10_000.0,
            color: true,
            memory_limit_bytes: 4 << 30,
        }
    }
}

impl TsdfConfig {
    /// The truncation distance in metres.
    pub fn truncation(&self) -> f64 {
        self.trunc_voxels * self.voxel_size
    }
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(FusionError::Config(m));
        if !(self.voxel_size.is_finite() && self.voxel_size > 0.0) {
            return bad(format!("voxel_size must be > 0, got {}", self.voxel_size));
        }
        if !(self.trunc_voxels.is_finite() && self.trunc_voxels >= 1.0) {
            return bad(format!("trunc_voxels must be >= 1, got {}", self.trunc_voxels));
        }
        if !(self.min_depth >= 0.0 && self.max_depth > self.min_depth && self.max_depth.is_finite()) {
            return bad(format!("need 0 <= min_depth < max_depth, got {} and {}", self.min_depth, self.max_depth));
        }
        if self.max_weight.is_nan() || self.max_weight < 1.0 {
            return bad(format!("max_weight must be >= 1, got {}", self.max_weight));
        }
        Ok(())
    }
    /// Bytes one block costs (voxels, colour, key, hash-table entry).
    pub fn block_bytes(&self) -> u64 {
        let voxels = (BLOCK_VOXELS * 8) as u64;
        let color = if self.color { (BLOCK_VOXELS * 12 + 16) as u64 } else { 0 };
        // key (12) + Option<Box> (8) in the block list, hash entry (16 bytes) at a load factor of ~0.6.
        voxels + color + 20 + 27
    }
}

/// One depth map to integrate.
#[derive(Clone, Copy, Debug)]
pub struct DepthFrame<'a> {
    /// The pinhole camera of the depth map.
    pub cam: &'a Pinhole,
    /// Camera-to-world pose.
    pub pose: &'a Pose,
    /// Depth along the optical axis in metres; invalid = not finite or <= 0.
    pub depth: &'a DepthMap,
    /// Optional RGB image in [0, 1] (3 channels, the depth map's size).
    pub color: Option<&'a Image<f32>>,
}

/// What one integration did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IntegrateStats {
    /// Pixels with a usable depth.
    pub valid_pixels: u64,
    /// Pixels whose depth is NaN, infinite, zero or negative (skipped).
    pub invalid_pixels: u64,
    /// Pixels with a finite positive depth outside [min_depth, max_depth] (skipped).
    pub out_of_range_pixels: u64,
    /// Blocks allocated by this frame.
    pub new_blocks: u64,
    /// Blocks updated by this frame.
    pub updated_blocks: u64,
}

impl IntegrateStats {
    /// Adds another frame's counts.
    pub fn add(&mut self, o: &IntegrateStats) {
        self.valid_pixels += o.valid_pixels;
        self.invalid_pixels += o.invalid_pixels;
        self.out_of_range_pixels += o.out_of_range_pixels;
        self.new_blocks += o.new_blocks;
        self.updated_blocks += o.updated_blocks;
    }
}

/// Memory needed by a volume.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MemoryEstimate {
    /// Blocks the frames touch (a lower bound when `complete` is false).
    pub blocks: u64,
    /// Bytes of those blocks.
    pub bytes: u64,
    /// The configured limit.
    pub limit_bytes: u64,
    /// False when counting stopped early because the limit was already exceeded.
    pub complete: bool,
}

/// One block of voxels; voxel (x, y, z) of the block is at index `x + 8 * (y + 8 * z)`.
#[derive(Clone)]
pub struct Block {
    /// Truncated signed distance in units of the truncation distance.
    pub tsdf: [f32; BLOCK_VOXELS],
    /// Accumulated weight; 0 = unobserved.
    pub weight: [f32; BLOCK_VOXELS],
    /// Running mean colour (RGB in [0, 1]) when colour is fused.
    pub color: Option<Box<[[f32; 3]; BLOCK_VOXELS]>>,
}

impl Block {
    fn new(color: bool) -> Self {
        Self {
            tsdf: [1.0; BLOCK_VOXELS],
            weight: [0.0; BLOCK_VOXELS],
            color: color.then(|| Box::new([[0.0f32; 3]; BLOCK_VOXELS])),
        }
    }
}

/// The sparse TSDF volume.
pub struct TsdfVolume {
    cfg: TsdfConfig,
    index: KeyMap<u32>,
    keys: Vec<BlockKey>,
    blocks: Vec<Block>,
    frames: u64,
    stats: IntegrateStats,
}

/// Floor of `v / 8` for the block of voxel index `v`.
#[inline]
pub(crate) fn block_of(v: i32) -> i32 {
    v >> 3
}

impl TsdfVolume {
    /// An empty volume.
    pub fn new(cfg: TsdfConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            index: KeyMap::default(),
            keys: Vec::new(),
            blocks: Vec::new(),
            frames: 0,
            stats: IntegrateStats::default(),
        })
    }
    /// The configuration.
    pub fn config(&self) -> &TsdfConfig {
        &self.cfg
    }
    /// Number of allocated blocks.
    pub fn num_blocks(&self) -> usize {
        self.blocks.len()
    }
    /// Number of frames integrated.
    pub fn num_frames(&self) -> u64 {
        self.frames
    }
    /// Sum of the per-frame statistics.
    pub fn stats(&self) -> &IntegrateStats {
        &self.stats
    }
    /// Bytes held by the volume (blocks, keys and hash table, as [`TsdfConfig::block_bytes`] counts them).
    pub fn memory_bytes(&self) -> u64 {
        self.blocks.len() as u64 * self.cfg.block_bytes()
    }
    /// Block keys in allocation order.
    pub(crate) fn keys(&self) -> &[BlockKey] {
        &self.keys
    }
    /// Blocks in allocation order.
    pub(crate) fn blocks(&self) -> &[Block] {
        &self.blocks
    }
    /// Index of a block.
    #[inline]
    pub(crate) fn find(&self, key: BlockKey) -> Option<u32> {
        self.index.get(&key).copied()
    }
    /// The voxel (tsdf, weight) at integer voxel coordinates; `None` when its block is not allocated.
    pub fn voxel(&self, g: [i32; 3]) -> Option<(f32, f32)> {
        let b = self.find(BlockKey([block_of(g[0]), block_of(g[1]), block_of(g[2])]))?;
        let i = local_index(g);
        let blk = &self.blocks[b as usize];
        Some((blk.tsdf[i], blk.weight[i]))
    }

    /// Checks a frame's sizes.
    fn check_frame(frame: &DepthFrame) -> Result<()> {
        let (w, h) = (frame.cam.width, frame.cam.height);
        let d = frame.depth;
        if d.width != w || d.height != h || d.channels != 1 {
            return Err(FusionError::DepthSize { got_w: d.width, got_h: d.height, want_w: w, want_h: h });
        }
        if let Some(c) = frame.color
            && (c.width != w || c.height != h || c.channels != 3)
        {
            return Err(FusionError::ColorSize {
                got_w: c.width,
                got_h: c.height,
                got_c: c.channels,
                want_w: w,
                want_h: h,
            });
        }
        Ok(())
    }

    /// The sorted, unique keys of the blocks that the frame's surface band touches, and the pixel counts.
    fn frame_blocks(&self, frame: &DepthFrame) -> (Vec<BlockKey>, IntegrateStats) {
        frame_blocks(&self.cfg, frame)
    }

    /// Counts the blocks that `frames` would allocate (the union over all of them, plus the blocks already
    /// held) and compares with the memory limit. Stops counting once the limit is exceeded, so the check
    /// itself stays small. Fails on frames of the wrong size.
    pub fn estimate_memory(&self, frames: &[DepthFrame]) -> Result<MemoryEstimate> {
        let per = self.cfg.block_bytes();
        let max_blocks = self.cfg.memory_limit_bytes / per;
        let mut set: std::collections::HashSet<BlockKey, std::hash::BuildHasherDefault<crate::hash::KeyHasher>> =
            self.keys.iter().copied().collect();
        let mut complete = true;
        for f in frames {
            Self::check_frame(f)?;
            let (keys, _) = self.frame_blocks(f);
            set.extend(keys);
            if set.len() as u64 > max_blocks {
                complete = false;
                break;
            }
        }
        let blocks = set.len() as u64;
        Ok(MemoryEstimate { blocks, bytes: blocks * per, limit_bytes: self.cfg.memory_limit_bytes, complete })
    }

    /// Like [`TsdfVolume::estimate_memory`], but fails with [`FusionError::Memory`] when over the limit.
    pub fn check_memory(&self, frames: &[DepthFrame]) -> Result<MemoryEstimate> {
        let e = self.estimate_memory(frames)?;
        if e.bytes > e.limit_bytes {
            return Err(FusionError::Memory {
                blocks: e.blocks,
                needed_bytes: e.bytes,
                limit_bytes: e.limit_bytes,
                voxel_size: self.cfg.voxel_size,
            });
        }
        Ok(e)
    }

    /// Integrates one depth map (and its colour when given and enabled). Invalid pixels are skipped and counted.
    /// Refuses, before allocating anything, when the new blocks would exceed the memory limit.
    pub fn integrate(&mut self, frame: &DepthFrame) -> Result<IntegrateStats> {
        Self::check_frame(frame)?;
        let (keys, mut stats) = self.frame_blocks(frame);
        let new: Vec<BlockKey> = keys.iter().copied().filter(|k| !self.index.contains_key(k)).collect();
        let per = self.cfg.block_bytes();
        let total = (self.blocks.len() + new.len()) as u64;
        if total * per > self.cfg.memory_limit_bytes {
            return Err(FusionError::Memory {
                blocks: total,
                needed_bytes: total * per,
                limit_bytes: self.cfg.memory_limit_bytes,
                voxel_size: self.cfg.voxel_size,
            });
        }
        self.blocks.reserve(new.len());
        self.keys.reserve(new.len());
        self.index.reserve(new.len());
        for k in &new {
            self.index.insert(*k, self.blocks.len() as u32);
            self.keys.push(*k);
            self.blocks.push(Block::new(self.cfg.color));
        }
        let mut active = vec![false; self.blocks.len()];
        for k in &keys {
            active[self.index[k] as usize] = true;
        }
        stats.new_blocks = new.len() as u64;
        stats.updated_blocks = keys.len() as u64;

        let ctx = IntegrateCtx::new(&self.cfg, frame);
        let color = if self.cfg.color { frame.color } else { None };
        let keys_ref = &self.keys;
        self.blocks.par_iter_mut().enumerate().filter(|(i, _)| active[*i]).for_each(|(i, blk)| {
            ctx.integrate_block(blk, keys_ref[i], frame.depth, color);
        });
        self.frames += 1;
        self.stats.add(&stats);
        Ok(stats)
    }
}

/// Index of voxel `g` inside its block.
#[inline]
pub(crate) fn local_index(g: [i32; 3]) -> usize {
    ((g[0] & 7) + 8 * ((g[1] & 7) + 8 * (g[2] & 7))) as usize
}

/// `floor(x) as i32` without a libm call.
#[inline]
fn ffloor(x: f32) -> i32 {
    let i = x as i32;
    if (i as f32) > x { i - 1 } else { i }
}

fn frame_blocks(cfg: &TsdfConfig, frame: &DepthFrame) -> (Vec<BlockKey>, IntegrateStats) {
    let cam = frame.cam;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let r = frame.pose.r.cast::<f32>();
    let o = frame.pose.t.cast::<f32>();
    let (fx, fy, cx, cy) = (cam.fx as f32, cam.fy as f32, cam.cx as f32, cam.cy as f32);
    let trunc = cfg.truncation() as f32;
    let (dmin, dmax) = (cfg.min_depth as f32, cfg.max_depth as f32);
    let inv_block = 1.0 / (cfg.voxel_size as f32 * BLOCK as f32);
    let half_block = 0.5 * cfg.voxel_size as f32 * BLOCK as f32;
    let depth = &frame.depth.data;
    const ROWS: usize = 8;
    const MAX_STEPS: usize = 64;
    let inv_n: Vec<f32> = (0..=MAX_STEPS).map(|n| 1.0 / n.max(1) as f32).collect();
    let xn: Vec<f32> = (0..w).map(|x| (x as f32 + 0.5 - cx) / fx).collect();
    let (col_x, col_y, col_z) = (r.column(0).into_owned(), r.column(1).into_owned(), r.column(2).into_owned());
    let inv_half_block = 1.0 / half_block;
    let ob = o * inv_block;
    let parts: Vec<(Vec<BlockKey>, IntegrateStats)> = (0..h.div_ceil(ROWS))
        .into_par_iter()
        .map(|chunk| {
            let mut keys = Vec::new();
            let mut st = IntegrateStats::default();
            let mut last = BlockKey([i32::MIN; 3]);
            const CACHE: usize = 1024;
            let mut cache = [BlockKey([i32::MIN; 3]); CACHE];
            for y in chunk * ROWS..((chunk + 1) * ROWS).min(h) {
                let row_dir = col_z + col_y * ((y as f32 + 0.5 - cy) / fy);
                for x in 0..w {
                    let d = depth[y * w + x];
                    if !(d.is_finite() && d > 0.0) {
                        st.invalid_pixels += 1;
                        continue;
                    }
                    if d < dmin || d > dmax {
                        st.out_of_range_pixels += 1;
                        continue;
                    }
                    st.valid_pixels += 1;
                    let dw = row_dir + col_x * xn[x];
                    let len = dw.norm();
                    let z0 = (d - trunc).max(dmin);
                    let z1 = d + trunc;
                    // Samples at most half a block apart along the ray.
                    let n = (((z1 - z0) * len * inv_half_block) as usize + 1).min(MAX_STEPS);
                    let step = (z1 - z0) * inv_n[n];
                    let dwb = dw * inv_block;
                    let start = ob + dwb * z0;
                    let inc = dwb * step;
                    for s in 0..=n {
                        let p = start + inc * s as f32;
                        let k = BlockKey([ffloor(p.x), ffloor(p.y), ffloor(p.z)]);
                        if k == last {
                            continue;
                        }
                        last = k;
                        // A small direct-mapped cache drops most repeats of neighbouring pixels before sorting.
                        let h = (k.0[0].wrapping_mul(73_856_093)
                            ^ k.0[1].wrapping_mul(19_349_663)
                            ^ k.0[2].wrapping_mul(83_492_791)) as u32 as usize
                            & (CACHE - 1);
                        if cache[h] != k {
                            cache[h] = k;
                            keys.push(k);
                        }
                    }
                }
            }
            keys.sort_unstable();
            keys.dedup();
            (keys, st)
        })
        .collect();
    let mut stats = IntegrateStats::default();
    let mut all = Vec::with_capacity(parts.iter().map(|p| p.0.len()).sum());
    for (k, s) in parts {
        all.extend(k);
        stats.add(&s);
    }
    all.par_sort_unstable();
    all.dedup();
    (all, stats)
}

struct IntegrateCtx {
    /// World-to-camera rotation (R^T) and translation.
    rt: nalgebra::Matrix3<f32>,
    tc: nalgebra::Vector3<f32>,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    w: usize,
    h: usize,
    voxel: f32,
    trunc: f32,
    inv_trunc: f32,
    dmin: f32,
    dmax: f32,
    max_weight: f32,
}

impl IntegrateCtx {
    fn new(cfg: &TsdfConfig, f: &DepthFrame) -> Self {
        let inv = f.pose.inverse();
        let trunc = cfg.truncation() as f32;
        Self {
            rt: inv.r.cast::<f32>(),
            tc: inv.t.cast::<f32>(),
            fx: f.cam.fx as f32,
            fy: f.cam.fy as f32,
            cx: f.cam.cx as f32,
            cy: f.cam.cy as f32,
            w: f.cam.width as usize,
            h: f.cam.height as usize,
            voxel: cfg.voxel_size as f32,
            trunc,
            inv_trunc: 1.0 / trunc,
            dmin: cfg.min_depth as f32,
            dmax: cfg.max_depth as f32,
            max_weight: cfg.max_weight,
        }
    }

    fn integrate_block(&self, blk: &mut Block, key: BlockKey, depth: &DepthMap, color: Option<&Image<f32>>) {
        let [bx, by, bz] = key.0;
        let g0 = nalgebra::Vector3::new((bx * 8) as f32, (by * 8) as f32, (bz * 8) as f32) * self.voxel;
        let p0 = self.rt * g0 + self.tc;
        let ax = self.rt.column(0) * self.voxel;
        let ay = self.rt.column(1) * self.voxel;
        let az = self.rt.column(2) * self.voxel;
        let (wf, hf) = (self.w as f32, self.h as f32);
        let depth = &depth.data;
        for z in 0..BLOCK {
            for y in 0..BLOCK {
                let row = p0 + az * z as f32 + ay * y as f32;
                let base = BLOCK * (y + BLOCK * z);
                // Projection of the 8 voxels of the row (branch-free, so it vectorises), then the updates.
                let mut pix = [u32::MAX; BLOCK];
                let mut zs = [0.0f32; BLOCK];
                let mut any = false;
                for x in 0..BLOCK {
                    let pc = row + ax * x as f32;
                    let inv = 1.0 / pc.z;
                    let u = self.fx * pc.x * inv + self.cx;
                    let v = self.fy * pc.y * inv + self.cy;
                    // `a >= b` is false for NaN.
                    let ok = pc.z >= self.dmin && u >= 0.0 && v >= 0.0 && u < wf && v < hf;
                    pix[x] = if ok { v as u32 * self.w as u32 + u as u32 } else { u32::MAX };
                    zs[x] = pc.z;
                    any |= ok;
                }
                if !any {
                    continue;
                }
                for x in 0..BLOCK {
                    if pix[x] == u32::MAX {
                        continue;
                    }
                    let pix = pix[x] as usize;
                    let d = depth[pix];
                    if !(d >= self.dmin && d <= self.dmax) {
                        continue;
                    }
                    let sdf = d - zs[x];
                    if sdf < -self.trunc {
                        continue;
                    }
                    let t = (sdf * self.inv_trunc).min(1.0);
                    let i = base + x;
                    let w0 = blk.weight[i];
                    let w1 = w0 + 1.0;
                    let a = 1.0 / w1;
                    blk.tsdf[i] = (blk.tsdf[i] * w0 + t) * a;
                    if let (Some(col), Some(img)) = (blk.color.as_mut(), color) {
                        let c = &img.data[pix * 3..pix * 3 + 3];
                        let cv = &mut col[i];
                        for k in 0..3 {
                            cv[k] = (cv[k] * w0 + c[k]) * a;
                        }
                    }
                    blk.weight[i] = w1.min(self.max_weight);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_index_and_block_of_handle_negative_coordinates() {
        assert_eq!(block_of(-1), -1);
        assert_eq!(block_of(-8), -1);
        assert_eq!(block_of(-9), -2);
        assert_eq!(block_of(7), 0);
        assert_eq!(local_index([-1, 0, 0]), 7);
        assert_eq!(local_index([0, -1, 0]), 56);
        assert_eq!(local_index([1, 2, 3]), 1 + 8 * (2 + 8 * 3));
    }
}
