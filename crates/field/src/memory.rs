//! The field's memory, estimated from the configuration alone (no allocation): the hash-grid tables, the MLP
//! weights, the gradient and the two Adam moments of every parameter, and the per-batch buffers of a training
//! step ([`crate::model::Workspace`] for `batch_rays` rays) or of a render batch. The arithmetic saturates at
//! `u64::MAX`, so an absurd size is an estimate over any budget, never an overflow.
//!
//! The formulas follow [`crate::model::Model::new`] and [`crate::model::Workspace::new`] term by term; the
//! test below checks them against the real layout.

use crate::config::{FieldConfig, GridConfig};
use crate::model::RAYS_PER_CHUNK;

/// Bytes of one `f32`.
const F32: u64 = 4;
/// Points per interval with multisampling (the hexagonal pattern).
const HEX: u64 = crate::backend::cpu::mip::HEX as u64;
/// Rays per render batch (`field.rs`).
pub const RENDER_BATCH: u64 = 4096;

/// The estimate, in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FieldMemory {
    /// Parameters (grids + MLPs).
    pub params: u64,
    /// Of which the hash-grid and dense-grid tables of the proposal levels.
    pub proposal_grids: u64,
    /// Of which the NeRF level's grid.
    pub nerf_grid: u64,
    /// Gradient and the two Adam moments (3 x params).
    pub optimizer: u64,
    /// The training step's buffers for `batch_rays` rays.
    pub batch: u64,
}

impl FieldMemory {
    /// Everything training holds at once.
    pub fn training(&self) -> u64 {
        self.params.saturating_add(self.optimizer).saturating_add(self.batch)
    }
}

fn mul(xs: &[u64]) -> u64 {
    xs.iter().fold(1u64, |a, &b| a.saturating_mul(b))
}

fn sum(xs: &[u64]) -> u64 {
    xs.iter().fold(0u64, |a, &b| a.saturating_add(b))
}

/// Entries (per feature) of every level of a grid, as `GridLayout::new` lays them out.
fn grid_entries(g: &GridConfig, dense_coarse: bool) -> u64 {
    let t = 1u64.checked_shl(g.log2_table).unwrap_or(u64::MAX);
    let b = if g.levels > 1 { ((g.max_res.ln() - g.min_res.ln()) / (g.levels - 1) as f64).exp() } else { 1.0 };
    // levels past the first 4096 are hashed in any layout that fits a machine (their (N+1)^3 exceeds T)
    let walked = g.levels.min(4096);
    let mut total = ((g.levels - walked) as u64).saturating_mul(t);
    for l in 0..walked {
        let r = g.min_res * b.powi(l.min(i32::MAX as usize) as i32);
        let res = if (r - r.round()).abs() < 1e-6 * r.max(1.0) { r.round() } else { r.floor() };
        let n = res.max(1.0) as u32 as u64 + 1;
        let dense = mul(&[n, n, n]);
        let entries = if !dense_coarse || dense > t { t } else { dense };
        total = total.saturating_add(entries);
        if total == u64::MAX {
            break;
        }
    }
    total
}

/// Parameters of a dense MLP with these widths.
fn mlp_params(dims: &[u64], bias: bool) -> u64 {
    sum(&dims
        .windows(2)
        .map(|w| w[0].saturating_mul(w[1]).saturating_add(if bias { w[1] } else { 0 }))
        .collect::<Vec<_>>())
}

/// The estimate for training with `cfg.batch_rays` rays per step.
pub fn estimate(cfg: &FieldConfig) -> FieldMemory {
    estimate_for_batch(cfg, cfg.batch_rays as u64)
}

