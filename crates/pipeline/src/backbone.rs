//! The backbone of the coarse and the refined field stages (`[backbone]`): the ZipNeRF-style radiance field
//! (`zipnerf`), its Nerfacto variant (`nerfacto`), or 3D Gaussian Splatting (`3dgs`, `nevstereo-gaussians`).
//! The later stages use whichever was trained through [`nevstereo_geom::ViewRenderer`] ([`load`]): the stereo
//! pairs, Mv-CG's photometric term (with the colour's pose Jacobians) and the held-out renders.

use anyhow::{Context, Result};
use nevstereo_field::FieldConfig;
use nevstereo_field::config::HashPrimes;
use nevstereo_gaussians::GsRenderer;
use nevstereo_gaussians::depth_loss::DepthTarget;
use nevstereo_gaussians::train::TrainConfig;
use nevstereo_geom::{DepthMap, Image, ViewRenderer};
use nevstereo_io::Scene;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The file a 3DGS field stage writes its Gaussians to (the standard 3DGS PLY layout).
pub const GAUSSIANS_PLY: &str = "gaussians.ply";

/// Which backbone the field stages train.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum BackboneKind {
    /// The ZipNeRF-style field with the `[field]` settings as they are.
    #[serde(rename = "zipnerf")]
    Zipnerf,
    /// The same field with Nerfacto's algorithmic choices (see [`nerfacto_field`]), sizes from `[field]`.
    #[serde(rename = "nerfacto")]
    Nerfacto,
    /// 3D Gaussian Splatting with the `[backbone.gs]` settings.
    #[serde(rename = "3dgs")]
    Gaussians,
}

impl BackboneKind {
    /// The name in the configuration.
    pub fn name(self) -> &'static str {
        match self {
            BackboneKind::Zipnerf => "zipnerf",
            BackboneKind::Nerfacto => "nerfacto",
            BackboneKind::Gaussians => "3dgs",
        }
    }

    /// The kind of a configuration name ([`BackboneKind::name`]).
    pub fn from_name(s: &str) -> Option<Self> {
        [BackboneKind::Zipnerf, BackboneKind::Nerfacto, BackboneKind::Gaussians].into_iter().find(|k| k.name() == s)
    }
}

/// `[backbone]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BackboneConfig {
    /// `zipnerf` (the default), `nerfacto` or `3dgs`.
    pub kind: BackboneKind,
    /// 3DGS training (gsplat's defaults; the refined stage adds the depth loss with `depth_weight`).
    pub gs: TrainConfig,
}

impl Default for BackboneConfig {
    fn default() -> Self {
        Self { kind: BackboneKind::Zipnerf, gs: TrainConfig::default() }
    }
}

impl BackboneConfig {
    /// Checks the 3DGS settings (the field's are checked by `[field]`).
    pub fn validate(&self) -> Result<(), String> {
        let g = &self.gs;
        if g.iters == 0 {
            return Err("gs.iters must be at least 1".into());
        }
        if g.sh_degree > 3 {
            return Err(format!("gs.sh_degree {} is above 3", g.sh_degree));
        }
        if !(g.depth_weight.is_finite() && g.depth_weight >= 0.0) {
            return Err(format!("gs.depth_weight {} must be finite and >= 0", g.depth_weight));
        }
        if !(0.0..=1.0).contains(&g.ssim_lambda) {
            return Err(format!("gs.ssim_lambda {} must be in [0, 1]", g.ssim_lambda));
        }
        Ok(())
    }
}

/// The Nerfacto variant of a field configuration **[defined here]**: nerfstudio's nerfacto samples one point
/// per interval (no ZipNeRF multisampling), hashes with instant-ngp's primes and has no grid-feature weight
/// decay; every size (grids, samples, networks, iterations) stays as `[field]` sets it, so that at a preset's
/// size the two backbones differ only in those choices (the paper-size Nerfacto sizes are the `nerfacto`
/// preset).
pub fn nerfacto_field(f: &FieldConfig) -> FieldConfig {
    FieldConfig { multisample: false, primes: HashPrimes::InstantNgp, grid_l2: 0.0, ..f.clone() }
}

/// The coarse stage's 3DGS settings: without the depth loss (there is no supervisory depth yet).
pub fn coarse_gs(gs: &TrainConfig) -> TrainConfig {
    TrainConfig { depth_weight: 0.0, ..gs.clone() }
}

