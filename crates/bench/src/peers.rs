//! The peers of `../shared/PEERS.md`, measured in the same run as our code: the Python interpreter that runs
//! them, the check that a peer is installed, and one runner per peer script of `<shared>/peers` (JAX's NeRF step,
//! OpenCV's StereoSGBM, Open3D's TSDF, scikit-image's marching cubes). Each script prints one JSON line.
//!
//! The interpreter is `--python`, else `$NEVSTEREO_PYTHON`, else `python3` on the PATH. A peer that is not
//! installed there is skipped with a warning on stderr and a sentence in the benchmark's JSON (the `*_error`
//! keys) saying how to install it: `bash ../shared/peers/setup.sh` makes a virtual environment with OpenCV,
//! Open3D and scikit-image (at `$PEERS_VENV`, default `/tmp/peers-venv`), JAX is added with its `pip`.

use anyhow::{Context, Result, bail};
use serde_json::Value;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The environment variable naming the peers' Python interpreter.
pub const PYTHON_ENV: &str = "NEVSTEREO_PYTHON";

/// How to install the peers (appended to every "not installed" message).
pub const SETUP_HINT: &str = "install the peers with `bash ../shared/peers/setup.sh` (a virtual environment at \
     $PEERS_VENV, default /tmp/peers-venv; JAX: `<venv>/bin/pip install \"jax[cpu]\"`), then pass \
     `--python <venv>/bin/python` or set NEVSTEREO_PYTHON";

/// The Python modules each peer imports.
pub mod modules {
    /// `nerf_jax.py`.
    pub const JAX: &[&str] = &["numpy", "jax"];
    /// `sgbm.py`.
    pub const OPENCV: &[&str] = &["numpy", "cv2"];
    /// `tsdf_open3d.py`.
    pub const OPEN3D: &[&str] = &["numpy", "open3d", "cv2"];
    /// `mc_skimage.py`.
    pub const SKIMAGE: &[&str] = &["numpy", "skimage"];
}

/// The peers' Python: `option` (`--python`), else `$NEVSTEREO_PYTHON`, else `python3` (found on the PATH).
pub fn python(option: Option<&Path>) -> PathBuf {
    option
        .map(Path::to_path_buf)
        .or_else(|| std::env::var_os(PYTHON_ENV).filter(|v| !v.is_empty()).map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from("python3"))
}

/// The folder of the peer scripts: `<shared>/peers`, `shared` defaulting to [`nevstereo_io::shared::shared_dir`]
/// (`NEVSTEREO_SHARED`, else `../shared`).
pub fn scripts_dir(shared: Option<&Path>) -> PathBuf {
    shared.map(Path::to_path_buf).unwrap_or_else(nevstereo_io::shared::shared_dir).join("peers")
}

/// Whether a peer can run: its script exists and `python` imports all of `modules`. The error is one sentence
/// for the JSON and the log, naming what is missing and how to install it.
pub fn check(python: &Path, script: &Path, modules: &[&str]) -> Result<(), String> {
    if !script.is_file() {
        return Err(format!(
            "peer not installed: the script {} is missing (set NEVSTEREO_SHARED to the shared folder)",
            script.display()
        ));
    }
    let import = format!("import {}", modules.join(", "));
    match Command::new(python).args(["-c", &import]).output() {
        Err(e) => Err(format!("peer not installed: cannot run the Python `{}` ({e}); {SETUP_HINT}", python.display())),
        Ok(o) if !o.status.success() => {
            let err = String::from_utf8_lossy(&o.stderr);
            let why = err.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("").trim().to_string();
            Err(format!("peer not installed: `{} -c '{import}'` failed ({why}); {SETUP_HINT}", python.display()))
        }
        Ok(_) => Ok(()),
    }
}

/// [`check`], with the warning on stderr when the peer cannot run (`name` names it in the warning).
pub fn check_and_warn(name: &str, python: &Path, script: &Path, modules: &[&str]) -> Result<(), String> {
    let r = check(python, script, modules);
    if let Err(e) = &r {
        tracing::warn!("{name} peer not run: {e}");
    }
    r
}

/// Runs `python script args...` and parses the last line of its output that starts with `{`.
pub fn run_script<S: AsRef<OsStr>>(python: &Path, script: &Path, args: &[S]) -> Result<Value> {
    let out = Command::new(python)
        .arg(script)
        .args(args)
        .output()
        .with_context(|| format!("running the peer {} {}", python.display(), script.display()))?;
    if !out.status.success() {
        bail!("peer {} failed: {}", script.display(), String::from_utf8_lossy(&out.stderr));
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .with_context(|| format!("peer {} printed no JSON", script.display()))?;
    serde_json::from_str(line).with_context(|| format!("peer {} JSON: {line}", script.display()))
}

/// JAX's canonical NeRF step (`nerf_jax.py --steps N`).
pub fn run_jax(python: &Path, script: &Path, steps: usize) -> Result<Value> {
    run_script(python, script, &["--steps".to_string(), steps.to_string()])
}

/// OpenCV's StereoSGBM (`sgbm.py LEFT RIGHT NDISP OUT.pfm --threads T`).
pub fn run_opencv_sgbm(
    python: &Path,
    script: &Path,
    left: &Path,
    right: &Path,
    ndisp: u32,
    out_pfm: &Path,
    threads: usize,
) -> Result<Value> {
    let args: [std::ffi::OsString; 6] = [
        left.into(),
        right.into(),
        ndisp.to_string().into(),
        out_pfm.into(),
        "--threads".into(),
        threads.to_string().into(),
    ];
    run_script(python, script, &args)
}

/// Open3D's tensor `VoxelBlockGrid` (`tsdf_open3d.py DIR VOXEL TRUNC MAXD OUT.ply`).
pub fn run_open3d_tsdf(
    python: &Path,
    script: &Path,
    frames: &Path,
    voxel: f64,
    trunc: f64,
    max_depth: f64,
    out_ply: &Path,
) -> Result<Value> {
    let args: [std::ffi::OsString; 5] = [
        frames.into(),
        format!("{voxel}").into(),
        format!("{trunc}").into(),
        format!("{max_depth}").into(),
        out_ply.into(),
    ];
    run_script(python, script, &args)
}

/// scikit-image's `marching_cubes` (`mc_skimage.py GRID.npy`).
pub fn run_skimage_mc(python: &Path, script: &Path, grid_npy: &Path) -> Result<Value> {
    run_script(python, script, &[grid_npy])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_interpreter_is_reported_as_not_installed() {
        let dir = std::env::temp_dir();
        let script = std::env::current_exe().unwrap(); // any existing file
        let e = check(&dir.join("no-such-python-nevstereo"), &script, &["numpy"]).unwrap_err();
        assert!(e.starts_with("peer not installed") && e.contains("setup.sh"), "{e}");
        let e = check(Path::new("python3"), &dir.join("no-such-script.py"), &["numpy"]).unwrap_err();
        assert!(e.contains("script") && e.contains("missing"), "{e}");
    }

    #[test]
    fn the_option_wins_over_the_default() {
        assert_eq!(python(Some(Path::new("/x/py"))), PathBuf::from("/x/py"));
    }
}
