//! `nevstereo eval run OUT --gt DATA`: metrics of every stage's product against ground truth.

use anyhow::{Context, Result, bail};
use nalgebra::Vector3;
use nevstereo_geom::{DepthMap, Pose, umeyama};
use nevstereo_io::{Scene, image_io};
use serde_json::{Map, Value, json};
use std::path::Path;

/// Figures as (path relative to the run folder, caption).
pub type Figures = Vec<(String, String)>;

fn stage_dir(out: &Path, name: &str) -> Option<std::path::PathBuf> {
    let i = crate::stages::stage_index(name)?;
    let d = out.join(format!("{i:02}_{name}"));
    d.is_dir().then_some(d)
}

/// Depth metrics of the maps `<dir>/<stem>.exr` against the GT depth of the frames that have both.
fn depth_product(dir: &Path, run_scene: &Scene, gt: &Scene) -> Result<Option<(Value, Vec<f64>)>> {
    let mut pairs = vec![];
    for f in &run_scene.frames {
        let Some(gi) = gt.frame_index(&f.name) else { continue };
        let Some(g) = nevstereo_io::load_depth_gt(gt, gi)? else { continue };
        let p = dir.join(format!("{}.exr", f.stem()));
        if !p.is_file() {
            continue;
        }
        let d: DepthMap = image_io::read_depth(&p, None)?;
        // at the run's working size: the GT reduced to the median of its valid pixels per footprint
        let g = if g.same_size(&d) { g } else { nevstereo_eval::depth::reduce_depth_median(&g, d.width, d.height) };
        pairs.push((f.stem(), d, g));
    }
    if pairs.is_empty() {
        return Ok(None);
    }
    // a frame filtered to nothing counts with a valid share of 0 and is named, rather than failing the run's
    // evaluation
    let (m, empty) = nevstereo_eval::depth::depth_metrics_of_set(&pairs, &Default::default())?;
    if !empty.is_empty() {
        tracing::warn!(
            "{}: {} of {} frames have no valid depth where the GT has some ({}); they count with a valid share of 0",
            dir.display(),
            empty.len(),
            pairs.len(),
            empty.join(", ")
        );
    }
    let Some(m) = m else { return Ok(None) };
    let per_frame: Vec<f64> = m.frames.iter().map(|f| f.metric.absrel).collect();
    let mut v = serde_json::to_value(&m)?;
    if let Some(o) = v.as_object_mut() {
        o.remove("frames");
        if !empty.is_empty() {
            o.insert("empty_frames".into(), json!(empty));
        }
    }
    Ok(Some((v, per_frame)))
}

fn matched_poses(run_scene: &Scene, gt: &Scene) -> (Vec<Pose>, Vec<Pose>) {
    let mut a = vec![];
    let mut b = vec![];
    for f in &run_scene.frames {
        if let (Some(p), Some(gi)) = (f.pose, gt.frame_index(&f.name))
            && let Some(q) = gt.frames[gi].pose
        {
            a.push(p);
            b.push(q);
        }
    }
    (a, b)
}

/// Held-out NVS of the renders in `dir` against the GT images; where a GT image's size differs from the render
/// (a run at a downscaled working size), against the run's own ingested copy of that photo (downscaled and
/// undistorted by the ingest, never used for training), and the reference is reported.
fn nvs_product(dir: &Path, gt: &Scene, run_scene: &Scene) -> Result<Option<Value>> {
    if !dir.is_dir() {
        return Ok(None);
    }
    let (mut psnr, mut ssim, mut n, mut n_run) = (0.0, 0.0, 0usize, 0usize);
    for gi in 0..gt.frames.len() {
        let p = dir.join(format!("{}.png", gt.frames[gi].stem()));
        if !p.is_file() {
            continue;
        }
        let pred = image_io::read_rgb(&p)?;
        let mut g = nevstereo_io::load_rgb(gt, gi)?;
        if !g.same_size(&pred) {
            let Some(ri) = run_scene.frame_index(&gt.frames[gi].name) else { continue };
            g = nevstereo_io::load_rgb(run_scene, ri)?;
            if !g.same_size(&pred) {
                continue;
            }
            n_run += 1;
        }
        let m = nevstereo_eval::nvs::nvs_metrics(&pred, &g)?;
        psnr += m.psnr;
        ssim += m.ssim;
        n += 1;
    }
    let reference = match n_run {
        0 => "gt images",
        k if k == n => "the run's ingested input images (the GT images are at another size)",
        _ => "gt images, and the run's ingested input images where the sizes differ",
    };
    Ok((n > 0).then(|| json!({"psnr": psnr / n as f64, "ssim": ssim / n as f64, "n_views": n, "reference": reference})))
}