/// The trained backbone of a field stage's folder `dir`, as a renderer; a field renders on `backend`
/// ([`on_backend`]).
pub fn load(
    kind: BackboneKind,
    dir: &Path,
    gs: &TrainConfig,
    backend: nevstereo_field::config::BackendChoice,
) -> Result<Box<dyn ViewRenderer>> {
    let at = match kind {
        BackboneKind::Zipnerf | BackboneKind::Nerfacto => Located::Field(dir.join("field")),
        BackboneKind::Gaussians => Located::Gaussians(dir.join(GAUSSIANS_PLY)),
    };
    Ok(match Trained::load(&at, gs.background)? {
        Trained::Field(f) => Box::new(on_backend(*f, backend)?),
        Trained::Gaussians(g) => Box::new(g),
    })
}

/// `field` rendering on `backend` (`[field] backend`: `auto` takes a hardware GPU when there is one; logged by
/// [`nevstereo_field::TrainedField::use_backend`]).
pub fn on_backend(
    mut field: nevstereo_field::TrainedField,
    backend: nevstereo_field::config::BackendChoice,
) -> Result<nevstereo_field::TrainedField> {
    field.use_backend(backend).context("choosing where the field renders")?;
    Ok(field)
}

/// Trains 3DGS on the scene's training views (with the supervisory depth `priors` of every frame when
/// given), writes the Gaussians (`dir/gaussians.ply`), their median depth of every view (`dir/depth`) and
/// their renders of the held-out views (`dir/val`), as the field stages do for the field.
pub fn train_gaussians(
    scene: &Scene,
    cfg: &TrainConfig,
    progress: bool,
    priors: Option<&[(DepthMap, Image<f32>)]>,
    dir: &Path,
    notes: &mut Vec<String>,
) -> Result<()> {
    let data = nevstereo_gaussians::data::from_scene(scene).context("reading the views for 3DGS")?;
    let train_idx = scene.train_indices();
    let targets: Option<Vec<Option<DepthTarget>>> = priors.map(|p| {
        train_idx
            .iter()
            .map(|&i| {
                let (d, s) = &p[i];
                Some(DepthTarget { depth: d.data.clone(), sigma: s.data.clone() })
            })
            .collect()
    });
    let every = if progress { (cfg.iters / 20).max(1) } else { 0 };
    let (g0, init) = nevstereo_gaussians::train::initial(&data, cfg);
    let t = nevstereo_gaussians::train::train_guided(&data, cfg, g0, init, targets.as_deref(), every, |p| {
        tracing::info!("3dgs step {} loss {:.4} gaussians {} {:.1} s", p.step, p.loss, p.gaussians, p.seconds)
    })?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    nevstereo_gaussians::ply::write(&dir.join(GAUSSIANS_PLY), &t.gaussians)?;
    notes.push(format!(
        "3dgs: {} training views, {} held out, {} iterations, {} Gaussians (initialised from {}){}, {:.1} s",
        data.train.len(),
        data.val.len(),
        cfg.iters,
        t.gaussians.len(),
        t.init,
        if targets.is_some() { format!(", depth loss weight {}", cfg.depth_weight) } else { String::new() },
        t.seconds
    ));
    let r = GsRenderer::new(t.gaussians, cfg.background);
    crate::stages::write_view_products(scene, &r, dir)
}

/// A field configuration as a stage's cache key: without `backend`, which says where the field trains, not
/// what it is (both backends train the same field within tolerance), so that a run's keys are unchanged by it
/// and a field trained on one backend is reused on the other.
fn field_key(f: &FieldConfig) -> serde_json::Value {
    let mut v = serde_json::json!(f);
    if let Some(o) = v.as_object_mut() {
        o.remove("backend");
    }
    v
}

/// The configuration the coarse field stage reads (its cache key): for `zipnerf` the `[field]` table without
/// its depth guidance, as before the backbone choice existed (a run's keys are unchanged by it).
pub fn coarse_stage_config(c: &crate::RunConfig) -> serde_json::Value {
    let coarse = |f: &FieldConfig| field_key(&crate::stages::coarse_field_config(f));
    match c.backbone.kind {
        BackboneKind::Zipnerf => coarse(&c.field),
        BackboneKind::Nerfacto => {
            serde_json::json!({"backbone": "nerfacto", "field": coarse(&nerfacto_field(&c.field))})
        }
        BackboneKind::Gaussians => serde_json::json!({"backbone": "3dgs", "gs": coarse_gs(&c.backbone.gs)}),
    }
}

