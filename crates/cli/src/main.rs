//! The `nevstereo` binary: one module per command, each thin over the library crates.

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

mod backend_args;
mod bench;
mod bench_backbones;
mod bench_fidelity;
mod complete;
mod config_args;
mod convert;
mod demo;
mod eval;
mod export;
mod fuse;
mod gs_train;
mod info;
mod mvcg;
mod pairs;
mod render;
mod render_path;
mod run;
mod sfm_args;
mod stereo;
mod synth;
mod train;
mod values;
mod view;

#[derive(Parser)]
#[command(
    name = "nevstereo",
    version,
    about = "Photos to refined poses, dense depth, meshes and a radiance field (NeVStereo)"
)]
struct Cli {
    /// Less output (no progress bars).
    #[arg(long, global = true)]
    quiet: bool,
    /// Worker threads (default: all cores; at most 4 per core).
    #[arg(long, global = true, value_parser = parse_threads)]
    threads: Option<usize>,
    /// Colour in log lines: auto (when stderr is a terminal and NO_COLOR is unset), always or never.
    #[arg(long, global = true, value_enum, default_value = "auto")]
    color: values::ColorArg,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate the built-in synthetic scene, run the whole pipeline on it and evaluate it against its exact GT.
    Demo(run::DemoArgs),
    /// Run the whole pipeline (SfM, coarse field, R1 pairs + stereo, Mv-CG, completion, refined field, R2, TSDF mesh).
    Run(run::RunArgs),
    /// Show what a data set holds: format, frames, cameras, image sizes, poses, GT depth and mesh, missing files.
    Info(info::InfoArgs),
    /// Write a data set as a COLMAP model (text or binary) or a nerfstudio transforms.json.
    Convert(convert::ConvertArgs),
    /// Write a finished run's products for another tool: nerfstudio, COLMAP, Open3D or PLY files.
    Export(export::ExportArgs),
    /// Generate a synthetic data set with exact ground truth (images, depth, poses, sparse points, mesh).
    Synth(synth::SynthArgs),
    /// Evaluate depth, poses, meshes, novel views, stereo disparities, distributions, or a whole run.
    Eval(eval::EvalArgs),
    /// Train the radiance field on a posed data set.
    Train(train::TrainArgs),
    /// Train 3D Gaussian Splatting (CPU reference) on a posed data set; writes a standard 3DGS PLY.
    GsTrain(gs_train::GsTrainArgs),
    /// Render a trained field at the data set's (or given) cameras.
    Render(render::RenderArgs),
    /// Serve a live view of a run (or a field) on 127.0.0.1: the 3D view beside the field rendered at its camera.
    View(view::ViewArgs),
    /// Render a rectified stereo pair at every camera of a data set with a trained field.
    Pairs(pairs::PairsArgs),
    /// Match one rectified stereo pair (SGM or an ONNX model) and write the left disparity.
    Stereo(stereo::StereoArgs),
    /// Mv-CG: multi-view confidence voting and joint pose and depth optimisation.
    Mvcg(mvcg::MvcgArgs),
    /// Fuse depth maps into a TSDF: mesh, point cloud, ray-cast depths.
    Fuse(fuse::FuseArgs),
    /// Depth completion: supervisory depth d^ and sigma from filtered and dense depth.
    Complete(complete::CompleteArgs),
    /// The configuration: `config show` prints every key of every stage with its value and source.
    #[command(subcommand)]
    Config(config_args::ConfigCmd),
    /// Benchmarks (JSON), peers measured in the same run.
    #[command(subcommand)]
    Bench(bench::BenchCmd),
    /// Print a shell completion script (`nevstereo completions bash > ~/.local/share/bash-completion/completions/nevstereo`).
    Completions {
        /// The shell.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// Print the version.
    Version,
}

/// The colour of clap's own messages from the raw arguments (`--color X` or `--color=X`; auto otherwise, where
/// clap itself checks the terminal and NO_COLOR).
fn clap_color(args: impl Iterator<Item = String>) -> clap::ColorChoice {
    let args: Vec<String> = args.collect();
    let value = args.iter().enumerate().find_map(|(i, a)| match a.strip_prefix("--color") {
        Some("") => args.get(i + 1).cloned(),
        Some(v) => v.strip_prefix('=').map(str::to_string),
        None => None,
    });
    match value.as_deref() {
        Some("always") => clap::ColorChoice::Always,
        Some("never") => clap::ColorChoice::Never,
        _ => clap::ColorChoice::Auto,
    }
}

/// `--threads`: a positive number.
fn parse_threads(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1 (leave --threads out to use every core)".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(format!("not a number of threads: {e}")),
    }
}

