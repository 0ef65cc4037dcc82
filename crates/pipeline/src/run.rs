//! `nevstereo run`: the stages of SPEC.md section 1 in order, each in its own folder with a manifest.

use crate::config::RunConfig;
use crate::report::Report;
use crate::stage::{StageRecord, StageSpec, data_key, run_stage};
use anyhow::{Context, Result, bail};
use nalgebra::Vector3;
use nevstereo_field::{TrainOptions, TrainView, TrainedField};
use nevstereo_geom::{DepthMap, DepthPrior, Image, Pinhole, Pose, ViewRenderer};
use nevstereo_io::{Scene, image_io};
use nevstereo_stereo::rig::Rotation;
use nevstereo_stereo::{Matcher, Sgm};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The stages, in order (SPEC.md section 1 / the paper's Table 8), with `ingest` first.
pub const STAGES: [&str; 11] = [
    "ingest",
    "sfm",
    "coarse_field",
    "r1_pairs",
    "r1_stereo",
    "mvcg",
    "completion",
    "refined_field",
    "r2_pairs",
    "r2_stereo",
    "tsdf_mesh",
];

/// Options of a run that are not part of the configuration.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Rerun this stage and every later one even when finished.
    pub from: Option<String>,
    /// Stop after this stage.
    pub until: Option<String>,
    /// Progress bars.
    pub progress: bool,
}

/// What the stages leave for the next ones.
struct Ctx<'a> {
    out: &'a Path,
    opts: &'a RunOptions,
    records: Vec<StageRecord>,
    keys: BTreeMap<String, String>,
    dirs: BTreeMap<String, PathBuf>,
    force: bool,
}

impl Ctx<'_> {
    fn stage(
        &mut self,
        name: &str,
        config: serde_json::Value,
        inputs: &[&str],
        work: impl FnOnce(&Path, &mut Vec<String>) -> Result<()>,
    ) -> Result<bool> {
        let index = STAGES.iter().position(|s| *s == name).unwrap_or(99);
        if self.opts.from.as_deref() == Some(name) {
            self.force = true;
        }
        let mut ins = BTreeMap::new();
        for i in inputs {
            ins.insert(i.to_string(), self.keys.get(*i).cloned().unwrap_or_default());
        }
        let spec = StageSpec { index, name, config, inputs: ins };
        let (dir, rec, key) = run_stage(self.out, &spec, self.force, work)?;
        self.records.push(rec);
        self.keys.insert(name.to_string(), key);
        self.dirs.insert(name.to_string(), dir);
        Ok(self.opts.until.as_deref() == Some(name))
    }
    fn dir(&self, name: &str) -> &Path {
        &self.dirs[name]
    }
}

/// Per-view facts of a stereo pair, kept in `pairs.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PairInfo {
    pub name: String,
    pub camera: Pinhole,
    pub view_camera: Pinhole,
    pub rotation: Rotation,
    pub baseline: f64,
    pub z_ref: f64,
    pub z_ref_source: String,
    pub max_disp: u32,
}

fn json<T: Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or(serde_json::Value::Null)
}

fn write_json(path: &Path, v: &impl Serialize) -> Result<()> {
    nevstereo_io::write_atomic(path, &serde_json::to_vec_pretty(v)?)?;
    Ok(())
}

fn stem_of(name: &str) -> String {
    Path::new(name).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| name.to_string())
}

/// Loads the posed scene a stage works on and checks it.
fn load_scene(dir: &Path) -> Result<Scene> {
    let s = nevstereo_io::read_scene(dir).with_context(|| format!("reading {}", dir.display()))?;
    if !s.has_poses() {
        bail!("{}: the scene has frames without poses", dir.display());
    }
    Ok(s)
}

fn poses_of(scene: &Scene) -> Vec<Pose> {
    scene.frames.iter().map(|f| f.pose.unwrap_or_default()).collect()
}

