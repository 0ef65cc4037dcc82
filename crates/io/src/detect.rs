//! [`read_scene`]: detects the layout of a data set and reads it into a [`Scene`].
//!
//! Detection order for a folder: synth (`sparse/0` + `split.json` or `gt_mesh.ply`), a COLMAP model (in the folder,
//! `sparse/0` or `sparse`), `transforms.json`, Blender (`transforms_train.json`), ScanNet++ (`dslr/`), MobileBrick
//! (`image/ intrinsic/ pose/`), TUM (`rgb.txt`), HOPE-Video (`NNNN_rgb.jpg` + `NNNN.json`), Redwood / Tanks and
//! Temples (a trajectory `.log` with a colour folder, here or one level down), Bundler (`bundle.out` here or one
//! level down), a COLMAP model in a subfolder, else a plain folder of images (`images/` or the folder itself).
//! A file is read by its name: `*.json` as transforms, `bundle.out`, `*.log`, or a COLMAP model file's folder.
//!
//! COLMAP and transforms scenes get `depth_gt` from a `depth/` folder beside the images (by frame stem).

use crate::{IoError, Result, Scene, colmap, formats, transforms};
use std::path::{Path, PathBuf};

/// A scene and the files it names that do not exist (frames skipped by the transforms reader, images or depth
/// maps of kept frames).
#[derive(Clone, Debug)]
pub struct SceneReport {
    /// The scene read.
    pub scene: Scene,
    /// Files named by the data set but not found.
    pub missing: Vec<PathBuf>,
}

/// Reads the data set at `path` (a folder or a file), detecting its format; see the module docs.
pub fn read_scene(path: &Path) -> Result<Scene> {
    read_scene_report(path).map(|r| r.scene)
}

fn colmap_dir(dir: &Path) -> Option<PathBuf> {
    [dir.to_path_buf(), dir.join("sparse").join("0"), dir.join("sparse")]
        .into_iter()
        .find(|d| colmap::is_text_model(d) || colmap::is_binary_model(d))
}

fn colmap_subdir(dir: &Path) -> Option<PathBuf> {
    let mut subs: Vec<PathBuf> =
        std::fs::read_dir(dir).ok()?.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_dir()).collect();
    subs.sort();
    subs.iter().find_map(|s| colmap_dir(s))
}

/// Attaches GT depth from `depth/` beside the images or the scene root.
fn attach_depth_dirs(scene: &mut Scene) {
    let mut dirs = vec![scene.root.join("depth")];
    if let Some(p) = scene.frames.first().and_then(|f| f.image.parent()).and_then(|d| d.parent()) {
        dirs.push(p.join("depth"));
    }
    if let Some(d) = dirs.into_iter().find(|d| d.is_dir()) {
        let n = formats::attach_depth(scene, &d, 1e-3);
        tracing::info!("{}: GT depth for {n} of {} frames", d.display(), scene.frames.len());
    }
}

