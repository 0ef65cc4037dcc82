//! The report's pictures: per view, side by side, the input image, the coarse field's render and the depth of
//! each stage (R1, Mv-CG filtered, final, GT) on one colour scale, the error maps on another; the held-out
//! renders of both fields beside the GT images with their PSNR; and the previews the 3D view shows for a view.
//! Every picture is a PNG written into `report_files/`.

use super::colour::{Scale, rgb8};
use super::run_folder::RunFolder;
use super::tables::esc;
use anyhow::{Context, Result};
use nevstereo_geom::{DepthMap, Image};
use nevstereo_io::image_io;
use std::path::Path;

/// At most this many views get a row of pictures (evenly spaced; the 3D view has every view).
pub const MAX_VIEW_ROWS: usize = 6;

/// The previews of one view that the 3D view shows when its frustum is clicked (paths relative to the report).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ViewFiles {
    pub name: String,
    pub image: Option<String>,
    pub depth: Option<String>,
    pub confidence: Option<String>,
}

/// Writes `img` as `report_files/<name>`; returns the path relative to the report.
fn save(files: &Path, name: &str, img: &Image<u8>) -> Result<String> {
    image_io::write_png8(&files.join(name), img)?;
    Ok(format!("{}/{name}", super::REPORT_FILES))
}

fn read_depth_if(p: Option<std::path::PathBuf>) -> Result<Option<DepthMap>> {
    match p {
        Some(p) => Ok(Some(image_io::read_depth(&p, None).with_context(|| format!("reading {}", p.display()))?)),
        None => Ok(None),
    }
}

/// The run's depth maps of a view: (label, map) for R1, Mv-CG filtered and final depth, where they exist.
fn stage_depths(rf: &RunFolder, stem: &str) -> Result<Vec<(&'static str, DepthMap)>> {
    let mut v = vec![];
    for (label, stage, rel) in [
        ("R1 stereo depth", "r1_stereo", format!("{stem}.exr")),
        ("Mv-CG filtered depth", "mvcg", format!("depth/{stem}.exr")),
        ("final depth", "r2_stereo", format!("{stem}.exr")),
    ] {
        if let Some(d) = read_depth_if(rf.stage_file(stage, &rel))? {
            v.push((label, d));
        }
    }
    Ok(v)
}

/// The GT depth of a view at the size `w` x `h` (the median of the valid GT pixels per footprint).
fn gt_depth(rf: &RunFolder, name: &str, w: u32, h: u32) -> Result<Option<DepthMap>> {
    let (Some(gt), Some(gi)) = (rf.gt.as_ref(), rf.gt_index(name)) else { return Ok(None) };
    let Some(g) = nevstereo_io::load_depth_gt(gt, gi)? else { return Ok(None) };
    Ok(Some(if g.width == w && g.height == h { g } else { nevstereo_eval::depth::reduce_depth_median(&g, w, h) }))
}

/// The coarse field's render of a view: the reference image of its R1 pair, turned back to the view's grid.
fn coarse_render(rf: &RunFolder, stem: &str, name: &str, w: u32, h: u32) -> Result<Option<Image<f32>>> {
    #[derive(serde::Deserialize)]
    struct PairInfo {
        name: String,
        rotation: nevstereo_stereo::rig::Rotation,
    }
    let (Some(left), Some(info)) =
        (rf.stage_file("r1_pairs", &format!("{stem}_left.png")), rf.stage_file("r1_pairs", "pairs.json"))
    else {
        return Ok(None);
    };
    let infos: Vec<PairInfo> = serde_json::from_slice(&std::fs::read(&info)?)
        .with_context(|| format!("{}: not a list of pairs", info.display()))?;
    let Some(p) = infos.iter().find(|p| p.name == name) else { return Ok(None) };
    let img = image_io::read_rgb(&left)?;
    Ok(Some(p.rotation.to_view(&img, w, h)))
}

/// `|d - g| / g` where both are valid, NaN elsewhere.
fn rel_error(d: &DepthMap, g: &DepthMap) -> Image<f32> {
    let data = d
        .data
        .iter()
        .zip(&g.data)
        .map(|(&a, &b)| if a.is_finite() && a > 0.0 && b.is_finite() && b > 0.0 { (a - b).abs() / b } else { f32::NAN })
        .collect();
    Image { width: d.width, height: d.height, channels: 1, data }
}

