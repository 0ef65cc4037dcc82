//! `nevstereo bench gs-render`: the time to render a view with trained Gaussians (`nevstereo_gaussians`'s CPU
//! rasteriser) against the radiance field of a preset at the same cameras. The field is freshly initialised:
//! its render does the same work whatever its weights (a fixed number of samples per ray at every level, no
//! early termination), so a trained checkpoint is not needed to time it.

use anyhow::{Context, Result};
use nevstereo_field::{FieldConfig, Normalization, TrainedField};
use nevstereo_gaussians::GsRenderer;
use nevstereo_geom::ViewRenderer;
use std::path::Path;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() { f64::NAN } else { v[v.len() / 2] }
}

/// Renders up to `views` frames of `data` with the Gaussians of `ply` and with a field of `field`; prints one
/// JSON object (milliseconds per view, median over the views, after one warm-up render each).
pub fn run(ply: &Path, data: &Path, field: &FieldConfig, views: usize) -> Result<()> {
    let scene = nevstereo_io::read_scene(data).with_context(|| format!("reading {}", data.display()))?;
    let frames: Vec<usize> = (0..scene.frames.len()).filter(|&i| scene.frames[i].pose.is_some()).take(views).collect();
    if frames.is_empty() {
        anyhow::bail!("{}: no posed frames", data.display());
    }
    let g = nevstereo_gaussians::ply::read(ply).with_context(|| format!("reading {}", ply.display()))?;
    let n_gaussians = g.len();
    let gs = GsRenderer::new(g, [0.0; 3]);
    let centres: Vec<_> = scene.frames.iter().filter_map(|f| f.pose.map(|p| p.t)).collect();
    let fld = TrainedField::new(field, Normalization::from_centers(&centres))?;
    let time = |r: &dyn ViewRenderer| -> Result<Vec<f64>> {
        let (c, p) = (scene.pinhole(frames[0]), scene.frames[frames[0]].pose.unwrap_or_default());
        r.render(&c, &p).map_err(anyhow::Error::msg)?;
        frames
            .iter()
            .map(|&i| {
                let (c, p) = (scene.pinhole(i), scene.frames[i].pose.unwrap_or_default());
                let t = Instant::now();
                r.render(&c, &p).map_err(anyhow::Error::msg)?;
                Ok(t.elapsed().as_secs_f64() * 1e3)
            })
            .collect()
    };
    let gs_ms = median(time(&gs)?);
    let field_ms = median(time(&fld)?);
    let cam = scene.pinhole(frames[0]);
    let js = serde_json::json!({
        "data": data, "ply": ply, "gaussians": n_gaussians, "views": frames.len(),
        "width": cam.width, "height": cam.height, "threads": rayon::current_num_threads(),
        "gs_ms_per_view": gs_ms, "field_ms_per_view": field_ms, "field_over_gs": field_ms / gs_ms,
        "field_samples_per_ray": field.samples_per_ray(), "field_multisample": field.multisample,
    });
    println!("{js}");
    Ok(())
}