/// The most worker threads `--threads` may ask for: 4 per available core.
fn max_threads() -> usize {
    4 * std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Restores the default action of SIGPIPE (end the process), which the Rust runtime sets to "ignore" so that a
/// write to a closed pipe returns an error, and `println!` turns that error into a panic. With the default
/// action, `nevstereo config show | head -1` ends quietly when `head` has read its line, as other Unix tools do
/// (exit status 141 in a shell).
#[cfg(unix)]
fn default_sigpipe() {
    // SAFETY: `signal` with `SIG_DFL` installs no handler (no code of ours runs in a signal context); it is
    // called first thing in `main`, before any thread is spawned, so no other thread races on the disposition.
    // The binary writes to no pipe of a child process, whose closing would now end it instead of failing a write.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() {
    #[cfg(unix)]
    default_sigpipe();
    // clap's own help and error messages follow --color too (read before parsing, which prints them)
    let matches = Cli::command().color(clap_color(std::env::args())).get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    use std::io::IsTerminal;
    let color =
        values::use_color(cli.color, std::io::stderr().is_terminal(), std::env::var("NO_COLOR").ok().as_deref());
    tracing_subscriber::fmt()
        .with_ansi(color)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(if cli.quiet { "warn" } else { "info" })),
        )
        .with_writer(std::io::stderr)
        .init();
    if let Some(mut n) = cli.threads {
        let cap = max_threads();
        if n > cap {
            tracing::warn!("--threads {n} is more than 4 per core; using {cap} threads");
            n = cap;
        }
        let _ = rayon::ThreadPoolBuilder::new().num_threads(n).build_global();
    }
    let res: anyhow::Result<()> = match cli.command {
        Command::Demo(a) => run::demo(a, cli.quiet),
        Command::Run(a) => run::run(a, cli.quiet),
        Command::Info(a) => info::run(&a),
        Command::Convert(a) => convert::run(&a),
        Command::Export(a) => export::run(&a),
        Command::Completions { shell } => {
            clap_complete::generate(shell, &mut Cli::command(), "nevstereo", &mut std::io::stdout());
            Ok(())
        }
        Command::Synth(a) => synth::run(&a, cli.quiet),
        Command::Eval(a) => eval::run(&a),
        Command::Train(a) => train::run(a, cli.quiet),
        Command::GsTrain(a) => gs_train::run(a, cli.quiet),
        Command::Render(a) => render::run(a),
        Command::View(a) => view::run(&a),
        Command::Pairs(a) => pairs::run(a),
        Command::Stereo(a) => stereo::run(a),
        Command::Mvcg(a) => mvcg::run(a),
        Command::Fuse(a) => fuse::run(a, cli.quiet),
        Command::Complete(a) => complete::run(a),
        Command::Config(c) => config_args::run(c),
        Command::Bench(b) => bench::run(b, cli.quiet),
        Command::Version => {
            println!("nevstereo {}", env!("CARGO_PKG_VERSION"));
            Ok(())
        }
    };
    if let Err(e) = res {
        if let Some(i) = e.downcast_ref::<nevstereo_pipeline::interrupt::RunInterrupted>() {
            eprintln!("{i}; resume with: {}", run::command_line());
            std::process::exit(130);
        }
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clap_follows_the_color_flag_in_both_spellings() {
        let c = |a: &[&str]| clap_color(a.iter().map(|s| s.to_string()));
        assert_eq!(c(&["nevstereo", "--color", "never", "run"]), clap::ColorChoice::Never);
        assert_eq!(c(&["nevstereo", "run", "--color=always"]), clap::ColorChoice::Always);
        assert_eq!(c(&["nevstereo", "run"]), clap::ColorChoice::Auto);
        assert_eq!(c(&["nevstereo", "--colorful"]), clap::ColorChoice::Auto);
    }
}
