//! `nevstereo bench fusion`: TSDF integration and mesh extraction against Open3D's VoxelBlockGrid on synthetic
//! room frames (same files, same run), dense marching cubes against scikit-image, and the memory of a
//! 640x480 room at 1 cm voxels.

use crate::peers;
use anyhow::{Context, Result};
use nevstereo_fusion::{DepthFrame, MeshConfig, TsdfConfig, TsdfVolume, extract_mesh, marching_cubes_dense};
use nevstereo_geom::{DepthMap, Image, Pinhole, Pose};
use nevstereo_io::image_io;
use nevstereo_synth::{SceneKind, SynthConfig, SynthScene, Trajectory};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options of `bench fusion` (the CLI's `Options` documents each).
#[derive(Clone, Debug)]
pub struct Options {
    /// Print one JSON object on the last line.
    pub json: bool,
    /// Number of room frames.
    pub frames: usize,
    /// Frame width.
    pub width: u32,
    /// Frame height.
    pub height: u32,
    /// Room size the voxel is derived from (voxel = room / 256 m).
    pub room: f64,
    /// Timing repeats (best of).
    pub repeats: usize,
    /// Dense marching-cubes grid size.
    pub grid: usize,
    /// Only the dense marching-cubes comparison.
    pub mc_only: bool,
    /// Skip the 640x480 / 1 cm memory measurement.
    pub skip_memory: bool,
    /// The peers' Python with Open3D and scikit-image (`None`: `$NEVSTEREO_PYTHON`, else `python3`).
    pub python: Option<PathBuf>,
    /// Folder for the frames and meshes (default: a temporary folder, removed afterwards).
    pub work: Option<PathBuf>,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            json: false,
            frames: 100,
            width: 320,
            height: 240,
            room: 4.0,
            repeats: 3,
            grid: 256,
            mc_only: false,
            skip_memory: false,
            python: None,
            work: None,
        }
    }
}

/// The synthetic room (`nevstereo_synth`, exact depth) and its trajectory.
struct Room {
    scene: SynthScene,
    poses: Vec<Pose>,
}

impl Room {
    fn new(frames: usize) -> Self {
        // One sample per pixel and one shadow ray: the colour only feeds the fused vertex colours.
        let cfg = SynthConfig { supersampling: 1, shadow_rays: 1, ..Default::default() };
        let scene = SynthScene::with_config(SceneKind::Room, 0, cfg);
        let poses = scene.trajectory(Trajectory::Orbit, frames, 0);
        Self { scene, poses }
    }
    fn render(&self, cam: &Pinhole, pose: &Pose) -> (DepthMap, Image<f32>) {
        let v = self.scene.render_view(cam, pose);
        (v.depth, v.rgb)
    }
}

struct Frame {
    depth: DepthMap,
    color: Image<f32>,
    pose: Pose,
}

/// Writes the frames in the layout of `shared/peers/tsdf_open3d.py` (depth as float .npy in metres).
fn write_frames(dir: &Path, cam: &Pinhole, frames: &[Frame]) -> Result<()> {
    let mut list = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        let dn = format!("depth_{i:03}.npy");
        let cn = format!("color_{i:03}.png");
        image_io::write_npy(&dir.join(&dn), &f.depth)?;
        image_io::write_rgb_png(&dir.join(&cn), &f.color)?;
        let m = f.pose.to_matrix();
        let rows: Vec<Vec<f64>> = (0..4).map(|r| (0..4).map(|c| m[(r, c)]).collect()).collect();
        list.push(json!({"depth": dn, "color": cn, "c2w": rows}));
    }
    let meta = json!({
        "width": cam.width, "height": cam.height,
        "K": [[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]],
        "frames": list, "depth_scale": 1000.0,
    });
    nevstereo_io::write_atomic(&dir.join("frames.json"), serde_json::to_string_pretty(&meta)?.as_bytes())?;
    Ok(())
}

/// Reads the frames back (as the peer does; not timed).
fn read_frames(dir: &Path, n: usize) -> Result<Vec<(DepthMap, Image<f32>)>> {
    (0..n)
        .map(|i| {
            let d = image_io::read_npy(&dir.join(format!("depth_{i:03}.npy")))?;
            let c = image_io::read_rgb(&dir.join(format!("color_{i:03}.png")))?;
            Ok((d, c))
        })
        .collect()
}

/// Mesh metrics against the room's GT mesh (accuracy = mean distance of predicted surface samples to GT
/// samples, F1 at one voxel); the GT is restricted to the surface the frames see, for completeness and F1.
fn metrics(pred: &nevstereo_io::Mesh, gt: &[[f64; 3]], voxel: f64) -> Result<serde_json::Value> {
    let p = nevstereo_eval::mesh::sample_surface(pred, 1_000_000, 1)?;
    let m = nevstereo_eval::mesh::point_metrics(&p, gt, &[voxel, 0.5 * voxel])?;
    let k = nevstereo_eval::mesh::threshold_key(voxel);
    Ok(json!({
        "accuracy_m": m.accuracy, "completeness_m": m.completeness,
        "f1_1voxel": m.f1.get(&k), "precision_1voxel": m.precision.get(&k), "recall_1voxel": m.recall.get(&k),
    }))
}

