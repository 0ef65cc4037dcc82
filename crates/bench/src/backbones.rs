//! `nevstereo bench backbones`: the NVS-stereo depth with each backbone (`zipnerf`, `nerfacto`, `3dgs`) against
//! the SfM depth, as the paper's Tables 9 (NVIDIA-HOPE, good SfM) and 10 (Redwood, weak SfM) and Figs. 10/11.
//!
//! Two synthetic tabletops stand in for the two data sets: the same scene with its sparse GT points moved by
//! noise proportional to their depth, small for the HOPE-like case, large with outliers for the Redwood-like
//! case **[defined here]** (the noise is in [`SfmCase`]). Each case is a data set at the exact poses whose
//! sparse points are the noisy ones (the 3DGS backbone starts from them; the fields do not use them). Per
//! backbone the pipeline runs to the end; the NVS-stereo depth is the R2 stereo depth (`09_r2_stereo/stereo`,
//! the paper's final depth). Per frame, its AbsRel and delta < 1.05 against the GT depth, and the same of the
//! SfM depth (the noisy sparse points seen in the frame against the GT depth at their pixels); the statistics of
//! the two per-frame samples are those of the tables (`nevstereo_eval::dist`).

use anyhow::{Context, Result};
use nevstereo_eval::dist::{DistStats, dist_stats};
use nevstereo_io::{Scene, image_io};
use nevstereo_pipeline::backbone::BackboneKind;
use nevstereo_pipeline::{RunConfig, RunOptions};
use nevstereo_synth::SceneKind;
use nevstereo_synth::dataset::{DatasetConfig, write_dataset};
use plotters::prelude::*;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The SfM quality of a case.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SfmCase {
    pub name: &'static str,
    /// What it stands for.
    pub like: &'static str,
    /// Isotropic noise of every point, as a fraction of its depth in its first view.
    pub noise_rel: f64,
    /// Share of the points that are outliers, moved by `outlier_rel` of their depth instead.
    pub outlier_share: f64,
    pub outlier_rel: f64,
}

/// The two cases: good SfM (as NVIDIA-HOPE) and weak SfM (as Redwood RGB-D).
pub const CASES: [SfmCase; 2] = [
    SfmCase { name: "good_sfm", like: "NVIDIA-HOPE (Table 9)", noise_rel: 0.005, outlier_share: 0.0, outlier_rel: 0.0 },
    SfmCase { name: "noisy_sfm", like: "Redwood (Table 10)", noise_rel: 0.03, outlier_share: 0.1, outlier_rel: 0.15 },
];

/// What to run.
#[derive(Clone, Debug)]
pub struct Options {
    pub views: usize,
    pub width: u32,
    pub height: u32,
    pub seed: u64,
    pub backbones: Vec<BackboneKind>,
    pub out: PathBuf,
    pub progress: bool,
}

/// The table row of one backbone in one case.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub case: &'static str,
    pub backbone: &'static str,
    /// Mean AbsRel / delta < 1.05 of the NVS-stereo depth against the GT depth.
    pub absrel_gt: f64,
    pub delta_gt: f64,
    /// The same of the SfM depth.
    pub sfm_absrel_gt: f64,
    pub sfm_delta_gt: f64,
    /// Per-frame AbsRel of the NVS-stereo depth against the per-frame AbsRel of the SfM depth.
    pub absrel: DistStats,
    /// The same for delta < 1.05.
    pub delta: DistStats,
    pub seconds: f64,
    /// Per-frame samples (the histograms').
    pub frames_absrel: Vec<f64>,
    pub frames_delta: Vec<f64>,
    pub sfm_frames_absrel: Vec<f64>,
    pub sfm_frames_delta: Vec<f64>,
}

