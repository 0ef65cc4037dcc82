//! `nevstereo bench ...`: benchmarks printing JSON, with peers measured in the same run.

use clap::Subcommand;

/// Benchmarks.
#[derive(Subcommand, Debug)]
pub enum BenchCmd {
    /// SGM on a synthetic pair and the Middlebury pairs, against OpenCV's StereoSGBM.
    Stereo(crate::bench_stereo::BenchStereoArgs),
}

/// Runs a benchmark.
pub fn run(cmd: BenchCmd) -> anyhow::Result<()> {
    match cmd {
        BenchCmd::Stereo(a) => crate::bench_stereo::run(a),
    }
}
