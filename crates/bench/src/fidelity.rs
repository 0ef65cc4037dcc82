//! `nevstereo bench fidelity`: the whole pipeline on a matrix of scenes, sizes and pose states, each cell
//! evaluated against its ground truth (`pipeline::evaluate::evaluate_run`), in one table whose worst cell is the
//! figure that counts.
//!
//! A cell is (scene, size, poses): a synthetic scene of `nevstereo synth` (written once into
//! `OUT/cells/NAME/data`) or the real `rgbd/open3d_rgbd` frames (their sensor depth as noisy GT, poses as given),
//! run with exact poses (`data`) or perturbed ones (`data/noisy`) into `OUT/cells/NAME/run`. A finished cell is
//! reused by the pipeline's own resume (its stage keys), so a bench that was stopped goes on where it was.

use anyhow::{Context, Result, bail};
use nevstereo_pipeline::{RunConfig, RunOptions};
use nevstereo_synth::dataset::{DatasetConfig, write_dataset};
use nevstereo_synth::{SceneKind, Trajectory};
use serde::Serialize;
use serde_json::{Map, Value, json};
use std::path::{Path, PathBuf};

/// The depth products of a run, in stage order, with their short names in the table.
pub const DEPTH_PRODUCTS: [(&str, &str); 6] = [
    ("coarse_depth", "coarse"),
    ("r1_stereo_depth", "R1"),
    ("mvcg_depth", "Mv-CG"),
    ("completion_depth", "compl"),
    ("refined_field_depth", "refined"),
    ("final_depth", "final"),
];

/// A scene of the matrix.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Scene {
    /// A synthetic scene with its trajectory.
    Synth(SceneKind, Trajectory),
    /// The real `rgbd/open3d_rgbd` frames (5 views, 640x480 sensor depth as noisy GT).
    Open3dRgbd,
}

impl Scene {
    /// The name on the command line and in the table.
    pub fn name(self) -> &'static str {
        match self {
            Scene::Synth(k, _) => k.name(),
            Scene::Open3dRgbd => "open3d_rgbd",
        }
    }

    /// Parses a scene name; each synthetic scene has the trajectory it is made for (the facade forward-facing,
    /// the others orbited).
    pub fn parse(s: &str) -> Result<Self> {
        if s == "open3d_rgbd" || s == "open3d-rgbd" {
            return Ok(Scene::Open3dRgbd);
        }
        let k: SceneKind = s.parse().map_err(|e| anyhow::anyhow!("--scenes: {e} (or open3d_rgbd)"))?;
        let t = if k == SceneKind::Facade { Trajectory::Forward } else { Trajectory::Orbit };
        Ok(Scene::Synth(k, t))
    }
}

/// Options of `nevstereo bench fidelity` (the CLI documents each).
#[derive(Clone, Debug)]
pub struct Options {
    pub scenes: Vec<Scene>,
    pub sizes: Vec<(u32, u32)>,
    /// Pose states: `false` exact, `true` perturbed.
    pub perturbed: Vec<bool>,
    pub views: usize,
    pub seed: u64,
    /// RMS pose noise of the perturbed state: degrees, fraction of the camera spread.
    pub pose_noise: (f64, f64),
    pub out: PathBuf,
    pub progress: bool,
}

/// One cell's figures.
#[derive(Clone, Debug, Serialize)]
pub struct Cell {
    pub scene: String,
    pub width: u32,
    pub height: u32,
    pub poses: &'static str,
    /// `product -> {absrel, delta_1_05, valid_fraction}` of every depth product the run has.
    pub depth: Map<String, Value>,
    pub psnr_coarse: Option<f64>,
    pub psnr_refined: Option<f64>,
    pub ate_input: Option<f64>,
    pub ate_refined: Option<f64>,
    pub mesh_f1: Option<f64>,
    pub seconds: f64,
    /// The error that stopped the cell, when it failed (a failed cell is the worst cell).
    pub error: Option<String>,
}

impl Cell {
    fn absrel(&self, product: &str) -> Option<f64> {
        self.depth.get(product)?.get("absrel")?.as_f64()
    }
    fn valid(&self, product: &str) -> Option<f64> {
        self.depth.get(product)?.get("valid_fraction")?.as_f64()
    }
    /// Final depth AbsRel over the coarse field's.
    pub fn final_over_coarse(&self) -> Option<f64> {
        Some(self.absrel("final_depth")? / self.absrel("coarse_depth")?)
    }
    /// Final depth AbsRel over the refined field's own depth.
    pub fn final_over_refined(&self) -> Option<f64> {
        Some(self.absrel("final_depth")? / self.absrel("refined_field_depth")?)
    }
    /// Valid share of the final depth.
    pub fn final_valid(&self) -> Option<f64> {
        self.valid("final_depth")
    }
    /// Refined minus coarse held-out PSNR (dB).
    pub fn psnr_gain(&self) -> Option<f64> {
        Some(self.psnr_refined? - self.psnr_coarse?)
    }
    /// Refined over input ATE (Sim3).
    pub fn ate_ratio(&self) -> Option<f64> {
        let (a, b) = (self.ate_input?, self.ate_refined?);
        (a > 0.0).then(|| b / a)
    }
}

