//! Training data: the views of a data set read through `nevstereo-io` (the held-out split as every command
//! makes it), pinhole cameras only.

use crate::project::View;
use crate::{GsError, Result};
use nevstereo_io::{Scene, SparsePoints};
use std::path::Path;

/// One view with its image (RGB, linear in [0, 1], row-major).
#[derive(Clone, Debug)]
pub struct ImageView {
    pub name: String,
    pub view: View,
    pub rgb: Vec<[f64; 3]>,
}

/// Training and held-out views and the SfM points, if any.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub train: Vec<ImageView>,
    pub val: Vec<ImageView>,
    pub points: Option<SparsePoints>,
}

fn load_view(scene: &Scene, i: usize) -> Result<ImageView> {
    let f = &scene.frames[i];
    let cam = scene.camera(f);
    if !cam.is_pinhole() {
        return Err(GsError::File {
            path: f.image.clone(),
            msg: format!("camera model {} is not a pinhole camera (undistort the data set first)", cam.model.name()),
        });
    }
    let pose = f.pose.ok_or_else(|| GsError::File { path: f.image.clone(), msg: "frame has no pose".into() })?;
    let img = nevstereo_io::detect::load_rgb(scene, i)?;
    let rgb = img.data.chunks_exact(3).map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]).collect();
    Ok(ImageView { name: f.name.clone(), view: View { cam: scene.pinhole(i), pose }, rgb })
}

/// The views of an already read `scene` (its split as it is).
pub fn from_scene(scene: &Scene) -> Result<Dataset> {
    let train = scene.train_indices().into_iter().map(|i| load_view(scene, i)).collect::<Result<Vec<_>>>()?;
    let val = scene.val_indices().into_iter().map(|i| load_view(scene, i)).collect::<Result<Vec<_>>>()?;
    if train.is_empty() {
        return Err(GsError::File { path: scene.root.clone(), msg: "no training views".into() });
    }
    Ok(Dataset { train, val, points: scene.points.clone().filter(|p| !p.points.is_empty()) })
}

/// Reads the data set at `path`; `holdout` as everywhere (the data set's own split first, else every
/// `holdout`-th frame held out).
pub fn load(path: &Path, holdout: usize) -> Result<Dataset> {
    let scene = nevstereo_io::detect::read_scene(path)?.with_split_or_every(holdout);
    if scene.frames.is_empty() {
        return Err(GsError::File { path: path.to_path_buf(), msg: "the data set has no frames".into() });
    }
    let train = scene.train_indices().into_iter().map(|i| load_view(&scene, i)).collect::<Result<Vec<_>>>()?;
    let val = scene.val_indices().into_iter().map(|i| load_view(&scene, i)).collect::<Result<Vec<_>>>()?;
    if train.is_empty() {
        return Err(GsError::File { path: path.to_path_buf(), msg: "no training views".into() });
    }
    Ok(Dataset { train, val, points: scene.points.clone().filter(|p| !p.points.is_empty()) })
}