fn read_any(path: &Path) -> Result<(Scene, Vec<PathBuf>)> {
    if !path.exists() {
        return Err(IoError::io(path, std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder")));
    }
    if path.is_file() {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let parent = path.parent().unwrap_or(Path::new("."));
        if name.ends_with(".json") {
            let (mut s, m) = transforms::read_report(path)?;
            attach_depth_dirs(&mut s);
            return Ok((s, m));
        }
        if name == "bundle.out" {
            let img_dir =
                if formats::list_images(parent)?.is_empty() { parent.parent().unwrap_or(parent) } else { parent };
            return Ok((formats::read_bundler(path, img_dir)?, vec![]));
        }
        if name.ends_with(".log") {
            return Ok((formats::read_redwood(parent, path, parent)?, vec![]));
        }
        if colmap::is_text_model(parent) || colmap::is_binary_model(parent) {
            return read_any(parent);
        }
        return Err(IoError::UnknownFormat { path: path.to_path_buf(), msg: "not a data-set file".into() });
    }
    let dir = path;
    if formats::is_synth(dir) {
        return Ok((formats::read_synth(dir)?, vec![]));
    }
    if let Some(m) = colmap_dir(dir) {
        let mut s = colmap::read(&m)?;
        attach_depth_dirs(&mut s);
        return Ok((s, vec![]));
    }
    if dir.join("transforms.json").is_file() {
        let (mut s, m) = transforms::read_report(&dir.join("transforms.json"))?;
        attach_depth_dirs(&mut s);
        return Ok((s, m));
    }
    if transforms::is_blender(dir) {
        return transforms::read_blender(dir);
    }
    if let Some(d) = formats::find_scannetpp(dir) {
        return formats::read_scannetpp(&d);
    }
    if formats::is_mobilebrick(dir) {
        return Ok((formats::read_mobilebrick(dir)?, vec![]));
    }
    if dir.join("rgb.txt").is_file() {
        return Ok((formats::read_tum(dir)?, vec![]));
    }
    if formats::is_hope(dir) {
        return Ok((formats::read_hope(dir)?, vec![]));
    }
    if let Some((d, log)) = formats::find_redwood(dir) {
        return Ok((formats::read_redwood(&d, &log, dir)?, vec![]));
    }
    if let Some(b) = formats::find_bundle(dir) {
        let img_dir = if formats::list_images(dir)?.is_empty() { b.parent().unwrap_or(dir) } else { dir };
        return Ok((formats::read_bundler(&b, img_dir)?, vec![]));
    }
    if let Some(m) = colmap_subdir(dir) {
        let mut s = colmap::read(&m)?;
        attach_depth_dirs(&mut s);
        return Ok((s, vec![]));
    }
    let mut s = if dir.join("images").is_dir() && !formats::list_images(&dir.join("images"))?.is_empty() {
        formats::read_image_folder(&dir.join("images"))?
    } else {
        formats::read_image_folder(dir)?
    };
    s.root = dir.to_path_buf();
    // a photo folder may carry a held-out split (the pipeline's ingest writes one)
    s.split = formats::read_split(dir)?;
    attach_depth_dirs(&mut s);
    Ok((s, vec![]))
}

/// [`read_scene`], also listing the files the data set names but that do not exist (one warning lists them).
pub fn read_scene_report(path: &Path) -> Result<SceneReport> {
    let (scene, mut missing) = read_any(path)?;
    let skipped = missing.len();
    for f in &scene.frames {
        if !f.image.is_file() {
            missing.push(f.image.clone());
        }
        if let Some(d) = &f.depth_gt
            && !d.path.is_file()
        {
            missing.push(d.path.clone());
        }
    }
    if let Some(m) = &scene.gt_mesh
        && !m.is_file()
    {
        missing.push(m.clone());
    }
    if missing.len() > skipped {
        let list: Vec<String> = missing[skipped..].iter().map(|p| p.display().to_string()).collect();
        tracing::warn!("{}: {} files not found: {}", path.display(), list.len(), list.join(", "));
    }
    Ok(SceneReport { scene, missing })
}

/// Reads the image of frame `i` as RGB in [0, 1] and checks its size against the frame's camera. An image with
/// transparency (Blender synthetic RGBA) is composited on white.
pub fn load_rgb(scene: &Scene, i: usize) -> Result<nevstereo_geom::Image<f32>> {
    let f = &scene.frames[i];
    let c = scene.camera(f);
    let rgba = crate::image_io::read_rgba(&f.image)?;
    if (rgba.width, rgba.height) != (c.width, c.height) {
        return Err(IoError::Size {
            path: f.image.clone(),
            got_w: rgba.width,
            got_h: rgba.height,
            want_w: c.width,
            want_h: c.height,
        });
    }
    let data = rgba
        .data
        .chunks_exact(4)
        .flat_map(|p| {
            let a = p[3];
            [p[0] * a + (1.0 - a), p[1] * a + (1.0 - a), p[2] * a + (1.0 - a)]
        })
        .collect();
    Ok(nevstereo_geom::Image { width: rgba.width, height: rgba.height, channels: 3, data })
}

/// Reads the GT depth of frame `i` in metres (`None` when the frame has none) and checks its size against the
/// frame's camera.
pub fn load_depth_gt(scene: &Scene, i: usize) -> Result<Option<nevstereo_geom::DepthMap>> {
    let f = &scene.frames[i];
    let Some(d) = &f.depth_gt else { return Ok(None) };
    let c = scene.camera(f);
    crate::image_io::read_depth_sized(&d.path, Some(d.scale), c.width, c.height).map(Some)
}