/// Writes the clean synthetic tabletop into `dir/clean` (once) and the case's copy with noisy sparse points
/// into `dir/<case>`; returns (GT data set, case data set).
fn case_data(case: &SfmCase, o: &Options) -> Result<(PathBuf, PathBuf)> {
    let clean = o.out.join("data").join("clean");
    let dcfg = DatasetConfig {
        scene: SceneKind::Tabletop,
        views: o.views,
        width: o.width,
        height: o.height,
        seed: o.seed,
        holdout: 8,
        ..Default::default()
    };
    if !clean.join("bench_backbones.json").is_file() {
        if clean.exists() {
            std::fs::remove_dir_all(&clean).with_context(|| format!("clearing {}", clean.display()))?;
        }
        write_dataset(&dcfg, &clean, &|_| {})?;
        nevstereo_io::write_atomic(&clean.join("bench_backbones.json"), &serde_json::to_vec_pretty(&dcfg)?)?;
    }
    let dir = o.out.join("data").join(case.name);
    if !dir.join("sparse/0/points3D.txt").is_file() {
        let mut scene = nevstereo_io::read_scene(&clean)?;
        perturb_points(&mut scene, case, o.seed)?;
        let _ = std::fs::remove_dir_all(&dir);
        nevstereo_pipeline::outputs::write_dataset(
            &scene,
            &dir,
            None,
            None,
            nevstereo_pipeline::config::LinkMode::Copy,
        )?;
        // the COLMAP model keeps the points' tracks; transforms.json without a point file would drop them
        std::fs::remove_file(dir.join("transforms.json")).ok();
    }
    Ok((clean, dir))
}

/// Moves every sparse point by the case's noise (relative to its depth in its first view).
fn perturb_points(scene: &mut Scene, case: &SfmCase, seed: u64) -> Result<()> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5f3d);
    let n = Normal::new(0.0, 1.0).expect("unit normal");
    let poses: Vec<_> = scene.frames.iter().map(|f| f.pose).collect();
    let pts = scene.points.as_mut().context("the synthetic data set has no sparse points")?;
    for p in &mut pts.points {
        let Some(pose) = p.track.first().and_then(|(fi, _)| poses.get(*fi).copied().flatten()) else { continue };
        let z = pose.inverse().transform_point(&p.xyz).z.abs();
        let rel = if rng.random::<f64>() < case.outlier_share { case.outlier_rel } else { case.noise_rel };
        let s = rel * z / 3f64.sqrt();
        for a in 0..3 {
            p.xyz[a] += s * n.sample(&mut rng);
        }
    }
    Ok(())
}

/// Per-frame AbsRel and delta < 1.05 of the sparse points seen in each frame against the GT depth.
fn sfm_frames(scene: &Scene, gt: &Scene) -> Result<(Vec<f64>, Vec<f64>)> {
    let pts = scene.points.as_ref().context("no sparse points")?;
    let (mut a, mut d) = (vec![], vec![]);
    for (fi, f) in scene.frames.iter().enumerate() {
        let (Some(gi), Some(pose)) = (gt.frame_index(&f.name), f.pose) else { continue };
        let Some(g) = nevstereo_io::load_depth_gt(gt, gi)? else { continue };
        let (inv, cam) = (pose.inverse(), scene.pinhole(fi));
        let (mut s, mut k, mut n) = (0.0, 0usize, 0usize);
        for p in pts.points.iter().filter(|p| p.track.iter().any(|(i, _)| *i == fi)) {
            let xc = inv.transform_point(&p.xyz);
            if let Some(q) = cam.project(&xc)
                && cam.in_image(&q)
            {
                let t = g.get(q.x as u32, q.y as u32, 0) as f64;
                if t > 0.0 && t.is_finite() && xc.z > 0.0 {
                    s += (xc.z - t).abs() / t;
                    k += usize::from((xc.z / t).max(t / xc.z) < 1.05);
                    n += 1;
                }
            }
        }
        if n > 0 {
            a.push(s / n as f64);
            d.push(k as f64 / n as f64);
        }
    }
    Ok((a, d))
}

