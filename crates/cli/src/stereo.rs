//! `nevstereo stereo LEFT RIGHT --max-disp N --out DISP.pfm`: match one rectified pair.

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use nevstereo_io::image_io;
use nevstereo_stereo::{Matcher, OnnxConfig, OnnxMatcher, PixelState, Sgm, SgmConfig};
use std::path::PathBuf;

/// Which matcher to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum MatcherKind {
    /// The built-in Semi-Global Matcher.
    Sgm,
    /// An ONNX stereo model (`--model`), e.g. a FoundationStereo export.
    Onnx,
}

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
    /// Matcher.
    #[arg(long, value_enum, default_value = "sgm")]
    pub matcher: MatcherKind,
    /// ONNX model file (with `--matcher onnx`).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// ONNX Runtime library (default: ORT_DYLIB_PATH, then the onnxruntime Python wheel).
    #[arg(long)]
    pub ort_lib: Option<PathBuf>,
    /// SGM parameters as a JSON file (fields of SgmConfig; missing fields keep their defaults).
    #[arg(long)]
    pub sgm_config: Option<PathBuf>,
    /// Also write the pixels filled by post-processing (from the background side) into the output;
    /// by default only matched and checked pixels are written, the rest is +inf.
    #[arg(long)]
    pub with_filled: bool,
    /// Write the per-pixel state as an 8-bit PNG (0 invalid, 255 valid, 128 filled).
    #[arg(long)]
    pub state: Option<PathBuf>,
    /// Print one JSON object with the result summary on the last line.
    #[arg(long)]
    pub json: bool,
}

fn load_sgm_config(path: &PathBuf) -> Result<SgmConfig> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading SGM config {}", path.display()))?;
    let cfg: SgmConfig =
        serde_json::from_str(&text).with_context(|| format!("parsing SGM config {}", path.display()))?;
    cfg.validate().with_context(|| format!("SGM config {}", path.display()))?;
    Ok(cfg)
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
    let matcher: Box<dyn Matcher> = match a.matcher {
        MatcherKind::Sgm => {
            let cfg = match &a.sgm_config {
                Some(p) => load_sgm_config(p)?,
                None => SgmConfig::default(),
            };
            Box::new(Sgm::new(cfg))
        }
        MatcherKind::Onnx => {
            let model = a.model.as_ref().context("--matcher onnx needs --model M.onnx")?;
            let cfg = OnnxConfig { ort_lib: a.ort_lib.clone(), ..Default::default() };
            Box::new(OnnxMatcher::new(model, cfg)?)
        }
    };
    let t = std::time::Instant::now();
    let disp = matcher
        .compute(&left, &right, max_disp)
        .with_context(|| format!("matching {} and {}", a.left.display(), a.right.display()))?;
    let secs = t.elapsed().as_secs_f64();
    image_io::write_pfm(&a.out, &disp.to_image(a.with_filled))
        .with_context(|| format!("writing {}", a.out.display()))?;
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
            "with_filled": a.with_filled,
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
