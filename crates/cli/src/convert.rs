//! `nevstereo convert DATA --to colmap-text|colmap-bin|transforms OUT`: writes a data set in another format,
//! optionally with its poses perturbed (`--perturb-deg/--perturb-rel`, to test pose refinement on real photos).

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use std::path::{Path, PathBuf};

/// Output formats of `nevstereo convert`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Target {
    /// COLMAP text model in OUT/sparse/0 (OUT/images links to the images).
    ColmapText,
    /// COLMAP binary model in OUT/sparse/0 (OUT/images links to the images).
    ColmapBin,
    /// nerfstudio / instant-ngp OUT/transforms.json (or OUT itself when it ends in .json).
    Transforms,
}

/// Arguments of `nevstereo convert`.
#[derive(Args)]
pub struct ConvertArgs {
    /// The data set to read (any format `nevstereo info` understands).
    pub data: PathBuf,
    /// The output format.
    #[arg(long, value_enum)]
    pub to: Target,
    /// The output folder (or .json file for `transforms`).
    pub out: PathBuf,
    /// Perturb every pose by a rotation of this RMS angle in degrees (about a random axis, in the camera frame),
    /// as `synth --pose-noise-deg` does; for testing pose refinement against the unperturbed model.
    #[arg(long, default_value_t = 0.0)]
    pub perturb_deg: f64,
    /// Perturb every camera centre by this RMS fraction of the spread of the centres (as `synth
    /// --pose-noise-rel`).
    #[arg(long, default_value_t = 0.0)]
    pub perturb_rel: f64,
    /// Seed of the perturbation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// Perturbs the posed frames of `scene` in place (the same rule and seed as `synth --pose-noise-*`).
fn perturb(scene: &mut nevstereo_io::Scene, deg: f64, rel: f64, seed: u64) -> anyhow::Result<()> {
    if !(deg.is_finite() && rel.is_finite() && deg >= 0.0 && rel >= 0.0) {
        bail!("--perturb-deg {deg} / --perturb-rel {rel}: must be finite and non-negative");
    }
    if deg == 0.0 && rel == 0.0 {
        return Ok(());
    }
    let posed: Vec<usize> = (0..scene.frames.len()).filter(|&i| scene.frames[i].pose.is_some()).collect();
    let poses: Vec<_> = posed.iter().filter_map(|&i| scene.frames[i].pose).collect();
    let noisy = nevstereo_synth::dataset::perturb_poses(&poses, deg, rel, seed);
    for (&i, p) in posed.iter().zip(noisy) {
        scene.frames[i].pose = Some(p);
    }
    tracing::info!("{} poses perturbed by {deg} deg / {rel} of the centres' spread (seed {seed})", posed.len());
    Ok(())
}

/// The single folder that holds every image of the scene, if there is one.
fn common_image_dir(scene: &nevstereo_io::Scene) -> Option<PathBuf> {
    let mut dir: Option<PathBuf> = None;
    for f in &scene.frames {
        let rel = Path::new(&f.name);
        // the image path is <dir>/<name>
        let mut d = f.image.clone();
        for _ in rel.components() {
            d = d.parent()?.to_path_buf();
        }
        match &dir {
            None => dir = Some(d),
            Some(x) if *x == d => {}
            Some(_) => return None,
        }
    }
    dir
}

/// Runs `nevstereo convert`.
pub fn run(args: &ConvertArgs) -> anyhow::Result<()> {
    let mut scene = nevstereo_io::read_scene(&args.data)
        .with_context(|| format!("reading the data set {}", args.data.display()))?;
    if !scene.frames.iter().any(|f| f.pose.is_some()) {
        bail!("{}: the data set has no poses ({}); run structure from motion first", args.data.display(), scene.format);
    }
    perturb(&mut scene, args.perturb_deg, args.perturb_rel, args.seed)?;
    let written = match args.to {
        Target::ColmapText | Target::ColmapBin => {
            let model = args.out.join("sparse").join("0");
            if args.to == Target::ColmapText {
                nevstereo_io::colmap::write_text(&scene, &model)
            } else {
                nevstereo_io::colmap::write_binary(&scene, &model)
            }
            .with_context(|| format!("writing the COLMAP model {}", model.display()))?;
            // COLMAP names images relative to one folder: link it so that OUT reads back as a data set
            let link = args.out.join("images");
            match common_image_dir(&scene) {
                Some(src) if !link.exists() => {
                    let src = std::path::absolute(&src).unwrap_or(src);
                    #[cfg(unix)]
                    std::os::unix::fs::symlink(&src, &link)
                        .with_context(|| format!("linking {} -> {}", link.display(), src.display()))?;
                    tracing::info!("{} -> {}", link.display(), src.display());
                }
                Some(_) => {}
                None => tracing::warn!(
                    "the images do not share one folder: COLMAP image names are frame names, images not linked"
                ),
            }
            model
        }
        Target::Transforms => {
            let file = if args.out.extension().is_some_and(|e| e == "json") {
                args.out.clone()
            } else {
                args.out.join("transforms.json")
            };
            nevstereo_io::transforms::write(&scene, &file).with_context(|| format!("writing {}", file.display()))?;
            file
        }
    };
    let posed = scene.frames.iter().filter(|f| f.pose.is_some()).count();
    if args.json {
        println!(
            "{}",
            serde_json::json!({"format": scene.format, "to": target_name(args.to), "frames": posed, "out": written.display().to_string()})
        );
    } else {
        println!("{} ({}, {} frames) -> {}", args.data.display(), scene.format, posed, written.display());
    }
    Ok(())
}

/// The `--to` value as typed (`colmap-bin`, not the Rust name).
fn target_name(t: Target) -> String {
    t.to_possible_value().map(|v| v.get_name().to_string()).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_target_is_reported_as_spelled() {
        assert_eq!(target_name(Target::ColmapBin), "colmap-bin");
        assert_eq!(target_name(Target::ColmapText), "colmap-text");
        assert_eq!(target_name(Target::Transforms), "transforms");
    }
}
