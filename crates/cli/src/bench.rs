//! `nevstereo bench ...`: benchmarks that print one JSON object, with peers measured in the same run. The
//! arguments are parsed here; the benchmarks are `nevstereo_bench`'s.
//!
//! The peers (`../shared/peers/*.py`) run with `--python`, else `$NEVSTEREO_PYTHON`, else `python3` on the PATH;
//! a peer that is not installed there is skipped, with a warning and an `*_error` entry in the JSON
//! (`bash ../shared/peers/setup.sh` installs them).

use clap::{Args, Subcommand};
use std::path::PathBuf;

/// The benchmarks.
#[derive(Subcommand)]
pub enum BenchCmd {
    /// Radiance-field training throughput (the canonical peer step, presets), with the JAX peer.
    ///
    /// The peers run with `--python`, else $NEVSTEREO_PYTHON, else `python3` on the PATH; a peer that is not
    /// installed there is skipped with a warning and an `*_error` entry in the JSON (`bash
    /// ../shared/peers/setup.sh` installs them).
    Field(BenchFieldArgs),
    /// SGM on a synthetic pair and the Middlebury pairs, against OpenCV's StereoSGBM.
    Stereo(BenchStereoArgs),
    /// Mv-CG on the synthetic room with exact GT: pose and depth figures before and after, time per step.
    ///
    /// Mv-CG is configured like `nevstereo run`: `[mvcg]` of `--preset` (default `paper`, whose `[mvcg]` is
    /// Mv-CG's defaults), then `--config FILE.toml`, then `--set mvcg.key=value`; `--schedule-div` divides the
    /// result's schedule. With `--field-preset P`, the field is `[field]` of preset P resolved with the same
    /// `--config` and `--set` (so `--set field.iters=1500` configures it).
    ///
    /// `--matrix` runs the robustness matrix instead (rooms and tabletops, 24/48 views, 96x72/160x120, three seeds,
    /// 1deg/1% and 3deg/3% pose noise, exact and stereo-like depth: 96 cells) and prints its table (and, with
    /// `--json`, one JSON object); `--matrix-quick` its 8 cells at 24 views, 96x72, one seed; `--scaling 50,100,300`
    /// the time per step and the peak memory at those view counts.
    Mvcg(BenchMvcgArgs),
    /// TSDF integration and mesh extraction vs Open3D, dense marching cubes vs scikit-image.
    Fusion(BenchFusionArgs),
    /// The whole pipeline on a matrix of scenes (five synthetic kinds and the real open3d_rgbd frames), sizes and
    /// pose states, each cell evaluated against its GT: AbsRel / delta < 1.05 / valid share of every stage's depth,
    /// held-out PSNR of both fields, pose ATE, mesh F1; the worst cell of each figure last. Cells run one after
    /// another; a stopped bench resumes (the pipeline reuses finished stages).
    Fidelity(crate::bench_fidelity::BenchFidelityArgs),
    /// The NVS-stereo depth of each backbone (zipnerf, nerfacto, 3dgs) against the SfM depth, as the paper's
    /// Tables 9/10 (KS, 1-Wasserstein, median difference, standard deviations of the per-frame AbsRel and delta <
    /// 1.05) and Figs. 10/11 (histograms, SVG), on a synthetic tabletop with good (HOPE-like) and with noisy
    /// (Redwood-like) SfM points, with the AbsRel against the GT depth.
    Backbones(crate::bench_backbones::BenchBackbonesArgs),
    /// The render time of a view with trained Gaussians (a 3DGS PLY) against the field of a preset (default cpu)
    /// at the same cameras; one JSON object.
    GsRender(crate::bench_backbones::BenchGsRenderArgs),
    /// Multi-baseline NVS stereo (K > 1 virtual views per camera) against the paper's one pair (K = 1), and the
    /// final depth rule, on synthetic scenes with exact GT.
    ///
    /// Two renderers make the pairs: `exact`, the synthetic ray tracer (every scene and size; its own depth is
    /// exact, so only K = 1 against K > 1 is reported), and `field`, a radiance field trained with `[field]` of
    /// `--preset` on every view at the true poses at `--field-size` (its own depth, K = 1, K > 1 and the final
    /// rule of `[final_depth]` with the votes of `[final_confidence]`; no Mv-CG, no refinement). `[pairs]`,
    /// `[matcher]` and `[mvcg]` are the preset's. Figures: AbsRel, delta < 1.05 and the valid share of each
    /// product, and the ratio of the K > 1 AbsRel to the K = 1 AbsRel.
    Nvs(BenchNvsArgs),
}