/// Mean and median distance of 200k samples of a mesh to the exact GT surface, along the viewing rays of every
/// 10th frame (the smallest over the views that see the sample): an upper bound of the point-to-surface
/// distance without the sampling floor of sample-to-sample metrics.
fn ray_accuracy(room: &Room, pred: &nevstereo_io::Mesh, cam: &Pinhole) -> Result<(f64, f64)> {
    use rayon::prelude::*;
    let p = nevstereo_eval::mesh::sample_surface(pred, 200_000, 3)?;
    let views: Vec<(Pose, Pose)> = room.poses.iter().step_by(10).map(|p| (*p, p.inverse())).collect();
    let mut d: Vec<f64> = p
        .par_iter()
        .filter_map(|q| {
            let x = nevstereo_geom::Vector3::new(q[0], q[1], q[2]);
            views
                .iter()
                .filter_map(|(pose, inv)| {
                    let c = inv.transform_point(&x);
                    let px = cam.project(&c)?;
                    if !cam.in_image(&px) {
                        return None;
                    }
                    Some((room.scene.depth_at(cam, pose, px.x, px.y)? - c.z).abs())
                })
                .reduce(f64::min)
        })
        .collect();
    if d.is_empty() {
        return Ok((f64::NAN, f64::NAN));
    }
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    d.sort_by(|a, b| a.total_cmp(b));
    Ok((mean, d[d.len() / 2]))
}

/// GT surface samples seen by at least one frame (within 1 voxel of its depth map).
fn visible_gt(room: &Room, cam: &Pinhole, frames: &[Frame], voxel: f64) -> Result<Vec<[f64; 3]>> {
    let mesh = room.scene.mesh();
    let s = nevstereo_eval::mesh::sample_surface(&mesh, 2_000_000, 7)?;
    use rayon::prelude::*;
    Ok(s.into_par_iter()
        .filter(|p| {
            let x = nevstereo_geom::Vector3::new(p[0], p[1], p[2]);
            frames.iter().any(|f| {
                let c = f.pose.inverse().transform_point(&x);
                match cam.project(&c) {
                    Some(px) if cam.in_image(&px) => {
                        let d = f.depth.get(px.x as u32, px.y as u32, 0) as f64;
                        d > 0.0 && (d - c.z).abs() < voxel
                    }
                    _ => false,
                }
            })
        })
        .collect())
}

fn best(ts: &[f64]) -> f64 {
    ts.iter().cloned().fold(f64::INFINITY, f64::min)
}

/// Runs the benchmark.
pub fn run(a: &Options) -> Result<()> {
    let (work, remove) = match &a.work {
        Some(w) => (w.clone(), false),
        None => (std::env::temp_dir().join(format!("nevstereo-bench-fusion-{}", std::process::id())), true),
    };
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    let res = run_in(a, &work);
    if remove {
        let _ = std::fs::remove_dir_all(&work);
    }
    res
}