fn figure(src: &str, caption: &str) -> String {
    format!(
        "<figure><img src=\"{}\" alt=\"{}\"><figcaption>{}</figcaption></figure>",
        esc(src),
        esc(caption),
        esc(caption)
    )
}

/// Evenly spaced indices, at most `k` of `n`.
pub fn spaced(n: usize, k: usize) -> Vec<usize> {
    if n <= k {
        return (0..n).collect();
    }
    let mut v: Vec<usize> =
        (0..k).map(|i| (i as f64 * (n - 1) as f64 / (k - 1).max(1) as f64).round() as usize).collect();
    v.dedup();
    v
}

/// The per-view rows (HTML); the PNGs go into `files`.
pub fn views_section(rf: &RunFolder, files: &Path) -> Result<String> {
    let Some(scene) = rf.scene.as_ref() else { return Ok(String::new()) };
    let mut h = String::new();
    let rows = spaced(scene.frames.len(), MAX_VIEW_ROWS);
    for &i in &rows {
        let f = &scene.frames[i];
        let stem = f.stem();
        let cam = scene.pinhole(i);
        let (w, ht) = (cam.width, cam.height);
        let mut figs = String::new();
        if let Ok(img) = image_io::read_rgb(&f.image) {
            figs.push_str(&figure(&save(files, &format!("{stem}_image.png"), &rgb8(&img))?, "input image"));
        }
        if let Some(img) = coarse_render(rf, &stem, &f.name, w, ht)? {
            figs.push_str(&figure(
                &save(files, &format!("{stem}_coarse_render.png"), &rgb8(&img))?,
                "coarse field render",
            ));
        }
        let depths = stage_depths(rf, &stem)?;
        let gt = match depths.first() {
            Some((_, d)) => gt_depth(rf, &f.name, d.width, d.height)?,
            None => gt_depth(rf, &f.name, w, ht)?,
        };
        // one depth scale per row: the GT's range where there is GT, else the final (or latest) depth's
        let scale_src: Vec<&DepthMap> = match (&gt, depths.last()) {
            (Some(g), _) => vec![g],
            (None, Some((_, d))) => vec![d],
            _ => vec![],
        };
        let mut bars = String::new();
        if let Some(scale) = Scale::of_quantiles(scale_src, 0.02, 0.98) {
            for (k, (label, d)) in depths.iter().enumerate() {
                let src = save(files, &format!("{stem}_depth{k}.png"), &scale.colourise(d, true))?;
                figs.push_str(&figure(&src, label));
            }
            if let Some(g) = &gt {
                figs.push_str(&figure(
                    &save(files, &format!("{stem}_depth_gt.png"), &scale.colourise(g, true))?,
                    "GT depth",
                ));
            }
            bars = scale.colour_bar(&format!("cb_d_{i}"), "depth (m)", 130);
        }
        h.push_str(&format!("<div class=\"view\"><h3>{}</h3><div class=\"strip\">{figs}{bars}</div>", esc(&f.name)));
        if let Some(g) = &gt {
            let errs: Vec<(&str, Image<f32>)> =
                depths.iter().filter(|(_, d)| d.same_size(g)).map(|(l, d)| (*l, rel_error(d, g))).collect();
            let scale = Scale::of_quantiles(errs.iter().map(|(_, e)| e), 0.0, 0.95);
            if let Some(scale) = scale {
                let scale = super::colour::Scale { lo: 0.0, hi: scale.hi };
                let mut efigs = String::new();
                for (k, (label, e)) in errs.iter().enumerate() {
                    let src = save(files, &format!("{stem}_error{k}.png"), &scale.colourise(e, false))?;
                    efigs.push_str(&figure(&src, &format!("|{label} - GT| / GT")));
                }
                let bar = scale.colour_bar(&format!("cb_e_{i}"), "rel. error", 130);
                h.push_str(&format!("<div class=\"strip\">{efigs}{bar}</div>"));
            }
        }
        h.push_str("</div>");
    }
    if rows.len() < scene.frames.len() {
        h.push_str(&format!(
            "<p class=\"note\">{} of {} views shown; the 3D view has all of them.</p>",
            rows.len(),
            scene.frames.len()
        ));
    }
    Ok(h)
}

