//! `nevstereo eval depth|pose|mesh|nvs|stereo|dist|run ... [--json]`: the paper's metrics on files.
//! Each prints a readable table, or with `--json` one JSON object on the last line of stdout.

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use nevstereo_eval::{depth, dist, figures, mesh, nvs, pose, stereo};
use nevstereo_geom::{DepthMap, Image};
use nevstereo_io::{Scene, image_io, ply, read_scene};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Arguments of `nevstereo eval`.
#[derive(Args)]
pub struct EvalArgs {
    #[command(subcommand)]
    pub kind: EvalKind,
}

/// What to evaluate.
#[derive(Subcommand)]
pub enum EvalKind {
    /// Depth maps against a data set's GT depth: AbsRel, RMSE, delta < 1.05 / 1.25, valid fraction.
    Depth(DepthArgs),
    /// Camera poses: ATE (Sim3, SE3), RPE, rotation error per view, AUC@30.
    Pose(PoseArgs),
    /// A mesh against the GT mesh: accuracy, completeness, Chamfer, precision / recall / F1.
    Mesh(MeshArgs),
    /// Rendered views against GT images: PSNR, SSIM.
    Nvs(NvsArgs),
    /// A disparity map against the GT disparity: bad-0.5/1/2/4, invalid share, EPE.
    Stereo(StereoArgs),
    /// Two sets of per-frame values: KS statistic, 1-Wasserstein, median difference, standard deviations.
    Dist(DistArgs),
    /// A whole `nevstereo run` folder: depth of every stage's product, input and refined poses, held-out NVS of
    /// the coarse and refined fields, the mesh, and the distribution statistics against the sparse-SfM depth.
    Run(RunEvalArgs),
}

