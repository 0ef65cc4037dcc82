//! `nevstereo bench mvcg --matrix` and `--scaling`: Mv-CG's robustness matrix (scenes, view counts, sizes, seeds,
//! pose noise, exact and stereo-like depth) and its scaling in the number of views (time per step, peak memory).

use crate::fixtures::{SynthCaseConfig, evaluate_case, make_case};
use anyhow::{Context, Result};
use nevstereo_mvcg::MvcgConfig;
use nevstereo_synth::SceneKind;
use serde::Serialize;

/// One cell of the matrix.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Cell {
    /// `room` or `tabletop`.
    pub scene: &'static str,
    /// Number of views.
    pub views: usize,
    /// Image size.
    pub width: u32,
    pub height: u32,
    /// Seed of the scene, the trajectory, the pose noise and the depth corruption.
    pub seed: u64,
    /// RMS pose noise: degrees and fraction of the scene extent.
    pub noise_deg: f64,
    pub noise_extent: f64,
    /// Exact depth, or stereo-like depth (1% noise, 10% outliers, warps on every 4th view).
    pub exact_depth: bool,
}

impl Cell {
    /// The case configuration of the cell.
    pub fn case_config(&self) -> SynthCaseConfig {
        let mut c = SynthCaseConfig {
            scene: if self.scene == "tabletop" { SceneKind::Tabletop } else { SceneKind::Room },
            num_views: self.views,
            width: self.width,
            height: self.height,
            pose_noise_deg: self.noise_deg,
            pose_noise_extent: self.noise_extent,
            seed: self.seed,
            ..Default::default()
        };
        if self.exact_depth {
            c.depth_noise = 0.0;
            c.outlier_frac = 0.0;
            c.warp_amp = 0.0;
        }
        c
    }
}

/// The figures of one cell.
#[derive(Clone, Debug, Serialize)]
pub struct CellResult {
    /// The cell.
    pub cell: Cell,
    /// ATE (Sim(3)) of the input and of the refined poses, and their ratio.
    pub ate_in: f64,
    pub ate_out: f64,
    pub ate_ratio: f64,
    /// Mean rotation error (degrees) of the input and the refined poses, and their ratio.
    pub rot_in_deg: f64,
    pub rot_out_deg: f64,
    pub rot_ratio: f64,
    /// Mean wall time of an optimisation step (seconds) and the number of steps.
    pub seconds_per_step: f64,
    pub steps: usize,
}

impl CellResult {
    /// Whether the cell meets the bounds: exact depth ATE <= 0.05x and rotation <= 0.1x; stereo-like
    /// depth ATE <= 0.3x; never worse than the input (ratios <= 1).
    pub fn meets_bounds(&self) -> bool {
        let never_worse = self.ate_ratio <= 1.0 && self.rot_ratio <= 1.0;
        never_worse
            && if self.cell.exact_depth {
                self.ate_ratio <= 0.05 && self.rot_ratio <= 0.1
            } else {
                self.ate_ratio <= 0.3
            }
    }
}

/// The cells: the full matrix (2 scenes x 24/48 views x 96x72/160x120 x 3 seeds x 1deg,1%/3deg,3% x exact/noisy
/// depth: 96 cells), or the quick one (both scenes, 24 views at 96x72, one seed, both noise levels
/// and both depth kinds: 8 cells).
pub fn cells(quick: bool) -> Vec<Cell> {
    let mut out = vec![];
    let (views, sizes, seeds): (&[usize], &[(u32, u32)], &[u64]) =
        if quick { (&[24], &[(96, 72)], &[1]) } else { (&[24, 48], &[(96, 72), (160, 120)], &[1, 2, 3]) };
    for scene in ["room", "tabletop"] {
        for &v in views {
            for &(w, h) in sizes {
                for &seed in seeds {
                    for (nd, ne) in [(1.0, 0.01), (3.0, 0.03)] {
                        for exact in [true, false] {
                            out.push(Cell {
                                scene,
                                views: v,
                                width: w,
                                height: h,
                                seed,
                                noise_deg: nd,
                                noise_extent: ne,
                                exact_depth: exact,
                            });
                        }
                    }
                }
            }
        }
    }
    out
}

/// Runs one cell with `cfg`.
pub fn run_cell(cell: &Cell, cfg: &MvcgConfig) -> Result<CellResult> {
    let case = make_case(&cell.case_config());
    let out = nevstereo_mvcg::run(&case.views, None, None, cfg).context("Mv-CG")?;
    let f = evaluate_case(&case, &out).context("evaluating")?;
    Ok(CellResult {
        cell: *cell,
        ate_in: f.ate_in,
        ate_out: f.ate_out,
        ate_ratio: f.ate_out / f.ate_in,
        rot_in_deg: f.rot_in_deg,
        rot_out_deg: f.rot_out_deg,
        rot_ratio: f.rot_out_deg / f.rot_in_deg,
        seconds_per_step: out.seconds_per_step,
        steps: out.log.len(),
    })
}