/// Reads `<dir>/<stem>.exr` for every frame.
fn read_depths(dir: &Path, scene: &Scene) -> Result<Vec<DepthMap>> {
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

fn write_depth_set(dir: &Path, name: &str, d: &DepthMap, previews: bool) -> Result<()> {
    let stem = stem_of(name);
    image_io::write_depth_exr(&dir.join(format!("{stem}.exr")), d)?;
    if previews {
        image_io::write_preview(&dir.join("preview").join(format!("{stem}.png")), d, None, None)?;
    }
    Ok(())
}

/// The training views of a scene (RGB from disk), with optional depth priors.
fn train_views(scene: &Scene, idx: &[usize], priors: Option<&[(DepthMap, Image<f32>)]>) -> Result<Vec<TrainView>> {
    idx.par_iter()
        .map(|&i| {
            let rgb = nevstereo_io::load_rgb(scene, i)?;
            let cam = scene.pinhole(i);
            Ok(TrainView {
                cam,
                pose: scene.frames[i].pose.unwrap_or_default(),
                rgb,
                depth_prior: priors.map(|p| p[i].clone()),
            })
        })
        .collect()
}

fn train_field(
    scene: &Scene,
    cfg: &RunConfig,
    progress: bool,
    priors: Option<&[(DepthMap, Image<f32>)]>,
    dir: &Path,
    notes: &mut Vec<String>,
) -> Result<TrainedField> {
    let train_idx = scene.train_indices();
    let val_idx = scene.val_indices();
    let views = train_views(scene, &train_idx, priors)?;
    let val = train_views(scene, &val_idx, None)?;
    let field = nevstereo_field::train(
        &views,
        &val,
        &cfg.field,
        TrainOptions { progress, resume: None },
        &mut nevstereo_field::NoCallbacks,
    )?;
    field.save(&dir.join("field"))?;
    notes.push(format!("{} training views, {} held out, {} iterations", views.len(), val.len(), cfg.field.iters));
    // held-out renders for the NVS metrics, and the field's own depth for every view
    let renders: Vec<_> = (0..scene.frames.len())
        .into_par_iter()
        .map(|i| (i, field.render_view(&scene.pinhole(i), &scene.frames[i].pose.unwrap_or_default())))
        .collect();
    for (i, r) in renders {
        let f = &scene.frames[i];
        write_depth_set(&dir.join("depth"), &f.name, &r.depth, false)?;
        if val_idx.contains(&i) {
            image_io::write_rgb_png(&dir.join("val").join(format!("{}.png", f.stem())), &r.rgb)?;
        }
    }
    Ok(field)
}

/// Renders a rectified pair at every camera of `scene` into `dir` (`<stem>_left.png`, `<stem>_right.png`,
/// `field_depth/<stem>.exr`, `pairs.json`).
pub fn render_pairs(
    scene: &Scene,
    renderer: &dyn ViewRenderer,
    cfg: &nevstereo_stereo::rig::PairConfig,
    priors: Option<&[(DepthMap, Image<f32>)]>,
    dir: &Path,
    notes: &mut Vec<String>,
) -> Result<()> {
    let poses = poses_of(scene);
    // sparse points seen in each view (their tracks)
    let mut seen: Vec<Vec<Vector3<f64>>> = vec![vec![]; scene.frames.len()];
    if let Some(pts) = &scene.points {
        for p in &pts.points {
            for (fi, _) in &p.track {
                if *fi < seen.len() {
                    seen[*fi].push(p.xyz);
                }
            }
        }
    }
    let infos: Vec<PairInfo> = (0..scene.frames.len())
        .into_par_iter()
        .map(|i| -> Result<PairInfo> {
            let f = &scene.frames[i];
            let others: Vec<Pose> = poses.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, p)| *p).collect();
            let pts = (!seen[i].is_empty()).then_some(seen[i].as_slice());
            let prior = priors.map(|p| DepthPrior { depth: p[i].0.clone(), sigma: p[i].1.clone() });
            let pair = nevstereo_stereo::rig::synthesize_pair_with_prior(
                renderer,
                &scene.pinhole(i),
                &poses[i],
                &others,
                pts,
                prior.as_ref(),
                cfg,
            )
            .with_context(|| format!("rendering the stereo pair of {}", f.name))?;
            let stem = f.stem();
            image_io::write_rgb_png(&dir.join(format!("{stem}_left.png")), &pair.left.rgb)?;
            image_io::write_rgb_png(&dir.join(format!("{stem}_right.png")), &pair.right)?;
            write_depth_set(&dir.join("field_depth"), &f.name, &pair.to_view(&pair.left.depth), false)?;
            Ok(PairInfo {
                name: f.name.clone(),
                camera: pair.camera,
                view_camera: pair.view_camera,
                rotation: pair.rotation,
                baseline: pair.baseline,
                z_ref: pair.z_ref,
                z_ref_source: pair.z_ref_source,
                max_disp: pair.max_disp,
            })
        })
        .collect::<Result<_>>()?;
    let rotated = infos.iter().filter(|p| p.rotation != Rotation::R0).count();
    notes.push(format!("{} pairs ({} with a rotated shift direction)", infos.len(), rotated));
    write_json(&dir.join("pairs.json"), &infos)
}