/// The worst cell of each figure (`None` where no cell has it; a failed cell makes every figure fail).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Worst {
    pub final_over_coarse: Option<f64>,
    pub final_over_refined: Option<f64>,
    pub final_valid: Option<f64>,
    pub psnr_gain: Option<f64>,
    pub ate_ratio: Option<f64>,
    pub mesh_f1: Option<f64>,
    pub failed_cells: usize,
}

/// The worst value of each figure over `cells`.
pub fn worst(cells: &[Cell]) -> Worst {
    let max = |f: &dyn Fn(&Cell) -> Option<f64>| cells.iter().filter_map(f).reduce(f64::max);
    let min = |f: &dyn Fn(&Cell) -> Option<f64>| cells.iter().filter_map(f).reduce(f64::min);
    Worst {
        final_over_coarse: max(&Cell::final_over_coarse),
        final_over_refined: max(&Cell::final_over_refined),
        final_valid: min(&Cell::final_valid),
        psnr_gain: min(&Cell::psnr_gain),
        ate_ratio: max(&Cell::ate_ratio),
        mesh_f1: min(&|c: &Cell| c.mesh_f1),
        failed_cells: cells.iter().filter(|c| c.error.is_some()).count(),
    }
}

/// The data set of a cell (written when missing) and the folder the pipeline reads.
fn cell_data(scene: Scene, (w, h): (u32, u32), o: &Options, dir: &Path) -> Result<(PathBuf, PathBuf)> {
    match scene {
        Scene::Open3dRgbd => {
            let d = nevstereo_io::shared::shared_data("rgbd/open3d_rgbd");
            if !d.is_dir() {
                bail!("open3d_rgbd: {} not found (scripts/fetch-data.sh fetches the test data)", d.display());
            }
            Ok((d.clone(), d))
        }
        Scene::Synth(kind, trajectory) => {
            let dcfg = DatasetConfig {
                scene: kind,
                views: o.views,
                width: w,
                height: h,
                trajectory,
                seed: o.seed,
                pose_noise_deg: o.pose_noise.0,
                pose_noise_rel: o.pose_noise.1,
                ..Default::default()
            };
            let data = dir.join("data");
            let marker = data.join("fidelity_dataset.json");
            let same = std::fs::read(&marker).ok().and_then(|b| serde_json::from_slice::<DatasetConfig>(&b).ok())
                == Some(dcfg.clone());
            if !same {
                if data.exists() {
                    std::fs::remove_dir_all(&data).with_context(|| format!("clearing {}", data.display()))?;
                }
                write_dataset(&dcfg, &data, &|_| {})?;
                nevstereo_io::write_atomic(&marker, &serde_json::to_vec_pretty(&dcfg)?)?;
            }
            Ok((data.clone(), data))
        }
    }
}

/// Runs one cell: the data set, the pipeline, the evaluation.
fn run_cell(scene: Scene, size: (u32, u32), perturbed: bool, cfg: &RunConfig, o: &Options) -> Cell {
    let poses = if perturbed { "perturbed" } else { "exact" };
    let name = format!("{}_{}x{}_{}", scene.name(), size.0, size.1, poses);
    let mut cell = Cell {
        scene: scene.name().into(),
        width: size.0,
        height: size.1,
        poses,
        depth: Map::new(),
        psnr_coarse: None,
        psnr_refined: None,
        ate_input: None,
        ate_refined: None,
        mesh_f1: None,
        seconds: 0.0,
        error: None,
    };
    let t0 = std::time::Instant::now();
    let dir = o.out.join("cells").join(&name);
    let scene_dir = o.out.join("cells").join(format!("{}_{}x{}", scene.name(), size.0, size.1));
    let r = (|| -> Result<Map<String, Value>> {
        let (gt, data) = cell_data(scene, size, o, &scene_dir)?;
        let input = match (scene, perturbed) {
            (Scene::Synth(..), true) => data.join("noisy"),
            (Scene::Open3dRgbd, true) => perturbed_copy(&data, &dir.join("input"), o)?,
            _ => data,
        };
        let mut cfg = cfg.clone();
        if let Scene::Open3dRgbd = scene {
            // the real frames are 640x480: the cell's width is the working width
            cfg.ingest.max_width = size.0;
        }
        let run_dir = dir.join("run");
        let opts = RunOptions { progress: o.progress, ..Default::default() };
        let lock = nevstereo_pipeline::lock_out(&run_dir)?;
        let mut report = nevstereo_pipeline::run_locked(&input, &run_dir, &cfg, &opts, &lock)?;
        let (metrics, figures) = nevstereo_pipeline::evaluate::evaluate_run(&run_dir, &gt)?;
        report.metrics = metrics.clone();
        report.figures.extend(figures);
        report.write(&run_dir)?;
        Ok(metrics)
    })();
    cell.seconds = t0.elapsed().as_secs_f64();
    match r {
        Ok(m) => fill(&mut cell, &m),
        Err(e) => {
            tracing::error!("bench fidelity: cell {name} failed: {e:#}");
            cell.error = Some(format!("{e:#}"));
        }
    }
    cell
}

