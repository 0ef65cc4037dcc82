//! `nevstereo train DATA --out DIR`: trains the radiance field on a posed data set and writes the checkpoint,
//! `metrics.json` (loss curve, train / held-out PSNR and SSIM, depth AbsRel vs GT) and preview images.

use crate::config_args::ConfigArgs;
use anyhow::{Context, Result, bail};
use clap::Args;
use nevstereo_field::train::psnr;
use nevstereo_field::{Callbacks, StepInfo, TrainOptions, TrainView, TrainedField};
use nevstereo_geom::DepthMap;
use nevstereo_io::Scene;
use std::path::{Path, PathBuf};

/// Arguments of `nevstereo train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// The data set (any format `nevstereo info` reads), with poses.
    pub data: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// The configuration: `train` reads `[field]`, and `[ingest]` for the working size (`max_width`) and the
    /// held-out split (`holdout`, used when the data set has no split of its own).
    #[command(flatten)]
    pub cfg: ConfigArgs,
    #[command(flatten)]
    pub backend: crate::backend_args::BackendArgs,
    /// Training iterations: a shorthand for `--set field.iters=N`.
    #[arg(long)]
    pub iters: Option<usize>,
    /// Continue from the checkpoint in `--out` if there is one.
    #[arg(long)]
    pub resume: bool,
    /// At every periodic validation (`val_every`), also render and score the whole held-out views (PSNR,
    /// depth AbsRel) and record them with the training time so far (`eval_curve` in metrics.json; the
    /// evaluation time is not counted as training time).
    #[arg(long)]
    pub eval_curve: bool,
    /// Memory budget in GiB that the field's estimate (grids, networks, optimiser, batch, images) is checked
    /// against before training (default: the machine's available memory, MemAvailable of /proc/meminfo).
    #[arg(long)]
    pub memory_gib: Option<f64>,
    /// Print the metrics as one JSON object on the last line.
    #[arg(long)]
    pub json: bool,
}

/// A loaded view: the training view plus its name and optional GT depth.
pub struct LoadedView {
    /// Frame name.
    pub name: String,
    /// Stem for output names.
    pub stem: String,
    /// The view.
    pub view: TrainView,
    /// GT depth (metres), resized like the image.
    pub depth_gt: Option<DepthMap>,
}

/// Loads the frames `idx` of a posed scene (images checked against their cameras), downscaled to `max_width`.
pub fn load_views(scene: &Scene, idx: &[usize], max_width: Option<u32>) -> Result<Vec<LoadedView>> {
    let mut out = vec![];
    // one undistortion map per distorted camera (built on first use)
    let mut maps: Vec<Option<nevstereo_geom::undistort::UndistortMap>> = vec![None; scene.cameras.len()];
    for &i in idx {
        let f = &scene.frames[i];
        let pose = f.pose.with_context(|| format!("frame {} has no pose (run SfM first)", f.name))?;
        let cam_full = scene.cameras[f.camera].clone();
        let mut cam = cam_full.pinhole();
        let mut rgb =
            nevstereo_io::image_io::read_rgb(&f.image).with_context(|| format!("reading {}", f.image.display()))?;
        if rgb.width != cam.width || rgb.height != cam.height {
            bail!(
                "{}: image is {}x{} but its camera is {}x{}",
                f.image.display(),
                rgb.width,
                rgb.height,
                cam.width,
                cam.height
            );
        }
        let mut depth_gt = match &f.depth_gt {
            Some(d) => Some(
                nevstereo_io::image_io::read_depth(&d.path, Some(d.scale))
                    .with_context(|| format!("reading depth {}", d.path.display()))?,
            ),
            None => None,
        };
        if !cam_full.is_pinhole() {
            // undistort to the pinhole camera of the valid area (as COLMAP's image_undistorter); the pose is
            // unchanged
            let map = maps[f.camera].get_or_insert_with(|| {
                tracing::info!(
                    "camera {} ({}): images undistorted to a pinhole camera",
                    f.camera,
                    cam_full.model.name()
                );
                nevstereo_geom::undistort::UndistortMap::new(&cam_full)
            });
            rgb = map.apply(&rgb).with_context(|| format!("undistorting {}", f.image.display()))?;
            cam = map.pinhole;
            if depth_gt.take().is_some() {
                tracing::warn!(
                    "frame {}: GT depth of a distorted camera is not undistorted; depth metrics skipped",
                    f.name
                );
            }
        }
        if let Some(mw) = max_width
            && cam.width > mw
        {
            let h = ((cam.height as f64 * mw as f64 / cam.width as f64).round() as u32).max(1);
            rgb = rgb.resize_area(mw, h);
            cam = cam.scaled(mw, h);
            depth_gt = depth_gt.map(|d| d.resize_area(mw, h));
        }
        if let Some(d) = &depth_gt
            && !d.same_size(&rgb)
        {
            tracing::warn!("frame {}: GT depth size differs from the image; depth metrics skipped", f.name);
            depth_gt = None;
        }
        out.push(LoadedView {
            name: f.name.clone(),
            stem: f.stem(),
            view: TrainView { cam, pose, rgb, depth_prior: None },
            depth_gt,
        });
    }
    Ok(out)
}