fn match_pairs(scene: &Scene, pairs_dir: &Path, cfg: &RunConfig, dir: &Path, notes: &mut Vec<String>) -> Result<()> {
    let infos: Vec<PairInfo> = serde_json::from_slice(&std::fs::read(pairs_dir.join("pairs.json"))?)?;
    let matcher: Box<dyn Matcher> = match cfg.matcher.kind.as_str() {
        "sgm" => Box::new(Sgm::new(cfg.matcher.sgm.clone())),
        "onnx" => {
            let m = cfg.matcher.model.as_ref().context(
                "matcher.kind = \"onnx\" needs matcher.model = \"path/to/model.onnx\" (for example an exported FoundationStereo)",
            )?;
            Box::new(nevstereo_stereo::OnnxMatcher::new(m, Default::default())?)
        }
        k => bail!("unknown matcher '{k}' (sgm, onnx)"),
    };
    let mut valid = 0usize;
    let mut total = 0usize;
    let mut border = 0usize;
    for (i, f) in scene.frames.iter().enumerate() {
        let info = infos.iter().find(|p| p.name == f.name).with_context(|| format!("no stereo pair for {}", f.name))?;
        let stem = f.stem();
        let left = image_io::read_rgb(&pairs_dir.join(format!("{stem}_left.png")))?;
        let right = image_io::read_rgb(&pairs_dir.join(format!("{stem}_right.png")))?;
        let mut disp = matcher
            .compute(&left, &right, info.max_disp)
            .with_context(|| format!("matching the pair of {}", f.name))?;
        // the renderer's depth of the left view says which matches fall outside the right image
        let fd = pairs_dir.join("field_depth").join(format!("{stem}.exr"));
        let field_depth = image_io::read_depth_sized(&fd, None, info.view_camera.width, info.view_camera.height)
            .with_context(|| format!("reading {}", fd.display()))?;
        border += nevstereo_stereo::invalidate_outside_right(
            &mut disp,
            &info.rotation.from_view(&field_depth),
            info.camera.fx,
            info.baseline,
        );
        let depth = info.rotation.to_view(
            &nevstereo_stereo::disparity_to_depth(&disp, info.camera.fx, info.baseline, cfg.matcher.use_filled),
            info.view_camera.width,
            info.view_camera.height,
        );
        let c = scene.pinhole(i);
        if depth.width != c.width || depth.height != c.height {
            bail!("{}: stereo depth is {}x{}, the camera {}x{}", f.name, depth.width, depth.height, c.width, c.height);
        }
        valid += depth.data.iter().filter(|&&d| DepthMap::valid_depth(d)).count();
        total += depth.data.len();
        write_depth_set(dir, &f.name, &depth, true)?;
    }
    notes.push(format!(
        "matcher {}, {:.1}% of pixels with depth ({:.1}% dropped: their match lies outside the right image)",
        matcher.name(),
        100.0 * valid as f64 / total.max(1) as f64,
        100.0 * border as f64 / total.max(1) as f64
    ));
    Ok(())
}

/// Robust scene extent: diagonal of the 2-98 percentile box of back-projected depth points (subsampled).
fn depth_extent(scene: &Scene, depths: &[DepthMap]) -> Option<(f64, f64, f64)> {
    let mut xs = [vec![], vec![], vec![]];
    let mut zs = vec![];
    for (i, d) in depths.iter().enumerate() {
        let c = scene.pinhole(i);
        let pose = scene.frames[i].pose.unwrap_or_default();
        for y in (0..d.height).step_by(4) {
            for x in (0..d.width).step_by(4) {
                let z = d.get(x, y, 0);
                if DepthMap::valid_depth(z) {
                    let p = pose.transform_point(&c.unproject_pixel(x, y, z as f64));
                    for k in 0..3 {
                        xs[k].push(p[k]);
                    }
                    zs.push(z as f64);
                }
            }
        }
    }
    if zs.len() < 10 {
        return None;
    }
    let pct = |v: &mut Vec<f64>, p: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * p) as usize]
    };
    let mut diag = 0.0;
    for v in xs.iter_mut() {
        let (a, b) = (pct(v, 0.02), pct(v, 0.98));
        diag += (b - a) * (b - a);
    }
    let zmax = pct(&mut zs, 0.999);
    let zmin = pct(&mut zs, 0.0);
    Some((diag.sqrt(), zmin, zmax))
}

