//! The validation pass that runs before any stage: the data set's views and cameras (at least 2 views, focal
//! lengths positive and finite, camera centres not all at one position) and the memory the run will need
//! (the field's grids, networks, optimiser state and batch buffers, the proposal grids, the TSDF of the mesh
//! and of the completion, the images and depth maps held) against a budget (`--memory-gib`, by default the
//! machine's available memory). A run that cannot work fails here, in the first second, with the reason and
//! the key to change, and nothing written.
//!
//! The estimate counts the largest holders only; a stage's transient buffers (SGM cost volumes, Mv-CG's
//! systems, decoded images in flight) are not in it, so it is a lower bound (the `cpu` demo's 0.46 GiB
//! estimate against its 1.16 GiB resident, BENCHMARKS.md): it exists to refuse sizes that cannot fit, not to
//! predict the peak.

use crate::config::RunConfig;
use anyhow::{Context, Result, bail};
use nevstereo_field::FieldConfig;
use nevstereo_field::memory::{RENDER_BATCH, estimate, estimate_for_batch};
use nevstereo_fusion::TsdfConfig;
use nevstereo_io::Scene;
use std::path::Path;

const GIB: f64 = (1u64 << 30) as f64;

/// The memory a run may use, and where that figure came from.
#[derive(Clone, Debug, PartialEq)]
pub struct MemoryBudget {
    /// Bytes.
    pub bytes: u64,
    /// Where it came from (`--memory-gib`, `MemAvailable in /proc/meminfo`, or the fallback).
    pub source: String,
}

/// The fallback budget when `/proc/meminfo` cannot be read: 8 GiB (logged).
pub const FALLBACK_BUDGET_GIB: f64 = 8.0;

impl MemoryBudget {
    /// `--memory-gib` when given (must be positive), else the machine's available memory (`MemAvailable` of
    /// `/proc/meminfo`), else [`FALLBACK_BUDGET_GIB`] with a warning.
    pub fn resolve(gib: Option<f64>) -> Result<Self> {
        if let Some(g) = gib {
            if !(g.is_finite() && g > 0.0) {
                bail!("--memory-gib must be a positive number of GiB, got {g}");
            }
            return Ok(Self { bytes: (g * GIB).min(u64::MAX as f64) as u64, source: format!("--memory-gib {g}") });
        }
        match mem_available() {
            Some(b) => Ok(Self { bytes: b, source: "the available memory (MemAvailable in /proc/meminfo)".into() }),
            None => {
                tracing::warn!(
                    "cannot read MemAvailable from /proc/meminfo; checking the run against {FALLBACK_BUDGET_GIB} GiB \
                     (set --memory-gib to change it)"
                );
                Ok(Self {
                    bytes: (FALLBACK_BUDGET_GIB * GIB) as u64,
                    source: format!("a fallback of {FALLBACK_BUDGET_GIB} GiB (/proc/meminfo unreadable)"),
                })
            }
        }
    }
}

/// `MemAvailable` of `/proc/meminfo`, in bytes.
fn mem_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// One part of the estimate: what, bytes, and the keys that size it.
#[derive(Clone, Debug, PartialEq)]
pub struct Part {
    pub what: &'static str,
    pub bytes: u64,
    pub keys: &'static str,
}

/// The memory estimate of a run: its parts and the peak (the stages run one after another; the images and
/// depth maps are held throughout, the field and the TSDF are not held at once), and the field key that
/// makes most of it, when one does.
#[derive(Clone, Debug, PartialEq)]
pub struct MemoryPlan {
    pub parts: Vec<Part>,
    pub peak: u64,
    pub culprit: Option<String>,
}

/// The field's total (training plus the render batch).
fn field_total(f: &FieldConfig) -> u64 {
    field_parts(f).iter().map(|p| p.bytes).fold(0, u64::saturating_add)
}