/// Runs a benchmark.
pub fn run(cmd: BenchCmd, quiet: bool) -> anyhow::Result<()> {
    match cmd {
        BenchCmd::Field(a) => nevstereo_bench::field::run(&a.into()),
        BenchCmd::Stereo(a) => nevstereo_bench::stereo::run(&a.into()),
        BenchCmd::Mvcg(a) => nevstereo_bench::mvcg::run(&a.into()),
        BenchCmd::Fusion(a) => nevstereo_bench::fusion::run(&a.into()),
        BenchCmd::Fidelity(a) => crate::bench_fidelity::run(a, quiet),
        BenchCmd::Backbones(a) => crate::bench_backbones::run(a, quiet),
        BenchCmd::GsRender(a) => crate::bench_backbones::run_gs_render(a),
        BenchCmd::Nvs(a) => nevstereo_bench::nvs::run(&a.try_into()?),
    }
}

/// Arguments of `bench field`.
#[derive(Args, Debug)]
pub struct BenchFieldArgs {
    /// Workload: `peer` (the canonical step of PEERS.md, with the JAX peer), a preset of the run configuration
    /// (`cpu`, `paper`, `nerfacto`, `test`: its `[field]` table, as `nevstereo run --preset` resolves it), or `all`
    /// (peer + cpu + paper).
    #[arg(long, default_value = "peer", value_parser = ["peer", "cpu", "paper", "nerfacto", "test", "gpu", "all"])]
    pub preset: String,
    /// Timed steps per workload.
    #[arg(long, default_value_t = 5)]
    pub steps: usize,
    /// Python interpreter with JAX for the peer (default: $NEVSTEREO_PYTHON, else `python3` on the PATH).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// The peer script (default: <shared>/peers/nerf_jax.py).
    #[arg(long)]
    pub peer_script: Option<PathBuf>,
    /// Skip the JAX peer.
    #[arg(long)]
    pub no_peer: bool,
    /// Largest batch timed for a preset (the paper's 65536-ray batch needs many GiB of activations).
    #[arg(long, default_value_t = 4096)]
    pub max_batch: usize,
    /// Runs of the peer workload, each followed by a JAX run (alternating, so both see the same load); the
    /// median of each and the median of the per-pair ratios are reported, with every run's figures.
    #[arg(long, default_value_t = 1)]
    pub repeats: usize,
    /// Print one JSON object on the last line.
    #[arg(long)]
    pub json: bool,
    /// Where the step runs: `cpu` (default: the fused CPU step, and the JAX peer beside it), `gpu` (any
    /// adapter, the software Vulkan device included, named in the output; no JAX peer), `auto` (a hardware
    /// GPU when present, else the CPU, saying so).
    #[arg(long, default_value = "cpu", value_name = "auto|cpu|gpu")]
    pub backend: nevstereo_field::config::BackendChoice,
    /// Rays per step of the `peer` workload (default: the canonical step's 4096; a multiple of 32). On a GPU a
    /// batch beyond the adapter's limits (a software device's 128 MiB bindings) is halved until it fits, said and
    /// recorded (`rays`, `rays_asked`); figures at another size are not the canonical step's.
    #[arg(long, default_value_t = 4096)]
    pub peer_rays: usize,
}

impl From<BenchFieldArgs> for nevstereo_bench::field::Options {
    fn from(a: BenchFieldArgs) -> Self {
        Self {
            preset: a.preset,
            steps: a.steps,
            python: a.python,
            peer_script: a.peer_script,
            no_peer: a.no_peer,
            max_batch: a.max_batch,
            repeats: a.repeats,
            json: a.json,
            backend: a.backend,
            peer_rays: a.peer_rays,
        }
    }
}