/// Evaluates the run folder `out` against the data set `gt_path`; returns the metrics keyed by product and
/// writes the AbsRel histograms into `out/figures/`.
pub fn evaluate_run(out: &Path, gt_path: &Path) -> Result<(Map<String, Value>, Figures)> {
    let gt =
        nevstereo_io::read_scene(gt_path).with_context(|| format!("reading the GT data set {}", gt_path.display()))?;
    let ingest = stage_dir(out, "ingest")
        .with_context(|| format!("{}: not a nevstereo run folder (no 00_ingest)", out.display()))?;
    let input = nevstereo_io::read_scene(&ingest)?;
    let scene = match stage_dir(out, "sfm") {
        Some(d) if d.join("sparse/0").is_dir() => nevstereo_io::read_scene(&d)?,
        _ => input.clone(),
    };
    let mut m = Map::new();
    let mut figures = vec![];
    let mut per_frame: Vec<(String, Vec<f64>)> = vec![];
    for (key, stage, sub) in [
        ("coarse_depth", "coarse_field", "depth"),
        ("r1_stereo_depth", "r1_stereo", ""),
        ("mvcg_depth", "mvcg", "depth"),
        ("completion_depth", "completion", "depth"),
        ("refined_field_depth", "refined_field", "depth"),
        ("final_depth", "r2_stereo", ""),
    ] {
        if let Some(d) = stage_dir(out, stage)
            && let Some((v, pf)) = depth_product(&d.join(sub), &scene, &gt)?
        {
            m.insert(key.into(), v);
            per_frame.push((key.into(), pf));
        }
    }
    // the sparse-SfM-depth baseline of Tables 9/10: depth of the sparse points seen in each view
    if let Some(pts) = &scene.points {
        let mut pf = vec![];
        for (fi, f) in scene.frames.iter().enumerate() {
            let Some(gi) = gt.frame_index(&f.name) else { continue };
            let Some(g) = nevstereo_io::load_depth_gt(&gt, gi)? else { continue };
            let Some(pose) = f.pose else { continue };
            let inv = pose.inverse();
            let cam = scene.pinhole(fi);
            let g = if g.width == cam.width && g.height == cam.height {
                g
            } else {
                nevstereo_eval::depth::reduce_depth_median(&g, cam.width, cam.height)
            };
            let (mut s, mut n) = (0.0, 0usize);
            for p in &pts.points {
                if !p.track.iter().any(|(i, _)| *i == fi) {
                    continue;
                }
                let xc = inv.transform_point(&p.xyz);
                if let Some(q) = cam.project(&xc)
                    && cam.in_image(&q)
                {
                    let gd = g.get(q.x as u32, q.y as u32, 0) as f64;
                    if gd > 0.0 && gd.is_finite() {
                        s += (xc.z - gd).abs() / gd;
                        n += 1;
                    }
                }
            }
            if n > 0 {
                pf.push(s / n as f64);
            }
        }
        if !pf.is_empty() {
            m.insert("sparse_sfm_depth".into(), json!({"absrel": nevstereo_eval::mean(&pf), "n_frames": pf.len()}));
            let mut dist = Map::new();
            for (k, v) in &per_frame {
                match nevstereo_eval::dist::dist_stats(v, &pf) {
                    Ok(d) => dist.insert(k.clone(), serde_json::to_value(d)?),
                    Err(e) => dist.insert(k.clone(), json!({ "error": e.to_string() })),
                };
            }
            m.insert("distribution_vs_sparse_sfm".into(), Value::Object(dist));
        }
    }
    for (k, v) in &per_frame {
        let style = nevstereo_eval::figures::HistogramStyle::default();
        if let Ok((img, _)) = nevstereo_eval::figures::histogram_image(v, &style) {
            let rel = format!("figures/absrel_{k}.png");
            image_io::write_png8(&out.join(&rel), &img)?;
            figures.push((rel, format!("per-frame AbsRel: {k}")));
        }
    }
    // poses
    let (a, b) = matched_poses(&scene, &gt);
    if a.len() >= 3 {
        m.insert("input_poses".into(), serde_json::to_value(nevstereo_eval::pose::pose_metrics(&a, &b)?)?);
    }
    let mut align = None;
    if let Some(d) = stage_dir(out, "mvcg") {
        let refined = nevstereo_io::colmap::read_text(&d.join("sparse/0"))?;
        let (a, b) = matched_poses(&refined, &gt);
        if a.len() >= 3 {
            m.insert("refined_poses".into(), serde_json::to_value(nevstereo_eval::pose::pose_metrics(&a, &b)?)?);
            let ca: Vec<Vector3<f64>> = a.iter().map(|p| p.t).collect();
            let cb: Vec<Vector3<f64>> = b.iter().map(|p| p.t).collect();
            align = umeyama(&ca, &cb, true).ok();
        }
    }
    for (key, stage) in [("coarse_nvs", "coarse_field"), ("refined_nvs", "refined_field")] {
        if let Some(d) = stage_dir(out, stage)
            && let Some(v) = nvs_product(&d.join("val"), &gt, &scene)?
        {
            m.insert(key.into(), v);
        }
    }
    // mesh, aligned to the GT frame by the Sim(3) of the refined camera centres
    if let (Some(d), Some(gm)) = (stage_dir(out, "tsdf_mesh"), gt.gt_mesh.as_ref()) {
        let mut pred = nevstereo_io::ply::read_mesh(&d.join("mesh.ply"))?;
        if pred.faces.is_empty() {
            bail!("{}: the fused mesh is empty", d.join("mesh.ply").display());
        }
        if let Some(s) = align {
            for v in &mut pred.vertices {
                *v = s.transform_point(&v.cast::<f64>()).cast::<f32>();
            }
        }
        // completeness and recall over the GT surface the GT views observe: by their GT depth when every posed
        // frame has it, else by ray casting the GT mesh from the posed frames' cameras
        let mut gt_views = vec![];
        let mut cams = vec![];
        for gi in 0..gt.frames.len() {
            let Some(p) = gt.frames[gi].pose else { continue };
            let cam = gt.pinhole(gi);
            cams.push((cam, p));
            if let Some(d) = nevstereo_io::load_depth_gt(&gt, gi)?
                && d.width == cam.width
                && d.height == cam.height
            {
                gt_views.push((cam, p, d));
            }
        }
        let views: Vec<nevstereo_eval::mesh::VisibilityView> = gt_views
            .iter()
            .map(|(cam, pose, depth)| nevstereo_eval::mesh::VisibilityView { cam, pose, depth })
            .collect();
        let vis = if !views.is_empty() && views.len() == cams.len() {
            Some(nevstereo_eval::mesh::Visibility::Depth(&views))
        } else if !cams.is_empty() {
            Some(nevstereo_eval::mesh::Visibility::Raycast(&cams))
        } else {
            None
        };
        let whole = nevstereo_io::ply::read_mesh(gm)?;
        m.insert("mesh_whole_scene".into(), mesh_product(&pred, &whole, vis, None, "whole GT mesh")?);
        // The scene's content (the objects without the enclosing floor, walls and ceiling, as the synthetic data
        // sets write it): the object-centric evaluation of multi-view benchmarks, inside the content's bounding
        // box; this is the `mesh` product when the GT has it.
        let content = gm.with_file_name("gt_mesh_content.ply");
        let primary = if content.is_file() {
            let c = nevstereo_io::ply::read_mesh(&content)?;
            let (lo, hi) = nevstereo_eval::mesh::mesh_bounds(&c);
            let margin = 0.02 * (hi - lo).norm();
            let bx = (lo.add_scalar(-margin), hi.add_scalar(margin));
            mesh_product(&pred, &c, vis, Some(bx), "GT content mesh (objects), inside its bounding box")?
        } else {
            m["mesh_whole_scene"].clone()
        };
        m.insert("mesh".into(), primary);
    }
    Ok((m, figures))
}