/// The worst cell (highest ATE ratio) of each depth kind: `(exact, noisy)`.
pub fn worst(results: &[CellResult]) -> (Option<&CellResult>, Option<&CellResult>) {
    let w = |exact: bool| {
        results.iter().filter(|r| r.cell.exact_depth == exact).max_by(|a, b| a.ate_ratio.total_cmp(&b.ate_ratio))
    };
    (w(true), w(false))
}

/// The table of the matrix (one line per cell, then the worst cell per depth kind).
pub fn table(results: &[CellResult]) -> String {
    let mut s = String::from(
        "scene     views  size     seed  noise     depth  ATE in    ATE out   ATE x   rot in  rot out  rot x   s/step  ok\n",
    );
    let line = |r: &CellResult| {
        let c = &r.cell;
        format!(
            "{:<9} {:>5}  {:>3}x{:<4} {:>4}  {:>3}d/{:<2}%  {:<5}  {:.5}  {:.5}  {:.3}  {:.3}   {:.3}    {:.3}  {:.3}   {}\n",
            c.scene,
            c.views,
            c.width,
            c.height,
            c.seed,
            c.noise_deg,
            (c.noise_extent * 100.0).round(),
            if c.exact_depth { "exact" } else { "noisy" },
            r.ate_in,
            r.ate_out,
            r.ate_ratio,
            r.rot_in_deg,
            r.rot_out_deg,
            r.rot_ratio,
            r.seconds_per_step,
            if r.meets_bounds() { "yes" } else { "NO" }
        )
    };
    for r in results {
        s += &line(r);
    }
    let (we, wn) = worst(results);
    for (name, w) in [("exact", we), ("noisy", wn)] {
        if let Some(w) = w {
            s += &format!("worst {name}: {}", line(w));
        }
    }
    s
}

/// Runs the matrix (`quick`: the quick cells) with `cfg`, the cells in sequence (each uses every thread).
pub fn run_matrix(quick: bool, cfg: &MvcgConfig, progress: bool) -> Result<Vec<CellResult>> {
    let cells = cells(quick);
    let mut out = Vec::with_capacity(cells.len());
    for (k, c) in cells.iter().enumerate() {
        let r = run_cell(c, cfg).with_context(|| format!("cell {k}: {c:?}"))?;
        if progress {
            eprint!("[{}/{}] {}", k + 1, cells.len(), table(std::slice::from_ref(&r)).lines().nth(1).unwrap_or(""));
            eprintln!();
        }
        out.push(r);
    }
    Ok(out)
}

/// The peak resident memory of this process so far (`VmHWM` of `/proc/self/status`, bytes), when readable.
pub fn peak_rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// One row of the scaling bench.
#[derive(Clone, Debug, Serialize)]
pub struct ScalingRow {
    /// Number of views.
    pub views: usize,
    /// Steps run and their mean wall time (seconds).
    pub steps: usize,
    pub seconds_per_step: f64,
    /// Time per step per view (milliseconds): constant when the time grows linearly.
    pub ms_per_step_per_view: f64,
    /// The process's peak resident memory after this size (bytes; the sizes run in ascending order, so it is the
    /// peak of the largest size so far).
    pub peak_rss_bytes: Option<u64>,
}

/// Runs Mv-CG on the synthetic room at 96x72 with each view count of `views` (ascending), `cfg`'s schedule.
pub fn run_scaling(views: &[usize], cfg: &MvcgConfig) -> Result<Vec<ScalingRow>> {
    let mut v = views.to_vec();
    v.sort_unstable();
    let mut out = vec![];
    for n in v {
        let c = Cell {
            scene: "room",
            views: n,
            width: 96,
            height: 72,
            seed: 1,
            noise_deg: 1.0,
            noise_extent: 0.01,
            exact_depth: false,
        };
        let case = make_case(&c.case_config());
        let r = nevstereo_mvcg::run(&case.views, None, None, cfg).context("Mv-CG")?;
        out.push(ScalingRow {
            views: n,
            steps: r.log.len(),
            seconds_per_step: r.seconds_per_step,
            ms_per_step_per_view: r.seconds_per_step * 1e3 / n as f64,
            peak_rss_bytes: peak_rss_bytes(),
        });
    }
    Ok(out)
}