fn run_in(a: &Options, work: &Path) -> Result<()> {
    let python = peers::python(a.python.as_deref());
    let peer_dir = peers::scripts_dir(None);
    if a.mc_only {
        let mc = bench_mc(a, work, &python, &peer_dir)?;
        println!("{mc}");
        return Ok(());
    }
    let room = Room::new(a.frames);
    let cam = SynthScene::default_camera(a.width, a.height);
    let voxel = a.room / 256.0;
    let trunc = 4.0 * voxel;
    let max_depth = 6.0;

    // 1. Frames.
    let t = Instant::now();
    let frames: Vec<Frame> = (0..a.frames)
        .map(|i| {
            let pose = room.poses[i];
            let (depth, color) = room.render(&cam, &pose);
            Frame { depth, color, pose }
        })
        .collect();
    let fdir = work.join("frames");
    write_frames(&fdir, &cam, &frames)?;
    let loaded = read_frames(&fdir, a.frames)?;
    tracing::info!("{} frames rendered and written in {:.1} s", a.frames, t.elapsed().as_secs_f64());

    // 2. nevstereo integration and extraction.
    let cfg = TsdfConfig { voxel_size: voxel, trunc_voxels: 4.0, max_depth, min_depth: 0.0, ..Default::default() };
    let mut t_int = Vec::new();
    let mut t_ext = Vec::new();
    let mut vol = None;
    for _ in 0..a.repeats.max(1) {
        let mut v = TsdfVolume::new(cfg.clone())?;
        let t = Instant::now();
        for ((d, c), f) in loaded.iter().zip(&frames) {
            v.integrate(&DepthFrame { cam: &cam, pose: &f.pose, depth: d, color: Some(c) })?;
        }
        t_int.push(t.elapsed().as_secs_f64());
        vol = Some(v);
    }
    let vol = vol.context("no run")?;
    let mut mesh = None;
    for _ in 0..a.repeats.max(1) {
        let t = Instant::now();
        let m = extract_mesh(&vol, &MeshConfig::default());
        t_ext.push(t.elapsed().as_secs_f64());
        mesh = Some(m);
    }
    let mesh = mesh.context("no mesh")?;
    let ours_ply = work.join("nevstereo_mesh.ply");
    nevstereo_io::ply::write_mesh(&ours_ply, &mesh, true)?;
    let gt = visible_gt(&room, &cam, &frames, voxel)?;
    let ours_metrics = metrics(&mesh, &gt, voxel)?;
    let (acc, acc_median) = ray_accuracy(&room, &mesh, &cam)?;

    // 3. Open3D in the same run.
    let mut o3d = serde_json::Value::Null;
    let mut o3d_err = None;
    let mut o3d_int = Vec::new();
    let mut o3d_ext = Vec::new();
    let o3d_ply = work.join("open3d_mesh.ply");
    let o3d_script = peer_dir.join("tsdf_open3d.py");
    if let Err(e) = peers::check_and_warn("Open3D", &python, &o3d_script, peers::modules::OPEN3D) {
        o3d_err = Some(e);
    }
    for _ in 0..if o3d_err.is_none() { a.repeats.max(1) } else { 0 } {
        match peers::run_open3d_tsdf(&python, &o3d_script, &fdir, voxel, trunc, max_depth, &o3d_ply) {
            Ok(v) => {
                o3d_int.push(v["integrate_s"].as_f64().unwrap_or(f64::NAN));
                o3d_ext.push(v["extract_s"].as_f64().unwrap_or(f64::NAN));
                o3d = v;
            }
            Err(e) => {
                tracing::warn!("Open3D peer not measured: {e:#}");
                o3d_err = Some(format!("{e:#}"));
                break;
            }
        }
    }
    let mut o3d_ray = (f64::NAN, f64::NAN);
    let o3d_metrics = if o3d_err.is_none() {
        let m = nevstereo_io::ply::read_mesh(&o3d_ply)?;
        let (a, med) = ray_accuracy(&room, &m, &cam)?;
        o3d_ray = (a, med);
        metrics(&m, &gt, voxel)?
    } else {
        serde_json::Value::Null
    };
    let o3d_acc = o3d_ray.0;

    let mc = bench_mc(a, work, &python, &peer_dir)?;

    // 5. Memory: 640x480 room at 1 cm.
    let memory = if a.skip_memory {
        serde_json::Value::Null
    } else {
        let cam2 = SynthScene::default_camera(640, 480);
        let mcfg = TsdfConfig { voxel_size: 0.01, max_depth, min_depth: 0.0, ..Default::default() };
        let mut v = TsdfVolume::new(mcfg)?;
        let t = Instant::now();
        // Exact depth only: the colour storage is allocated with every block (color = true) either way.
        for pose in &room.poses {
            let d = room.scene.render_depth(&cam2, pose);
            v.integrate(&DepthFrame { cam: &cam2, pose, depth: &d, color: None })?;
        }
        json!({
            "frames": a.frames, "width": 640, "height": 480, "voxel_m": 0.01,
            "blocks": v.num_blocks(), "bytes": v.memory_bytes(),
            "gib": v.memory_bytes() as f64 / (1u64 << 30) as f64,
            "fits_2gib": v.memory_bytes() <= 2 << 30,
            "wall_s": t.elapsed().as_secs_f64(),
        })
    };

    let (ti, te) = (best(&t_int), best(&t_ext));
    let (oi, oe) = (best(&o3d_int), best(&o3d_ext));
    let mut out = serde_json::Map::new();
    if let serde_json::Value::Object(m) = json!({
        "bench": "fusion",
        "threads": rayon::current_num_threads(),
        "scene": "synth-room-seed0-orbit",
        "frames": a.frames, "width": a.width, "height": a.height,
        "voxel_m": voxel, "trunc_m": trunc, "max_depth_m": max_depth,
        "integrate_s": ti, "integrate_runs_s": t_int,
        "extract_s": te, "extract_runs_s": t_ext,
        "blocks": vol.num_blocks(), "volume_bytes": vol.memory_bytes()
    }) {
        out.extend(m);
    }
    if let serde_json::Value::Object(m) = json!({
        "vertices": mesh.vertices.len(), "triangles": mesh.faces.len(),
        "accuracy_m": acc, "accuracy_median_m": acc_median, "accuracy_voxels": acc / voxel,
        "open3d_accuracy_median_m": o3d_ray.1, "metrics": ours_metrics, "open3d_metrics": o3d_metrics,
        "gt_visible_samples": gt.len(),
        "open3d": o3d, "open3d_error": o3d_err,
        "open3d_integrate_s": oi, "open3d_extract_s": oe, "open3d_accuracy_m": o3d_acc,
        "integrate_ratio": ti / oi, "extract_ratio": te / oe,
        "integrate_target_met": ti / oi <= 0.5, "extract_target_met": te / oe <= 1.0,
        // The median: the mean of the along-ray distance is dominated by samples that every probe view sees
        // through an occluder (a property of the probing, the same for both meshes).
        "accuracy_no_worse": acc_median <= o3d_ray.1
    }) {
        out.extend(m);
    }
    if let serde_json::Value::Object(m) = json!({
        "memory_640x480_1cm": memory
    }) {
        out.extend(m);
    }
    if let serde_json::Value::Object(m) = mc {
        out.extend(m);
    }
    let out = serde_json::Value::Object(out);
    if !a.json {
        println!(
            "integrate {ti:.3} s (Open3D {oi:.3} s, ratio {:.2}); extract {te:.3} s (Open3D {oe:.3} s, ratio {:.2}); accuracy {:.2} mm (Open3D {:.2} mm); dense MC {:.3} s (scikit-image {:.3} s, ratio {:.2})",
            ti / oi,
            te / oe,
            acc * 1e3,
            o3d_acc * 1e3,
            out["mc_s"].as_f64().unwrap_or(f64::NAN),
            out["skimage_s"].as_f64().unwrap_or(f64::NAN),
            out["mc_ratio"].as_f64().unwrap_or(f64::NAN)
        );
    }
    println!("{out}");
    Ok(())
}