/// PSNR of `pred` against `gt` when they have the same size.
fn psnr(pred: &Image<f32>, gt: &Image<f32>) -> Option<f64> {
    if !pred.same_size(gt) {
        return None;
    }
    nevstereo_eval::nvs::nvs_metrics(pred, gt).ok().map(|m| m.psnr)
}

/// The held-out renders of the coarse and refined fields beside the GT images (or the run's own copy of the
/// photo when there is no GT), each with its PSNR.
pub fn heldout_section(rf: &RunFolder, files: &Path) -> Result<String> {
    let Some(scene) = rf.scene.as_ref() else { return Ok(String::new()) };
    let mut h = String::new();
    for (i, f) in scene.frames.iter().enumerate() {
        let stem = f.stem();
        let renders: Vec<(&str, std::path::PathBuf)> =
            [("coarse field", "coarse_field"), ("refined field", "refined_field")]
                .into_iter()
                .filter_map(|(l, st)| rf.stage_file(st, &format!("val/{stem}.png")).map(|p| (l, p)))
                .collect();
        if renders.is_empty() {
            continue;
        }
        let reference = match (rf.gt.as_ref(), rf.gt_index(&f.name)) {
            (Some(gt), Some(gi)) => Some(("GT image", nevstereo_io::load_rgb(gt, gi)?)),
            _ => nevstereo_io::load_rgb(scene, i).ok().map(|img| ("held-out photo", img)),
        };
        let mut figs = String::new();
        if let Some((label, img)) = &reference {
            figs.push_str(&figure(&save(files, &format!("{stem}_heldout_ref.png"), &rgb8(img))?, label));
        }
        for (k, (label, p)) in renders.iter().enumerate() {
            let img = image_io::read_rgb(p)?;
            let score = reference.as_ref().and_then(|(_, r)| psnr(&img, r));
            let caption = match score {
                Some(s) => format!("{label}: PSNR {s:.2} dB"),
                None => format!("{label} (no reference of its size)"),
            };
            figs.push_str(&figure(&save(files, &format!("{stem}_heldout{k}.png"), &rgb8(&img))?, &caption));
        }
        h.push_str(&format!("<div class=\"view\"><h3>{}</h3><div class=\"strip\">{figs}</div></div>", esc(&f.name)));
    }
    Ok(h)
}

/// The previews of every view for the 3D view's panel: the input image, the final (else the latest) depth on its
/// own scale, and the final confidence.
pub fn view_files(rf: &RunFolder, files: &Path) -> Result<Vec<ViewFiles>> {
    let Some(scene) = rf.scene.as_ref() else { return Ok(vec![]) };
    let mut out = vec![];
    for f in &scene.frames {
        let stem = f.stem();
        let mut v = ViewFiles { name: f.name.clone(), ..Default::default() };
        if let Ok(img) = image_io::read_rgb(&f.image) {
            v.image = Some(save(files, &format!("{stem}_image.png"), &rgb8(&img))?);
        }
        if let Some((_, d)) = stage_depths(rf, &stem)?.pop()
            && let Some(s) = Scale::of_quantiles([&d], 0.02, 0.98)
        {
            v.depth = Some(save(files, &format!("{stem}_panel_depth.png"), &s.colourise(&d, true))?);
        }
        if let Some(c) = read_depth_if(rf.stage_file("r2_stereo", &format!("confidence/{stem}.exr")))? {
            let s = Scale { lo: 0.0, hi: 1.0 };
            v.confidence = Some(save(files, &format!("{stem}_panel_confidence.png"), &s.colourise(&c, false))?);
        }
        out.push(v);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spaced_views_include_the_first_and_the_last() {
        assert_eq!(spaced(3, 6), vec![0, 1, 2]);
        assert_eq!(spaced(24, 6), vec![0, 5, 9, 14, 18, 23]);
        assert_eq!(spaced(5, 1), vec![0]);
    }

    #[test]
    fn the_error_map_is_relative_and_nan_where_either_is_invalid() {
        let d = Image { width: 3, height: 1, channels: 1, data: vec![1.1, 0.0, 2.0] };
        let g = Image { width: 3, height: 1, channels: 1, data: vec![1.0, 1.0, f32::NAN] };
        let e = rel_error(&d, &g);
        assert!((e.data[0] - 0.1).abs() < 1e-6 && e.data[1].is_nan() && e.data[2].is_nan());
    }
}