/// Arguments of `nevstereo bench stereo`.
#[derive(Args, Debug)]
pub struct BenchStereoArgs {
    /// Timed runs per pair (after one warm-up); the median is reported.
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// Folder holding `data/stereo` and `peers/sgbm.py` (default: NEVSTEREO_SHARED, else ../shared).
    #[arg(long)]
    pub shared: Option<PathBuf>,
    /// Python with OpenCV for the peer (default: $NEVSTEREO_PYTHON, else `python3` on the PATH); skipped with a
    /// warning when OpenCV is not installed there.
    #[arg(long, alias = "peer-python")]
    pub python: Option<PathBuf>,
    /// Only the synthetic pair (no shared data needed).
    #[arg(long)]
    pub synthetic_only: bool,
    /// Print one JSON object on the last line.
    #[arg(long)]
    pub json: bool,
}

impl From<BenchStereoArgs> for nevstereo_bench::stereo::Options {
    fn from(a: BenchStereoArgs) -> Self {
        Self { runs: a.runs, shared: a.shared, python: a.python, synthetic_only: a.synthetic_only, json: a.json }
    }
}

/// Arguments of `nevstereo bench nvs` (see `BenchCmd::Nvs`).
#[derive(Args, Debug)]
pub struct BenchNvsArgs {
    /// Scenes, comma-separated (tabletop, room, textureless-wall).
    #[arg(long, value_delimiter = ',', default_value = "tabletop,room")]
    pub scenes: Vec<crate::values::SceneArg>,
    /// Image sizes of the exact-renderer cases, comma-separated WxH.
    #[arg(long, value_delimiter = ',', default_value = "96x72,160x120")]
    pub sizes: Vec<String>,
    /// Cameras on the orbit of each scene.
    #[arg(long, default_value_t = 24)]
    pub cameras: usize,
    /// K, the virtual views per camera of the multi-baseline stereo (at least 2; K = 1 is always measured).
    #[arg(long, default_value_t = 4)]
    pub k: usize,
    /// The preset of `[pairs]`, `[matcher]`, `[mvcg]`, `[final_confidence]` and the field's `[field]`.
    #[arg(long, default_value = "test", value_parser = ["cpu", "test", "paper", "nerfacto"])]
    pub preset: String,
    /// Size WxH of the trained-field cases (one per scene).
    #[arg(long, default_value = "96x72")]
    pub field_size: String,
    /// Skip the trained-field cases (the exact renderer only).
    #[arg(long)]
    pub no_field: bool,
    /// Print one JSON object on the last line.
    #[arg(long)]
    pub json: bool,
}

fn parse_size(s: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = s.split_once('x').ok_or_else(|| anyhow::anyhow!("size '{s}' is not WxH (e.g. 96x72)"))?;
    let p =
        |v: &str| v.trim().parse::<u32>().map_err(|e| anyhow::anyhow!("size '{s}': '{v}' is not a width/height: {e}"));
    Ok((p(w)?, p(h)?))
}

impl TryFrom<BenchNvsArgs> for nevstereo_bench::nvs::Options {
    type Error = anyhow::Error;
    fn try_from(a: BenchNvsArgs) -> anyhow::Result<Self> {
        Ok(Self {
            scenes: a.scenes.into_iter().map(Into::into).collect(),
            sizes: a.sizes.iter().map(|s| parse_size(s)).collect::<anyhow::Result<_>>()?,
            cameras: a.cameras,
            k: a.k,
            preset: a.preset,
            field_size: if a.no_field { None } else { Some(parse_size(&a.field_size)?) },
            json: a.json,
        })
    }
}

