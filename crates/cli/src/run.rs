//! `nevstereo run` and `nevstereo demo`.

use crate::config_args::ConfigArgs;
use crate::demo;
use anyhow::Result;
use clap::Args;
use nevstereo_pipeline::{RunOptions, stage_names};
use std::path::PathBuf;

/// Arguments of `nevstereo run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// The data set: a folder of photos (SfM is run) or any posed data set `nevstereo info` reads.
    pub data: PathBuf,
    /// Output folder (stage folders, poses/, depth/, confidence/, mesh.ply, points.ply, field/, report.json/html).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub cfg: ConfigArgs,
    #[command(flatten)]
    pub backend: crate::backend_args::BackendArgs,
    #[command(flatten)]
    pub sfm: crate::sfm_args::SfmArgs,
    /// Rerun from this stage on, even if finished.
    #[arg(long, value_parser = stage_names())]
    pub from: Option<String>,
    /// Stop after this stage.
    #[arg(long, value_parser = stage_names())]
    pub until: Option<String>,
    /// Fill `OUT/poses/images/` and `poses/depth/` with hard or symbolic links instead of copies (a shorthand
    /// for `--set outputs.images="hardlink"` or `"symlink"`).
    #[arg(long, value_enum, value_name = "KIND")]
    pub link_images: Option<LinkArg>,
    /// Evaluate the result against this ground-truth data set (metrics in report.json).
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Memory budget in GiB that the run's estimate (field, grids, TSDF, images) is checked against before
    /// any stage starts (default: the machine's available memory, MemAvailable of /proc/meminfo).
    #[arg(long)]
    pub memory_gib: Option<f64>,
    /// Print the report as one JSON line.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `nevstereo demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Output folder (data/ with the generated scene, run/ with the pipeline's results).
    #[arg(long, default_value = "demo_out")]
    pub out: PathBuf,
    /// The configuration (presets cpu: 11-13 minutes on 2 cores, or test: a 30-second smoke run).
    #[command(flatten)]
    pub cfg: ConfigArgs,
    #[command(flatten)]
    pub backend: crate::backend_args::BackendArgs,
    /// RMS rotation noise of the demo scene's input poses, degrees (default: the order of an SfM
    /// reconstruction's error, about a pixel at the demo's size).
    #[arg(long, default_value_t = crate::demo::DEMO_POSE_NOISE_DEG)]
    pub pose_noise_deg: f64,
    /// RMS translation noise of the demo scene's input poses, as a fraction of the spread of the camera centres.
    #[arg(long, default_value_t = crate::demo::DEMO_POSE_NOISE_REL)]
    pub pose_noise_rel: f64,
    /// Memory budget in GiB that the run's estimate (field, grids, TSDF, images) is checked against before
    /// any stage starts (default: the machine's available memory, MemAvailable of /proc/meminfo).
    #[arg(long)]
    pub memory_gib: Option<f64>,
    /// Print the report as one JSON line.
    #[arg(long)]
    pub json: bool,
    /// Exit with status 1 when a claim does not hold (or none could be evaluated).
    #[arg(long)]
    pub check: bool,
}

/// Installs the handler of SIGINT and SIGTERM (Ctrl-C on Windows) for a pipeline run: the first signal asks the
/// run to stop at its next safe point ([`nevstereo_pipeline::interrupt`]; `main` then prints where it stopped and
/// exits with 130), a second one ends the program at once (what it leaves is removed by the next run).
pub fn stop_on_interrupt() {
    let res = ctrlc::set_handler(|| {
        if nevstereo_pipeline::interrupt::request() {
            eprintln!("\ninterrupted again: stopping at once (the next run removes the unfinished stage)");
            std::process::exit(130);
        }
        eprintln!("\ninterrupted: stopping at the next safe point (interrupt again to stop at once)");
    });
    if let Err(e) = res {
        tracing::warn!("cannot install the interrupt handler (an interrupt ends the run at once): {e}");
    }
}

/// The program's command line, quoted for a POSIX shell where needed.
pub fn command_line() -> String {
    std::env::args().map(|a| shell_quote(&a)).collect::<Vec<_>>().join(" ")
}