/// The real frames with their poses perturbed (as `convert --perturb-deg`), as a transforms.json data set whose
/// images and depth are the originals.
fn perturbed_copy(data: &Path, dir: &Path, o: &Options) -> Result<PathBuf> {
    let mut scene = nevstereo_io::read_scene(data)?;
    let idx: Vec<usize> = (0..scene.frames.len()).filter(|&i| scene.frames[i].pose.is_some()).collect();
    let poses: Vec<_> = idx.iter().filter_map(|&i| scene.frames[i].pose).collect();
    let noisy = nevstereo_synth::dataset::perturb_poses(&poses, o.pose_noise.0, o.pose_noise.1, o.seed);
    for (&i, p) in idx.iter().zip(noisy) {
        scene.frames[i].pose = Some(p);
    }
    std::fs::create_dir_all(dir)?;
    let file = dir.join("transforms.json");
    nevstereo_io::transforms::write(&scene, &file)?;
    Ok(dir.to_path_buf())
}

fn fill(cell: &mut Cell, m: &Map<String, Value>) {
    let g = |p: &str, k: &str| m.get(p).and_then(|v| v.get(k)).and_then(Value::as_f64);
    for (p, _) in DEPTH_PRODUCTS {
        if m.contains_key(p) {
            cell.depth.insert(
                p.into(),
                json!({"absrel": g(p, "absrel"), "delta_1_05": g(p, "delta_1_05"), "valid_fraction": g(p, "valid_fraction")}),
            );
        }
    }
    cell.psnr_coarse = g("coarse_nvs", "psnr");
    cell.psnr_refined = g("refined_nvs", "psnr");
    cell.ate_input = g("input_poses", "ate_sim3");
    cell.ate_refined = g("refined_poses", "ate_sim3");
    cell.mesh_f1 = g("mesh", "f1_at_1pct");
}

/// Runs the matrix (cells in sequence, each one using every core), prints the table and returns the cells and
/// the worst cell.
pub fn run_matrix(cfg: &RunConfig, o: &Options) -> Result<(Vec<Cell>, Worst)> {
    if o.scenes.is_empty() || o.sizes.is_empty() || o.perturbed.is_empty() {
        bail!("bench fidelity: no cell (scenes, sizes and pose states must each have one entry)");
    }
    let mut cells = vec![];
    let n = o.scenes.len() * o.sizes.len() * o.perturbed.len();
    for &scene in &o.scenes {
        for &size in &o.sizes {
            for &p in &o.perturbed {
                tracing::info!(
                    "bench fidelity: cell {} of {n}: {} {}x{} {}",
                    cells.len() + 1,
                    scene.name(),
                    size.0,
                    size.1,
                    if p { "perturbed" } else { "exact" }
                );
                cells.push(run_cell(scene, size, p, cfg, o));
            }
        }
    }
    let w = worst(&cells);
    Ok((cells, w))
}

fn f(v: Option<f64>, prec: usize) -> String {
    v.map(|x| format!("{x:.prec$}")).unwrap_or_else(|| "-".into())
}

