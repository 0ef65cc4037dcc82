//! What a stage's body sees: the run's input, configuration and output folder, the folders of the stages
//! finished so far, and loaders of their products (read from disk on first use, so a skipped stage costs
//! nothing).

use crate::config::RunConfig;
use anyhow::{Context, Result, bail};
use nevstereo_field::TrainedField;
use nevstereo_geom::{DepthMap, Image, Pinhole, Pose};
use nevstereo_io::{Scene, image_io};
use rayon::prelude::*;
use std::cell::OnceCell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The run as the stages see it.
pub struct StageCtx<'a> {
    /// The input data set.
    pub input: &'a Path,
    /// The output folder.
    pub out: &'a Path,
    /// The resolved configuration (a body reads only what its stage's `config` declares).
    pub cfg: &'a RunConfig,
    /// Progress bars.
    pub progress: bool,
    dirs: BTreeMap<&'static str, PathBuf>,
    scene: OnceCell<Scene>,
    refined: OnceCell<Scene>,
}

impl<'a> StageCtx<'a> {
    pub(crate) fn new(input: &'a Path, out: &'a Path, cfg: &'a RunConfig, progress: bool) -> Self {
        Self { input, out, cfg, progress, dirs: BTreeMap::new(), scene: OnceCell::new(), refined: OnceCell::new() }
    }

    pub(crate) fn finished(&mut self, name: &'static str, dir: PathBuf) {
        self.dirs.insert(name, dir);
    }

    /// The folder of a finished stage.
    pub fn dir(&self, name: &str) -> Result<&Path> {
        self.dirs.get(name).map(PathBuf::as_path).with_context(|| format!("stage '{name}' has not run"))
    }

    /// The posed scene the stages work on: the ingested data set when it has poses, else SfM's model.
    pub fn scene(&self) -> Result<&Scene> {
        if let Some(s) = self.scene.get() {
            return Ok(s);
        }
        let ingest = self.dir("ingest")?;
        let ingested = read_scene(ingest)?;
        let s = if ingested.has_poses() { ingested } else { read_scene(self.dir("sfm")?)? };
        if !s.has_poses() {
            bail!("{}: the scene has frames without poses", s.root.display());
        }
        Ok(self.scene.get_or_init(|| s))
    }

    /// The scene with Mv-CG's refined poses.
    pub fn refined_scene(&self) -> Result<&Scene> {
        if let Some(s) = self.refined.get() {
            return Ok(s);
        }
        let mut refined = self.scene()?.clone();
        let dir = self.dir("mvcg")?.join("sparse/0");
        let r = nevstereo_io::colmap::read_text(&dir).with_context(|| format!("reading {}", dir.display()))?;
        for f in refined.frames.iter_mut() {
            let k = r.frame_index(&f.name).with_context(|| format!("Mv-CG output has no pose for {}", f.name))?;
            f.pose = r.frames[k].pose;
        }
        Ok(self.refined.get_or_init(|| refined))
    }

    /// Reads `<stage folder>/<sub>/<stem>.exr` for every frame of the scene.
    pub fn depths(&self, stage: &str, sub: &str) -> Result<Vec<DepthMap>> {
        read_depths(&self.dir(stage)?.join(sub), self.scene()?)
    }

    /// The supervisory depth d^ and its sigma of every frame (the completion stage's products).
    pub fn priors(&self) -> Result<Vec<(DepthMap, Image<f32>)>> {
        let dir = self.dir("completion")?;
        self.scene()?
            .frames
            .iter()
            .map(|f| -> Result<_> {
                let s = f.stem();
                Ok((
                    image_io::read_depth(&dir.join("depth").join(format!("{s}.exr")), None)?,
                    image_io::read_depth(&dir.join("sigma").join(format!("{s}.exr")), None)?,
                ))
            })
            .collect()
    }

    /// The trained backbone of a field stage (`[backbone] kind`) as a renderer.
    pub fn renderer(&self, stage: &str) -> Result<Box<dyn nevstereo_geom::ViewRenderer>> {
        let b = &self.cfg.backbone;
        crate::backbone::load(b.kind, self.dir(stage)?, &b.gs, self.cfg.field.backend)
    }

    /// The trained field of a field stage, rendering on `[field] backend`.
    pub fn field(&self, stage: &str) -> Result<TrainedField> {
        let p = self.dir(stage)?.join("field");
        let f = TrainedField::load(&p).with_context(|| format!("loading the field {}", p.display()))?;
        crate::backbone::on_backend(f, self.cfg.field.backend)
    }
}

fn read_scene(dir: &Path) -> Result<Scene> {
    nevstereo_io::read_scene(dir).with_context(|| format!("reading {}", dir.display()))
}

/// The camera-to-world pose of every frame.
pub fn poses_of(scene: &Scene) -> Vec<Pose> {
    scene.frames.iter().map(|f| f.pose.unwrap_or_default()).collect()
}

/// The pinhole camera of every frame.
pub fn cameras_of(scene: &Scene) -> Vec<Pinhole> {
    (0..scene.frames.len()).map(|i| scene.pinhole(i)).collect()
}

/// Reads `<dir>/<stem>.exr` for every frame, checked against its camera's size.
pub fn read_depths(dir: &Path, scene: &Scene) -> Result<Vec<DepthMap>> {
    scene
        .frames
        .par_iter()
        .enumerate()
        .map(|(i, f)| {
            let c = scene.pinhole(i);
            let p = dir.join(format!("{}.exr", f.stem()));
            image_io::read_depth_sized(&p, None, c.width, c.height).with_context(|| format!("reading {}", p.display()))
        })
        .collect()
}

/// Writes `<dir>/<stem>.exr` and, with `previews`, `<dir>/preview/<stem>.png`.
pub fn write_depth_set(dir: &Path, stem: &str, d: &DepthMap, previews: bool) -> Result<()> {
    image_io::write_depth_exr(&dir.join(format!("{stem}.exr")), d)?;
    if previews {
        image_io::write_preview(&dir.join("preview").join(format!("{stem}.png")), d, None, None)?;
    }
    Ok(())
}

/// Writes a value as pretty JSON, atomically.
pub fn write_json(path: &Path, v: &impl serde::Serialize) -> Result<()> {
    nevstereo_io::write_atomic(path, &serde_json::to_vec_pretty(v)?)?;
    Ok(())
}
