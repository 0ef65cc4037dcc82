//! What the report reads from a run folder: the stage folders, the input and refined poses, the ground truth.

use anyhow::{Context, Result};
use nevstereo_io::Scene;
use std::path::{Path, PathBuf};

/// A run folder as the report sees it; every product is optional (a run stopped by `--until` has fewer).
pub(crate) struct RunFolder {
    pub out: PathBuf,
    /// The views as the run used them (the SfM result where SfM ran, else the ingested data set).
    pub scene: Option<Scene>,
    /// The poses Mv-CG refined (`05_mvcg/sparse/0`), in the frame of `scene`.
    pub refined: Option<Scene>,
    /// The ground truth the run was evaluated against.
    pub gt: Option<Scene>,
}

impl RunFolder {
    /// Reads the scenes of the run folder `out` (and of `gt`, when given).
    pub fn open(out: &Path, gt: Option<&str>) -> Result<RunFolder> {
        let mut rf = RunFolder { out: out.to_path_buf(), scene: None, refined: None, gt: None };
        if let Some(ingest) = rf.stage("ingest") {
            rf.scene = Some(match rf.stage("sfm") {
                Some(d) if d.join("sparse/0").is_dir() => {
                    nevstereo_io::read_scene(&d).with_context(|| format!("reading the SfM result {}", d.display()))?
                }
                _ => nevstereo_io::read_scene(&ingest)
                    .with_context(|| format!("reading the ingested data set {}", ingest.display()))?,
            });
        }
        if let Some(d) = rf.stage("mvcg")
            && d.join("sparse/0").is_dir()
        {
            let p = d.join("sparse/0");
            rf.refined = Some(
                nevstereo_io::colmap::read_text(&p)
                    .with_context(|| format!("reading the refined poses {}", p.display()))?,
            );
        }
        if let Some(g) = gt {
            rf.gt =
                Some(nevstereo_io::read_scene(Path::new(g)).with_context(|| format!("reading the GT data set {g}"))?);
        }
        Ok(rf)
    }

    /// A finished stage's folder (`NN_name`).
    pub fn stage(&self, name: &str) -> Option<PathBuf> {
        let i = crate::stages::stage_index(name)?;
        let d = self.out.join(format!("{i:02}_{name}"));
        d.is_dir().then_some(d)
    }

    /// A file of a finished stage, when it exists.
    pub fn stage_file(&self, name: &str, rel: &str) -> Option<PathBuf> {
        self.stage(name).map(|d| d.join(rel)).filter(|p| p.is_file())
    }

    /// A top-level product, else the same file in a stage folder.
    pub fn product(&self, rel: &str, stage: &str) -> Option<PathBuf> {
        let top = self.out.join(rel);
        if top.is_file() { Some(top) } else { self.stage_file(stage, rel) }
    }

    /// The index of the GT frame of the same name.
    pub fn gt_index(&self, name: &str) -> Option<usize> {
        self.gt.as_ref()?.frame_index(name)
    }
}
