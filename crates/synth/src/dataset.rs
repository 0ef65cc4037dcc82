//! A complete synthetic data set on disk: images, exact GT depth, GT poses (COLMAP text model and
//! `transforms.json`), sparse points with tracks, the GT mesh, the train / val split and, on request, a
//! `noisy/` copy with perturbed poses.
//!
//! Layout of `out/`:
//! ```text
//! images/NNNN.png           RGB, 8-bit
//! depth/NNNN.png, .exr      GT depth along the optical axis: 16-bit mm (0 = invalid) and float metres
//! sparse/0/*.txt            COLMAP text model of the GT poses with the sparse points and their tracks
//! transforms.json           GT poses (nerfstudio / instant-ngp)
//! gt_mesh.ply               the exact GT mesh (every traced triangle), binary PLY
//! gt_mesh_content.ply       the GT mesh without the enclosing floor / walls / ceiling
//! split.json                {"train": [names], "val": [names]}
//! synth.json                the generator settings and scene facts (extent, bounds)
//! noisy/                    with pose noise: images/, sparse/0/, transforms.json, split.json (perturbed poses, no GT)
//! ```

use crate::{SceneKind, SynthConfig, SynthScene, Trajectory};
use nalgebra::Vector3;
use nevstereo_geom::{Camera, Pose, ViewRenderer};
use nevstereo_io::{DepthRef, Frame, Scene, Split, image_io, ply, write_atomic};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Errors of the data-set writer.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// Bad settings.
    #[error("invalid data-set settings: {0}")]
    Invalid(String),
    /// Writing a file failed.
    #[error(transparent)]
    Io(#[from] nevstereo_io::IoError),
    /// Rendering failed.
    #[error("rendering view {view}: {msg}")]
    Render {
        /// Index of the view.
        view: usize,
        /// The renderer's message.
        msg: String,
    },
}

/// Settings of a generated data set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DatasetConfig {
    /// Which scene.
    pub scene: SceneKind,
    /// Number of views.
    pub views: usize,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Camera trajectory.
    pub trajectory: Trajectory,
    /// Seed of the layout, textures, trajectory jitter, sparse points and pose noise.
    pub seed: u64,
    /// Every `holdout`-th view (index 0, K, 2K, ...) goes to the validation split; 0 = no validation views.
    pub holdout: usize,
    /// Number of sparse GT points to draw (points seen by fewer than two views are dropped).
    pub points: usize,
    /// Rotation noise of the `noisy/` copy: RMS rotation angle in degrees (0 = none).
    pub pose_noise_deg: f64,
    /// Translation noise of the `noisy/` copy: RMS displacement as a fraction of the RMS distance of the camera
    /// centres from their centroid (0 = none).
    pub pose_noise_rel: f64,
    /// Rendering settings.
    pub render: SynthConfig,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            scene: SceneKind::Room,
            views: 60,
            width: 320,
            height: 240,
            trajectory: Trajectory::Orbit,
            seed: 0,
            holdout: 8,
            points: 4000,
            pose_noise_deg: 0.0,
            pose_noise_rel: 0.0,
            render: SynthConfig::default(),
        }
    }
}

/// What was written.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DatasetSummary {
    /// The output folder.
    pub out: PathBuf,
    /// Number of views.
    pub views: usize,
    /// Number of training and validation views.
    pub train: usize,
    /// Validation views.
    pub val: usize,
    /// Sparse points written.
    pub points: usize,
    /// Triangles of the GT mesh.
    pub triangles: usize,
    /// Scene size (diagonal of the bounds), metres.
    pub extent: f64,
    /// Whether a `noisy/` copy was written.
    pub noisy: bool,
    /// Seconds spent rendering and writing the views.
    pub render_s: f64,
    /// Seconds in total.
    pub total_s: f64,
}

/// The image name of view `i`.
pub fn view_name(i: usize) -> String {
    format!("{i:04}.png")
}

/// Perturbs camera-to-world poses: a rotation about a random axis with RMS angle `deg` degrees (applied in
/// the camera frame) and a translation with RMS norm `rel` times the RMS distance of the centres from their
/// centroid. Deterministic for `seed`.
pub fn perturb_poses(poses: &[Pose], deg: f64, rel: f64, seed: u64) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6e01_5e00);
    let n = poses.len().max(1) as f64;
    let c = poses.iter().fold(Vector3::zeros(), |a, p| a + p.t) / n;
    let spread = (poses.iter().map(|p| (p.t - c).norm_squared()).sum::<f64>() / n).sqrt();
    let per_axis = |rms: f64| Normal::new(0.0, (rms / 3f64.sqrt()).max(0.0)).ok();
    let (nr, nt) = (per_axis(deg.to_radians()), per_axis(rel * spread));
    poses
        .iter()
        .map(|p| {
            let mut draw = |d: &Option<Normal<f64>>| match d {
                Some(d) => Vector3::new(d.sample(&mut rng), d.sample(&mut rng), d.sample(&mut rng)),
                None => Vector3::zeros(),
            };
            let w = draw(&nr);
            let dt = draw(&nt);
            Pose::new(p.r * nevstereo_geom::so3::exp(&w), p.t + dt)
        })
        .collect()
}

