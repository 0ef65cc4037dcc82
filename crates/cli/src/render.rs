//! `nevstereo render CKPT --data DATA --out DIR`: renders a trained field (or 3DGS Gaussians) at a data set's
//! cameras (RGB PNG, depth PNG16 (mm) + PFM + preview, accumulation) and scores the renders when the images exist; with `--orbit`,
//! `--interpolate` or `--path`, along a camera path instead (`render_path.rs`).

use anyhow::{Context, Result, bail};
use clap::Args;
use nevstereo_pipeline::backbone::Trained;
use std::path::PathBuf;

/// Arguments of `nevstereo render`.
#[derive(Args, Debug)]
pub struct RenderArgs {
    /// A field checkpoint (a folder with field.json, or the file) or 3DGS Gaussians (a .ply, or a folder with
    /// gaussians.ply or gs-train's point_cloud.ply).
    pub ckpt: PathBuf,
    /// The data set whose cameras are rendered (with --orbit / --interpolate: the cameras the path follows).
    #[arg(long, required_unless_present = "path")]
    pub data: Option<PathBuf>,
    /// Which frames (the data set's split, else the `[ingest]` holdout rule).
    #[arg(long, value_enum, default_value = "all")]
    pub split: crate::values::SplitArg,
    /// The configuration (`render` reads `[ingest]`'s `holdout` for data sets without a split).
    #[command(flatten)]
    pub cfg: crate::config_args::ConfigArgs,
    #[command(flatten)]
    pub backend: crate::backend_args::BackendArgs,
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
    /// Render N frames around an orbit fitted to the data set's cameras (centre: where their optical axes meet).
    #[arg(long, value_name = "N", group = "trajectory")]
    pub orbit: Option<usize>,
    /// Render K frames between each pair of consecutive data-set poses, and the poses (slerp, linear centres).
    #[arg(long, value_name = "K", group = "trajectory")]
    pub interpolate: Option<usize>,
    /// Render the cameras of a nerfstudio camera path (camera_path.json: camera_to_world, fov, render_width/height).
    #[arg(long, value_name = "FILE", group = "trajectory", conflicts_with_all = ["cameras", "split"])]
    pub path: Option<PathBuf>,
    /// Frames per second of a camera path's MP4 (and its camera_path.json).
    #[arg(long, default_value_t = 24.0)]
    pub fps: f64,
}

impl RenderArgs {
    /// The camera path asked for, if any.
    fn trajectory(&self) -> Option<crate::render_path::Trajectory> {
        use crate::render_path::Trajectory;
        self.orbit
            .map(Trajectory::Orbit)
            .or(self.interpolate.map(Trajectory::Interpolate))
            .or(self.path.clone().map(Trajectory::File))
    }
}

/// Runs `nevstereo render`.
pub fn run(args: RenderArgs) -> Result<()> {
    // a camera path is read (and refused with its message) before the backbone is loaded
    let path_cams = match args.trajectory() {
        Some(t) => Some(crate::render_path::cameras(&t, args.data.as_deref(), args.max_width)?),
        None => None,
    };
    // PLY files do not store a background: the `[backbone.gs]` one, as the pipeline renders
    let run_cfg = args.cfg.resolve_with(None, &args.backend.sets())?.config;
    let background = run_cfg.backbone.gs.background;
    let mut trained = match Trained::open(&args.ckpt, background)? {
        Trained::Field(f) if args.sample_scale != 1.0 => {
            Trained::Field(Box::new(f.with_sample_scale(args.sample_scale)?))
        }
        Trained::Gaussians(_) if args.sample_scale != 1.0 => bail!(
            "--sample-scale {}: 3DGS renders every Gaussian a pixel meets; it has no samples per ray",
            args.sample_scale
        ),
        t => t,
    };
    crate::backend_args::render_on("render", &mut trained, run_cfg.field.backend)?;
    let renderer = trained.renderer();
    if let Some(cams) = path_cams {
        let summary = crate::render_path::render(renderer, &cams, &args.out, args.fps)?;
        if args.json {
            println!("{summary}");
        }
        return Ok(());
    }
    let data = args.data.as_ref().context("--data is needed")?;
    let src = args.cameras.as_ref().unwrap_or(data);
    let scene = nevstereo_io::read_scene(src).with_context(|| format!("reading {}", src.display()))?;
    if !scene.has_poses() {
        bail!("{}: no camera poses to render", src.display());
    }
    let scene = scene.with_split_or_every(run_cfg.ingest.holdout);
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
        let r = renderer.render(&cam, &pose).map_err(|e| anyhow::anyhow!("rendering {}: {e}", f.name))?;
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
