//! `nevstereo bench nvs`: multi-baseline NVS stereo against the paper's single pair, and the final depth rule,
//! on synthetic scenes with exact ground truth.
//!
//! Two kinds of "field" render the pairs:
//! - `exact`: the synthetic ray tracer itself (exact images and depth), on every scene and size: the stereo
//!   comparison K = 1 against K > 1 without the field's rendering errors. Its own depth is exact, so the field's
//!   depth and the final rule are not reported for it.
//! - `field`: a radiance field trained with `[field]` of a preset (`--field-preset`, default `test`) on every
//!   view at the true poses, at one size (`--field-size`): the field's own depth, K = 1 and K > 1 stereo on pairs
//!   it renders, and the final rule of `[final_depth]` (stereo where its multi-view confidence, the votes of
//!   `[final_confidence]` with the true poses, supports it, the field's depth elsewhere). There is no Mv-CG and no
//!   refinement here: the field plays the refined field's part.
//!
//! Depth figures are the project's depth metrics (`nevstereo_eval::depth`, unaligned): AbsRel and delta < 1.05
//! over the pixels with a depth, and the valid share (pixels with a depth among those with GT).

use anyhow::{Context, Result};
use nevstereo_eval::depth::{DepthConfig, DepthMetrics, depth_metrics};
use nevstereo_geom::{DepthMap, Pinhole, Pose, ViewRenderer};
use nevstereo_pipeline::config::{RunConfig, resolve};
use nevstereo_stereo::{Matcher, PairConfig, Sgm, match_views, synthesize_views};
use nevstereo_synth::{SceneKind, SynthScene, Trajectory};
use rayon::prelude::*;
use serde_json::{Value, json};

/// Options of `nevstereo bench nvs` (the CLI's `BenchNvsArgs` documents each).
#[derive(Clone, Debug)]
pub struct Options {
    /// Scenes.
    pub scenes: Vec<SceneKind>,
    /// Image sizes of the exact-renderer cases.
    pub sizes: Vec<(u32, u32)>,
    /// Cameras on the orbit.
    pub cameras: usize,
    /// K of the multi-baseline stereo.
    pub k: usize,
    /// The preset whose `[pairs]`, `[matcher]`, `[mvcg]`, `[final_confidence]` (and `[field]`) are used.
    pub preset: String,
    /// Train a field with the preset's `[field]` at `field_size` on every scene (`None`: exact renderer only).
    pub field_size: Option<(u32, u32)>,
    /// Print one JSON object on the last line.
    pub json: bool,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            scenes: vec![SceneKind::Tabletop, SceneKind::Room],
            sizes: vec![(96, 72), (160, 120)],
            cameras: 24,
            k: 4,
            preset: "test".into(),
            field_size: Some((96, 72)),
            json: false,
        }
    }
}

/// The depth figures of one product.
#[derive(Clone, Copy, Debug)]
pub struct Figures {
    /// Mean AbsRel over the pixels with a depth.
    pub abs_rel: f64,
    /// Mean share of delta < 1.05.
    pub delta_1_05: f64,
    /// Mean share of GT pixels with a depth.
    pub valid: f64,
}

impl Figures {
    fn of(m: &DepthMetrics) -> Self {
        Self { abs_rel: m.metric.absrel, delta_1_05: m.metric.delta_1_05, valid: m.valid_fraction }
    }
    fn json(&self) -> Value {
        json!({"abs_rel": self.abs_rel, "delta_1_05": self.delta_1_05, "valid": self.valid})
    }
}

/// The products of one case: the field's own depth (none for the exact renderer), K = 1, K > 1 stereo, and
/// the final rule on the K > 1 stereo (none for the exact renderer).
#[derive(Clone, Debug)]
pub struct CaseFigures {
    pub field: Option<Figures>,
    pub k1: Figures,
    pub kn: Figures,
    pub final_depth: Option<Figures>,
}

impl CaseFigures {
    /// K > 1 AbsRel over K = 1 AbsRel.
    pub fn ratio(&self) -> f64 {
        self.kn.abs_rel / self.k1.abs_rel
    }
}

