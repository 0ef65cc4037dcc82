//! The report's orbit: the refined field rendered along an orbit fitted to the run's cameras
//! (`camera_path::Orbit`), a small looping animated GIF (`orbit.gif` in the output folder, `[outputs]`
//! `orbit_frames` x `orbit_width`).

use crate::camera_path::Orbit;
use anyhow::{Context, Result, bail};
use nevstereo_geom::ViewRenderer;
use nevstereo_io::Scene;
use std::path::Path;

/// Renders `frames` views of `renderer` (the chosen backbone) around the orbit of `scene`'s posed cameras at `width` pixels (the first
/// camera's aspect) and writes them as a looping GIF at `path` (about 12 frames per second).
pub fn write_orbit_gif(
    renderer: &dyn ViewRenderer,
    scene: &Scene,
    path: &Path,
    frames: usize,
    width: u32,
) -> Result<()> {
    let posed: Vec<usize> = (0..scene.frames.len()).filter(|&i| scene.frames[i].pose.is_some()).collect();
    let Some(&first) = posed.first() else { bail!("no posed camera to fit an orbit to") };
    if frames == 0 || width == 0 {
        bail!("an orbit of {frames} frames at {width} px");
    }
    let poses: Vec<_> = posed.iter().filter_map(|&i| scene.frames[i].pose).collect();
    let cam = scene.pinhole(first);
    let h = ((cam.height as f64 * width as f64 / cam.width as f64).round() as u32).max(1);
    let cam = cam.scaled(width, h);
    if width > u16::MAX as u32 || h > u16::MAX as u32 {
        bail!("a GIF of {width}x{h} is too large");
    }
    let orbit = Orbit::fit(&poses)?;
    let mut buf = Vec::new();
    {
        let mut enc = gif::Encoder::new(&mut buf, width as u16, h as u16, &[]).context("starting the GIF")?;
        enc.set_repeat(gif::Repeat::Infinite).context("writing the GIF")?;
        for pose in orbit.poses(frames) {
            let r = renderer.render(&cam, &pose).map_err(|e| anyhow::anyhow!("rendering an orbit frame: {e}"))?;
            let rgb: Vec<u8> = r
                .rgb
                .data
                .iter()
                .map(|&v| if v.is_finite() { (v.clamp(0.0, 1.0) * 255.0).round() as u8 } else { 0 })
                .collect();
            let mut f = gif::Frame::from_rgb_speed(width as u16, h as u16, &rgb, 10);
            f.delay = 8;
            enc.write_frame(&f).context("writing the GIF")?;
        }
    }
    nevstereo_io::write_atomic(path, &buf)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_orbit_gif_has_its_frames_at_its_size() {
        let dir = tempfile::tempdir().unwrap();
        let cfg: nevstereo_field::FieldConfig = crate::config::resolve("test", None, &[]).unwrap().field;
        let field = nevstereo_field::TrainedField::new(&cfg, nevstereo_field::Normalization::identity()).unwrap();
        let mut scene = Scene::default();
        scene
            .cameras
            .push(nevstereo_geom::Camera::from_pinhole(&nevstereo_geom::Pinhole::new(40.0, 40.0, 32.0, 24.0, 64, 48)));
        for i in 0..4 {
            let a = i as f64 * 0.4;
            let eye = nalgebra::Vector3::new(2.0 * a.cos(), 2.0 * a.sin(), 0.5);
            let pose = crate::camera_path::look_at(&eye, &nalgebra::Vector3::zeros(), &nalgebra::Vector3::z());
            scene.frames.push(nevstereo_io::Frame {
                name: format!("{i}.png"),
                image: dir.path().join(format!("{i}.png")),
                camera: 0,
                pose: Some(pose),
                depth_gt: None,
            });
        }
        let p = dir.path().join("orbit.gif");
        write_orbit_gif(&field, &scene, &p, 5, 32).unwrap();
        let mut d = gif::DecodeOptions::new();
        d.set_color_output(gif::ColorOutput::RGBA);
        let mut dec = d.read_info(std::fs::File::open(&p).unwrap()).unwrap();
        assert_eq!((dec.width(), dec.height()), (32, 24));
        let mut n = 0;
        while dec.read_next_frame().unwrap().is_some() {
            n += 1;
        }
        assert_eq!(n, 5);
    }
}