/// `eval run`.
#[derive(Args)]
pub struct RunEvalArgs {
    /// The output folder of `nevstereo run`.
    pub out: PathBuf,
    /// The ground-truth data set.
    #[arg(long)]
    pub gt: PathBuf,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

fn run_run(a: &RunEvalArgs) -> anyhow::Result<()> {
    let (m, figs) = nevstereo_pipeline::evaluate::evaluate_run(&a.out, &a.gt)?;
    if a.json {
        println!("{}", Value::Object(m));
        return Ok(());
    }
    for (product, v) in &m {
        if let Some(o) = v.as_object() {
            let nums: Vec<String> =
                o.iter().filter_map(|(k, x)| x.as_f64().map(|f| format!("{k}={f:.4}"))).take(6).collect();
            println!("{product:<22} {}", nums.join("  "));
        }
    }
    for (p, c) in figs {
        println!("figure {p}: {c}");
    }
    Ok(())
}

/// `eval depth`.
#[derive(Args)]
pub struct DepthArgs {
    /// Folder of predicted depth maps named after the image stems (.png 16-bit mm, .exr, .pfm, .npy metres),
    /// or `gt` for the data set's own GT depth.
    #[arg(long)]
    pub pred: String,
    /// The data set with GT depth.
    #[arg(long)]
    pub gt: PathBuf,
    /// Frames to evaluate.
    #[arg(long, value_enum, default_value = "all")]
    pub split: crate::values::SplitArg,
    /// Scale of predicted 16-bit PNG values to metres (default 0.001 = mm).
    #[arg(long)]
    pub pred_png_scale: Option<f64>,
    /// Ignore GT depths at or below this (metres).
    #[arg(long, default_value_t = 0.0)]
    pub min_depth: f64,
    /// Ignore GT depths above this (metres).
    #[arg(long, default_value_t = f64::INFINITY)]
    pub max_depth: f64,
    /// Grid of the evaluation when a prediction's size differs from its GT's: `pred` (the GT reduced to the median
    /// of its valid pixels in each prediction pixel's footprint) or `gt` (the prediction upsampled nearest).
    #[arg(long, value_enum, default_value = "pred")]
    pub at: AtGrid,
    /// Write AbsRel heat maps per view and the histogram of per-frame AbsRel into this folder.
    #[arg(long)]
    pub figures: Option<PathBuf>,
    /// Print one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// The grid of `eval depth --at`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum AtGrid {
    /// The prediction's grid.
    Pred,
    /// The GT's grid.
    Gt,
}

/// `eval pose`.
#[derive(Args)]
pub struct PoseArgs {
    /// The data set (or model) with the predicted poses.
    #[arg(long)]
    pub pred: PathBuf,
    /// The data set with the GT poses.
    #[arg(long)]
    pub gt: PathBuf,
    /// Evaluate on the frames both have (warned) instead of failing on frames missing from the prediction.
    #[arg(long)]
    pub allow_missing: bool,
    /// Print one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// `eval mesh`.
#[derive(Args)]
pub struct MeshArgs {
    /// Predicted mesh (PLY).
    #[arg(long)]
    pub pred: PathBuf,
    /// GT mesh (PLY), or a data set with a GT mesh.
    #[arg(long)]
    pub gt: PathBuf,
    /// Surface samples per mesh.
    #[arg(long, default_value_t = 200_000)]
    pub samples: usize,
    /// Thresholds of precision / recall / F1 (metres, comma-separated).
    #[arg(long, default_value = "0.0025,0.005", value_delimiter = ',')]
    pub thresholds: Vec<f64>,
    /// Seed of the sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Object-centric (MobileBrick-style) evaluation: only the predicted triangles whose centroid lies inside the
    /// GT mesh's bounding box, enlarged on every side by this fraction of its diagonal (e.g. 0.02), are scored.
    #[arg(long)]
    pub crop_to_gt: Option<f64>,
    /// Score completeness and recall only over the GT surface that some camera of this data set sees (the
    /// visibility mask of scene-scale benchmarks); accuracy and precision stay against the whole GT.
    #[arg(long)]
    pub visible_from: Option<PathBuf>,
    /// How `--visible-from` finds the visible GT surface: `depth` (a GT sample is seen when it projects into a
    /// frame and agrees with that frame's GT depth), `raycast` (when no GT surface lies before it on the ray from
    /// the camera; needs no depth maps), or `auto` (depth when every posed frame has GT depth of its camera's size).
    #[arg(long, value_enum, default_value = "auto")]
    pub visibility: VisibilityMode,
    /// Absolute part of the depth tolerance of the visibility test (metres).
    #[arg(long, default_value_t = 0.0)]
    pub visible_tol: f64,
    /// Part of the depth tolerance of the visibility test relative to the depth.
    #[arg(long, default_value_t = 0.01)]
    pub visible_tol_rel: f64,
    /// A GT sample counts as visible when at least this many cameras see it (1 = any camera; a TSDF mesh keeps
    /// only surface observed about 3 times, `fuse`'s default weight threshold).
    #[arg(long, default_value_t = 1)]
    pub visible_min_views: usize,
    /// Print one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// The visibility test of `eval mesh --visible-from`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum VisibilityMode {
    /// `depth` when every posed frame has GT depth, else `raycast`.
    Auto,
    /// The frames' GT depth maps.
    Depth,
    /// Ray casts of the GT mesh.
    Raycast,
}

/// `eval nvs`.
#[derive(Args)]
pub struct NvsArgs {
    /// Folder of rendered images named after the GT image stems (.png, .jpg).
    #[arg(long)]
    pub pred: PathBuf,
    /// A data set (its validation views when it has a split) or a folder of GT images.
    #[arg(long)]
    pub gt: PathBuf,
    /// Frames of a data set to evaluate (default: val when the data set has a split, else all).
    #[arg(long, value_enum)]
    pub split: Option<crate::values::SplitArg>,
    /// Print one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// `eval stereo`.
#[derive(Args)]
pub struct StereoArgs {
    /// Predicted disparity (.pfm, .exr, .npy, or .png with raw values); inf / NaN / negative = invalid.
    #[arg(long)]
    pub disp: PathBuf,
    /// GT disparity (.pfm with inf = unknown, or .png with 0 = unknown).
    #[arg(long)]
    pub gt: PathBuf,
    /// Factor from stored GT values to pixels of the predicted disparity.
    #[arg(long, default_value_t = 1.0)]
    pub gt_scale: f64,
    /// Write the error heat map (0..4 px, turbo; black = unknown GT) to this PNG.
    #[arg(long)]
    pub figure: Option<PathBuf>,
    /// Print one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// `eval dist`.
#[derive(Args)]
pub struct DistArgs {
    /// Sample a: a text file of numbers, a JSON array, or the JSON output of `eval depth` (per-frame values).
    #[arg(long)]
    pub a: PathBuf,
    /// Sample b (the reference), same formats.
    #[arg(long)]
    pub b: PathBuf,
    /// Key of the per-frame value taken from `eval depth` JSON files.
    #[arg(long, default_value = "absrel")]
    pub key: String,
    /// Print one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs `nevstereo eval`.
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    match &args.kind {
        EvalKind::Depth(a) => run_depth(a),
        EvalKind::Pose(a) => run_pose(a),
        EvalKind::Mesh(a) => run_mesh(a),
        EvalKind::Nvs(a) => run_nvs(a),
        EvalKind::Stereo(a) => run_stereo(a),
        EvalKind::Dist(a) => run_dist(a),
        EvalKind::Run(a) => run_run(a),
    }
}

fn emit(json: bool, v: &Value, table: &[(&str, String)]) {
    if json {
        println!("{v}");
    } else {
        for (k, s) in table {
            println!("{k:<20} {s}");
        }
    }
}

fn load_scene(p: &Path) -> anyhow::Result<Scene> {
    read_scene(p).with_context(|| format!("reading the data set {}", p.display()))
}

fn frames_of(scene: &Scene, split: &str) -> anyhow::Result<Vec<usize>> {
    Ok(match split {
        "all" => (0..scene.frames.len()).collect(),
        "train" => scene.train_indices(),
        "val" => {
            if scene.split.is_none() {
                bail!("{}: --split val, but the data set has no split", scene.root.display());
            }
            scene.val_indices()
        }
        other => bail!("unknown split '{other}' (expected all, train or val)"),
    })
}

fn run_depth(a: &DepthArgs) -> anyhow::Result<()> {
    let scene = load_scene(&a.gt)?;
    let idx = frames_of(&scene, a.split.as_str())?;
    let idx: Vec<usize> = idx.into_iter().filter(|&i| scene.frames[i].depth_gt.is_some()).collect();
    if idx.is_empty() {
        bail!("{}: no frame with GT depth to evaluate (split {})", a.gt.display(), a.split);
    }
    let use_gt = a.pred == "gt";
    let pred_dir = PathBuf::from(&a.pred);
    if !use_gt && !pred_dir.is_dir() {
        bail!("--pred {}: not a folder of depth maps (or `gt`)", a.pred);
    }
    let missing: Vec<String> = if use_gt {
        vec![]
    } else {
        idx.iter().map(|&i| scene.frames[i].stem()).filter(|s| image_io::find_depth(&pred_dir, s).is_none()).collect()
    };
    if !missing.is_empty() {
        bail!(
            "--pred {}: no depth map (.exr, .pfm, .npy or .png) for {} of {} frames: {}",
            pred_dir.display(),
            missing.len(),
            idx.len(),
            missing.join(", ")
        );
    }
    let cfg = depth::DepthConfig { min_depth: a.min_depth, max_depth: a.max_depth };
    let at = match a.at {
        AtGrid::Pred => depth::EvalGrid::Pred,
        AtGrid::Gt => depth::EvalGrid::Gt,
    };
    let mut resampled: Vec<depth::Resampling> = Vec::new();
    let mut frames = Vec::new();
    // a frame that cannot be read or scored (unreadable, wrong kind, no valid pixel) is an invalid frame
    // (0% valid, listed with its reason), not the end of the evaluation
    let mut failed: Vec<(String, String)> = Vec::new();
    for &i in &idx {
        let f = &scene.frames[i];
        let scored =
            (|| -> anyhow::Result<(depth::FrameDepthMetrics, Option<depth::Resampling>, DepthMap, DepthMap)> {
                let gt = nevstereo_io::load_depth_gt(&scene, i)
                    .with_context(|| format!("reading the GT depth of frame {}", f.name))?
                    .context("GT depth vanished")?;
                let pred = if use_gt {
                    gt.clone()
                } else {
                    let p = image_io::find_depth(&pred_dir, &f.stem()).context("depth map vanished")?;
                    image_io::read_depth(&p, a.pred_png_scale).with_context(|| format!("reading {}", p.display()))?
                };
                let (pred, gt, how) = depth::common_grid(&f.stem(), &pred, &gt, at)?;
                let m = depth::frame_depth_metrics(&f.stem(), &pred, &gt, &cfg)?;
                Ok((m, how, pred, gt))
            })();
        let (m, how, pred, gt) = match scored {
            Ok(r) => r,
            Err(e) => {
                failed.push((f.stem(), format!("{e:#}")));
                continue;
            }
        };
        resampled.extend(how);
        if let Some(dir) = &a.figures {
            let map = depth::absrel_map(&pred, &gt)?;
            let p = dir.join(format!("absrel_{}.png", f.stem()));
            image_io::write_preview(&p, &map, Some(0.0), Some(0.2))
                .with_context(|| format!("writing {}", p.display()))?;
        }
        frames.push(m);
    }
    let failed_list = || failed.iter().map(|(n, r)| format!("{n}: {r}")).collect::<Vec<_>>().join("; ");
    if frames.is_empty() {
        bail!("no frame could be scored ({} of {} failed): {}", failed.len(), idx.len(), failed_list());
    }
    if !failed.is_empty() {
        eprintln!(
            "warning: eval depth: {} of {} frames failed and are scored as invalid (0% valid): {}",
            failed.len(),
            idx.len(),
            failed_list()
        );
    }
    let mut m = depth::aggregate(frames)?;
    // the failed frames count as 0% valid in the mean valid fraction
    m.valid_fraction *= m.n_frames as f64 / (m.n_frames + failed.len()) as f64;
    if let Some(dir) = &a.figures {
        let vals: Vec<f64> = m.frames.iter().map(|f| f.metric.absrel).collect();
        let (img, _) = figures::histogram_image(&vals, &figures::HistogramStyle::default())?;
        let p = dir.join("absrel_hist.png");
        image_io::write_png8(&p, &img).with_context(|| format!("writing {}", p.display()))?;
    }
    let mut v = serde_json::to_value(&m)?;
    let grid = match resampled.first() {
        None => "every prediction has its GT's size".to_string(),
        Some(r) => {
            let sizes: std::collections::BTreeSet<(&str, &str)> =
                resampled.iter().map(|r| (r.pred_size.as_str(), r.gt_size.as_str())).collect();
            let line = format!(
                "{} of {} frames evaluated {}{}",
                resampled.len(),
                m.n_frames,
                r.method,
                if sizes.len() > 1 {
                    format!(" (sizes differ between frames: {} pairs)", sizes.len())
                } else {
                    String::new()
                }
            );
            eprintln!("eval depth: {line}");
            line
        }
    };
    v["failed_frames"] =
        json!(failed.iter().map(|(n, r)| json!({"name": n, "valid_fraction": 0.0, "reason": r})).collect::<Vec<_>>());
    v["grid"] = json!({
        "at": if resampled.is_empty() { "same size" } else if at == depth::EvalGrid::Pred { "pred" } else { "gt" },
        "resampled_frames": resampled.len(),
        "method": grid,
    });
    let s = &m.median_scaled;
    emit(
        a.json,
        &v,
        &[
            ("frames", format!("{} scored, {} failed (invalid)", m.n_frames, failed.len())),
            ("grid", grid.clone()),
            ("absrel", format!("{:.5}   (median-scaled {:.5})", m.metric.absrel, s.absrel)),
            ("rmse", format!("{:.5} m (median-scaled {:.5})", m.metric.rmse, s.rmse)),
            ("delta_1_05", format!("{:.4}   (median-scaled {:.4})", m.metric.delta_1_05, s.delta_1_05)),
            ("delta_1_25", format!("{:.4}   (median-scaled {:.4})", m.metric.delta_1_25, s.delta_1_25)),
            ("valid_fraction", format!("{:.4}", m.valid_fraction)),
        ],
    );
    Ok(())
}

fn run_pose(a: &PoseArgs) -> anyhow::Result<()> {
    let pred = load_scene(&a.pred)?;
    let gt = load_scene(&a.gt)?;
    let (mut pp, mut gp, mut missing) = (Vec::new(), Vec::new(), Vec::new());
    for f in &gt.frames {
        let Some(g) = f.pose else { continue };
        match pred.frame_index(&f.name).and_then(|i| pred.frames[i].pose) {
            Some(p) => {
                pp.push(p);
                gp.push(g);
            }
            None => missing.push(f.name.clone()),
        }
    }
    if !missing.is_empty() {
        let msg = format!(
            "{}: no pose for {} of {} GT frames: {}",
            a.pred.display(),
            missing.len(),
            gt.frames.len(),
            missing.join(", ")
        );
        if !a.allow_missing {
            bail!("{msg} (use --allow-missing to evaluate the others)");
        }
        tracing::warn!("{msg}; evaluating the {} others", pp.len());
    }
    let m = pose::pose_metrics(&pp, &gp)?;
    let mut v = serde_json::to_value(&m)?;
    v["missing"] = json!(missing);
    emit(
        a.json,
        &v,
        &[
            ("views", format!("{} ({} missing)", m.n_views, missing.len())),
            ("ate_sim3", format!("{:.6} (scale {:.5})", m.ate_sim3, m.sim3_scale)),
            ("ate_se3", format!("{:.6}", m.ate_se3)),
            ("rpe_trans", format!("{:.6}", m.rpe_trans)),
            ("rpe_rot", format!("{:.4} deg", m.rpe_rot)),
            ("rot_err", format!("{:.4} deg mean, {:.4} median", m.rot_err_mean, m.rot_err_median)),
            ("auc_30", format!("{:.4}", m.auc_30)),
        ],
    );
    Ok(())
}

fn run_mesh(a: &MeshArgs) -> anyhow::Result<()> {
    let gt_path = if a.gt.is_dir() {
        load_scene(&a.gt)?.gt_mesh.with_context(|| format!("{}: the data set has no GT mesh", a.gt.display()))?
    } else {
        a.gt.clone()
    };
    let mut pred =
        ply::read_mesh(&a.pred).with_context(|| format!("reading the predicted mesh {}", a.pred.display()))?;
    let gt = ply::read_mesh(&gt_path).with_context(|| format!("reading the GT mesh {}", gt_path.display()))?;
    let mut crop_info = None;
    if let Some(margin) = a.crop_to_gt {
        if !(margin.is_finite() && margin >= 0.0) {
            bail!("--crop-to-gt {margin}: the margin must be a fraction >= 0 of the GT's bounding-box diagonal");
        }
        let (lo, hi) = mesh::mesh_bounds(&gt);
        let m = margin * (hi - lo).norm();
        let (lo, hi) = (lo.add_scalar(-m), hi.add_scalar(m));
        let before = pred.faces.len();
        pred = mesh::crop_to_box(&pred, lo, hi);
        if pred.faces.is_empty() {
            bail!(
                "{}: no predicted triangle lies inside the GT's bounding box (--crop-to-gt {margin})",
                a.pred.display()
            );
        }
        crop_info = Some(json!({
            "crop_to_gt": margin, "crop_box": [[lo.x, lo.y, lo.z], [hi.x, hi.y, hi.z]],
            "pred_faces": before, "pred_faces_in_box": pred.faces.len(),
        }));
    }
    let cfg = mesh::MeshConfig { samples: a.samples, thresholds: a.thresholds.clone(), seed: a.seed };
    let what = || format!("evaluating {} against {}", a.pred.display(), gt_path.display());
    let (m, vis_info) = match &a.visible_from {
        None => (mesh::mesh_metrics(&pred, &gt, &cfg).with_context(what)?, None),
        Some(data) => {
            let scene = load_scene(data)?;
            let tol = mesh::VisibilityTolerance { abs: a.visible_tol, rel: a.visible_tol_rel };
            let mut cams = vec![];
            let mut depths = vec![];
            for (i, f) in scene.frames.iter().enumerate() {
                let Some(pose) = f.pose else { continue };
                let cam = scene.pinhole(i);
                let d = if a.visibility == VisibilityMode::Raycast {
                    None
                } else {
                    nevstereo_io::load_depth_gt(&scene, i)
                        .with_context(|| format!("reading the GT depth of frame {}", f.name))?
                        .filter(|d| d.width == cam.width && d.height == cam.height)
                };
                cams.push((cam, pose));
                depths.push(d);
            }
            if cams.is_empty() {
                bail!("--visible-from {}: no frame has a pose", data.display());
            }
            let all_depth = depths.iter().all(|d| d.is_some());
            let use_depth = match a.visibility {
                VisibilityMode::Depth if !all_depth => bail!(
                    "--visible-from {} --visibility depth: {} of {} posed frames have no GT depth of their camera's size",
                    data.display(),
                    depths.iter().filter(|d| d.is_none()).count(),
                    depths.len()
                ),
                VisibilityMode::Depth => true,
                VisibilityMode::Auto => all_depth,
                VisibilityMode::Raycast => false,
            };
            let views: Vec<mesh::VisibilityView> = if use_depth {
                cams.iter()
                    .zip(&depths)
                    .filter_map(|((cam, pose), d)| d.as_ref().map(|depth| mesh::VisibilityView { cam, pose, depth }))
                    .collect()
            } else {
                vec![]
            };
            let vis = if use_depth { mesh::Visibility::Depth(&views) } else { mesh::Visibility::Raycast(&cams) };
            let m = mesh::mesh_metrics_visible(&pred, &gt, vis, tol, a.visible_min_views, &cfg).with_context(what)?;
            let info = json!({
                "visible_from": data, "visibility": if use_depth { "depth" } else { "raycast" },
                "cameras": cams.len(), "visible_tol": a.visible_tol, "visible_tol_rel": a.visible_tol_rel,
                "visible_min_views": a.visible_min_views,
            });
            (m, Some(info))
        }
    };
    let mut v = serde_json::to_value(&m)?;
    let mut table = vec![
        ("accuracy", format!("{:.6}", m.accuracy)),
        ("completeness", format!("{:.6}", m.completeness)),
        ("chamfer", format!("{:.6}", m.chamfer)),
    ];
    for (k, f) in &m.f1 {
        table.push(("f1", format!("{f:.4} at {k} (precision {:.4}, recall {:.4})", m.precision[k], m.recall[k])));
    }
    table.push((
        "samples",
        format!("{} predicted, {} GT, measured to the other mesh's triangles", m.pred_samples, m.gt_samples),
    ));
    if let (Some(info), Some(vf)) = (vis_info, m.gt_visible_fraction) {
        table.push((
            "visible_gt",
            format!(
                "{:.2}% of the GT samples, seen by at least {} of {} cameras ({}, tolerance {} m + {} x depth)",
                100.0 * vf,
                a.visible_min_views.max(1),
                info["cameras"],
                info["visibility"].as_str().unwrap_or_default(),
                a.visible_tol,
                a.visible_tol_rel
            ),
        ));
        if let (Some(o), Value::Object(i)) = (v.as_object_mut(), info) {
            o.extend(i);
        }
    }
    if let Some(Value::Object(c)) = crop_info {
        table.push((
            "crop",
            format!("{} of {} predicted faces inside the GT's bounding box", c["pred_faces_in_box"], c["pred_faces"]),
        ));
        if let Some(o) = v.as_object_mut() {
            o.extend(c);
        }
    }
    emit(a.json, &v, &table);
    Ok(())
}

fn find_image(dir: &Path, stem: &str) -> Option<PathBuf> {
    ["png", "jpg", "jpeg", "PNG", "JPG"].iter().map(|e| dir.join(format!("{stem}.{e}"))).find(|p| p.is_file())
}

fn run_nvs(a: &NvsArgs) -> anyhow::Result<()> {
    let scene = load_scene(&a.gt)?;
    let split: String = match a.split {
        Some(s) => s.as_str().into(),
        None if scene.split.is_some() => "val".into(),
        None => "all".into(),
    };
    let idx = frames_of(&scene, &split)?;
    if idx.is_empty() {
        bail!("{}: no frames to evaluate (split {split})", a.gt.display());
    }
    let missing: Vec<String> =
        idx.iter().map(|&i| scene.frames[i].stem()).filter(|s| find_image(&a.pred, s).is_none()).collect();
    if !missing.is_empty() {
        bail!(
            "--pred {}: no rendered image for {} of {} views: {}",
            a.pred.display(),
            missing.len(),
            idx.len(),
            missing.join(", ")
        );
    }
    let mut views = Vec::new();
    let (mut ps, mut ss) = (Vec::new(), Vec::new());
    for &i in &idx {
        let f = &scene.frames[i];
        let gt = image_io::read_rgb(&f.image).with_context(|| format!("reading the GT image {}", f.image.display()))?;
        let p = find_image(&a.pred, &f.stem()).context("image vanished")?;
        let pred = image_io::read_rgb(&p).with_context(|| format!("reading {}", p.display()))?;
        let m = nvs::nvs_metrics(&pred, &gt).with_context(|| format!("view {}", f.name))?;
        ps.push(m.psnr);
        ss.push(m.ssim);
        views.push(json!({"name": f.name, "psnr": m.psnr, "ssim": m.ssim}));
    }
    let (psnr, ssim) = (nevstereo_eval::mean(&ps), nevstereo_eval::mean(&ss));
    let v = json!({"psnr": psnr, "ssim": ssim, "n_views": idx.len(), "split": split, "views": views});
    emit(
        a.json,
        &v,
        &[
            ("views", format!("{} ({split})", idx.len())),
            ("psnr", format!("{psnr:.3} dB")),
            ("ssim", format!("{ssim:.4}")),
        ],
    );
    Ok(())
}

/// Reads a disparity map with its raw values (no unit conversion).
fn read_disparity(p: &Path) -> anyhow::Result<Image<f32>> {
    image_io::read_disparity(p, Some(1.0)).with_context(|| format!("reading the disparity map {}", p.display()))
}

fn run_stereo(a: &StereoArgs) -> anyhow::Result<()> {
    let pred = read_disparity(&a.disp)?;
    let gt = read_disparity(&a.gt)?;
    let cfg = stereo::StereoConfig { gt_scale: a.gt_scale };
    let m = stereo::stereo_metrics(&pred, &gt, &cfg)
        .with_context(|| format!("comparing {} with {}", a.disp.display(), a.gt.display()))?;
    if let Some(p) = &a.figure {
        let mut e = stereo::disparity_error_map(&pred, &gt, &cfg)?;
        e.data.iter_mut().for_each(|v| {
            if v.is_infinite() {
                *v = 4.0; // invalid predictions show as the worst error
            }
        });
        image_io::write_preview(p, &e, Some(0.0), Some(4.0)).with_context(|| format!("writing {}", p.display()))?;
    }
    let v = serde_json::to_value(&m)?;
    emit(
        a.json,
        &v,
        &[
            ("bad_0_5", format!("{:.2} %", m.bad_0_5)),
            ("bad_1", format!("{:.2} %", m.bad_1)),
            ("bad_2", format!("{:.2} %", m.bad_2)),
            ("bad_4", format!("{:.2} %", m.bad_4)),
            ("invalid", format!("{:.2} % (counted as bad)", m.invalid)),
            ("epe", format!("{:.4} px", m.epe)),
            ("valid_gt_pixels", m.valid_gt_pixels.to_string()),
        ],
    );
    Ok(())
}

/// Reads a sample: JSON (an array of numbers, or an object with `frames: [{key: value}]`), else text numbers.
fn read_values(p: &Path, key: &str) -> anyhow::Result<Vec<f64>> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    let t = text.trim_start();
    if t.starts_with('[') || t.starts_with('{') {
        let v: Value = serde_json::from_str(t).with_context(|| format!("{}: invalid JSON", p.display()))?;
        let arr = match &v {
            Value::Array(a) => a.clone(),
            Value::Object(o) => match o.get("frames") {
                Some(Value::Array(fr)) => fr.iter().map(|f| f.get(key).cloned().unwrap_or(Value::Null)).collect(),
                _ => bail!("{}: JSON object without a `frames` array", p.display()),
            },
            _ => bail!("{}: expected a JSON array or object", p.display()),
        };
        return arr
            .iter()
            .enumerate()
            .map(|(i, x)| {
                x.as_f64().with_context(|| format!("{}: value {i} ({x}) is not a number (key {key})", p.display()))
            })
            .collect();
    }
    let mut out = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("");
        for tok in line.split(|c: char| c.is_whitespace() || c == ',').filter(|s| !s.is_empty()) {
            out.push(
                tok.parse::<f64>().with_context(|| format!("{}:{}: '{tok}' is not a number", p.display(), ln + 1))?,
            );
        }
    }
    Ok(out)
}

fn run_dist(a: &DistArgs) -> anyhow::Result<()> {
    let va = read_values(&a.a, &a.key)?;
    let vb = read_values(&a.b, &a.key)?;
    let s =
        dist::dist_stats(&va, &vb).with_context(|| format!("comparing {} with {}", a.a.display(), a.b.display()))?;
    let v = serde_json::to_value(&s)?;
    emit(
        a.json,
        &v,
        &[
            ("n", format!("{} vs {}", s.n_a, s.n_b)),
            ("ks", format!("{:.5}", s.ks)),
            ("wasserstein", format!("{:.6}", s.wasserstein)),
            ("median_diff", format!("{:.6} ({:.6} vs {:.6})", s.median_diff, s.median_a, s.median_b)),
            ("std", format!("{:.6} vs {:.6}", s.std_a, s.std_b)),
        ],
    );
    Ok(())
}