fn figures(pred: &[DepthMap], gt: &[DepthMap]) -> Result<Figures> {
    let pairs: Vec<(String, DepthMap, DepthMap)> =
        pred.iter().zip(gt).enumerate().map(|(i, (p, g))| (format!("{i}"), p.clone(), g.clone())).collect();
    Ok(Figures::of(&depth_metrics(&pairs, &DepthConfig::default())?))
}

/// A synthetic scene seen from `cameras` cameras on an orbit, with the exact depth of every view.
pub struct Scene {
    pub scene: SynthScene,
    pub cam: Pinhole,
    pub poses: Vec<Pose>,
    pub gt: Vec<DepthMap>,
}

impl Scene {
    /// Builds the scene (cheap render settings, seed 0).
    pub fn new(kind: SceneKind, width: u32, height: u32, cameras: usize) -> Self {
        let scene = SynthScene::with_config(kind, 0, crate::fixtures::fast_render_config());
        let poses = scene.trajectory(Trajectory::Orbit, cameras, 0);
        let cam = SynthScene::default_camera(width, height);
        let gt = poses.par_iter().map(|p| scene.render_depth(&cam, p)).collect();
        Self { scene, cam, poses, gt }
    }
}

/// K = 1 and K > 1 stereo depth of every view on pairs rendered by `renderer` (the first of the K pairs is the
/// K = 1 pair, so the two share it).
pub fn stereo_depths(
    renderer: &dyn ViewRenderer,
    s: &Scene,
    pairs: &PairConfig,
    matcher: &dyn Matcher,
    fuse: &nevstereo_stereo::FuseConfig,
    k: usize,
) -> Result<(Vec<DepthMap>, Vec<DepthMap>)> {
    let cfg = PairConfig { views: k, ..pairs.clone() };
    let out: Vec<(DepthMap, DepthMap)> = (0..s.poses.len())
        .into_par_iter()
        .map(|i| -> Result<_> {
            let others: Vec<Pose> = s.poses.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, p)| *p).collect();
            let views = synthesize_views(renderer, &s.cam, &s.poses[i], &others, None, None, &cfg)
                .with_context(|| format!("rendering the pairs of view {i}"))?;
            let (fused, per_pair, _) = match_views(matcher, &views, false, fuse)?;
            Ok((per_pair.into_iter().next().context("no pair")?, fused))
        })
        .collect::<Result<_>>()?;
    Ok(out.into_iter().unzip())
}

/// The final rule of `[final_depth]` (`confident_stereo`) on the stereo depths with the true poses.
pub fn final_depths(s: &Scene, stereo: &[DepthMap], field: &[DepthMap], rc: &RunConfig) -> Result<Vec<DepthMap>> {
    let cams = vec![s.cam; s.poses.len()];
    let views: Vec<nevstereo_mvcg::VoteView> = (0..stereo.len())
        .map(|i| nevstereo_mvcg::VoteView { cam: &cams[i], pose: &s.poses[i], depth: &stereo[i] })
        .collect();
    let conf = nevstereo_mvcg::confidence(&views, None, &rc.mvcg, &rc.final_confidence);
    (0..stereo.len())
        .map(|i| {
            let (n, th) = (rc.mvcg.num_neighbors, &rc.final_confidence);
            nevstereo_pipeline::stages::final_depth(&stereo[i], &field[i], &conf[i], n, th, &rc.final_depth)
        })
        .collect()
}

/// The exact-renderer case: K = 1 against K > 1 stereo.
pub fn exact_case(s: &Scene, rc: &RunConfig, k: usize) -> Result<CaseFigures> {
    let sgm = Sgm::new(rc.matcher.sgm.clone());
    let (k1, kn) = stereo_depths(&s.scene, s, &rc.pairs, &sgm, &rc.matcher.fuse, k)?;
    Ok(CaseFigures { field: None, k1: figures(&k1, &s.gt)?, kn: figures(&kn, &s.gt)?, final_depth: None })
}

