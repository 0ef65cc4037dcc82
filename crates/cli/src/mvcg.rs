//! `nevstereo mvcg DATA --depth DIR [--field CKPT] --out DIR [--json]`: multi-view confidence voting and joint
//! pose and depth optimisation (docs/method.md section 7).

use anyhow::{Context, Result, bail};
use clap::Args;
use nevstereo_geom::DepthMap;
use nevstereo_io::image_io;
use nevstereo_mvcg::{MvcgConfig, ViewInput};
use std::path::PathBuf;

/// Arguments of `nevstereo mvcg`.
#[derive(Args, Debug)]
pub struct MvcgArgs {
    /// Input data set with poses (COLMAP model, transforms.json, ...).
    pub data: PathBuf,
    /// Folder with one stereo depth map per frame, named by the frame stem (.exr, .pfm, .npy or 16-bit .png in mm).
    #[arg(long)]
    pub depth: PathBuf,
    /// Radiance-field checkpoint folder (`field.json` + `field.safetensors`) for the photometric term (off
    /// without it); the real images of the data set are then read too.
    #[arg(long)]
    pub field: Option<PathBuf>,
    /// Output folder (itself a data set).
    #[arg(long)]
    pub out: PathBuf,
    /// The configuration: `mvcg` reads `[mvcg]` (default preset: paper, i.e. Mv-CG's defaults).
    #[command(flatten)]
    pub cfg: crate::config_args::ConfigArgs,
    /// Print one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs the command.
pub fn run(a: MvcgArgs) -> Result<()> {
    let field = match &a.field {
        Some(f) => Some(
            nevstereo_field::TrainedField::load(f)
                .with_context(|| format!("loading the radiance field {}", f.display()))?,
        ),
        None => None,
    };
    let cfg: MvcgConfig = a.cfg.resolve(None)?.mvcg;
    let scene =
        nevstereo_io::read_scene(&a.data).with_context(|| format!("reading the data set {}", a.data.display()))?;
    if !scene.has_poses() {
        bail!("{}: Mv-CG needs a pose for every frame (run SfM first)", a.data.display());
    }
    let mut views = Vec::with_capacity(scene.frames.len());
    let mut missing = vec![];
    for (i, f) in scene.frames.iter().enumerate() {
        let cam_full = scene.camera(f);
        if !cam_full.is_pinhole() {
            tracing::warn!("frame '{}': camera has distortion; Mv-CG uses its pinhole part", f.name);
        }
        let camera = scene.pinhole(i);
        let depth = match image_io::find_depth(&a.depth, &f.stem()) {
            Some(p) => image_io::read_depth_sized(&p, None, camera.width, camera.height)
                .with_context(|| format!("reading the depth of frame '{}'", f.name))?,
            None => {
                missing.push(f.name.clone());
                DepthMap::filled(camera.width, camera.height, 1, f32::NAN)
            }
        };
        views.push(ViewInput {
            name: f.name.clone(),
            camera,
            pose: f.pose.context("pose checked above")?,
            depth,
            // the real images only for the photometric term
            image: if field.is_some() {
                Some(nevstereo_io::load_rgb(&scene, i).with_context(|| format!("reading the image of '{}'", f.name))?)
            } else {
                None
            },
        });
    }
    if missing.len() == views.len() {
        bail!("{}: no depth map found for any frame (looked for <stem>.exr/.pfm/.npy/.png)", a.depth.display());
    }
    for m in &missing {
        tracing::warn!("frame '{m}': no depth map in {}; kept as a view without valid depth", a.depth.display());
    }
    let rend = field.as_ref().map(|f| f as &dyn nevstereo_geom::ViewRenderer);
    let out = nevstereo_mvcg::run(&views, scene.points.as_ref(), rend, &cfg).context("Mv-CG")?;
    nevstereo_mvcg::write_outputs(&a.out, &scene, &out, &cfg)
        .with_context(|| format!("writing the outputs to {}", a.out.display()))?;
    let flagged: Vec<_> = out.views.iter().filter(|v| !v.flags.is_empty()).map(|v| (&v.name, &v.flags)).collect();
    let last = out.log.last();
    if a.json {
        let j = serde_json::json!({
            "out": a.out,
            "views": out.views.len(),
            "photometric": out.photometric,
            "photometric_note": out.photometric_note,
            "kept_fraction": out.kept_fraction,
            "steps": out.log.len(),
            "seconds": out.seconds,
            "seconds_per_step": out.seconds_per_step,
            "reverted_intervals": out.reverted_intervals,
            "final_loss": last.map(|l| l.loss),
            "missing_depth": missing,
            "flagged_views": flagged.iter().map(|(n, f)| serde_json::json!({"name": n, "flags": f})).collect::<Vec<_>>(),
        });
        println!("{j}");
    } else {
        println!("{}", out.photometric_note);
        println!(
            "Mv-CG: {} views, {} steps in {:.1} s ({:.1} ms/step), kept {:.1}% of the valid depth pixels",
            out.views.len(),
            out.log.len(),
            out.seconds,
            out.seconds_per_step * 1e3,
            out.kept_fraction * 100.0
        );
        for (n, f) in &flagged {
            println!("  flagged {n}: {}", f.join(", "));
        }
        println!("wrote {}", a.out.display());
    }
    Ok(())
}
