//! `nevstereo bench fidelity`: the pipeline on a matrix of scenes, sizes and pose states
//! (`nevstereo_bench::fidelity`).

use anyhow::{Result, bail};
use clap::Args;
use nevstereo_bench::fidelity::{Options, Scene};
use std::path::PathBuf;

/// Arguments of `nevstereo bench fidelity`.
#[derive(Args, Debug)]
pub struct BenchFidelityArgs {
    /// Scenes, comma-separated: the synthetic tabletop, room, textureless-wall, turntable (orbited) and facade
    /// (forward-facing), and the real open3d_rgbd frames (sensor depth as noisy GT).
    #[arg(long, value_delimiter = ',', default_value = "tabletop,room,textureless-wall,facade,turntable,open3d_rgbd")]
    pub scenes: Vec<String>,
    /// Image sizes WxH, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "160x120,320x240")]
    pub sizes: Vec<String>,
    /// Pose states, comma-separated: exact (the GT poses) and/or perturbed (`--pose-noise-*`).
    #[arg(long, value_delimiter = ',', default_value = "exact,perturbed")]
    pub poses: Vec<String>,
    /// Views of each synthetic scene (every 8th held out).
    #[arg(long, default_value_t = 32)]
    pub views: usize,
    /// Seed of the synthetic scenes and of the pose perturbation.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// RMS rotation noise of the perturbed poses, degrees (the demo's).
    #[arg(long, default_value_t = crate::demo::DEMO_POSE_NOISE_DEG)]
    pub pose_noise_deg: f64,
    /// RMS translation noise of the perturbed poses, fraction of the camera centres' spread (the demo's).
    #[arg(long, default_value_t = crate::demo::DEMO_POSE_NOISE_REL)]
    pub pose_noise_rel: f64,
    /// The configuration of every cell's run (default preset: cpu).
    #[command(flatten)]
    pub cfg: crate::config_args::ConfigArgs,
    /// Output folder: `cells/NAME/{data,run}`, `fidelity.md`, `fidelity.json`; finished stages are reused.
    #[arg(long)]
    pub out: PathBuf,
    /// Print only the JSON line.
    #[arg(long)]
    pub json: bool,
}

fn size(s: &str) -> Result<(u32, u32)> {
    let parse = || -> Option<(u32, u32)> {
        let (w, h) = s.split_once('x')?;
        Some((w.trim().parse().ok()?, h.trim().parse().ok()?))
    };
    match parse() {
        Some((w, h)) if w >= 16 && h >= 16 => Ok((w, h)),
        _ => bail!("--sizes: '{s}' is not WIDTHxHEIGHT of at least 16x16 (e.g. 160x120)"),
    }
}

/// Runs `nevstereo bench fidelity`.
pub fn run(a: BenchFidelityArgs, quiet: bool) -> Result<()> {
    let cfg = a.cfg.resolve(Some("cpu"))?;
    let scenes = a.scenes.iter().map(|s| Scene::parse(s.trim())).collect::<Result<Vec<_>>>()?;
    let sizes = a.sizes.iter().map(|s| size(s)).collect::<Result<Vec<_>>>()?;
    let perturbed = a
        .poses
        .iter()
        .map(|p| match p.trim() {
            "exact" => Ok(false),
            "perturbed" => Ok(true),
            other => bail!("--poses: '{other}' is neither exact nor perturbed"),
        })
        .collect::<Result<Vec<_>>>()?;
    let o = Options {
        scenes,
        sizes,
        perturbed,
        views: a.views,
        seed: a.seed,
        pose_noise: (a.pose_noise_deg, a.pose_noise_rel),
        out: a.out,
        progress: !quiet && !a.json,
    };
    nevstereo_bench::fidelity::run(&cfg, &o, a.json)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_and_bad_ones_are_named() {
        assert_eq!(size("160x120").unwrap(), (160, 120));
        let e = size("160").unwrap_err().to_string();
        assert!(e.contains("'160'"), "{e}");
        assert!(size("8x8").is_err());
    }
}