/// The table: one row per cell, then the worst cell.
pub fn table(cells: &[Cell], w: &Worst) -> String {
    let mut s = String::new();
    s.push_str("| scene | size | poses |");
    for (_, short) in DEPTH_PRODUCTS {
        s.push_str(&format!(" {short} AbsRel (d<1.05, valid) |"));
    }
    s.push_str(" final/coarse | final/refined | PSNR coarse | PSNR refined | ATE in -> out | mesh F1 | s |\n");
    s.push_str(&"|---".repeat(3 + DEPTH_PRODUCTS.len() + 7));
    s.push_str("|\n");
    for c in cells {
        s.push_str(&format!("| {} | {}x{} | {} |", c.scene, c.width, c.height, c.poses));
        if let Some(e) = &c.error {
            s.push_str(&format!(" FAILED: {} |\n", e.lines().next().unwrap_or_default()));
            continue;
        }
        for (p, _) in DEPTH_PRODUCTS {
            let g = |k: &str| c.depth.get(p).and_then(|v| v.get(k)).and_then(Value::as_f64);
            if c.depth.contains_key(p) {
                s.push_str(&format!(
                    " {} ({}, {}) |",
                    f(g("absrel"), 4),
                    f(g("delta_1_05"), 2),
                    f(g("valid_fraction"), 2)
                ));
            } else {
                s.push_str(" - |");
            }
        }
        s.push_str(&format!(
            " {} | {} | {} | {} | {} -> {} | {} | {:.0} |\n",
            f(c.final_over_coarse(), 3),
            f(c.final_over_refined(), 3),
            f(c.psnr_coarse, 2),
            f(c.psnr_refined, 2),
            f(c.ate_input, 5),
            f(c.ate_refined, 5),
            f(c.mesh_f1, 3),
            c.seconds
        ));
    }
    s.push_str(&format!(
        "\nworst cell: final/coarse {} (must <= 0.7), final/refined {} (must <= 1.0), final valid {} (must >= 0.85), \
         PSNR refined - coarse {} dB (must >= -0.1), ATE refined/input {}, mesh F1 {}; failed cells {}\n",
        f(w.final_over_coarse, 3),
        f(w.final_over_refined, 3),
        f(w.final_valid, 3),
        f(w.psnr_gain, 2),
        f(w.ate_ratio, 3),
        f(w.mesh_f1, 3),
        w.failed_cells
    ));
    s
}

/// Runs `nevstereo bench fidelity`: the matrix, the table on stdout (or one JSON line with `json`).
pub fn run(cfg: &RunConfig, o: &Options, json_out: bool) -> Result<()> {
    let (cells, w) = run_matrix(cfg, o)?;
    let t = table(&cells, &w);
    nevstereo_io::write_atomic(&o.out.join("fidelity.md"), t.as_bytes())?;
    let j = json!({"preset": cfg.preset, "views": o.views, "seed": o.seed, "cells": cells, "worst": w});
    nevstereo_io::write_atomic(&o.out.join("fidelity.json"), serde_json::to_string_pretty(&j)?.as_bytes())?;
    if json_out {
        println!("{j}");
    } else {
        print!("{t}");
        println!("table: {}", o.out.join("fidelity.md").display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(coarse: f64, fin: f64, refined: f64, valid: f64, psnr: (f64, f64)) -> Cell {
        let mut depth = Map::new();
        depth.insert("coarse_depth".into(), json!({"absrel": coarse, "valid_fraction": 1.0}));
        depth.insert("refined_field_depth".into(), json!({"absrel": refined, "valid_fraction": 1.0}));
        depth.insert("final_depth".into(), json!({"absrel": fin, "valid_fraction": valid}));
        Cell {
            scene: "s".into(),
            width: 8,
            height: 6,
            poses: "exact",
            depth,
            psnr_coarse: Some(psnr.0),
            psnr_refined: Some(psnr.1),
            ate_input: Some(0.02),
            ate_refined: Some(0.01),
            mesh_f1: Some(0.9),
            seconds: 1.0,
            error: None,
        }
    }

    #[test]
    fn the_worst_cell_takes_the_worst_of_each_figure() {
        let cells = [cell(0.1, 0.05, 0.06, 0.9, (25.0, 26.0)), cell(0.1, 0.08, 0.04, 0.8, (25.0, 24.5))];
        let w = worst(&cells);
        assert!((w.final_over_coarse.unwrap() - 0.8).abs() < 1e-12);
        assert!((w.final_over_refined.unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(w.final_valid, Some(0.8));
        assert!((w.psnr_gain.unwrap() + 0.5).abs() < 1e-12);
        assert_eq!(w.failed_cells, 0);
        let t = table(&cells, &w);
        assert!(t.contains("final/coarse 0.800") && t.contains("final/refined 2.000"), "{t}");
    }

    #[test]
    fn scenes_parse_with_their_trajectory() {
        assert_eq!(Scene::parse("facade").unwrap(), Scene::Synth(SceneKind::Facade, Trajectory::Forward));
        assert_eq!(Scene::parse("room").unwrap(), Scene::Synth(SceneKind::Room, Trajectory::Orbit));
        assert_eq!(Scene::parse("open3d_rgbd").unwrap(), Scene::Open3dRgbd);
        let e = Scene::parse("kitchen").unwrap_err().to_string();
        assert!(e.contains("kitchen") && e.contains("open3d_rgbd"), "{e}");
    }
}