/// The estimate with `rays` rays per batch (a render uses [`RENDER_BATCH`]).
pub fn estimate_for_batch(cfg: &FieldConfig, rays: u64) -> FieldMemory {
    let grids: Vec<&GridConfig> = cfg.proposal_grids.iter().chain(std::iter::once(&cfg.nerf_grid)).collect();
    let grid_params: Vec<u64> =
        grids.iter().map(|g| grid_entries(g, cfg.dense_coarse_levels).saturating_mul(g.features as u64)).collect();
    let out_dims: Vec<u64> = grids.iter().map(|g| (g.levels as u64).saturating_mul(g.features as u64)).collect();
    let k = grids.len() - 1;
    let (hidden, bottleneck) = (cfg.density_hidden as u64, cfg.bottleneck as u64);
    let dmlps: Vec<Vec<u64>> = out_dims
        .iter()
        .enumerate()
        .map(|(i, &d)| vec![d, hidden, if i == k { bottleneck.saturating_add(1) } else { 1 }])
        .collect();
    let direnc = (cfg.dir_freqs as u64).saturating_mul(6).saturating_add(3);
    let mut cdims = vec![bottleneck.saturating_add(direnc)];
    cdims.extend(std::iter::repeat_n(cfg.color_hidden as u64, cfg.color_layers.min(1 << 20)));
    cdims.push(3);
    let mlp: u64 =
        sum(&dmlps.iter().chain(std::iter::once(&cdims)).map(|d| mlp_params(d, cfg.mlp_bias)).collect::<Vec<_>>());
    let n_params = sum(&grid_params).saturating_add(mlp);
    let mut samples: Vec<u64> = cfg.proposal_samples.iter().map(|&s| s as u64).collect();
    samples.push(cfg.nerf_samples as u64);
    // Workspace::new, per ray (level buffers) and per chunk of RAYS_PER_CHUNK rays
    let cap = rays.div_ceil(RAYS_PER_CHUNK as u64).saturating_mul(RAYS_PER_CHUNK as u64);
    let group = if cfg.multisample { HEX } else { 1 };
    let mut per_ray = 3u64; // background
    let mut per_chunk = 0u64;
    let rows_of = |n: u64| n.saturating_mul(RAYS_PER_CHUNK as u64);
    for (i, (&n, g)) in samples.iter().zip(&grids).enumerate() {
        let (levels, od) = (g.levels as u64, out_dims[i]);
        per_ray = sum(&[
            per_ray,
            mul(&[2, n.saturating_add(1)]),
            mul(&[n, group, 3]),
            mul(&[n, group, levels]),
            mul(&[2, n, od]),
            n,
        ]);
        let rows = rows_of(n);
        let act = sum(&dmlps[i][1..]).saturating_mul(rows);
        per_chunk =
            sum(&[per_chunk, mul(&[2, rows, od]), act, rows, mul(&[rows, *dmlps[i].last().unwrap_or(&1)]), 2 * n]);
    }
    let rk = rows_of(*samples.last().unwrap_or(&1));
    let maxw = dmlps.iter().chain(std::iter::once(&cdims)).flat_map(|d| d.iter().copied()).max().unwrap_or(1);
    let max_n = samples.iter().copied().max().unwrap_or(1);
    per_chunk = sum(&[
        per_chunk,
        mul(&[2, rk, cdims[0]]),
        sum(&cdims[1..]).saturating_mul(rk),
        mul(&[3, rk, 3]),
        mul(&[2, rows_of(max_n), maxw]),
        mul(&[6, max_n.saturating_add(2)]),
        mlp,
    ]);
    let chunks = cap / RAYS_PER_CHUNK as u64;
    let batch = sum(&[cap.saturating_mul(per_ray), chunks.saturating_mul(per_chunk)]).saturating_mul(F32);
    FieldMemory {
        params: n_params.saturating_mul(F32),
        proposal_grids: sum(&grid_params[..k]).saturating_mul(F32),
        nerf_grid: grid_params[k].saturating_mul(F32),
        optimizer: mul(&[3, n_params, F32]),
        batch,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Model;

    #[test]
    fn the_estimate_matches_the_model_layout() {
        let cfg = FieldConfig::default();
        let m = Model::new(&cfg);
        let e = estimate(&cfg);
        assert_eq!(e.params, m.n_params as u64 * 4);
        assert_eq!(e.optimizer, 3 * m.n_params as u64 * 4);
        let nerf = m.grids.last().unwrap().params as u64 * 4;
        assert_eq!(e.nerf_grid, nerf);
        let prop: usize = m.grids[..m.grids.len() - 1].iter().map(|g| g.params).sum();
        assert_eq!(e.proposal_grids, prop as u64 * 4);
        // the batch buffers grow linearly with the rays
        let b1 = estimate_for_batch(&cfg, 1024).batch;
        let b2 = estimate_for_batch(&cfg, 2048).batch;
        assert_eq!(b2, 2 * b1);
    }

    #[test]
    fn absurd_sizes_saturate_instead_of_overflowing() {
        let cfg = FieldConfig { density_hidden: usize::MAX / 2, batch_rays: usize::MAX / 2, ..FieldConfig::default() };
        assert_eq!(estimate(&cfg).training(), u64::MAX);
        let mut cfg = FieldConfig::default();
        cfg.nerf_grid.levels = 100_000;
        assert!(estimate(&cfg).training() > 1 << 40, "{:?}", estimate(&cfg));
    }
}