/// The field key whose value makes the field's estimate large: each size is set back to its default in turn,
/// and the one whose reset shrinks the estimate most (at least 4-fold) is named, with its value and the
/// estimate at the default.
fn culprit(f: &FieldConfig) -> Option<String> {
    let d = FieldConfig::default();
    type Reset = fn(&mut FieldConfig, &FieldConfig);
    type Shown = fn(&FieldConfig) -> String;
    let keys: [(&str, Reset, Shown); 12] = [
        ("field.density_hidden", |c, d| c.density_hidden = d.density_hidden, |c| c.density_hidden.to_string()),
        ("field.bottleneck", |c, d| c.bottleneck = d.bottleneck, |c| c.bottleneck.to_string()),
        ("field.color_hidden", |c, d| c.color_hidden = d.color_hidden, |c| c.color_hidden.to_string()),
        ("field.color_layers", |c, d| c.color_layers = d.color_layers, |c| c.color_layers.to_string()),
        ("field.dir_freqs", |c, d| c.dir_freqs = d.dir_freqs, |c| c.dir_freqs.to_string()),
        ("field.batch_rays", |c, d| c.batch_rays = d.batch_rays, |c| c.batch_rays.to_string()),
        ("field.nerf_samples", |c, d| c.nerf_samples = d.nerf_samples, |c| c.nerf_samples.to_string()),
        (
            "field.proposal_samples",
            |c, d| c.proposal_samples = d.proposal_samples.clone(),
            |c| format!("{:?}", c.proposal_samples),
        ),
        ("field.nerf_grid.levels", |c, d| c.nerf_grid.levels = d.nerf_grid.levels, |c| c.nerf_grid.levels.to_string()),
        (
            "field.nerf_grid.log2_table",
            |c, d| c.nerf_grid.log2_table = d.nerf_grid.log2_table,
            |c| c.nerf_grid.log2_table.to_string(),
        ),
        (
            "field.nerf_grid.features",
            |c, d| c.nerf_grid.features = d.nerf_grid.features,
            |c| c.nerf_grid.features.to_string(),
        ),
        (
            "field.proposal_grids",
            |c, d| c.proposal_grids = d.proposal_grids.clone(),
            |c| {
                format!(
                    "{} grids of {:?} levels",
                    c.proposal_grids.len(),
                    c.proposal_grids.iter().map(|g| g.levels).collect::<Vec<_>>()
                )
            },
        ),
    ];
    let now = field_total(f);
    let (key, reset, value) = keys
        .iter()
        .map(|(k, reset, value)| {
            let mut c = f.clone();
            reset(&mut c, &d);
            (k, field_total(&c), value)
        })
        .min_by_key(|(_, b, _)| *b)
        .map(|(k, b, v)| (*k, b, v))?;
    if reset.saturating_mul(4) > now {
        return None;
    }
    let mut at_default = f.clone();
    let default_value = {
        let (_, r, v) = keys.iter().find(|(k, _, _)| *k == key)?;
        r(&mut at_default, &d);
        v(&at_default)
    };
    Some(format!(
        "{key} = {} makes most of it (with {default_value}, the default, the field needs {})",
        value(f),
        gib(reset)
    ))
}

fn gib(b: u64) -> String {
    if b == u64::MAX {
        "more than 16 EiB (the sizes overflow 64-bit arithmetic)".into()
    } else {
        format!("{:.2} GiB", b as f64 / GIB)
    }
}

impl MemoryPlan {
    /// Refuses when the peak is over the budget, naming the estimate, the budget and the keys of the largest part.
    pub fn check(&self, budget: &MemoryBudget, what: &str) -> Result<()> {
        if self.peak <= budget.bytes {
            return Ok(());
        }
        let largest = self.parts.iter().max_by_key(|p| p.bytes).expect("a plan has parts");
        let parts: Vec<String> = self.parts.iter().map(|p| format!("{} {}", p.what, gib(p.bytes))).collect();
        let change = match &self.culprit {
            Some(c) => format!("{c}: lower it"),
            None => format!("lower {}", largest.keys),
        };
        bail!(
            "{what} needs about {} of memory but the budget is {} ({}); the largest part is {} ({}); {change}, or \
             raise the budget with --memory-gib. Estimate: {}",
            gib(self.peak),
            gib(budget.bytes),
            budget.source,
            largest.what,
            gib(largest.bytes),
            parts.join(", ")
        )
    }
}