/// Mesh metrics of `pred` against `gt` at 0.5% and 1% of the GT's extent (bounding-box diagonal), recall over
/// the GT surface `vis` tells (the whole GT without); with `crop`, only the predicted triangles whose centroid
/// lies in the box. Distances to the other mesh's triangles (exact).
fn mesh_product(
    pred: &nevstereo_io::Mesh,
    gt: &nevstereo_io::Mesh,
    vis: Option<nevstereo_eval::mesh::Visibility>,
    crop: Option<(Vector3<f64>, Vector3<f64>)>,
    what: &str,
) -> Result<Value> {
    let (lo, hi) = nevstereo_eval::mesh::mesh_bounds(gt);
    let extent = (hi - lo).norm();
    let mut pred = pred.clone();
    if let Some((a, b)) = crop {
        pred = nevstereo_eval::mesh::crop_to_box(&pred, a, b);
        if pred.faces.is_empty() {
            bail!("the fused mesh has no triangle inside the evaluation box of the {what}");
        }
    }
    let cfg =
        nevstereo_eval::mesh::MeshConfig { samples: 100_000, thresholds: vec![0.005 * extent, 0.01 * extent], seed: 0 };
    let (mm, recall_over) = match vis {
        None => (nevstereo_eval::mesh::mesh_metrics(&pred, gt, &cfg)?, "the whole GT surface"),
        Some(vis) => {
            let tol = 0.005 * extent;
            let over = match vis {
                nevstereo_eval::mesh::Visibility::Depth(_) => "the GT surface the GT views see (by their GT depth)",
                nevstereo_eval::mesh::Visibility::Raycast(_) => "the GT surface the GT views see (by ray casts)",
            };
            (nevstereo_eval::mesh::mesh_metrics_visible(&pred, gt, vis, tol, 1, &cfg)?, over)
        }
    };
    let mut v = serde_json::to_value(&mm)?;
    if let Some(o) = v.as_object_mut() {
        o.insert("extent".into(), json!(extent));
        o.insert("against".into(), json!(what));
        o.insert("recall_over".into(), json!(recall_over));
        o.insert("f1_at_1pct".into(), json!(mm.f1.get(&nevstereo_eval::mesh::threshold_key(0.01 * extent)).copied()));
        o.insert(
            "f1_at_0_5pct".into(),
            json!(mm.f1.get(&nevstereo_eval::mesh::threshold_key(0.005 * extent)).copied()),
        );
    }
    Ok(v)
}