/// Per-view evaluation of a field.
#[derive(serde::Serialize)]
pub struct ViewMetrics {
    /// Frame name.
    pub name: String,
    /// PSNR in dB.
    pub psnr: f64,
    /// SSIM.
    pub ssim: f64,
    /// Median-depth AbsRel vs GT over valid GT pixels (invalid predictions excluded, their share reported).
    pub depth_absrel: Option<f64>,
    /// Share of valid-GT pixels where the field's depth is invalid.
    pub depth_invalid: Option<f64>,
}

/// Renders and scores views; writes previews into `preview_dir` when given.
pub fn evaluate(field: &TrainedField, views: &[LoadedView], preview_dir: Option<&Path>) -> Result<Vec<ViewMetrics>> {
    let mut out = vec![];
    for v in views {
        let r = field.render_view(&v.view.cam, &v.view.pose);
        let mse = r.rgb.data.iter().zip(&v.view.rgb.data).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>()
            / r.rgb.data.len().max(1) as f64;
        let (mut absrel, mut invalid) = (None, None);
        if let Some(gt) = &v.depth_gt {
            match nevstereo_eval::depth::frame_depth_metrics(&v.name, &r.depth, gt, &Default::default()) {
                Ok(m) => {
                    absrel = Some(m.metric.absrel);
                    invalid = Some(1.0 - m.valid_fraction);
                }
                // no valid GT, or no valid prediction where the GT is valid: nothing to score
                Err(nevstereo_eval::EvalError::Empty(msg) | nevstereo_eval::EvalError::NoPrediction(msg)) => {
                    tracing::warn!("{msg}")
                }
                Err(e) => return Err(e.into()),
            }
        }
        if let Some(dir) = preview_dir {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            nevstereo_io::image_io::write_rgb_png(&dir.join(format!("{}_rgb.png", v.stem)), &r.rgb)?;
            nevstereo_io::image_io::write_preview(&dir.join(format!("{}_depth.png", v.stem)), &r.depth, None, None)?;
        }
        out.push(ViewMetrics {
            name: v.name.clone(),
            psnr: psnr(mse),
            ssim: nevstereo_eval::nvs::ssim(&r.rgb, &v.view.rgb)?,
            depth_absrel: absrel,
            depth_invalid: invalid,
        });
    }
    Ok(out)
}

/// One point of the quality-versus-time curve (`--eval-curve`).
#[derive(serde::Serialize)]
struct CurvePoint {
    iter: u64,
    train_seconds: f64,
    val_psnr: Option<f64>,
    val_depth_absrel: Option<f64>,
}

struct Recorder<'a> {
    curve: Vec<StepInfo>,
    val: Vec<(u64, f64)>,
    ckpt: PathBuf,
    /// Held-out views scored at every validation (`--eval-curve`), else `None`.
    eval_views: Option<&'a [LoadedView]>,
    eval_curve: Vec<CurvePoint>,
    start: std::time::Instant,
    /// Seconds spent in the curve's evaluations (subtracted from the training time).
    eval_s: f64,
}

impl Recorder<'_> {
    fn train_seconds(&self) -> f64 {
        self.start.elapsed().as_secs_f64() - self.eval_s
    }
}

impl Callbacks for Recorder<'_> {
    fn on_step(&mut self, info: &StepInfo) {
        if info.iter.is_multiple_of(10) || info.iter == 1 {
            self.curve.push(info.clone());
        }
    }
    fn on_validation(&mut self, iter: u64, psnr: f64) {
        self.val.push((iter, psnr));
    }
    fn on_validation_field(&mut self, iter: u64, field: &TrainedField) {
        let Some(views) = self.eval_views else { return };
        let train_seconds = self.train_seconds();
        let t0 = std::time::Instant::now();
        match evaluate(field, views, None) {
            Ok(m) => {
                let p = CurvePoint {
                    iter,
                    train_seconds,
                    val_psnr: mean(m.iter().map(|v| v.psnr)),
                    val_depth_absrel: mean(m.iter().filter_map(|v| v.depth_absrel)),
                };
                tracing::info!(
                    "iter {iter} ({train_seconds:.1} s): held-out PSNR {}, depth AbsRel {}",
                    shown(p.val_psnr, " dB"),
                    shown(p.val_depth_absrel, "")
                );
                self.eval_curve.push(p);
            }
            Err(e) => tracing::warn!("eval curve at iter {iter}: {e:#}"),
        }
        self.eval_s += t0.elapsed().as_secs_f64();
    }
    fn on_checkpoint(&mut self, field: &TrainedField) -> Result<(), String> {
        field.save(&self.ckpt).map_err(|e| e.to_string())
    }
}