fn tsdf_config(
    stage: &crate::config::FusionStageConfig,
    scene: &Scene,
    depths: &[DepthMap],
) -> Result<(nevstereo_fusion::TsdfConfig, f64)> {
    let (extent, zmin, zmax) = depth_extent(scene, depths).context(
        "no valid depth to fuse: the depth maps are (almost) empty; if Mv-CG rejected nearly every pixel, the coarse \
         field's stereo pairs are too poor (more views, larger images or more field iterations help)",
    )?;
    let mut t = stage.tsdf.clone();
    t.voxel_size = extent / stage.voxels_per_extent;
    t.min_depth = (zmin * 0.5).max(1e-6);
    t.max_depth = zmax * 1.05;
    Ok((t, extent))
}

/// Runs the pipeline on the data set `input` into `out`.
pub fn run(input: &Path, out: &Path, cfg: &RunConfig, opts: &RunOptions) -> Result<Report> {
    if let Some(s) = opts.from.as_deref().or(opts.until.as_deref())
        && !STAGES.contains(&s)
    {
        bail!("unknown stage '{s}'; the stages are: {}", STAGES.join(", "));
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let t0 = std::time::Instant::now();
    let mut cx = Ctx { out, opts, records: vec![], keys: BTreeMap::new(), dirs: BTreeMap::new(), force: false };
    cx.keys.insert("input".into(), data_key(input));
    let progress = opts.progress;
    let report = Report {
        nevstereo_version: env!("CARGO_PKG_VERSION").into(),
        input: input.display().to_string(),
        preset: cfg.preset.clone(),
        ..Default::default()
    };
    let finish = |cx: Ctx, mut report: Report| -> Result<Report> {
        report.stages = cx.records;
        report.total_seconds = t0.elapsed().as_secs_f64();
        for st in &report.stages {
            for n in &st.notes {
                if let Some(w) = n.strip_prefix("warning") {
                    report.warnings.push(format!("{}: {}", st.name, w.trim_start_matches(':').trim_start()));
                }
            }
        }
        report.write(out)?;
        Ok(report)
    };
    macro_rules! stop_if {
        ($e:expr) => {
            if $e? {
                return finish(cx, report);
            }
        };
    }

    // 0. ingest
    let holdout = cfg.ingest.holdout;
    stop_if!(cx.stage("ingest", json(&cfg.ingest), &["input"], |dir, notes| {
        let (mut scene, n) = crate::data::ingest_scene(input, dir, cfg.ingest.max_width)?;
        notes.extend(n);
        if scene.split.is_none() && holdout > 0 && scene.frames.len() >= 2 * holdout {
            let val: Vec<String> = scene.frames.iter().step_by(holdout).map(|f| f.name.clone()).collect();
            let train = scene.frames.iter().map(|f| f.name.clone()).filter(|n| !val.contains(n)).collect();
            scene.split = Some(nevstereo_io::Split { train, val });
            crate::data::write_layout(&scene, dir)?;
        }
        Ok(())
    }));
    let ingest_dir = cx.dir("ingest").to_path_buf();

    // 1a. SfM (skipped when the data set has poses)
    let ingested = nevstereo_io::read_scene(&ingest_dir)?;
    let has_poses = ingested.has_poses();
    stop_if!(cx.stage("sfm", json(&(&cfg.sfm, has_poses)), &["ingest"], |dir, notes| {
        if has_poses {
            notes.push("the data set has poses: SfM not needed".into());
            return Ok(());
        }
        let r = crate::sfm::run_sfm(&ingest_dir.join("images"), dir, &cfg.sfm)?;
        notes.push(format!("COLMAP registered {} of {} images, {} points", r.registered, r.images, r.points));
        if !r.unregistered.is_empty() {
            notes.push(format!("warning: not registered: {}", r.unregistered.join(", ")));
        }
        // keep the held-out split for the registered images
        let mut s = nevstereo_io::read_scene(dir)?;
        if let Some(sp) = &ingested.split {
            let have = |n: &String| s.frame_index(n).is_some();
            s.split = Some(nevstereo_io::Split {
                train: sp.train.iter().filter(|n| have(n)).cloned().collect(),
                val: sp.val.iter().filter(|n| have(n)).cloned().collect(),
            });
            crate::data::write_layout(&s, dir)?;
        }
        write_json(&dir.join("sfm_report.json"), &r)
    }));
    if let Some(r) = cx.records.last_mut()
        && has_poses
    {
        r.skipped = true;
        r.not_needed = true;
    }
    let scene_dir = if has_poses { ingest_dir.clone() } else { cx.dir("sfm").to_path_buf() };
    let scene = load_scene(&scene_dir)?;

    // 1b. coarse field
    // the coarse field's key leaves out the settings only the depth-guided refined field uses
    let mut coarse_key = json(&cfg.field);
    if let Some(o) = coarse_key.as_object_mut() {
        o.remove("guided_share");
    }
    stop_if!(cx.stage("coarse_field", coarse_key, &["sfm", "ingest"], |dir, notes| {
        train_field(&scene, cfg, progress, None, dir, notes).map(|_| ())
    }));
    let coarse = TrainedField::load(&cx.dir("coarse_field").join("field"))?;

    // 2a/2b. R1 pairs and stereo
    stop_if!(cx.stage("r1_pairs", json(&cfg.pairs), &["coarse_field"], |dir, notes| {
        render_pairs(&scene, &coarse, &cfg.pairs, None, dir, notes)
    }));
    let r1_pairs = cx.dir("r1_pairs").to_path_buf();
    stop_if!(cx.stage("r1_stereo", json(&cfg.matcher), &["r1_pairs"], |dir, notes| {
        match_pairs(&scene, &r1_pairs, cfg, dir, notes)
    }));
    let r1_depth = read_depths(cx.dir("r1_stereo"), &scene)?;

    // 2c. Mv-CG
    stop_if!(cx.stage("mvcg", json(&cfg.mvcg), &["r1_stereo", "coarse_field"], |dir, notes| {
        let views: Vec<nevstereo_mvcg::ViewInput> = (0..scene.frames.len())
            .map(|i| -> Result<_> {
                Ok(nevstereo_mvcg::ViewInput {
                    name: scene.frames[i].name.clone(),
                    camera: scene.pinhole(i),
                    pose: scene.frames[i].pose.unwrap_or_default(),
                    depth: r1_depth[i].clone(),
                    image: Some(nevstereo_io::load_rgb(&scene, i)?),
                })
            })
            .collect::<Result<_>>()?;
        let o = nevstereo_mvcg::run(&views, scene.points.as_ref(), Some(&coarse as &dyn ViewRenderer), &cfg.mvcg)?;
        notes.extend(nevstereo_mvcg::write_outputs(dir, &scene, &o, &cfg.mvcg)?);
        Ok(())
    }));
    let mvcg_dir = cx.dir("mvcg").to_path_buf();
    let mut refined_scene = scene.clone();
    {
        let r = nevstereo_io::colmap::read_text(&mvcg_dir.join("sparse/0"))?;
        for f in refined_scene.frames.iter_mut() {
            let k = r.frame_index(&f.name).with_context(|| format!("Mv-CG output has no pose for {}", f.name))?;
            f.pose = r.frames[k].pose;
        }
    }
    let filtered = read_depths(&mvcg_dir.join("depth"), &scene)?;

    // 2d. completion
    stop_if!(cx.stage(
        "completion",
        json(&(&cfg.completion, &cfg.completion_depth)),
        &["mvcg", "r1_stereo"],
        |dir, notes| {
            let (tsdf, extent) = tsdf_config(&cfg.completion, &refined_scene, &filtered)?;
            let cams: Vec<Pinhole> = (0..scene.frames.len()).map(|i| scene.pinhole(i)).collect();
            let poses = poses_of(&refined_scene);
            let views: Vec<nevstereo_fusion::CompletionView> = (0..scene.frames.len())
                .map(|i| nevstereo_fusion::CompletionView {
                    cam: &cams[i],
                    pose: &poses[i],
                    filtered: &filtered[i],
                    dense: &r1_depth[i],
                })
                .collect();
            let (done, vol) = nevstereo_fusion::complete_views(&views, &tsdf, &cfg.completion_depth)?;
            notes.push(format!("extent {extent:.3}, voxel {:.4}, {} MiB", tsdf.voxel_size, vol.memory_bytes() >> 20));
            let refused = done.iter().filter(|c| c.alignment.is_none()).count();
            if refused > 0 {
                notes.push(format!("warning: affine alignment refused for {refused} views (dense depth used as is)"));
            }
            for (f, c) in scene.frames.iter().zip(&done) {
                let stem = f.stem();
                write_depth_set(&dir.join("depth"), &f.name, &c.depth, true)?;
                image_io::write_exr(&dir.join("sigma").join(format!("{stem}.exr")), &c.sigma)?;
                image_io::write_png8(&dir.join("source").join(format!("{stem}.png")), &c.source)?;
            }
            Ok(())
        }
    ));
    let comp_dir = cx.dir("completion").to_path_buf();
    let priors: Vec<(DepthMap, Image<f32>)> = scene
        .frames
        .iter()
        .map(|f| -> Result<_> {
            let s = f.stem();
            Ok((
                image_io::read_depth(&comp_dir.join("depth").join(format!("{s}.exr")), None)?,
                image_io::read_depth(&comp_dir.join("sigma").join(format!("{s}.exr")), None)?,
            ))
        })
        .collect::<Result<_>>()?;

    // 3a. refined field (depth-guided, refined poses)
    stop_if!(cx.stage("refined_field", json(&cfg.field), &["completion", "mvcg"], |dir, notes| {
        train_field(&refined_scene, cfg, progress, Some(&priors), dir, notes).map(|_| ())
    }));
    let refined = TrainedField::load(&cx.dir("refined_field").join("field"))?;

    // 3b/3c. R2 pairs and stereo
    // R2: left views sampled around their d^, right views around d^ forward-warped from the left (section 9)
    stop_if!(cx.stage(
        "r2_pairs",
        json(&(&cfg.pairs, "depth_guided")),
        &["refined_field", "completion"],
        |dir, notes| {
            notes.push("depth-guided: left views use d^, right views d^ forward-warped from the left".into());
            render_pairs(&refined_scene, &refined, &cfg.pairs, Some(&priors), dir, notes)
        }
    ));
    let r2_pairs = cx.dir("r2_pairs").to_path_buf();
    // the multi-view confidence of the final depth (the voting of Mv-CG, SPEC.md section 7, with the refined poses
    // and the thresholds of `final_confidence`): the TSDF mesh fuses the pixels with at least `min_votes` votes
    // **[defined here]**: the dense maps stay complete, the mesh is not built from the outliers a matcher leaves on
    // textureless or occluded pixels
    let fc = &cfg.final_confidence;
    let vote_cfg = (cfg.mvcg.num_neighbors, fc);
    stop_if!(cx.stage("r2_stereo", json(&(&cfg.matcher, vote_cfg)), &["r2_pairs"], |dir, notes| {
        match_pairs(&refined_scene, &r2_pairs, cfg, dir, notes)?;
        let depth = read_depths(dir, &scene)?;
        let cams: Vec<Pinhole> = (0..scene.frames.len()).map(|i| refined_scene.pinhole(i)).collect();
        let poses = poses_of(&refined_scene);
        let views: Vec<nevstereo_mvcg::VoteView> = (0..depth.len())
            .map(|i| nevstereo_mvcg::VoteView { cam: &cams[i], pose: &poses[i], depth: &depth[i] })
            .collect();
        let conf = nevstereo_mvcg::confidence(&views, refined_scene.points.as_ref(), &cfg.mvcg, fc);
        let (mut kept, mut valid) = (0usize, 0usize);
        for ((f, c), d) in scene.frames.iter().zip(&conf).zip(&depth) {
            let stem = f.stem();
            image_io::write_exr(&dir.join("confidence").join(format!("{stem}.exr")), c)?;
            image_io::write_preview(&dir.join("confidence").join(format!("{stem}.png")), c, Some(0.0), Some(1.0))?;
            valid += d.data.iter().filter(|&&z| DepthMap::valid_depth(z)).count();
            let mask = nevstereo_mvcg::min_votes_mask(c, &cfg.mvcg, fc);
            kept += d.data.iter().zip(&mask).filter(|(z, m)| DepthMap::valid_depth(**z) && **m).count();
        }
        notes.push(format!(
            "multi-view confidence: {:.1}% of the depth pixels have >= {} votes (fused into the mesh)",
            100.0 * kept as f64 / valid.max(1) as f64,
            fc.min_votes
        ));
        Ok(())
    }));
    let final_depth = read_depths(cx.dir("r2_stereo"), &scene)?;
    let confident_depth: Vec<DepthMap> = scene
        .frames
        .iter()
        .zip(&final_depth)
        .map(|(f, d)| -> Result<DepthMap> {
            let c =
                image_io::read_depth(&cx.dir("r2_stereo").join("confidence").join(format!("{}.exr", f.stem())), None)?;
            if !c.same_size(d) {
                bail!("{}: confidence map {}x{} but depth {}x{}", f.name, c.width, c.height, d.width, d.height);
            }
            Ok(nevstereo_mvcg::keep_min_votes(d, &c, &cfg.mvcg, fc))
        })
        .collect::<Result<_>>()?;

    // 3d. TSDF mesh
    stop_if!(cx.stage("tsdf_mesh", json(&(&cfg.mesh, &cfg.final_confidence)), &["r2_stereo", "mvcg"], |dir, notes| {
        let (mut tsdf, extent) = tsdf_config(&cfg.mesh, &refined_scene, &confident_depth)?;
        tsdf.color = true;
        let mut vol = nevstereo_fusion::TsdfVolume::new(tsdf.clone())?;
        let cams: Vec<Pinhole> = (0..scene.frames.len()).map(|i| scene.pinhole(i)).collect();
        let poses = poses_of(&refined_scene);
        let rgbs: Vec<Image<f32>> =
            (0..scene.frames.len()).map(|i| nevstereo_io::load_rgb(&scene, i)).collect::<Result<_, _>>()?;
        let frames: Vec<nevstereo_fusion::DepthFrame> = (0..scene.frames.len())
            .map(|i| nevstereo_fusion::DepthFrame {
                cam: &cams[i],
                pose: &poses[i],
                depth: &confident_depth[i],
                color: Some(&rgbs[i]),
            })
            .collect();
        vol.check_memory(&frames)?;
        for f in &frames {
            vol.integrate(f)?;
        }
        let mesh = nevstereo_fusion::extract_mesh(&vol, &cfg.mesh.mesh);
        let points = nevstereo_fusion::extract_points(&vol, &cfg.mesh.mesh);
        notes.push(format!(
            "extent {extent:.3}, voxel {:.4}: {} vertices, {} faces, {} MiB volume",
            tsdf.voxel_size,
            mesh.vertices.len(),
            mesh.faces.len(),
            vol.memory_bytes() >> 20
        ));
        nevstereo_io::ply::write_mesh(&dir.join("mesh.ply"), &mesh, true)?;
        nevstereo_io::ply::write_points(&dir.join("points.ply"), &points, true)?;
        Ok(())
    }));

    // the products, in the output folder's top level (SPEC.md section 0)
    collect_outputs(&cx, &refined_scene)?;
    finish(cx, report)
}

fn copy_dir(src: &Path, dst: &Path) -> Result<()> {
    std::fs::create_dir_all(dst)?;
    for e in std::fs::read_dir(src)?.flatten() {
        let p = e.path();
        let d = dst.join(e.file_name());
        if p.is_dir() {
            copy_dir(&p, &d)?;
        } else {
            std::fs::copy(&p, &d).with_context(|| format!("copying {}", p.display()))?;
        }
    }
    Ok(())
}

fn collect_outputs(cx: &Ctx, refined: &Scene) -> Result<()> {
    let out = cx.out;
    crate::data::write_layout(refined, &out.join("poses"))?;
    let depth = read_depths(cx.dir("r2_stereo"), refined)?;
    for (f, d) in refined.frames.iter().zip(&depth) {
        // final depth maps: EXR (metres), 16-bit PNG (mm) and a turbo preview
        let stem = f.stem();
        image_io::write_depth_exr(&out.join("depth").join(format!("{stem}.exr")), d)?;
        image_io::write_depth_png16(&out.join("depth").join(format!("{stem}.png")), d)?;
        image_io::write_preview(&out.join("depth").join("preview").join(format!("{stem}.png")), d, None, None)?;
    }
    copy_dir(&cx.dir("r2_stereo").join("confidence"), &out.join("confidence"))?;
    let mesh_dir = cx.dir("tsdf_mesh");
    std::fs::copy(mesh_dir.join("mesh.ply"), out.join("mesh.ply"))?;
    std::fs::copy(mesh_dir.join("points.ply"), out.join("points.ply"))?;
    copy_dir(&cx.dir("refined_field").join("field"), &out.join("field"))?;
    Ok(())
}