/// The configuration the refined field stage reads (its cache key).
pub fn refined_stage_config(c: &crate::RunConfig) -> serde_json::Value {
    match c.backbone.kind {
        BackboneKind::Zipnerf => field_key(&c.field),
        BackboneKind::Nerfacto => {
            serde_json::json!({"backbone": "nerfacto", "field": field_key(&nerfacto_field(&c.field))})
        }
        BackboneKind::Gaussians => serde_json::json!({"backbone": "3dgs", "gs": c.backbone.gs}),
    }
}

/// The field configuration the field stages train with for a field backbone.
pub fn field_of(c: &crate::RunConfig) -> FieldConfig {
    match c.backbone.kind {
        BackboneKind::Nerfacto => nerfacto_field(&c.field),
        _ => c.field.clone(),
    }
}

/// Where a trained backbone lies, as `render` and `view` are given it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Located {
    /// A field checkpoint: the folder holding `field.json`.
    Field(std::path::PathBuf),
    /// 3DGS Gaussians: the PLY file.
    Gaussians(std::path::PathBuf),
}

/// Finds the trained backbone at `path` without loading it: a field checkpoint (a folder with `field.json`,
/// `train --out`'s folder with `checkpoint/field.json`, or the `field.json` file), or 3DGS Gaussians (a `.ply`
/// file, or a folder with the pipeline's `gaussians.ply` or `gs-train`'s `point_cloud.ply`). `None` when it is
/// neither.
pub fn locate(path: &Path) -> Option<Located> {
    if path.is_file() {
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        return match ext.as_deref() {
            Some("ply") => Some(Located::Gaussians(path.to_path_buf())),
            _ if path.file_name().is_some_and(|n| n == "field.json") => {
                Some(Located::Field(path.parent().unwrap_or(Path::new(".")).to_path_buf()))
            }
            _ => None,
        };
    }
    for dir in [path.to_path_buf(), path.join("checkpoint")] {
        if dir.join("field.json").is_file() {
            return Some(Located::Field(dir));
        }
    }
    [GAUSSIANS_PLY, "point_cloud.ply"].iter().map(|n| path.join(n)).find(|p| p.is_file()).map(Located::Gaussians)
}

/// A trained backbone opened from a path a user names: the field or the Gaussians, each with its own renderer.
pub enum Trained {
    /// The ZipNeRF-style field (either field backbone).
    Field(Box<nevstereo_field::TrainedField>),
    /// 3DGS, rendered with `background`.
    Gaussians(GsRenderer),
}

impl Trained {
    /// Opens `path` (see [`locate`]); a 3DGS render's background is `background` (a run's `[backbone.gs]`
    /// background; PLY files do not store it).
    pub fn open(path: &Path, background: [f64; 3]) -> Result<Self> {
        match locate(path) {
            Some(l) => Self::load(&l, background),
            None => anyhow::bail!(
                "{}: neither a field checkpoint (a folder with field.json) nor 3DGS Gaussians (a .ply, or a folder \
                 with {GAUSSIANS_PLY} or point_cloud.ply)",
                path.display()
            ),
        }
    }

    /// Loads what [`locate`] found.
    pub fn load(l: &Located, background: [f64; 3]) -> Result<Self> {
        Ok(match l {
            Located::Field(p) => Trained::Field(Box::new(
                nevstereo_field::TrainedField::load(p).with_context(|| format!("loading the field {}", p.display()))?,
            )),
            Located::Gaussians(p) => {
                let g = nevstereo_gaussians::ply::read(p)
                    .with_context(|| format!("loading the Gaussians {}", p.display()))?;
                Trained::Gaussians(GsRenderer::new(g, background))
            }
        })
    }

    /// The renderer.
    pub fn renderer(&self) -> &dyn ViewRenderer {
        match self {
            Trained::Field(f) => f.as_ref(),
            Trained::Gaussians(g) => g,
        }
    }

    /// The backbone's name for messages: `field` or `3dgs`.
    pub fn kind(&self) -> &'static str {
        match self {
            Trained::Field(_) => "field",
            Trained::Gaussians(_) => "3dgs",
        }
    }
}
