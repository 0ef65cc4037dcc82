//! `nevstereo render CKPT --orbit N | --interpolate K --data DATA` and `render CKPT --path camera_path.json`: the
//! field along a camera path (`nevstereo_pipeline::camera_path`): `rgb/NNNNN.png`, `depth/NNNNN.exr` (median
//! depth along the optical axis, metres) and `depth/NNNNN.png` (16-bit mm), `depth_preview/NNNNN.png` (turbo, one
//! scale for every frame), `accumulation/NNNNN.png`, the path itself as `camera_path.json` (nerfstudio's format),
//! and `rgb.mp4` / `depth.mp4` when `ffmpeg` is on the PATH (said when it is not).

use anyhow::{Context, Result, bail};
use nevstereo_geom::Image;
use nevstereo_geom::ViewRenderer;
use nevstereo_io::image_io;
use nevstereo_pipeline::camera_path::{self, Orbit, PathCamera};
use std::path::{Path, PathBuf};

/// The camera path a `render` asked for.
#[derive(Clone, Debug, PartialEq)]
pub enum Trajectory {
    /// `--orbit N`.
    Orbit(usize),
    /// `--interpolate K`.
    Interpolate(usize),
    /// `--path FILE`.
    File(PathBuf),
}

/// The path's cameras: fitted to or between the data set's cameras, or read from the file; every camera scaled
/// to at most `max_width`.
pub fn cameras(t: &Trajectory, data: Option<&Path>, max_width: Option<u32>) -> Result<Vec<PathCamera>> {
    let mut cams = match t {
        Trajectory::File(p) => camera_path::read_nerfstudio(p)?,
        Trajectory::Orbit(0) => bail!("--orbit 0: an orbit needs at least one frame"),
        Trajectory::Orbit(_) | Trajectory::Interpolate(_) => {
            let Some(data) = data else { bail!("--orbit and --interpolate need --data (the cameras to follow)") };
            let scene = nevstereo_io::read_scene(data).with_context(|| format!("reading {}", data.display()))?;
            let posed: Vec<usize> = (0..scene.frames.len()).filter(|&i| scene.frames[i].pose.is_some()).collect();
            let Some(&first) = posed.first() else { bail!("{}: no camera poses to follow", data.display()) };
            let poses: Vec<_> = posed.iter().filter_map(|&i| scene.frames[i].pose).collect();
            let cam = scene.pinhole(first);
            if posed.iter().any(|&i| scene.pinhole(i) != cam) {
                tracing::warn!("{}: the cameras differ; the path uses the first one's intrinsics", data.display());
            }
            let path = match t {
                Trajectory::Orbit(n) => {
                    let o = Orbit::fit(&poses)?;
                    tracing::info!(
                        "orbit of {n} frames around ({:.3}, {:.3}, {:.3}), radius {:.3}, height {:.3}",
                        o.centre.x,
                        o.centre.y,
                        o.centre.z,
                        o.radius,
                        o.height
                    );
                    o.poses(*n)
                }
                Trajectory::Interpolate(k) => camera_path::interpolate(&poses, *k),
                Trajectory::File(_) => unreachable!(),
            };
            path.into_iter().map(|pose| PathCamera { pose, camera: cam }).collect()
        }
    };
    if let Some(mw) = max_width {
        for c in cams.iter_mut().filter(|c| c.camera.width > mw) {
            let h = ((c.camera.height as f64 * mw as f64 / c.camera.width as f64).round() as u32).max(1);
            c.camera = c.camera.scaled(mw, h);
        }
    }
    Ok(cams)
}

/// `ffmpeg` on the PATH.
pub fn ffmpeg() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).map(|d| d.join("ffmpeg")).find(|p| p.is_file())
}

/// The 2nd and 98th percentiles of a depth map's valid values.
fn depth_range(d: &Image<f32>) -> Option<(f32, f32)> {
    let mut v: Vec<f32> = d.data.iter().copied().filter(|x| x.is_finite() && *x > 0.0).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let pct = |p: f64| v[((v.len() - 1) as f64 * p) as usize];
    Some((pct(0.02), pct(0.98)))
}

/// Renders `cams` into `out`; returns the summary (frames, seconds, the MP4s written).
pub fn render(renderer: &dyn ViewRenderer, cams: &[PathCamera], out: &Path, fps: f64) -> Result<serde_json::Value> {
    if !(fps.is_finite() && fps > 0.0) {
        bail!("--fps {fps}: must be a positive number");
    }
    for sub in ["rgb", "depth", "depth_preview", "accumulation"] {
        let d = out.join(sub);
        std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
    }
    let t0 = std::time::Instant::now();
    let mut range = None;
    for (i, c) in cams.iter().enumerate() {
        let r = renderer.render(&c.camera, &c.pose).map_err(|e| anyhow::anyhow!("rendering frame {i}: {e}"))?;
        let name = format!("{i:05}.png");
        image_io::write_rgb_png(&out.join("rgb").join(&name), &r.rgb)?;
        image_io::write_depth_exr(&out.join("depth").join(format!("{i:05}.exr")), &r.depth)?;
        image_io::write_depth_png16(&out.join("depth").join(&name), &r.depth)?;
        // one colour scale for the whole path: the first frame with depth sets it
        if range.is_none() {
            range = depth_range(&r.depth);
        }
        let (lo, hi) = range.unzip();
        image_io::write_preview(&out.join("depth_preview").join(&name), &r.depth, lo, hi)?;
        let acc = r.accumulation.as_ref().context("the renderer has no accumulation")?;
        image_io::write_rgb_png(&out.join("accumulation").join(&name), acc)?;
        if (i + 1) % 10 == 0 || i + 1 == cams.len() {
            tracing::info!("rendered {} of {} frames", i + 1, cams.len());
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    camera_path::write_nerfstudio(&out.join("camera_path.json"), cams, fps)?;
    let mut videos = vec![];
    match ffmpeg() {
        None => eprintln!(
            "ffmpeg is not on the PATH: no MP4 written; the frames are in {}/rgb (with ffmpeg: ffmpeg -framerate \
             {fps} -i {}/rgb/%05d.png -pix_fmt yuv420p rgb.mp4)",
            out.display(),
            out.display()
        ),
        Some(ff) => {
            for (dir, mp4) in [("rgb", "rgb.mp4"), ("depth_preview", "depth.mp4")] {
                let o = std::process::Command::new(&ff)
                    .args(["-y", "-loglevel", "error", "-framerate", &fps.to_string(), "-i"])
                    .arg(out.join(dir).join("%05d.png"))
                    .args(["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-pix_fmt", "yuv420p"])
                    .arg(out.join(mp4))
                    .output()
                    .with_context(|| format!("running {}", ff.display()))?;
                if !o.status.success() {
                    bail!("{} failed writing {mp4}: {}", ff.display(), String::from_utf8_lossy(&o.stderr).trim());
                }
                videos.push(mp4);
            }
            eprintln!(
                "wrote {}",
                videos.iter().map(|v| out.join(v).display().to_string()).collect::<Vec<_>>().join(", ")
            );
        }
    }
    eprintln!("rendered {} frames in {secs:.1} s into {}", cams.len(), out.display());
    Ok(serde_json::json!({"rendered": cams.len(), "seconds": secs, "mp4": videos, "camera_path": "camera_path.json"}))
}
