//! `nevstereo render CKPT --data DATA --out DIR`: renders a trained field at a data set's cameras (RGB PNG,
//! depth PNG16 (mm) + PFM + preview, accumulation) and scores the renders when the images exist.

use anyhow::{Context, Result, bail};
use clap::Args;
use nevstereo_field::TrainedField;
use std::path::PathBuf;

/// Arguments of `nevstereo render`.
#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Checkpoint folder (or its field.json).
    pub ckpt: PathBuf,
    /// The data set whose cameras are rendered.
    #[arg(long)]
    pub data: PathBuf,
    /// Which frames (the data set's split, else the `[ingest]` holdout rule).
    #[arg(long, value_enum, default_value = "all")]
    pub split: crate::values::SplitArg,
    /// The configuration (`render` reads `[ingest]`'s `holdout` for data sets without a split).
    #[command(flatten)]
    pub cfg: crate::config_args::ConfigArgs,
    /// Render these cameras instead (another data set / camera file with poses).
    #[arg(long)]
    pub cameras: Option<PathBuf>,
    /// Downscale cameras to at most this width.
    #[arg(long)]
    pub max_width: Option<u32>,
    /// Render with this share of the field's samples per ray at every level (in (0, 1]; 1: as trained).
    #[arg(long, default_value_t = 1.0)]
    pub sample_scale: f64,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Print a JSON summary on the last line.
    #[arg(long)]
    pub json: bool,
}

/// Runs `nevstereo render`.
pub fn run(args: RenderArgs) -> Result<()> {
    let field = TrainedField::load(&args.ckpt).with_context(|| format!("loading {}", args.ckpt.display()))?;
    let field = if args.sample_scale == 1.0 { field } else { field.with_sample_scale(args.sample_scale)? };
    let src = args.cameras.as_ref().unwrap_or(&args.data);
    let scene = nevstereo_io::read_scene(src).with_context(|| format!("reading {}", src.display()))?;
    if !scene.has_poses() {
        bail!("{}: no camera poses to render", src.display());
    }
    let scene = scene.with_split_or_every(args.cfg.resolve(None)?.ingest.holdout);
    let (ti, vi) = (scene.train_indices(), scene.val_indices());
    let idx: Vec<usize> = match args.split {
        crate::values::SplitArg::Val => vi,
        crate::values::SplitArg::Train => ti,
        crate::values::SplitArg::All => (0..scene.frames.len()).collect(),
    };
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let mut rendered = 0;
    let t0 = std::time::Instant::now();
    let mut scores = vec![];
    for &i in &idx {
        let f = &scene.frames[i];
        let pose = f.pose.with_context(|| format!("frame {} has no pose", f.name))?;
        let mut cam = scene.cameras[f.camera].pinhole();
        if let Some(mw) = args.max_width
            && cam.width > mw
        {
            let h = ((cam.height as f64 * mw as f64 / cam.width as f64).round() as u32).max(1);
            cam = cam.scaled(mw, h);
        }
        let r = field.render_view(&cam, &pose);
        let stem = f.stem();
        nevstereo_io::image_io::write_rgb_png(&args.out.join(format!("{stem}.png")), &r.rgb)?;
        nevstereo_io::image_io::write_depth_png16(&args.out.join(format!("{stem}_depth.png")), &r.depth)?;
        nevstereo_io::image_io::write_pfm(&args.out.join(format!("{stem}_depth.pfm")), &r.depth)?;
        nevstereo_io::image_io::write_preview(
            &args.out.join(format!("{stem}_depth_preview.png")),
            &r.depth,
            None,
            None,
        )?;
        if args.cameras.is_none()
            && let Ok(img) = nevstereo_io::image_io::read_rgb(&f.image)
        {
            let img = if img.width != cam.width { img.resize_area(cam.width, cam.height) } else { img };
            if img.same_size(&r.rgb) {
                let mse = r.rgb.data.iter().zip(&img.data).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>()
                    / img.data.len() as f64;
                scores.push(nevstereo_field::train::psnr(mse));
            }
        }
        rendered += 1;
    }
    let secs = t0.elapsed().as_secs_f64();
    let mean_psnr = if scores.is_empty() { None } else { Some(scores.iter().sum::<f64>() / scores.len() as f64) };
    eprintln!("rendered {rendered} views in {secs:.1} s into {}; mean PSNR {:?}", args.out.display(), mean_psnr);
    if args.json {
        println!("{}", serde_json::json!({"rendered": rendered, "seconds": secs, "mean_psnr": mean_psnr}));
    }
    Ok(())
}
