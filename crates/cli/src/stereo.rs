//! `nevstereo stereo LEFT RIGHT --max-disp N --out DISP.pfm`: match one rectified pair.

use anyhow::{Context, Result, bail};
use clap::Args;
use nevstereo_io::image_io;
use nevstereo_stereo::PixelState;
use std::path::PathBuf;

/// Arguments of `nevstereo stereo`.
#[derive(Args, Debug)]
pub struct StereoArgs {
    /// Rectified left image.
    pub left: PathBuf,
    /// Rectified right image (same size).
    pub right: PathBuf,
    /// Disparities searched: 0 .. N-1 (OpenCV's numDisparities).
    #[arg(long, allow_negative_numbers = true)]
    pub max_disp: i64,
    /// Output left-view disparity (PFM; +inf = invalid).
    #[arg(long)]
    pub out: PathBuf,
    /// Matcher: a shorthand for `--set matcher.kind=K` (default: the configuration's, sgm).
    #[arg(long, value_parser = ["sgm", "onnx"])]
    pub matcher: Option<String>,
    /// ONNX model file (with `--matcher onnx`): a shorthand for `--set matcher.model=M`.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// ONNX Runtime library (default: ORT_DYLIB_PATH, then the onnxruntime Python wheel).
    #[arg(long)]
    pub ort_lib: Option<PathBuf>,
    /// The configuration: `stereo` reads `[matcher]` (SGM settings in `[matcher.sgm]`, e.g.
    /// `--set matcher.sgm.p2=96`; `matcher.use_filled` also writes the pixels filled by post-processing).
    #[command(flatten)]
    pub cfg: crate::config_args::ConfigArgs,
    /// Write the per-pixel state as an 8-bit PNG (0 invalid, 255 valid, 128 filled).
    #[arg(long)]
    pub state: Option<PathBuf>,
    /// Print one JSON object with the result summary on the last line.
    #[arg(long)]
    pub json: bool,
}

/// Runs the command.
pub fn run(a: StereoArgs) -> Result<()> {
    if a.max_disp <= 0 {
        bail!("--max-disp must be positive, got {}", a.max_disp);
    }
    let max_disp = u32::try_from(a.max_disp).with_context(|| format!("--max-disp {} is too large", a.max_disp))?;
    let left = image_io::read_rgb(&a.left).with_context(|| format!("reading the left image {}", a.left.display()))?;
    let right =
        image_io::read_rgb(&a.right).with_context(|| format!("reading the right image {}", a.right.display()))?;
    if !left.same_size(&right) {
        bail!(
            "the images differ in size: {} is {}x{}, {} is {}x{}",
            a.left.display(),
            left.width,
            left.height,
            a.right.display(),
            right.width,
            right.height
        );
    }
    let mut extra = vec![];
    if let Some(k) = &a.matcher {
        extra.push(format!("matcher.kind=\"{k}\""));
    }
    if let Some(m) = &a.model {
        extra.push(format!("matcher.model={}", toml::Value::String(m.display().to_string())));
    }
    let cfg = a.cfg.resolve_with(None, &extra)?.config.matcher;
    let with_filled = cfg.use_filled;
    let matcher = nevstereo_pipeline::stages::matcher(&cfg, a.ort_lib.clone())?;
    let t = std::time::Instant::now();
    let disp = matcher
        .compute(&left, &right, max_disp)
        .with_context(|| format!("matching {} and {}", a.left.display(), a.right.display()))?;
    let secs = t.elapsed().as_secs_f64();
    image_io::write_pfm(&a.out, &disp.to_image(with_filled)).with_context(|| format!("writing {}", a.out.display()))?;
    if let Some(p) = &a.state {
        let data = disp
            .state
            .data
            .iter()
            .map(|&s| match s {
                x if x == PixelState::Valid as u8 => 255,
                x if x == PixelState::Filled as u8 => 128,
                _ => 0,
            })
            .collect();
        let im = nevstereo_geom::Image { width: disp.width(), height: disp.height(), channels: 1, data };
        image_io::write_png8(p, &im).with_context(|| format!("writing {}", p.display()))?;
    }
    let (valid, filled, invalid) = disp.fractions();
    if a.json {
        let j = serde_json::json!({
            "matcher": matcher.name(),
            "width": left.width,
            "height": left.height,
            "max_disp": max_disp,
            "time_s": secs,
            "valid_frac": valid,
            "filled_frac": filled,
            "invalid_frac": invalid,
            "with_filled": with_filled,
            "out": a.out,
        });
        println!("{j}");
    } else {
        println!(
            "{}: {}x{}, {max_disp} disparities, {:.3} s; valid {:.1}%, filled {:.1}%, invalid {:.1}% -> {}",
            matcher.name(),
            left.width,
            left.height,
            secs,
            100.0 * valid,
            100.0 * filled,
            100.0 * invalid,
            a.out.display()
        );
    }
    Ok(())
}