fn add(a: u64, b: u64) -> u64 {
    a.saturating_add(b)
}

/// The field's parts: grids, networks + optimiser, batch buffers (training) and the render batch.
pub fn field_parts(f: &FieldConfig) -> Vec<Part> {
    let e = estimate(f);
    let render = estimate_for_batch(f, RENDER_BATCH).batch;
    let mlp = e.params.saturating_sub(e.nerf_grid).saturating_sub(e.proposal_grids);
    vec![
        Part {
            what: "the field's NeRF grid (with its gradient and Adam moments)",
            bytes: e.nerf_grid.saturating_mul(4),
            keys: "field.nerf_grid.levels, field.nerf_grid.log2_table or field.nerf_grid.features",
        },
        Part {
            what: "the proposal grids (with their gradient and Adam moments)",
            bytes: e.proposal_grids.saturating_mul(4),
            keys: "field.proposal_grids (levels, log2_table)",
        },
        Part {
            what: "the field's MLPs (with their gradient and Adam moments)",
            bytes: mlp.saturating_mul(4),
            keys: "field.density_hidden, field.bottleneck, field.color_hidden or field.color_layers",
        },
        Part {
            what: "the training batch's buffers",
            bytes: add(e.batch, render),
            keys: "field.batch_rays, field.nerf_samples or field.proposal_samples (the buffers also grow with the \
                   grids' levels and the MLP widths)",
        },
    ]
}

/// The TSDF of a fusion with `voxels_per_extent` voxels along the scene's diagonal: the blocks a surface
/// through the scene's bounding cube touches (6 faces of `n x n` blocks, `n` blocks per side, twice for the
/// truncation band), capped by the volume's own limit (`memory_limit_bytes`; the stage checks the exact figure
/// from the depth maps before it allocates).
pub fn tsdf_bytes(voxels_per_extent: f64, tsdf: &TsdfConfig) -> u64 {
    let side_blocks = (voxels_per_extent.max(1.0) / 3f64.sqrt() / 8.0).ceil();
    let band = ((2.0 * tsdf.trunc_voxels) / 8.0).ceil().max(1.0) + 1.0;
    let blocks = (6.0 * side_blocks * side_blocks * band).min(side_blocks.powi(3));
    let bytes = blocks * tsdf.block_bytes() as f64;
    if bytes.is_finite() { (bytes as u64).min(tsdf.memory_limit_bytes) } else { tsdf.memory_limit_bytes }
}

/// The working size of the frames (downscaled to `max_width`), for every frame whose camera knows its size.
pub fn working_pixels(scene: &Scene, max_width: u32) -> u64 {
    scene
        .frames
        .iter()
        .map(|f| {
            let c = &scene.cameras[f.camera];
            let (w, h) = (c.width as u64, c.height as u64);
            if max_width > 0 && w > max_width as u64 {
                let mw = max_width as u64;
                mw.saturating_mul(h.saturating_mul(mw).div_ceil(w.max(1)))
            } else {
                w.saturating_mul(h)
            }
        })
        .fold(0u64, u64::saturating_add)
}

/// Bytes per working pixel held through the run: the RGB image (3 f32), the depth, confidence and completed
/// depth of both rounds (6 f32) and the rendered prior depth (1 f32).
const BYTES_PER_PIXEL: u64 = 10 * 4;

/// The memory plan of a pipeline run on `scene` (the frames' sizes from their cameras).
pub fn run_plan(cfg: &RunConfig, scene: &Scene) -> MemoryPlan {
    let mut parts = field_parts(&cfg.field);
    let images = working_pixels(scene, cfg.ingest.max_width).saturating_mul(BYTES_PER_PIXEL);
    let field: u64 = parts.iter().map(|p| p.bytes).fold(0, u64::saturating_add);
    let mesh = tsdf_bytes(cfg.mesh.voxels_per_extent, &cfg.mesh.tsdf);
    let completion = tsdf_bytes(cfg.completion.voxels_per_extent, &cfg.completion.tsdf);
    parts.push(Part { what: "the images and depth maps", bytes: images, keys: "ingest.max_width (or fewer views)" });
    parts.push(Part {
        what: "the mesh TSDF",
        bytes: mesh,
        keys: "mesh.voxels_per_extent or mesh.tsdf.memory_limit_bytes",
    });
    parts.push(Part {
        what: "the completion TSDF",
        bytes: completion,
        keys: "completion.voxels_per_extent or completion.tsdf.memory_limit_bytes",
    });
    let peak = add(images, field.max(mesh).max(completion));
    MemoryPlan { parts, peak, culprit: culprit(&cfg.field) }
}

