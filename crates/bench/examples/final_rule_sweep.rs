//! Diagnostics: the final-depth rule of `[final_depth]` swept over finished `bench fidelity` cells, without
//! running the pipeline again. Reads each cell's R2 stereo depth (`09_r2_stereo/stereo`), its multi-view
//! confidence (`09_r2_stereo/confidence`), the refined field's own depth (`07_refined_field/depth`) and the GT, and
//! prints the AbsRel of the final depth over the refined field's for every rule parameter set, per cell and the
//! worst cell, plus the per-pixel error of the stereo and the field binned by votes, by their agreement and by
//! the spread of the field's ray weights (|expected - median| / median, rendered here), and an inverse-variance
//! fusion with that spread as the field's uncertainty (measured and not adopted: BENCHMARKS.md).
//!
//! `cargo run --release -p nevstereo-bench --example final_rule_sweep -- FIDELITY_OUT [more...]`

use anyhow::{Context, Result};
use nevstereo_geom::DepthMap;
use nevstereo_io::image_io;
use nevstereo_pipeline::config::FinalDepthConfig;
use std::path::{Path, PathBuf};

struct Frame {
    s: DepthMap,
    f: DepthMap,
    conf: DepthMap,
    g: DepthMap,
    /// |expected - median| / median of the refined field's render at the refined pose (diagnostics)
    u: DepthMap,
    /// its expected depth
    e: DepthMap,
    /// sqrt(sum (f b)^2) of the view's pairs
    fb: f64,
}

fn stage(run: &Path, name: &str) -> PathBuf {
    run.join(format!("{:02}_{name}", nevstereo_pipeline::stage_index(name).unwrap()))
}

fn load_cell(run: &Path, gt: &Path) -> Result<Vec<Frame>> {
    let scene = nevstereo_io::read_scene(&stage(run, "ingest"))?;
    let refined = nevstereo_io::colmap::read_text(&stage(run, "mvcg").join("sparse/0"))?;
    let field = nevstereo_field::TrainedField::load(&stage(run, "refined_field").join("field"))?;
    let infos: Vec<nevstereo_pipeline::stages::PairInfo> =
        serde_json::from_slice(&std::fs::read(stage(run, "r2_pairs").join("pairs.json"))?)?;
    let gts = nevstereo_io::read_scene(gt)?;
    let mut out = vec![];
    for (fi, f) in scene.frames.iter().enumerate() {
        let info = infos.iter().find(|p| p.name == f.name).context("pair info")?;
        let fb = (0..=info.extra.len())
            .map(|k| {
                let g = info.geometry(k);
                (g.camera.fx * g.baseline).powi(2)
            })
            .sum::<f64>()
            .sqrt();
        let ri = refined.frame_index(&f.name).context("refined pose")?;
        let r = field.render_view(&scene.pinhole(fi), &refined.frames[ri].pose.unwrap());
        let e = r.expected_depth.unwrap();
        let u = DepthMap {
            data: r.depth.data.iter().zip(&e.data).map(|(m, x)| ((x - m) / m).abs()).collect(),
            ..r.depth.clone()
        };
        let Some(gi) = gts.frame_index(&f.name) else { continue };
        let Some(g) = nevstereo_io::load_depth_gt(&gts, gi)? else { continue };
        let st = f.stem();
        let rd = |p: PathBuf| image_io::read_depth(&p, None).with_context(|| p.display().to_string());
        let s = rd(stage(run, "r2_stereo").join("stereo").join(format!("{st}.exr")))?;
        let fd = rd(stage(run, "refined_field").join("depth").join(format!("{st}.exr")))?;
        let conf = rd(stage(run, "r2_stereo").join("confidence").join(format!("{st}.exr")))?;
        let g = if g.same_size(&s) { g } else { nevstereo_eval::depth::reduce_depth_median(&g, s.width, s.height) };
        out.push(Frame { s, f: fd, conf, g, u, e, fb });
    }
    Ok(out)
}

