//! `nevstereo bench stereo --json`: SGM accuracy and speed on a synthetic 640x480 pair (128 disparities) and the
//! two Middlebury pairs of `shared/data/stereo`, with OpenCV's StereoSGBM (`shared/peers/sgbm.py`) measured in the
//! same run when the peer virtual environment exists.

use crate::peers;
use anyhow::{Context, Result};
use nevstereo_eval::stereo::{StereoConfig, StereoMetrics, stereo_metrics};
use nevstereo_geom::Image;
use nevstereo_io::image_io;
use nevstereo_stereo::{Matcher, Sgm, SgmConfig, synthetic_pair};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Options of `nevstereo bench stereo` (the CLI's `BenchStereoArgs` documents each).
#[derive(Clone, Debug)]
pub struct Options {
    /// Timed runs per pair (after one warm-up); the median is reported.
    pub runs: usize,
    /// Folder holding `data/stereo` and `peers/sgbm.py` (default: NEVSTEREO_SHARED, else ../shared).
    pub shared: Option<PathBuf>,
    /// The peers' Python with OpenCV (`None`: `$NEVSTEREO_PYTHON`, else `python3`); skipped with a warning and
    /// an `opencv_error` in the JSON when OpenCV is not installed there.
    pub python: Option<PathBuf>,
    /// Only the synthetic pair (no shared data needed).
    pub synthetic_only: bool,
    /// Print one JSON object on the last line.
    pub json: bool,
}

impl Default for Options {
    fn default() -> Self {
        Self { runs: 5, shared: None, python: None, synthetic_only: false, json: false }
    }
}

struct Case {
    name: String,
    left_path: PathBuf,
    right_path: PathBuf,
    left: Image<f32>,
    right: Image<f32>,
    gt: Image<f32>,
    ndisp: u32,
}

fn metrics_json(m: &StereoMetrics) -> Value {
    json!({"bad_0_5": m.bad_0_5, "bad_1": m.bad_1, "bad_2": m.bad_2, "bad_4": m.bad_4, "invalid": m.invalid, "epe": m.epe})
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// The aloe GT: 8-bit disparity in pixels, 0 = unknown (+inf here).
fn read_gt_png8(path: &Path) -> Result<Image<f32>> {
    let g = image_io::read_rgb8(path).with_context(|| format!("reading GT {}", path.display()))?;
    let data = g.data.chunks_exact(3).map(|p| if p[0] == 0 { f32::INFINITY } else { p[0] as f32 }).collect();
    Ok(Image { width: g.width, height: g.height, channels: 1, data })
}

fn run_opencv(python: &Path, script: &Path, c: &Case, tmp: &Path) -> Result<Value> {
    let out_pfm = tmp.join(format!("{}_opencv.pfm", c.name));
    let mut peer = peers::run_opencv_sgbm(
        python,
        script,
        &c.left_path,
        &c.right_path,
        c.ndisp,
        &out_pfm,
        rayon::current_num_threads(),
    )?;
    let disp = image_io::read_pfm(&out_pfm).with_context(|| format!("reading {}", out_pfm.display()))?;
    let m = stereo_metrics(&disp, &c.gt, &StereoConfig::default())?;
    peer["metrics"] = metrics_json(&m);
    Ok(peer)
}

/// Runs the benchmark.
pub fn run(a: &Options) -> Result<()> {
    let shared = a.shared.clone().unwrap_or_else(nevstereo_io::shared::shared_dir);
    let tmp = std::env::temp_dir().join(format!("nevstereo-bench-stereo-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    let mut cases = Vec::new();
    // synthetic 640x480, 128 disparities, exact GT; written to PNG for the peer
    let p = synthetic_pair(640, 480, 128, 1);
    let (lp, rp) = (tmp.join("synthetic_left.png"), tmp.join("synthetic_right.png"));
    image_io::write_rgb_png(&lp, &p.left)?;
    image_io::write_rgb_png(&rp, &p.right)?;
    // the matcher sees exactly what the peer reads (8-bit)
    let (left, right) = (image_io::read_rgb(&lp)?, image_io::read_rgb(&rp)?);
    cases.push(Case { name: "synthetic".into(), left_path: lp, right_path: rp, left, right, gt: p.disp, ndisp: 128 });
    if !a.synthetic_only {
        let st = match &a.shared {
            Some(s) => s.join("data/stereo"),
            None => nevstereo_io::shared::data_root().join("stereo"),
        };
        for (name, l, r, g, nd) in [
            (
                "motorcycle",
                "motorcycle/motorcycle_left.png",
                "motorcycle/motorcycle_right.png",
                "motorcycle/disp0GT.pfm",
                80,
            ),
            ("aloe", "aloe/aloeL.jpg", "aloe/aloeR.jpg", "aloe/aloeGT.png", 272),
        ] {
            let (lp, rp, gp) = (st.join(l), st.join(r), st.join(g));
            let left = image_io::read_rgb(&lp).with_context(|| format!("reading {}", lp.display()))?;
            let right = image_io::read_rgb(&rp).with_context(|| format!("reading {}", rp.display()))?;
            let gt = if g.ends_with(".pfm") {
                image_io::read_pfm(&gp).with_context(|| format!("reading GT {}", gp.display()))?
            } else {
                read_gt_png8(&gp)?
            };
            cases.push(Case { name: name.into(), left_path: lp, right_path: rp, left, right, gt, ndisp: nd });
        }
    }
    let script = peers::scripts_dir(Some(&shared)).join("sgbm.py");
    let python = peers::python(a.python.as_deref());
    let peer_error = peers::check_and_warn("OpenCV", &python, &script, peers::modules::OPENCV).err();
    let peer_ok = peer_error.is_none();
    let sgm = Sgm::new(SgmConfig::default());
    let mut results = Vec::new();
    for c in &cases {
        sgm.compute(&c.left, &c.right, c.ndisp)?; // warm-up
        let mut times = Vec::new();
        let mut disp = None;
        for _ in 0..a.runs.max(1) {
            let t = std::time::Instant::now();
            disp = Some(sgm.compute(&c.left, &c.right, c.ndisp)?);
            times.push(t.elapsed().as_secs_f64());
        }
        let d = disp.context("no run")?;
        let min_s = times.iter().copied().fold(f64::INFINITY, f64::min);
        let med = median(&mut times);
        let raw = stereo_metrics(&d.to_image(false), &c.gt, &StereoConfig::default())?;
        let filled = stereo_metrics(&d.to_image(true), &c.gt, &StereoConfig::default())?;
        let (vf, ff, inf) = d.fractions();
        let mut r = json!({
            "name": c.name, "width": c.left.width, "height": c.left.height, "ndisp": c.ndisp,
            "sgm": {"median_s": med, "min_s": min_s, "valid_frac": vf, "filled_frac": ff, "invalid_frac": inf,
                    "metrics": metrics_json(&raw), "metrics_with_filled": metrics_json(&filled)},
        });
        if peer_ok {
            match run_opencv(&python, &script, c, &tmp) {
                Ok(peer) => {
                    let ps = peer["median_s"].as_f64().unwrap_or(f64::NAN);
                    r["time_ratio_vs_opencv"] = json!(med / ps);
                    r["opencv"] = peer;
                }
                Err(e) => {
                    tracing::warn!("OpenCV peer failed on {}: {e:#}", c.name);
                    r["opencv_error"] = json!(format!("{e:#}"));
                }
            }
        }
        if !a.json {
            println!(
                "{}: sgm {:.1} ms, bad-2 {:.2}% (invalid {:.1}%), EPE {:.3}; with filled bad-2 {:.2}% EPE {:.3}{}",
                c.name,
                med * 1e3,
                raw.bad_2,
                raw.invalid,
                raw.epe,
                filled.bad_2,
                filled.epe,
                match r.get("opencv") {
                    Some(o) => format!(
                        " | opencv {:.1} ms, bad-2 {:.2}% EPE {:.3}",
                        o["median_s"].as_f64().unwrap_or(f64::NAN) * 1e3,
                        o["metrics"]["bad_2"].as_f64().unwrap_or(f64::NAN),
                        o["metrics"]["epe"].as_f64().unwrap_or(f64::NAN)
                    ),
                    None => String::new(),
                }
            );
        }
        results.push(r);
    }
    let _ = std::fs::remove_dir_all(&tmp);
    if a.json {
        let mut j =
            json!({"bench": "stereo", "threads": rayon::current_num_threads(), "runs": a.runs, "cases": results});
        if let Some(e) = peer_error {
            j["opencv_error"] = json!(e);
        }
        println!("{j}");
    }
    Ok(())
}
