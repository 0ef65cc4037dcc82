//! The one scene model: cameras, frames, sparse points, GT mesh, split.

use nalgebra::Vector3;
use nevstereo_geom::{Camera, Pinhole, Pose};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Index into [`Scene::cameras`].
pub type CameraId = usize;

/// A ground-truth depth image: the file and the factor that turns its stored values into metres
/// (0.001 for 16-bit PNG in mm, 1/5000 for TUM, 1.0 for EXR/PFM/NPY in metres).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DepthRef {
    pub path: PathBuf,
    pub scale: f64,
}

/// One view.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Unique name, normally the image file name (`img_0001.png`); its stem names depth maps.
    pub name: String,
    /// Absolute (or data-set-relative) path of the image.
    pub image: PathBuf,
    pub camera: CameraId,
    /// Camera-to-world, OpenCV axes. `None` when the data set has no poses (SfM needed).
    pub pose: Option<Pose>,
    pub depth_gt: Option<DepthRef>,
}

impl Frame {
    /// The stem of the frame name, used to name per-view outputs (depth maps, previews).
    pub fn stem(&self) -> String {
        std::path::Path::new(&self.name)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| self.name.clone())
    }
}

/// One sparse 3D point with its track (frame index, 2D observation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SparsePoint {
    pub xyz: Vector3<f64>,
    pub rgb: [u8; 3],
    pub error: f64,
    /// (index into `Scene::frames`, pixel position with centres at +0.5)
    pub track: Vec<(usize, [f64; 2])>,
}

/// Sparse points, e.g. from SfM.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SparsePoints {
    pub points: Vec<SparsePoint>,
}

/// Train / validation split by frame name.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Split {
    pub train: Vec<String>,
    pub val: Vec<String>,
}

impl Split {
    /// The hold-out rule of every command: every `holdout`-th name (the first, then every `holdout`-th after
    /// it) to validation, the rest to training; `holdout` 0 holds out nothing.
    pub fn every(names: &[String], holdout: usize) -> Split {
        let mut s = Split::default();
        for (i, n) in names.iter().enumerate() {
            if holdout > 0 && i % holdout == 0 {
                s.val.push(n.clone());
            } else {
                s.train.push(n.clone());
            }
        }
        s
    }
}

/// A data set in nevstereo's conventions.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Detected source format (`colmap-text`, `transforms`, `blender`, `synth`, ...).
    pub format: String,
    /// The folder the scene was read from.
    pub root: PathBuf,
    pub cameras: Vec<Camera>,
    pub frames: Vec<Frame>,
    pub points: Option<SparsePoints>,
    pub gt_mesh: Option<PathBuf>,
    pub split: Option<Split>,
}

impl Scene {
    pub fn camera(&self, f: &Frame) -> &Camera {
        &self.cameras[f.camera]
    }
    /// The pinhole intrinsics of a frame (distortion dropped; undistort first when it matters).
    pub fn pinhole(&self, i: usize) -> Pinhole {
        self.cameras[self.frames[i].camera].pinhole()
    }
    pub fn has_poses(&self) -> bool {
        !self.frames.is_empty() && self.frames.iter().all(|f| f.pose.is_some())
    }
    pub fn has_depth(&self) -> bool {
        !self.frames.is_empty() && self.frames.iter().all(|f| f.depth_gt.is_some())
    }
    pub fn frame_index(&self, name: &str) -> Option<usize> {
        self.frames.iter().position(|f| f.name == name)
    }
    /// The split of the scene's frames by [`Split::every`].
    pub fn split_every(&self, holdout: usize) -> Split {
        Split::every(&self.frames.iter().map(|f| f.name.clone()).collect::<Vec<_>>(), holdout)
    }
    /// The scene with a split: its own when it has one, else [`Scene::split_every`] with `holdout`.
    pub fn with_split_or_every(mut self, holdout: usize) -> Scene {
        if self.split.is_none() {
            self.split = Some(self.split_every(holdout));
        }
        self
    }
    /// Indices of the training frames (all frames without a split).
    pub fn train_indices(&self) -> Vec<usize> {
        match &self.split {
            Some(s) if !s.train.is_empty() => {
                (0..self.frames.len()).filter(|&i| s.train.contains(&self.frames[i].name)).collect()
            }
            _ => (0..self.frames.len()).collect(),
        }
    }
    /// Indices of the validation frames (none without a split).
    pub fn val_indices(&self) -> Vec<usize> {
        match &self.split {
            Some(s) => (0..self.frames.len()).filter(|&i| s.val.contains(&self.frames[i].name)).collect(),
            None => vec![],
        }
    }
}