/// A case whose pairs are rendered by `field` (any renderer with a depth of its own): its depth, K = 1, K > 1
/// and the final rule on the K > 1 stereo.
pub fn field_case(field: &dyn ViewRenderer, s: &Scene, rc: &RunConfig, k: usize) -> Result<CaseFigures> {
    let sgm = Sgm::new(rc.matcher.sgm.clone());
    let own: Vec<DepthMap> = s
        .poses
        .par_iter()
        .map(|p| field.render(&s.cam, p).map(|v| v.depth).map_err(|e| anyhow::anyhow!("rendering: {e}")))
        .collect::<Result<_>>()?;
    let (k1, kn) = stereo_depths(field, s, &rc.pairs, &sgm, &rc.matcher.fuse, k)?;
    let fin = final_depths(s, &kn, &own, rc)?;
    Ok(CaseFigures {
        field: Some(figures(&own, &s.gt)?),
        k1: figures(&k1, &s.gt)?,
        kn: figures(&kn, &s.gt)?,
        final_depth: Some(figures(&fin, &s.gt)?),
    })
}

fn train_field(s: &Scene, rc: &RunConfig, progress: bool) -> Result<nevstereo_field::TrainedField> {
    let views: Vec<nevstereo_field::TrainView> = s
        .poses
        .par_iter()
        .map(|p| nevstereo_field::TrainView {
            cam: s.cam,
            pose: *p,
            rgb: s.scene.render_view(&s.cam, p).rgb,
            depth_prior: None,
        })
        .collect();
    nevstereo_field::train(
        &views,
        &[],
        &rc.field,
        nevstereo_field::TrainOptions { progress, resume: None },
        &mut nevstereo_field::NoCallbacks,
    )
    .context("training the field")
}

fn fmt(f: &Option<Figures>) -> String {
    match f {
        Some(f) => format!("{:.4} {:.3} {:.3}", f.abs_rel, f.delta_1_05, f.valid),
        None => format!("{:>17}", "-"),
    }
}

/// Runs the benchmark.
pub fn run(o: &Options) -> Result<()> {
    let rc = resolve(&o.preset, None, &[])?;
    anyhow::ensure!(o.k > 1, "--k must be at least 2 (K = 1 is always measured)");
    let mut rows = vec![];
    let mut cases: Vec<(SceneKind, (u32, u32), &str)> = vec![];
    for &kind in &o.scenes {
        for &size in &o.sizes {
            cases.push((kind, size, "exact"));
        }
        if let Some(fs) = o.field_size {
            cases.push((kind, fs, "field"));
        }
    }
    if !o.json {
        println!(
            "{:<17} {:>8} {:>6} | {:^17} | {:^17} | {:^17} | {:^17} | K>1/K=1",
            "scene", "size", "field", "field own depth", "K=1 stereo", "K>1 stereo", "final rule"
        );
        println!("{:<33} | {:^17} | {:^17} | {:^17} | {:^17} |", "", "AbsRel d1.05 valid", "", "", "");
    }
    for (kind, (w, h), what) in cases {
        let t = std::time::Instant::now();
        let s = Scene::new(kind, w, h, o.cameras);
        let (c, extra) = if what == "exact" {
            (exact_case(&s, &rc, o.k)?, json!(null))
        } else {
            let tt = std::time::Instant::now();
            let f = train_field(&s, &rc, !o.json)?;
            let train_s = tt.elapsed().as_secs_f64();
            (
                field_case(&f, &s, &rc, o.k)?,
                json!({"preset": o.preset, "iters": rc.field.iters, "train_seconds": train_s}),
            )
        };
        if !o.json {
            println!(
                "{:<17} {:>8} {:>6} | {} | {} | {} | {} | {:.3}",
                kind.name(),
                format!("{w}x{h}"),
                what,
                fmt(&c.field),
                fmt(&Some(c.k1)),
                fmt(&Some(c.kn)),
                fmt(&c.final_depth),
                c.ratio()
            );
        }
        rows.push(json!({
            "scene": kind.name(), "width": w, "height": h, "renderer": what, "field": extra,
            "field_depth": c.field.map(|f| f.json()), "k1": c.k1.json(), "kn": c.kn.json(),
            "final": c.final_depth.map(|f| f.json()), "ratio_kn_k1": c.ratio(), "seconds": t.elapsed().as_secs_f64(),
        }));
    }
    if o.json {
        let j = json!({"bench": "nvs", "preset": o.preset, "k": o.k, "cameras": o.cameras,
            "baseline_scales": rc.pairs.baseline_scales, "threads": rayon::current_num_threads(), "cases": rows});
        println!("{j}");
    }
    Ok(())
}
