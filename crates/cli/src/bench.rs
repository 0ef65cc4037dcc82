//! `nevstereo bench ...`: benchmarks that print one JSON object, with peers measured in the same run.

use clap::Subcommand;

/// The benchmarks.
#[derive(Subcommand)]
pub enum BenchCmd {
    /// Radiance-field training throughput (the canonical peer step, presets), with the JAX peer.
    Field(crate::bench_field::BenchFieldArgs),
    /// SGM on a synthetic pair and the Middlebury pairs, against OpenCV's StereoSGBM.
    Stereo(crate::bench_stereo::BenchStereoArgs),
    /// Mv-CG on the synthetic room with exact GT: pose and depth figures before and after, time per step.
    Mvcg(crate::bench_mvcg::BenchMvcgArgs),
    /// TSDF integration and mesh extraction vs Open3D, dense marching cubes vs scikit-image.
    Fusion(crate::bench_fusion::BenchFusionArgs),
}

/// Runs a benchmark.
pub fn run(cmd: BenchCmd) -> anyhow::Result<()> {
    match cmd {
        BenchCmd::Field(a) => crate::bench_field::run(a),
        BenchCmd::Stereo(a) => crate::bench_stereo::run(a),
        BenchCmd::Mvcg(a) => crate::bench_mvcg::run(a),
        BenchCmd::Fusion(a) => crate::bench_fusion::run(a),
    }
}
