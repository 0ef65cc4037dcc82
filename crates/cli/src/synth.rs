//! `nevstereo synth --scene tabletop|room|textureless-wall --views N --width W --height H
//! --trajectory orbit|video|forward --seed S --out DIR [--pose-noise-deg A --pose-noise-rel R] [--holdout K]`:
//! a synthetic data set with exact ground truth.

use anyhow::Context;
use clap::Args;
use nevstereo_synth::dataset::{DatasetConfig, write_dataset};
use nevstereo_synth::{SceneKind, SynthConfig, Trajectory};
use std::path::PathBuf;

/// Arguments of `nevstereo synth`.
#[derive(Args)]
pub struct SynthArgs {
    /// Scene.
    #[arg(long, value_enum, default_value = "room")]
    pub scene: crate::values::SceneArg,
    /// Number of views.
    #[arg(long, default_value_t = 60)]
    pub views: usize,
    /// Image width.
    #[arg(long, default_value_t = 320)]
    pub width: u32,
    /// Image height.
    #[arg(long, default_value_t = 240)]
    pub height: u32,
    /// Camera trajectory.
    #[arg(long, value_enum, default_value = "orbit")]
    pub trajectory: crate::values::TrajectoryArg,
    /// Seed of the layout, textures, trajectory, sparse points and pose noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder (the data set).
    #[arg(long)]
    pub out: PathBuf,
    /// RMS rotation noise (degrees) of the poses in `noisy/`.
    #[arg(long, default_value_t = 0.0)]
    pub pose_noise_deg: f64,
    /// RMS translation noise of the poses in `noisy/`, relative to the spread of the camera centres.
    #[arg(long, default_value_t = 0.0)]
    pub pose_noise_rel: f64,
    /// Every K-th view (starting with the first) is held out for validation; 0 = none.
    #[arg(long, default_value_t = 8)]
    pub holdout: usize,
    /// Number of sparse GT points with tracks.
    #[arg(long, default_value_t = 4000)]
    pub points: usize,
    /// Supersampling per axis (n x n rotated-grid samples per pixel).
    #[arg(long, default_value_t = 2)]
    pub supersampling: u32,
    /// Shadow rays per sub-sample.
    #[arg(long, default_value_t = 2)]
    pub shadow_rays: u32,
    /// Use only procedural textures (no photo textures from ../shared/data).
    #[arg(long)]
    pub no_photo_textures: bool,
    /// Print one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// Bytes per pixel of one view while it renders and is written: RGB, depth (twice) and coverage as f32,
/// the per-row buffers, and the encoded 8-bit PNG, 16-bit PNG and EXR.
const SYNTH_BYTES_PER_PIXEL: u64 = 48;

/// Refuses, before rendering, an image size whose views (rendered in parallel, one per worker thread) need more
/// memory than is available.
fn check_size(args: &SynthArgs) -> anyhow::Result<()> {
    let pixels = (args.width as u64).saturating_mul(args.height as u64);
    let at_once = (args.views.min(rayon::current_num_threads()).max(1)) as u64;
    let need = pixels.saturating_mul(SYNTH_BYTES_PER_PIXEL).saturating_mul(at_once);
    let budget = nevstereo_pipeline::validate::MemoryBudget::resolve(None)?;
    if need > budget.bytes {
        anyhow::bail!(
            "--width {} --height {}: {} views rendered at once need about {:.1} GiB, more than {:.1} GiB ({}); \
             choose a smaller image size",
            args.width,
            args.height,
            at_once,
            need as f64 / (1u64 << 30) as f64,
            budget.bytes as f64 / (1u64 << 30) as f64,
            budget.source
        );
    }
    Ok(())
}

/// Runs `nevstereo synth`.
pub fn run(args: &SynthArgs, quiet: bool) -> anyhow::Result<()> {
    check_size(args)?;
    let scene: SceneKind = args.scene.into();
    let trajectory: Trajectory = args.trajectory.into();
    let cfg = DatasetConfig {
        scene,
        views: args.views,
        width: args.width,
        height: args.height,
        trajectory,
        seed: args.seed,
        holdout: args.holdout,
        points: args.points,
        pose_noise_deg: args.pose_noise_deg,
        pose_noise_rel: args.pose_noise_rel,
        render: SynthConfig {
            supersampling: args.supersampling,
            shadow_rays: args.shadow_rays,
            photo_textures: !args.no_photo_textures,
            ..Default::default()
        },
    };
    let bar = if quiet || args.json {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(args.views as u64).with_message("rendering")
    };
    let s = write_dataset(&cfg, &args.out, &|n| bar.set_position(n as u64))
        .with_context(|| format!("writing the synthetic data set to {}", args.out.display()))?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        println!("synth      {} ({} views, {} train / {} val)", args.out.display(), s.views, s.train, s.val);
        println!("scene      {} ({} triangles, extent {:.3} m)", scene.name(), s.triangles, s.extent);
        println!("points     {}", s.points);
        println!("noisy      {}", if s.noisy { "noisy/ written" } else { "no" });
        println!("time       {:.2} s ({:.2} s rendering)", s.total_s, s.render_s);
    }
    Ok(())
}