/// The memory plan of `nevstereo train`: the field and the training views' images.
pub fn train_plan(field: &FieldConfig, pixels: u64) -> MemoryPlan {
    let mut parts = field_parts(field);
    // the view's RGB (3 f32), its rays (origin, direction: 6 f32) and the GT depth (1 f32)
    parts.push(Part { what: "the training images", bytes: pixels.saturating_mul(40), keys: "ingest.max_width" });
    let peak = parts.iter().map(|p| p.bytes).fold(0, u64::saturating_add);
    MemoryPlan { parts, peak, culprit: culprit(field) }
}

/// The cameras of the scene's frames: fx, fy positive and finite, every parameter finite.
pub fn check_cameras(scene: &Scene) -> Result<()> {
    let mut used = vec![false; scene.cameras.len()];
    for f in &scene.frames {
        if let Some(u) = used.get_mut(f.camera) {
            *u = true;
        }
    }
    for (id, c) in scene.cameras.iter().enumerate().filter(|(i, _)| used[*i]) {
        if let Some(p) = c.params.iter().find(|p| !p.is_finite()) {
            bail!("camera {id} ({}): a parameter is not finite ({p}); parameters {:?}", c.model.name(), c.params);
        }
        let (fx, fy, _, _) = c.focal_principal();
        if !(fx > 0.0 && fy > 0.0) {
            bail!("camera {id} ({}): focal length fx = {fx}, fy = {fy}; both must be positive", c.model.name());
        }
    }
    Ok(())
}

/// At least two views, and, when posed, camera centres that do not all coincide (the largest distance
/// between two centres at least 1e-6 of the scene's scale, or of 1 when the scene is smaller).
pub fn check_views(scene: &Scene) -> Result<()> {
    let n = scene.frames.len();
    if n < 2 {
        bail!("the data set has {n} view(s); the pipeline needs at least 2 (stereo pairs and multi-view voting)");
    }
    if !scene.has_poses() {
        return Ok(());
    }
    let centres: Vec<_> = scene.frames.iter().filter_map(|f| f.pose.as_ref().map(|p| p.center())).collect();
    let mut scale = 1.0f64;
    for c in &centres {
        scale = scale.max(c.norm());
    }
    if let Some(pts) = &scene.points {
        for p in pts.points.iter().take(100_000) {
            let v = nalgebra::Vector3::new(p.xyz[0], p.xyz[1], p.xyz[2]);
            if v.iter().all(|x| x.is_finite()) {
                scale = scale.max(v.norm());
            }
        }
    }
    if let Some(c) = centres.iter().find(|c| !c.iter().all(|x| x.is_finite())) {
        bail!("a camera centre is not finite ({:?}); check the poses", c.as_slice());
    }
    // the largest distance from the first centre is within a factor 2 of the diameter
    let c0 = centres[0];
    let spread = centres.iter().map(|c| (c - c0).norm()).fold(0.0, f64::max);
    if spread < 1e-6 * scale {
        bail!(
            "all {} cameras are at one position (largest distance between camera centres {spread:.3e}, scene scale \
             {scale:.3e}): there is no baseline for stereo or triangulation; check the poses",
            centres.len()
        );
    }
    Ok(())
}