/// A figure for people: 4 decimals and its unit, or "n/a" (no held-out views, no GT depth).
fn shown(v: Option<f64>, unit: &str) -> String {
    v.map(|x| format!("{x:.4}{unit}")).unwrap_or_else(|| "n/a".into())
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (mut s, mut n) = (0.0, 0.0);
    for x in v {
        s += x;
        n += 1.0;
    }
    (n > 0.0).then_some(s / n)
}

/// Runs `nevstereo train`.
pub fn run(args: TrainArgs, quiet: bool) -> Result<()> {
    let mut extra: Vec<String> = args.iters.iter().map(|n| format!("field.iters={n}")).collect();
    extra.extend(args.backend.sets());
    let run_cfg = args.cfg.resolve_with(Some("cpu"), &extra)?.config;
    let cfg = &run_cfg.field;
    let scene = nevstereo_io::read_scene(&args.data)
        .with_context(|| format!("reading the data set {}", args.data.display()))?;
    if !scene.has_poses() {
        bail!("{}: the data set has no camera poses for every frame (run SfM first)", args.data.display());
    }
    // the cameras and the memory, before any image is loaded
    {
        use nevstereo_pipeline::validate as v;
        v::check_cameras(&scene).with_context(|| format!("the data set {}", args.data.display()))?;
        let budget = v::MemoryBudget::resolve(args.memory_gib)?;
        let pixels = v::working_pixels(&scene, run_cfg.ingest.max_width);
        v::train_plan(cfg, pixels).check(&budget, "training")?;
    }
    let scene = scene.with_split_or_every(run_cfg.ingest.holdout);
    let (ti, vi) = (scene.train_indices(), scene.val_indices());
    let max_width = (run_cfg.ingest.max_width > 0).then_some(run_cfg.ingest.max_width);
    let train_v = load_views(&scene, &ti, max_width)?;
    let val_v = load_views(&scene, &vi, max_width)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let ckpt = args.out.join("checkpoint");
    let resume = if args.resume && ckpt.join("field.json").exists() {
        Some(TrainedField::load(&ckpt).with_context(|| format!("resuming from {}", ckpt.display()))?)
    } else {
        None
    };
    let tv: Vec<TrainView> = train_v.iter().map(|v| v.view.clone()).collect();
    let vv: Vec<TrainView> = val_v.iter().map(|v| v.view.clone()).collect();
    let mut rec = Recorder {
        curve: vec![],
        val: vec![],
        ckpt: ckpt.clone(),
        eval_views: args.eval_curve.then_some(&val_v[..]),
        eval_curve: vec![],
        start: std::time::Instant::now(),
        eval_s: 0.0,
    };
    let field = nevstereo_field::train(&tv, &vv, cfg, TrainOptions { progress: !quiet, resume }, &mut rec)?;
    let train_s = rec.train_seconds();
    let prev = args.out.join("previews");
    let tm = evaluate(&field, &train_v[..train_v.len().min(3)], Some(&prev))?;
    let vm = evaluate(&field, &val_v, Some(&prev))?;
    let metrics = serde_json::json!({
        "data": args.data,
        "preset": run_cfg.preset,
        "iters": cfg.iters,
        "train_views": train_v.len(),
        "val_views": val_v.len(),
        "train_seconds": train_s,
        "train_psnr": mean(tm.iter().map(|m| m.psnr)),
        "train_ssim": mean(tm.iter().map(|m| m.ssim)),
        "val_psnr": mean(vm.iter().map(|m| m.psnr)),
        "val_ssim": mean(vm.iter().map(|m| m.ssim)),
        "val_depth_absrel": mean(vm.iter().filter_map(|m| m.depth_absrel)),
        "train_depth_absrel": mean(tm.iter().filter_map(|m| m.depth_absrel)),
        "per_view_val": vm,
        "per_view_train": tm,
        "validation_curve": rec.val,
        "eval_curve": rec.eval_curve,
        "loss_curve": rec.curve,
        "config": cfg,
    });
    let text = serde_json::to_string_pretty(&metrics)?;
    nevstereo_io::write_atomic(&args.out.join("metrics.json"), text.as_bytes())?;
    eprintln!(
        "trained {} iterations in {:.1} s; held-out PSNR {}, depth AbsRel {}; checkpoint {}",
        cfg.iters,
        train_s,
        shown(metrics["val_psnr"].as_f64(), " dB"),
        shown(metrics["val_depth_absrel"].as_f64(), ""),
        ckpt.display()
    );
    if args.json {
        let mut m = metrics.clone();
        if let Some(o) = m.as_object_mut() {
            o.remove("loss_curve");
            o.remove("config");
        }
        println!("{}", serde_json::to_string(&m)?);
    }
    Ok(())
}
