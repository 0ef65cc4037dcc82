//! `nevstereo bench ...`: benchmarks that print one JSON object with ratios against peers measured in the same run.

use clap::Subcommand;

/// The benchmarks.
#[derive(Subcommand)]
pub enum BenchCmd {
    /// Radiance-field training throughput (the canonical peer step, presets), with the JAX peer.
    Field(crate::bench_field::BenchFieldArgs),
    /// TSDF integration and mesh extraction vs Open3D, dense marching cubes vs scikit-image.
    Fusion(crate::bench_fusion::BenchFusionArgs),
}

/// Runs a benchmark.
pub fn run(cmd: BenchCmd) -> anyhow::Result<()> {
    match cmd {
        BenchCmd::Field(a) => crate::bench_field::run(a),
        BenchCmd::Fusion(a) => crate::bench_fusion::run(a),
    }
}