/// The validation pass of `run`: reads the data set's description (no images), checks its views and cameras
/// and the run's memory against the budget.
pub fn validate_run(input: &Path, cfg: &RunConfig, budget: &MemoryBudget) -> Result<()> {
    let rep =
        nevstereo_io::read_scene_report(input).with_context(|| format!("reading the data set {}", input.display()))?;
    let scene = rep.scene;
    check_views(&scene).with_context(|| format!("the data set {}", input.display()))?;
    if scene.has_poses() {
        check_cameras(&scene).with_context(|| format!("the data set {}", input.display()))?;
    }
    let plan = run_plan(cfg, &scene);
    tracing::debug!("memory estimate {} of {} ({})", gib(plan.peak), gib(budget.bytes), budget.source);
    plan.check(budget, "the run")
}

/// The configuration's memory alone (field, grids, TSDF; no images), for a caller that checks before it has
/// a data set (the demo, before it generates its scene).
pub fn check_config_memory(cfg: &RunConfig, budget: &MemoryBudget) -> Result<()> {
    run_plan(cfg, &Scene::default()).check(budget, "the run")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve;
    use nevstereo_geom::{Camera, CameraModel, Pose};
    use nevstereo_io::Frame;

    fn budget(gib: f64) -> MemoryBudget {
        MemoryBudget::resolve(Some(gib)).unwrap()
    }

    #[test]
    fn the_presets_fit_and_each_oversized_key_is_named() {
        for p in ["test", "cpu"] {
            let cfg = resolve(p, None, &[]).unwrap();
            let plan = run_plan(&cfg, &Scene::default());
            assert!(plan.peak < 2 << 30, "preset {p}: {plan:?}");
            assert_eq!(plan.culprit, None, "preset {p}");
        }
        for (set, key) in [
            ("field.density_hidden=1000000", "field.density_hidden = 1000000 makes most of it"),
            ("field.nerf_grid.levels=100000", "field.nerf_grid.levels = 100000 makes most of it"),
            ("field.batch_rays=67108864", "field.batch_rays = 67108864 makes most of it"),
            ("field.nerf_samples=1000000", "field.nerf_samples = 1000000 makes most of it"),
        ] {
            let cfg = resolve("test", None, &[set.into()]).unwrap();
            let e = check_config_memory(&cfg, &budget(64.0)).unwrap_err().to_string();
            assert!(
                e.contains(key) && e.contains("(--memory-gib 64)") && e.contains("the run needs about"),
                "{set}: {e}"
            );
        }
        let e = check_config_memory(&resolve("test", None, &[]).unwrap(), &budget(1e-4)).unwrap_err().to_string();
        assert!(e.contains("lower ") && e.contains("budget is 0.00 GiB"), "{e}");
    }

    fn scene(centres: &[[f64; 3]], fx: f64) -> Scene {
        let cam = Camera::new(CameraModel::Pinhole, 64, 48, vec![fx, 50.0, 32.0, 24.0]).unwrap();
        let frames = centres
            .iter()
            .enumerate()
            .map(|(k, c)| Frame {
                name: format!("{k}.png"),
                image: format!("{k}.png").into(),
                camera: 0,
                pose: Some(Pose { t: nalgebra::Vector3::from(*c), ..Pose::default() }),
                depth_gt: None,
            })
            .collect();
        Scene { cameras: vec![cam], frames, ..Default::default() }
    }

    #[test]
    fn views_and_cameras_are_checked() {
        check_views(&scene(&[[0.0; 3], [0.1, 0.0, 0.0]], 50.0)).unwrap();
        let e = check_views(&scene(&[[0.0; 3]], 50.0)).unwrap_err().to_string();
        assert!(e.contains("has 1 view(s); the pipeline needs at least 2"), "{e}");
        let e = check_views(&scene(&[[5.0; 3], [5.0; 3], [5.0, 5.0, 5.000_000_1]], 50.0)).unwrap_err().to_string();
        assert!(e.contains("all 3 cameras are at one position"), "{e}");
        let e = check_cameras(&scene(&[[0.0; 3]], 0.0)).unwrap_err().to_string();
        assert!(e.contains("camera 0 (PINHOLE): focal length fx = 0"), "{e}");
        let e = check_cameras(&scene(&[[0.0; 3]], f64::NAN)).unwrap_err().to_string();
        assert!(e.contains("not finite"), "{e}");
    }
}