/// Per-frame AbsRel and delta < 1.05 of the depth maps `dir/<stem>.exr` against the GT depth.
fn depth_frames(dir: &Path, scene: &Scene, gt: &Scene) -> Result<(Vec<f64>, Vec<f64>)> {
    let mut pairs = vec![];
    for f in &scene.frames {
        let Some(gi) = gt.frame_index(&f.name) else { continue };
        let Some(g) = nevstereo_io::load_depth_gt(gt, gi)? else { continue };
        let d = image_io::read_depth(&dir.join(format!("{}.exr", f.stem())), None)?;
        pairs.push((f.stem(), d, g));
    }
    let m = nevstereo_eval::depth::depth_metrics(&pairs, &Default::default())?;
    Ok((m.frames.iter().map(|f| f.metric.absrel).collect(), m.frames.iter().map(|f| f.metric.delta_1_05).collect()))
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Runs one backbone on one case.
fn run_one(case: &SfmCase, kind: BackboneKind, base: &RunConfig, o: &Options) -> Result<Row> {
    let t0 = std::time::Instant::now();
    let (gt_dir, input) = case_data(case, o)?;
    let mut cfg = base.clone();
    cfg.backbone.kind = kind;
    let run_dir = o.out.join("runs").join(format!("{}_{}", case.name, kind.name()));
    let opts = RunOptions { progress: o.progress, ..Default::default() };
    nevstereo_pipeline::run(&input, &run_dir, &cfg, &opts)?;
    let gt = nevstereo_io::read_scene(&gt_dir)?;
    let scene = nevstereo_io::read_scene(&run_dir.join("00_ingest"))?;
    let stereo = run_dir.join("09_r2_stereo");
    let stereo = if stereo.join("stereo").is_dir() { stereo.join("stereo") } else { stereo };
    let (fa, fd) = depth_frames(&stereo, &scene, &gt)?;
    let (sa, sd) = sfm_frames(&scene, &gt)?;
    Ok(Row {
        case: case.name,
        backbone: kind.name(),
        absrel_gt: mean(&fa),
        delta_gt: mean(&fd),
        sfm_absrel_gt: mean(&sa),
        sfm_delta_gt: mean(&sd),
        absrel: dist_stats(&fa, &sa)?,
        delta: dist_stats(&fd, &sd)?,
        seconds: t0.elapsed().as_secs_f64(),
        frames_absrel: fa,
        frames_delta: fd,
        sfm_frames_absrel: sa,
        sfm_frames_delta: sd,
    })
}

/// The table (Markdown) in the layout of Tables 9/10.
pub fn table(rows: &[Row]) -> String {
    let mut s = String::from(
        "| case | metric | backbone | KS | 1-Wasserstein | median diff | std pred / std SfM | mean vs GT (pred / SfM) \
         | s |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        for (metric, d, (p, q)) in [
            ("AbsRel", &r.absrel, (r.absrel_gt, r.sfm_absrel_gt)),
            ("delta<1.05", &r.delta, (r.delta_gt, r.sfm_delta_gt)),
        ] {
            s += &format!(
                "| {} | {metric} | {} | {:.3} | {:.4} | {:+.4} | {:.4} / {:.4} | {:.4} / {:.4} | {:.0} |\n",
                r.case, r.backbone, d.ks, d.wasserstein, d.median_diff, d.std_a, d.std_b, p, q, r.seconds
            );
        }
    }
    s
}

/// A histogram (frequency polygons) of the SfM sample and of each backbone's, as Figs. 10/11.
fn histogram_svg(title: &str, series: &[(String, Vec<f64>)]) -> Result<String> {
    let all: Vec<f64> = series.iter().flat_map(|(_, v)| v.iter().copied()).filter(|v| v.is_finite()).collect();
    let (lo, hi) = all.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let (lo, hi) = if hi > lo { (lo, hi) } else { (lo - 0.5, lo + 0.5) };
    let bins = 12;
    let w = (hi - lo) / bins as f64;
    let hist = |v: &[f64]| -> Vec<(f64, f64)> {
        let h = nevstereo_eval::figures::histogram(v, bins, lo, hi);
        let n = v.len().max(1) as f64;
        h.iter().enumerate().map(|(i, c)| (lo + (i as f64 + 0.5) * w, *c as f64 / n)).collect()
    };
    let e = |e: &dyn std::fmt::Display| anyhow::anyhow!("plotting {title}: {e}");
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (640, 360)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(50)
            .build_cartesian_2d(lo..hi, 0.0..1.0)
            .map_err(|x| e(&x))?;
        chart.configure_mesh().y_desc("share of frames").draw().map_err(|x| e(&x))?;
        let colours = [RGBColor(40, 90, 200), RGBColor(230, 120, 30), RGBColor(40, 160, 60), RGBColor(200, 40, 60)];
        for (k, (name, v)) in series.iter().enumerate() {
            let c = colours[k % colours.len()];
            chart
                .draw_series(LineSeries::new(hist(v), c.stroke_width(2)))
                .map_err(|x| e(&x))?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
        }
        chart.configure_series_labels().border_style(BLACK).background_style(WHITE).draw().map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    Ok(s)
}