fn scene_model(
    root: &Path,
    cam: &nevstereo_geom::Pinhole,
    names: &[String],
    poses: &[Pose],
    depth: bool,
    points: &nevstereo_io::SparsePoints,
    split: &Split,
) -> Scene {
    let frames = names
        .iter()
        .zip(poses)
        .map(|(n, p)| {
            let stem = n.trim_end_matches(".png");
            Frame {
                name: n.clone(),
                image: root.join("images").join(n),
                camera: 0,
                pose: Some(*p),
                depth_gt: depth.then(|| DepthRef { path: root.join("depth").join(format!("{stem}.exr")), scale: 1.0 }),
            }
        })
        .collect();
    Scene {
        format: "synth".into(),
        root: root.to_path_buf(),
        cameras: vec![Camera::from_pinhole(cam)],
        frames,
        points: Some(points.clone()),
        gt_mesh: depth.then(|| root.join("gt_mesh.ply")),
        split: Some(split.clone()),
    }
}

fn write_json(path: &Path, v: &impl Serialize) -> Result<(), DatasetError> {
    let text = serde_json::to_string_pretty(v).map_err(|e| DatasetError::Invalid(e.to_string()))?;
    Ok(write_atomic(path, text.as_bytes())?)
}

/// Renders and writes the data set into `out` (see the module docs). `progress` is called after each view
/// with the number of views done (views are rendered in parallel, so calls may come from any thread).
pub fn write_dataset(
    cfg: &DatasetConfig,
    out: &Path,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<DatasetSummary, DatasetError> {
    let t0 = std::time::Instant::now();
    if cfg.views < 2 {
        return Err(DatasetError::Invalid(format!("need at least 2 views, got {}", cfg.views)));
    }
    if cfg.width < 8 || cfg.height < 8 {
        return Err(DatasetError::Invalid(format!("image size {}x{} is too small (min 8x8)", cfg.width, cfg.height)));
    }
    if !(cfg.pose_noise_deg >= 0.0 && cfg.pose_noise_rel >= 0.0) {
        return Err(DatasetError::Invalid("pose noise must be >= 0".into()));
    }
    let scene = SynthScene::with_config(cfg.scene, cfg.seed, cfg.render.clone());
    let cam = SynthScene::default_camera(cfg.width, cfg.height);
    let poses = scene.trajectory(cfg.trajectory, cfg.views, cfg.seed);
    let names: Vec<String> = (0..cfg.views).map(view_name).collect();
    // views in parallel (each render is parallel too): file encoding overlaps with rendering
    let t = std::time::Instant::now();
    let done = std::sync::atomic::AtomicUsize::new(0);
    poses.par_iter().zip(names.par_iter()).enumerate().try_for_each(
        |(i, (pose, name))| -> Result<(), DatasetError> {
            let v = scene.render(&cam, pose).map_err(|msg| DatasetError::Render { view: i, msg })?;
            let stem = name.trim_end_matches(".png");
            image_io::write_rgb_png(&out.join("images").join(name), &v.rgb)?;
            image_io::write_depth_png16(&out.join("depth").join(format!("{stem}.png")), &v.depth)?;
            image_io::write_depth_exr(&out.join("depth").join(format!("{stem}.exr")), &v.depth)?;
            progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
            Ok(())
        },
    )?;
    let render_s = t.elapsed().as_secs_f64();
    let points = scene.sparse_points(&poses, &cam, cfg.points);
    let sp = Split::every(&names, cfg.holdout);
    let gt = scene_model(out, &cam, &names, &poses, true, &points, &sp);
    nevstereo_io::colmap::write_text(&gt, &out.join("sparse").join("0"))?;
    nevstereo_io::transforms::write(&gt, &out.join("transforms.json"))?;
    let mesh = scene.mesh();
    ply::write_mesh(&out.join("gt_mesh.ply"), &mesh, true)?;
    ply::write_mesh(&out.join("gt_mesh_content.ply"), &scene.content_mesh(), true)?;
    write_json(&out.join("split.json"), &sp)?;
    let noisy = cfg.pose_noise_deg > 0.0 || cfg.pose_noise_rel > 0.0;
    if noisy {
        let nd = out.join("noisy");
        let np = perturb_poses(&poses, cfg.pose_noise_deg, cfg.pose_noise_rel, cfg.seed);
        for name in &names {
            let src = out.join("images").join(name);
            let bytes = std::fs::read(&src).map_err(|e| nevstereo_io::IoError::io(&src, e))?;
            write_atomic(&nd.join("images").join(name), &bytes)?;
        }
        let ns = scene_model(&nd, &cam, &names, &np, false, &points, &sp);
        nevstereo_io::colmap::write_text(&ns, &nd.join("sparse").join("0"))?;
        nevstereo_io::transforms::write(&ns, &nd.join("transforms.json"))?;
        write_json(&nd.join("split.json"), &sp)?;
    }
    let (lo, hi) = scene.bounds();
    let (clo, chi) = scene.content_bounds();
    let summary = DatasetSummary {
        out: out.to_path_buf(),
        views: cfg.views,
        train: sp.train.len(),
        val: sp.val.len(),
        points: points.points.len(),
        triangles: mesh.faces.len(),
        extent: scene.extent(),
        noisy,
        render_s,
        total_s: t0.elapsed().as_secs_f64(),
    };
    write_json(
        &out.join("synth.json"),
        &serde_json::json!({
            "config": cfg,
            "camera": cam,
            "extent": scene.extent(),
            "bounds": [[lo.x, lo.y, lo.z], [hi.x, hi.y, hi.z]],
            "content_bounds": [[clo.x, clo.y, clo.z], [chi.x, chi.y, chi.z]],
            "target": [scene.target().x, scene.target().y, scene.target().z],
            "triangles": mesh.faces.len(),
            "points": points.points.len(),
        }),
    )?;
    Ok(summary)
}