/// Arguments of `nevstereo bench mvcg` (configuration: see `BenchCmd::Mvcg`).
#[derive(Args, Debug)]
pub struct BenchMvcgArgs {
    /// Number of views.
    #[arg(long, default_value_t = 48)]
    pub views: usize,
    /// Image width.
    #[arg(long, default_value_t = 160)]
    pub width: u32,
    /// Image height.
    #[arg(long, default_value_t = 120)]
    pub height: u32,
    /// Divide the schedule (by default 500 warm-up, interval 100, 1000 steps) by this (4 or 10: a quick run).
    #[arg(long, default_value_t = 1)]
    pub schedule_div: usize,
    /// The configuration: `[mvcg]` (default preset paper, whose `[mvcg]` is Mv-CG's defaults) and, with
    /// `--field-preset`, `[field]` (e.g. `--set mvcg.total_steps=200 --set field.iters=1500`).
    #[command(flatten)]
    pub cfg: crate::config_args::ConfigArgs,
    /// Also run with the photometric term through the synthetic renderer (exact geometry, finite-difference
    /// pose gradients).
    #[arg(long)]
    pub photometric: bool,
    /// With `--photometric`: the photometric term renders through a radiance field trained with `[field]` of this
    /// preset (`cpu`, `test`, ...; with `--config` and `--set field.key=value` applied) on the case's images at
    /// the perturbed input poses, as in the pipeline, instead of the exact ray tracer.
    #[arg(long)]
    pub field_preset: Option<String>,
    /// With `--field-preset`: a folder for the trained field's checkpoint: loaded when it holds one (trained by
    /// an earlier run of the same case and preset, which the JSON's `field` records), else trained and saved
    /// there.
    #[arg(long)]
    pub field_dir: Option<PathBuf>,
    /// With `--photometric`: skip the run with the photometric term off (for exploring the coupled run; the
    /// comparison needs both).
    #[arg(long)]
    pub coupled_only: bool,
    /// Run the robustness matrix (96 cells) and print its table.
    #[arg(long, conflicts_with_all = ["matrix_quick", "scaling", "photometric"])]
    pub matrix: bool,
    /// Run the quick matrix (8 cells: both scenes, 24 views at 96x72, seed 1).
    #[arg(long, conflicts_with_all = ["scaling", "photometric"])]
    pub matrix_quick: bool,
    /// Time per step and peak memory (VmHWM) on the synthetic room at 96x72 at these view counts (e.g.
    /// `50,100,300`).
    #[arg(long, value_delimiter = ',', conflicts_with = "photometric")]
    pub scaling: Option<Vec<usize>>,
    /// Print only the JSON line.
    #[arg(long)]
    pub json: bool,
}

impl From<BenchMvcgArgs> for nevstereo_bench::mvcg::Options {
    fn from(a: BenchMvcgArgs) -> Self {
        Self {
            views: a.views,
            width: a.width,
            height: a.height,
            schedule_div: a.schedule_div,
            preset: a.cfg.preset_or("paper").to_string(),
            config: a.cfg.config,
            sets: a.cfg.sets,
            photometric: a.photometric,
            field_preset: a.field_preset,
            field_dir: a.field_dir,
            coupled_only: a.coupled_only,
            matrix: if a.matrix {
                Some(false)
            } else if a.matrix_quick {
                Some(true)
            } else {
                None
            },
            scaling: a.scaling,
            json: a.json,
        }
    }
}

/// Arguments of `bench fusion`.
#[derive(Args, Debug)]
pub struct BenchFusionArgs {
    /// Print one JSON object on the last line.
    #[arg(long)]
    json: bool,
    /// Number of room frames.
    #[arg(long, default_value_t = 100)]
    frames: usize,
    /// Frame width.
    #[arg(long, default_value_t = 320)]
    width: u32,
    /// Frame height.
    #[arg(long, default_value_t = 240)]
    height: u32,
    /// Room size the voxel is derived from (voxel = room / 256 m).
    #[arg(long, default_value_t = 4.0)]
    room: f64,
    /// Timing repeats (best of).
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Dense marching-cubes grid size.
    #[arg(long, default_value_t = 256)]
    grid: usize,
    /// Only the dense marching-cubes comparison.
    #[arg(long)]
    mc_only: bool,
    /// Skip the 640x480 / 1 cm memory measurement.
    #[arg(long)]
    skip_memory: bool,
    /// Python with Open3D and scikit-image (default: $NEVSTEREO_PYTHON, else `python3` on the PATH).
    #[arg(long)]
    python: Option<PathBuf>,
    /// Folder for the frames and meshes (default: a temporary folder, removed afterwards).
    #[arg(long)]
    work: Option<PathBuf>,
}

impl From<BenchFusionArgs> for nevstereo_bench::fusion::Options {
    fn from(a: BenchFusionArgs) -> Self {
        Self {
            json: a.json,
            frames: a.frames,
            width: a.width,
            height: a.height,
            room: a.room,
            repeats: a.repeats,
            grid: a.grid,
            mc_only: a.mc_only,
            skip_memory: a.skip_memory,
            python: a.python,
            work: a.work,
        }
    }
}