/// Dense marching cubes on a `grid`^3 field against scikit-image (best of 3 each).
fn bench_mc(a: &Options, work: &Path, python: &Path, peer_dir: &Path) -> Result<serde_json::Value> {
    let n = a.grid;
    let grid = dense_field(n);
    let mut t_mc = Vec::new();
    let mut mc_mesh = None;
    for _ in 0..3 {
        let t = Instant::now();
        let m = marching_cubes_dense(&grid, 0.0);
        t_mc.push(t.elapsed().as_secs_f64());
        mc_mesh = Some(m);
    }
    let mc_mesh = mc_mesh.context("no mesh")?;
    let npy = work.join("grid.npy");
    image_io::write_npy(
        &npy,
        &Image { width: n as u32, height: n as u32, channels: n as u32, data: grid.data.clone() },
    )?;
    let sk_script = peer_dir.join("mc_skimage.py");
    let (sk, sk_err) = match peers::check_and_warn("scikit-image", python, &sk_script, peers::modules::SKIMAGE) {
        Err(e) => (serde_json::Value::Null, Some(e)),
        Ok(()) => match peers::run_skimage_mc(python, &sk_script, &npy) {
            Ok(v) => (v, None),
            Err(e) => {
                tracing::warn!("scikit-image peer not measured: {e:#}");
                (serde_json::Value::Null, Some(format!("{e:#}")))
            }
        },
    };
    let _ = std::fs::remove_file(&npy);

    let sk_best = sk["best_s"].as_f64().unwrap_or(f64::NAN);
    let mc_best = best(&t_mc);
    Ok(json!({
        "mc_grid": n, "mc_s": mc_best, "mc_runs_s": t_mc,
        "mc_vertices": mc_mesh.vertices.len(), "mc_triangles": mc_mesh.faces.len(),
        "skimage": sk, "skimage_error": sk_err, "skimage_s": sk_best, "mc_ratio": mc_best / sk_best,
        "mc_target_met": mc_best / sk_best <= 0.5,
    }))
}

/// The dense field of the marching-cubes benchmark: signed distance (in voxels) to a union of spheres.
fn dense_field(n: usize) -> nevstereo_fusion::DenseGrid {
    let s = n as f32;
    let spheres = [
        ([0.5 * s, 0.5 * s, 0.5 * s], 0.3 * s),
        ([0.25 * s, 0.3 * s, 0.7 * s], 0.15 * s),
        ([0.75 * s, 0.7 * s, 0.3 * s], 0.18 * s),
        ([0.7 * s, 0.25 * s, 0.75 * s], 0.12 * s),
    ];
    nevstereo_fusion::DenseGrid::from_fn([n, n, n], |i, j, k| {
        let p = [i as f32, j as f32, k as f32];
        spheres
            .iter()
            .map(|(c, r)| ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt() - r)
            .fold(f32::INFINITY, f32::min)
    })
}