/// Runs every case and backbone; writes `backbones.md`, `backbones.json` and the histograms
/// `hist_<case>_<metric>.svg` into `o.out`, and prints the table (or the JSON line).
pub fn run(base: &RunConfig, o: &Options, json_out: bool) -> Result<()> {
    std::fs::create_dir_all(&o.out).with_context(|| format!("creating {}", o.out.display()))?;
    let mut rows = vec![];
    for case in &CASES {
        for &kind in &o.backbones {
            tracing::info!("bench backbones: {} with {}", case.name, kind.name());
            rows.push(run_one(case, kind, base, o).with_context(|| format!("{} with {}", case.name, kind.name()))?);
        }
        let mine: Vec<&Row> = rows.iter().filter(|r| r.case == case.name).collect();
        if let Some(first) = mine.first() {
            for (metric, sfm, get) in [
                ("absrel", &first.sfm_frames_absrel, (|r: &Row| r.frames_absrel.clone()) as fn(&Row) -> Vec<f64>),
                ("delta", &first.sfm_frames_delta, |r: &Row| r.frames_delta.clone()),
            ] {
                let mut series = vec![("SfM".to_string(), sfm.clone())];
                series.extend(mine.iter().map(|r| (r.backbone.to_string(), get(r))));
                let title = format!("per-frame {metric}, {} ({})", case.name, case.like);
                let svg = histogram_svg(&title, &series)?;
                nevstereo_io::write_atomic(&o.out.join(format!("hist_{}_{metric}.svg", case.name)), svg.as_bytes())?;
            }
        }
    }
    let t = table(&rows);
    nevstereo_io::write_atomic(&o.out.join("backbones.md"), t.as_bytes())?;
    let js = serde_json::json!({"cases": CASES, "views": o.views, "width": o.width, "height": o.height,
        "preset": base.preset, "rows": rows});
    nevstereo_io::write_atomic(&o.out.join("backbones.json"), &serde_json::to_vec_pretty(&js)?)?;
    if json_out {
        println!("{js}");
    } else {
        print!("{t}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_noise_of_the_cases_reaches_the_sfm_depth() {
        let tmp = tempfile::tempdir().unwrap();
        let o = Options {
            views: 6,
            width: 48,
            height: 36,
            seed: 2,
            backbones: vec![],
            out: tmp.path().to_path_buf(),
            progress: false,
        };
        let mut abs = vec![];
        for case in &CASES {
            let (gt, data) = case_data(case, &o).unwrap();
            let (g, s) = (nevstereo_io::read_scene(&gt).unwrap(), nevstereo_io::read_scene(&data).unwrap());
            let (a, d) = sfm_frames(&s, &g).unwrap();
            assert_eq!(a.len(), 6, "{}: every frame sees points", case.name);
            abs.push((mean(&a), mean(&d)));
        }
        // Measured at 48x36: good SfM AbsRel 0.0194, delta 0.966 (mostly the GT lookup at the point's pixel near
        // depth edges); noisy 0.0621, 0.757. Without the noise both would be the same.
        assert!(abs[0].0 < 0.03 && abs[0].1 > 0.93, "{abs:?}");
        assert!(abs[1].0 > 2.5 * abs[0].0 && abs[1].1 < 0.85, "{abs:?}");
    }
}
