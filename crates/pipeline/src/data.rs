//! The working data set of a run: the input scene, ingested (downscaled) into the run folder in the
//! synthetic/COLMAP layout (`images/`, `sparse/0/`, `transforms.json`, `depth/`, `split.json`, `gt_mesh.ply`),
//! which every later stage reads with `nevstereo_io::read_scene`.

use anyhow::{Context, Result, bail};
use nevstereo_geom::{Camera, Image};
use nevstereo_io::photo::Orientation;
use nevstereo_io::{Scene, image_io};
use std::path::Path;

/// Writes the scene's posed layout into `dir`: `sparse/0/` (COLMAP text), `transforms.json`, `split.json`.
pub fn write_layout(scene: &Scene, dir: &Path) -> Result<()> {
    if scene.has_poses() {
        nevstereo_io::colmap::write_text(scene, &dir.join("sparse/0"))?;
        nevstereo_io::transforms::write(scene, &dir.join("transforms.json"))?;
    }
    if let Some(s) = &scene.split {
        nevstereo_io::write_atomic(&dir.join("split.json"), &serde_json::to_vec_pretty(s)?)?;
    }
    Ok(())
}

/// Ingests the data set at `input` into `out`: images downscaled to at most `max_width` (0 = keep), intrinsics,
/// sparse-point tracks and GT depth scaled with them, the GT mesh copied. Returns the scene as read back from
/// `out` and notes for the manifest.
pub fn ingest_scene(input: &Path, out: &Path, max_width: u32) -> Result<(Scene, Vec<String>)> {
    let rep =
        nevstereo_io::read_scene_report(input).with_context(|| format!("reading the data set {}", input.display()))?;
    let mut scene = rep.scene;
    let mut notes = vec![format!("format {}, {} frames", scene.format, scene.frames.len())];
    if scene.frames.is_empty() {
        bail!("{}: no images found (expected a folder of photos or a data set)", input.display());
    }
    if !rep.missing.is_empty() {
        notes.push(format!("{} files named by the data set are missing (skipped)", rep.missing.len()));
    }
    let sources: Vec<_> = scene.frames.iter().map(|f| f.image.clone()).collect();
    let orient = if scene.has_poses() { Orientation::Stored } else { Orientation::Apply };
    let ing = crate::ingest::ingest_images(&sources, &out.join("images"), max_width, orient)?;
    // cameras: scale each frame's camera to its ingested size (frames of one camera share the scale)
    let mut cams: Vec<Option<Camera>> = vec![None; scene.cameras.len()];
    for (f, i) in scene.frames.iter().zip(&ing) {
        let c = &scene.cameras[f.camera];
        if c.width != 0 && (c.width as f64 - i.width as f64 / i.scale).abs() > 1.5 {
            bail!(
                "{}: image is {}x{} but its camera says {}x{}",
                f.image.display(),
                (i.width as f64 / i.scale).round(),
                (i.height as f64 / i.scale).round(),
                c.width,
                c.height
            );
        }
        if cams[f.camera].is_none() {
            let nc = if i.scale != 1.0 { c.scaled(i.width, i.height) } else { c.clone() };
            cams[f.camera] = Some(nc);
        }
    }
    scene.cameras = cams.into_iter().enumerate().map(|(k, c)| c.unwrap_or_else(|| scene.cameras[k].clone())).collect();
    if let Some(pts) = &mut scene.points {
        for p in &mut pts.points {
            for (fi, xy) in &mut p.track {
                let s = ing[*fi].scale;
                *xy = [xy[0] * s, xy[1] * s];
            }
        }
    }
    // GT depth at the ingested size
    let mut depth_frames = 0;
    for (k, f) in scene.frames.iter_mut().enumerate() {
        f.image = out.join("images").join(&ing[k].name);
        if let Some(d) = f.depth_gt.take() {
            let dm = image_io::read_depth(&d.path, Some(d.scale))
                .with_context(|| format!("reading GT depth {}", d.path.display()))?;
            let dm = if dm.width != ing[k].width || dm.height != ing[k].height {
                dm.resize_nearest(ing[k].width, ing[k].height)
            } else {
                dm
            };
            let p = out.join("depth").join(format!("{}.exr", f.stem()));
            image_io::write_depth_exr(&p, &dm)?;
            f.depth_gt = Some(nevstereo_io::DepthRef { path: p, scale: 1.0 });
            depth_frames += 1;
        }
    }
    if depth_frames > 0 {
        notes.push(format!("GT depth for {depth_frames} frames"));
    }
    // lens distortion of a posed data set: the images are undistorted to pinhole cameras here (the poses are
    // unchanged); without poses SfM estimates and removes the distortion itself
    if scene.has_poses() {
        undistort_scene(&mut scene, out, &ing, &mut notes)?;
    }
    if let Some(m) = scene.gt_mesh.take() {
        let dst = out.join("gt_mesh.ply");
        std::fs::copy(&m, &dst).with_context(|| format!("copying the GT mesh {}", m.display()))?;
        scene.gt_mesh = Some(dst);
    }
    scene.root = out.to_path_buf();
    write_layout(&scene, out)?;
    if !scene.has_poses() {
        notes.push("no poses: SfM is needed".into());
    }
    Ok((scene, notes))
}