fn shell_quote(a: &str) -> String {
    let plain = !a.is_empty() && a.bytes().all(|b| b.is_ascii_alphanumeric() || b"_-./=:,+@%".contains(&b));
    if plain { a.to_string() } else { format!("'{}'", a.replace('\'', "'\\''")) }
}

fn print_report(r: &nevstereo_pipeline::report::Report, json: bool) -> Result<()> {
    eprintln!("\n{}", r.timing_table());
    for w in &r.warnings {
        eprintln!("warning: {w}");
    }
    if json {
        println!("{}", serde_json::to_string(r)?);
    }
    Ok(())
}

/// `run --link-images`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LinkArg {
    /// Hard links.
    Hard,
    /// Relative symbolic links.
    Sym,
}

/// Runs `nevstereo run`.
pub fn run(a: RunArgs, quiet: bool) -> Result<()> {
    stop_on_interrupt();
    let mut extra = a.sfm.sets();
    extra.extend(a.backend.sets());
    match a.link_images {
        Some(LinkArg::Hard) => extra.push("outputs.images=\"hardlink\"".into()),
        Some(LinkArg::Sym) => extra.push("outputs.images=\"symlink\"".into()),
        None => {}
    }
    let cfg = a.cfg.resolve_with(Some("cpu"), &extra)?.config;
    let opts = RunOptions {
        from: a.from.clone(),
        until: a.until.clone(),
        progress: !quiet && !a.json,
        memory_gib: a.memory_gib,
    };
    opts.validate()?;
    // held through the evaluation, which writes into the output folder too
    let lock = nevstereo_pipeline::lock_out(&a.out)?;
    let mut r = nevstereo_pipeline::run_locked(&a.data, &a.out, &cfg, &opts, &lock)?;
    if let Some(gt) = &a.gt {
        let (m, figs) = nevstereo_pipeline::evaluate::evaluate_run(&a.out, gt)?;
        r.metrics = m;
        r.figures.extend(figs);
        r.gt = Some(gt.display().to_string());
        r.write(&a.out)?;
    }
    drop(lock);
    eprintln!("results in {} (report.html)", a.out.display());
    print_report(&r, a.json)
}

/// Runs `nevstereo demo`.
pub fn demo(a: DemoArgs, quiet: bool) -> Result<()> {
    stop_on_interrupt();
    let preset = a.cfg.preset_or("cpu");
    if !["cpu", "test"].contains(&preset) {
        anyhow::bail!("the demo runs with preset cpu or test, not '{preset}'");
    }
    let cfg = a.cfg.resolve_with(Some("cpu"), &a.backend.sets())?.config;
    nevstereo_pipeline::check_out_folder(&a.out)?;
    let opts = RunOptions { progress: !quiet && !a.json, memory_gib: a.memory_gib, ..Default::default() };
    let r = demo::demo(&a.out, &cfg, &opts, (a.pose_noise_deg, a.pose_noise_rel))?;
    print_report(&r, false)?;
    let rows = demo::summary(&r);
    eprintln!("{:<42} {:<28} claim", "the paper's claim on the demo scene", "measured");
    for (name, value, ok) in &rows {
        eprintln!("{name:<42} {value:<28} {}", if *ok { "holds" } else { "does NOT hold" });
    }
    eprintln!("report: {}", a.out.join("run/report.html").display());
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
    }
    if a.check {
        demo::check_claims(&rows)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::shell_quote;

    #[test]
    fn arguments_are_quoted_for_a_shell_where_needed() {
        assert_eq!(shell_quote("--set"), "--set");
        assert_eq!(shell_quote("field.iters=7"), "field.iters=7");
        assert_eq!(shell_quote("/tmp/a b"), "'/tmp/a b'");
        assert_eq!(shell_quote("matcher.model=\"x\""), "'matcher.model=\"x\"'");
        assert_eq!(shell_quote("it's"), "'it'\\''s'");
        assert_eq!(shell_quote(""), "''");
    }
}
