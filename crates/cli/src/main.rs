//! The `nevstereo` binary: one module per command, each thin over the library crates.

use clap::{Parser, Subcommand};

mod bench;
mod bench_fusion;
mod complete;
mod convert;
mod fuse;
mod info;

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
    /// Worker threads (default: all cores).
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the version.
    Version,
    /// TSDF fusion of depth maps: mesh, point cloud, ray-cast depths.
    Fuse(fuse::FuseArgs),
    /// Depth completion: supervisory depth and sigma from filtered and dense depth.
    Complete(complete::CompleteArgs),
    /// Benchmarks against peers (JSON).
    #[command(subcommand)]
    Bench(bench::BenchCmd),
    /// Show what a data set holds: format, frames, cameras, image sizes, poses, GT depth and mesh, missing files.
    Info(info::InfoArgs),
    /// Write a data set as a COLMAP model (text or binary) or a nerfstudio transforms.json.
    Convert(convert::ConvertArgs),
}

fn main() {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(if cli.quiet { "warn" } else { "info" })),
        )
        .with_writer(std::io::stderr)
        .init();
    if let Some(n) = cli.threads {
        let _ = rayon::ThreadPoolBuilder::new().num_threads(n).build_global();
    }
    let res: anyhow::Result<()> = match cli.command {
        Command::Version => {
            println!("nevstereo {}", env!("CARGO_PKG_VERSION"));
            Ok(())
        }
        Command::Fuse(a) => fuse::run(a, cli.quiet),
        Command::Complete(a) => complete::run(a),
        Command::Bench(b) => bench::run(b),
        Command::Info(a) => info::run(&a),
        Command::Convert(a) => convert::run(&a),
    };
    if let Err(e) = res {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