/// Undistorts the ingested images of every distorted camera of `scene` (in `out/images`) to the pinhole camera of
/// the valid area and replaces the camera; sparse-point observations move with the pixels. GT depth of a distorted
/// camera is resampled with the same map (nearest sample, no mixing across depth edges).
fn undistort_scene(
    scene: &mut Scene,
    out: &Path,
    ing: &[crate::ingest::Ingested],
    notes: &mut Vec<String>,
) -> Result<()> {
    use nevstereo_geom::undistort::UndistortMap;
    use rayon::prelude::*;
    let distorted: Vec<usize> = (0..scene.cameras.len()).filter(|&k| !scene.cameras[k].is_pinhole()).collect();
    if distorted.is_empty() {
        return Ok(());
    }
    let mut undistorted_frames = 0;
    for &k in &distorted {
        let src = scene.cameras[k].clone();
        let map = UndistortMap::new(&src);
        let frames: Vec<usize> = (0..scene.frames.len()).filter(|&i| scene.frames[i].camera == k).collect();
        frames.par_iter().try_for_each(|&i| -> Result<()> {
            let path = out.join("images").join(&ing[i].name);
            let img = image_io::read_rgb(&path).with_context(|| format!("reading {}", path.display()))?;
            let und = map.apply(&img).with_context(|| format!("undistorting {}", path.display()))?;
            write_rgb_keep_format(&path, &und)
        })?;
        undistorted_frames += frames.len();
        if let Some(pts) = &mut scene.points {
            let pin = map.pinhole;
            for p in &mut pts.points {
                for (fi, xy) in &mut p.track {
                    if scene.frames[*fi].camera == k {
                        let r = src.unproject(&nevstereo_geom::Vector2::new(xy[0], xy[1]));
                        *xy = [pin.fx * r.x + pin.cx, pin.fy * r.y + pin.cy];
                    }
                }
            }
        }
        for &i in &frames {
            if let Some(d) = &scene.frames[i].depth_gt {
                let dm = image_io::read_depth(&d.path, Some(d.scale))
                    .with_context(|| format!("reading GT depth {}", d.path.display()))?;
                if (dm.width, dm.height) == (src.width, src.height) {
                    let mut o = Image::new(dm.width, dm.height, 1);
                    for (j, m) in map.map.iter().enumerate() {
                        o.data[j] = if m[0].is_nan() {
                            f32::NAN
                        } else {
                            let x = (m[0] as u32).min(dm.width - 1);
                            let y = (m[1] as u32).min(dm.height - 1);
                            dm.get(x, y, 0)
                        };
                    }
                    let p = out.join("depth").join(format!("undistorted_{}.exr", scene.frames[i].stem()));
                    image_io::write_depth_exr(&p, &o)?;
                    scene.frames[i].depth_gt = Some(nevstereo_io::DepthRef { path: p, scale: 1.0 });
                }
            }
        }
        let msg = format!(
            "camera {k} ({}): {} image(s) undistorted to a pinhole camera (fx {:.1} -> {:.1})",
            src.model.name(),
            frames.len(),
            src.focal_principal().0,
            map.pinhole.fx
        );
        tracing::info!("{msg}");
        notes.push(msg);
        scene.cameras[k] = Camera::from_pinhole(&map.pinhole);
    }
    tracing::debug!("{undistorted_frames} frames undistorted");
    Ok(())
}

/// Writes an RGB image (values in [0, 1]) atomically, encoded as its file extension says.
fn write_rgb_keep_format(path: &Path, img: &Image<f32>) -> Result<()> {
    let buf: Vec<u8> = img.data.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8).collect();
    let rgb = image::RgbImage::from_raw(img.width, img.height, buf).context("image buffer size")?;
    crate::ingest::write_rgb8_keep_format(path, &rgb)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ingest_downscales_lund_door_and_keeps_poses_and_tracks_consistent() {
        let src = nevstereo_io::shared::shared_data("multiview/lund_door/colmap_ground_truth");
        let orig = nevstereo_io::read_scene(&src).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let (scene, _notes) = ingest_scene(&src, dir.path(), 320).unwrap();
        let back = nevstereo_io::read_scene(dir.path()).unwrap();
        assert_eq!(back.frames.len(), orig.frames.len());
        let c = &back.cameras[back.frames[0].camera];
        assert_eq!(c.width, 320);
        // the SIMPLE_RADIAL camera (k1 = -0.034) is undistorted to a pinhole camera of the valid area: the focal
        // length stays within a few percent of the scaled one
        assert!(!orig.cameras[0].is_pinhole() && c.is_pinhole());
        let s = 320.0 / orig.cameras[0].width as f64;
        let rel = c.params[0] / (orig.cameras[0].params[0] * s) - 1.0;
        assert!(rel.abs() < 0.05, "focal changed by {rel}");
        for (a, b) in back.frames.iter().zip(&orig.frames) {
            let (pa, pb) = (a.pose.unwrap(), b.pose.unwrap());
            assert!((pa.t - pb.t).norm() < 1e-9 && (pa.r - pb.r).norm() < 1e-9);
        }
        // scaled and undistorted tracks reproject through the pinhole camera: median error below 0.5 px
        let pts = scene.points.as_ref().unwrap();
        let mut errs = vec![];
        for p in pts.points.iter().take(2000) {
            for &(fi, xy) in &p.track {
                let f = &scene.frames[fi];
                let xc = f.pose.unwrap().inverse().transform_point(&p.xyz);
                if let Some(q) = scene.cameras[f.camera].project(&xc) {
                    errs.push(((q.x - xy[0]).powi(2) + (q.y - xy[1]).powi(2)).sqrt());
                }
            }
        }
        errs.sort_by(f64::total_cmp);
        let (med, p90) = (errs[errs.len() / 2], errs[errs.len() * 9 / 10]);
        eprintln!("reprojection median {med:.3} px, p90 {p90:.3} px over {} observations", errs.len());
        // the dropped distortion would move border points by about 2 px at this size
        assert!(med < 0.5 && p90 < 0.8, "median reprojection {med}, p90 {p90}");
    }
}