/// Mean over frames of the per-frame AbsRel of `pred` (as the evaluation does).
fn absrel(frames: &[Frame], pred: &dyn Fn(&Frame) -> DepthMap) -> f64 {
    let mut t = 0.0;
    for fr in frames {
        let d = pred(fr);
        let (mut s, mut n) = (0.0, 0usize);
        for (&z, &g) in d.data.iter().zip(&fr.g.data) {
            if DepthMap::valid_depth(g) && DepthMap::valid_depth(z) {
                s += ((z - g) as f64).abs() / g as f64;
                n += 1;
            }
        }
        t += s / n.max(1) as f64;
    }
    t / frames.len() as f64
}

fn main() -> Result<()> {
    let outs: Vec<PathBuf> = std::env::args().skip(1).map(PathBuf::from).collect();
    let mut cells = vec![];
    for o in &outs {
        for e in std::fs::read_dir(o.join("cells"))? {
            let p = e?.path();
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            let run = p.join("run");
            if !stage(&run, "r2_stereo").join("confidence").is_dir() {
                continue;
            }
            let base = name.rsplit_once('_').map(|(a, _)| a.to_string()).unwrap_or(name.clone());
            let gt = o.join("cells").join(base).join("data");
            cells.push((name, load_cell(&run, &gt)?));
        }
    }
    let n_nb = nevstereo_mvcg::MvcgConfig::default().num_neighbors; // the presets keep Mv-CG's 10
    // diagnostics: errors binned by confidence and by |s - f| / f
    for (name, frames) in &cells {
        println!("== {name}: refined {:.4}", absrel(frames, &|f| f.f.clone()));
        let mut bins: Vec<(f64, f64, f64, usize)> = vec![(0.0, 0.0, 0.0, 0); 12];
        let edges = [0.005, 0.01, 0.02, 0.03, 0.05, 0.1, 0.2, f64::INFINITY];
        let mut ab: Vec<(f64, f64, usize)> = vec![(0.0, 0.0, 0); edges.len()];
        let mut total = 0usize;
        for fr in frames {
            for i in 0..fr.g.data.len() {
                let (s, f, c, g) = (fr.s.data[i], fr.f.data[i], fr.conf.data[i], fr.g.data[i]);
                if !(DepthMap::valid_depth(g) && DepthMap::valid_depth(f)) {
                    continue;
                }
                total += 1;
                if !DepthMap::valid_depth(s) {
                    continue;
                }
                let (es, ef) = (((s - g) / g).abs() as f64, ((f - g) / g).abs() as f64);
                let b = ((c as f64 * n_nb as f64).round() as usize).min(11);
                bins[b].0 += es;
                bins[b].1 += ef;
                bins[b].3 += 1;
                if c >= 0.2 - 1e-4 {
                    let a = ((s - f) / f).abs() as f64;
                    let k = edges.iter().position(|&e| a <= e).unwrap();
                    ab[k].0 += es;
                    ab[k].1 += ef;
                    ab[k].2 += 1;
                }
            }
        }
        let ue = [0.005, 0.01, 0.02, 0.05, 0.1, 0.2, f64::INFINITY];
        let mut ub: Vec<(f64, f64, usize)> = vec![(0.0, 0.0, 0); ue.len()];
        for fr in frames {
            for i in 0..fr.g.data.len() {
                let (s, f, g) = (fr.s.data[i], fr.f.data[i], fr.g.data[i]);
                if DepthMap::valid_depth(g) && DepthMap::valid_depth(f) && DepthMap::valid_depth(s) {
                    let k = ue.iter().position(|&e| fr.u.data[i] as f64 <= e).unwrap_or(ue.len() - 1);
                    ub[k].0 += ((s - g) / g).abs() as f64;
                    ub[k].1 += ((f - g) / g).abs() as f64;
                    ub[k].2 += 1;
                }
            }
        }
        for (k, b) in ub.iter().enumerate().filter(|(_, b)| b.2 > 0) {
            println!(
                "  field |exp-med|/med <= {:5}: {:5.1}%, stereo {:.4} field {:.4}",
                ue[k],
                100.0 * b.2 as f64 / total as f64,
                b.0 / b.2 as f64,
                b.1 / b.2 as f64
            );
        }
        for (v, b) in bins.iter().enumerate().filter(|(_, b)| b.3 > 0) {
            println!(
                "  votes {v}: {:5.1}% of pixels, stereo {:.4} field {:.4}",
                100.0 * b.3 as f64 / total as f64,
                b.0 / b.3 as f64,
                b.1 / b.3 as f64
            );
        }
        for (k, b) in ab.iter().enumerate().filter(|(_, b)| b.2 > 0) {
            println!(
                "  votes>=2, |s-f|/f <= {:5}: {:5.1}%, stereo {:.4} field {:.4}",
                edges[k],
                100.0 * b.2 as f64 / total as f64,
                b.0 / b.2 as f64,
                b.1 / b.2 as f64
            );
        }
    }
    // the sweep: final/refined per cell and the worst cell of each parameter set
    let mut rows = vec![];
    for w in [0.25, 0.4, 0.5, 0.6, 0.75, 1.0] {
        for mv in [0u32, 1, 2, 3, 4] {
            for agree in [Some(0.03), Some(0.05), Some(0.075), Some(0.1), Some(0.15), Some(0.2), Some(0.3), None] {
                let cfg = FinalDepthConfig { stereo_weight: w, max_rel_diff: agree, ..Default::default() };
                let th = nevstereo_mvcg::VoteThresholds { min_votes: mv, ..Default::default() };
                let ratios: Vec<f64> = cells
                    .iter()
                    .map(|(_, frames)| {
                        let fin = absrel(frames, &|fr| {
                            nevstereo_pipeline::stages::final_depth(&fr.s, &fr.f, &fr.conf, n_nb, &th, &cfg).unwrap()
                        });
                        fin / absrel(frames, &|f| f.f.clone())
                    })
                    .collect();
                let worst = ratios.iter().cloned().fold(0.0, f64::max);
                let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
                rows.push((worst, mean, w, mv, agree, ratios));
            }
        }
    }
    // inverse-variance fusion: stereo sigma sd z / fb (relative), field sigma sqrt(u^2 + cf^2) (relative),
    // optionally only where the stereo has min_votes votes
    let mut iv = vec![];
    for sd in [0.25, 0.5, 1.0, 2.0] {
        for cf in [0.0025, 0.005, 0.01, 0.02, 0.04] {
            for ku in [0.0, 0.5, 1.0, 2.0] {
                for mv in [0u32, 1, 2] {
                    let ratios: Vec<f64> = cells
                        .iter()
                        .map(|(_, frames)| {
                            let fin = absrel(frames, &|fr| {
                                let mut d = fr.f.clone();
                                for i in 0..d.data.len() {
                                    let (s, f, e, c) = (fr.s.data[i], fr.f.data[i], fr.e.data[i], fr.conf.data[i]);
                                    let enters =
                                        DepthMap::valid_depth(s) && (c as f64 * n_nb as f64).round() >= mv as f64;
                                    if !(enters && DepthMap::valid_depth(f)) {
                                        continue;
                                    }
                                    let vs = (sd * s as f64 / fr.fb).powi(2);
                                    let u = if DepthMap::valid_depth(e) { ((e - f) / f).abs() as f64 } else { 0.0 };
                                    let vf = (ku * u).powi(2) + cf * cf;
                                    let w = vf / (vf + vs);
                                    d.data[i] = (w * s as f64 + (1.0 - w) * f as f64) as f32;
                                }
                                d
                            });
                            fin / absrel(frames, &|f| f.f.clone())
                        })
                        .collect();
                    let worst = ratios.iter().cloned().fold(0.0, f64::max);
                    let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
                    iv.push((worst, mean, sd, cf, ku, mv, ratios));
                }
            }
        }
    }
    iv.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
    for r in iv.iter().take(25) {
        println!(
            "IV worst {:.4} mean {:.4}  sigma_disp {} field_floor {} k_u {} min_votes {}  {}",
            r.0,
            r.1,
            r.2,
            r.3,
            r.4,
            r.5,
            r.6.iter().map(|x| format!("{x:.4}")).collect::<Vec<_>>().join(" ")
        );
    }
    rows.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
    println!("cells: {}", cells.iter().map(|c| c.0.as_str()).collect::<Vec<_>>().join(" "));
    for r in &rows {
        println!(
            "worst {:.4} mean {:.4}  w {:.2} min_votes {} max_rel_diff {:?}  {}",
            r.0,
            r.1,
            r.2,
            r.3,
            r.4,
            r.5.iter().map(|x| format!("{x:.4}")).collect::<Vec<_>>().join(" ")
        );
    }
    Ok(())
}
