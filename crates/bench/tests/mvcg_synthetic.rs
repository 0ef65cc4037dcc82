//! Mv-CG on the project's synthetic room (exact GT, `nevstereo_synth`), small size for CI.

use nevstereo_bench::fixtures::{SynthCaseConfig, evaluate_case, make_case, make_case_with_poses};
use nevstereo_bench::mvcg_matrix::{Cell, run_cell};
use nevstereo_geom::{DepthMap, Vector3};
use nevstereo_mvcg::{MvcgConfig, run};
use nevstereo_synth::{SceneKind, SynthScene, Trajectory, look_at};

fn small(noise: bool) -> SynthCaseConfig {
    let mut c = SynthCaseConfig { num_views: 24, width: 80, height: 60, ..Default::default() };
    if !noise {
        c.depth_noise = 0.0;
        c.outlier_frac = 0.0;
        c.warp_amp = 0.0;
    }
    c
}

/// Voting + correction on noisy stereo-like depth: AbsRel among kept pixels <= 0.3x the unfiltered input's,
/// gross outliers almost all rejected.
#[test]
fn filtering_removes_outliers_and_noise() {
    let case = make_case(&small(true));
    let out = run(&case.views, None, None, &MvcgConfig::default().scaled_schedule(10)).unwrap();
    let f = evaluate_case(&case, &out).unwrap();
    eprintln!("{f:?}");
    assert!(f.absrel_out <= 0.3 * f.absrel_in, "AbsRel {} vs input {}", f.absrel_out, f.absrel_in);
    assert!(f.kept_outlier < 0.02, "kept {} of the outliers", f.kept_outlier);
    assert!(f.kept_non_outlier > 0.1, "kept only {} of the good pixels", f.kept_non_outlier);
    assert!(!out.photometric && out.photometric_note.contains("off"));
    // regression guard only: at this small size (24 views, 80x60, 50 free steps) noisy depth determines the poses
    // weakly (measured ATE 0.56x, rotation 0.92x; the 48-view 160x120 benchmark meets the issue's 0.3x, see
    // BENCHMARKS.md); they must at least not get worse
    assert!(f.ate_out <= 0.8 * f.ate_in, "ATE {} -> {}", f.ate_in, f.ate_out);
    assert!(f.rot_out_deg <= f.rot_in_deg, "rotation {} -> {}", f.rot_in_deg, f.rot_out_deg);
    assert_eq!(out.log.len(), 100);
}

/// Exact depth (no noise, no outliers, no warps), poses perturbed by 1 degree / 1% of the extent: the dense
/// depth-consistency BA alone (no bilinear correction grid: with exact depth there is nothing to correct, and the
/// grid would absorb part of the pose error, see `MvcgConfig::reset_corrections_after_warmup`) brings the poses
/// to a small fraction of the input error. Measured at this size and schedule: ATE 0.054x, rotation 0.073x (18 Dec,
/// with the thresholds held through the warm-up and the vote after the reset; 0.039x / 0.062x before). The ATE
/// bound is 0.06x: at this size the result sits at the floor of the objective's bias (started at the true poses the
/// room drifts to 0.037x of the input's ATE, `exact_depth_at_the_true_poses_stays_near_them`); the issue's 0.05x is
/// asserted on the matrix's cells (`*_meets_the_issue_bounds`).
#[test]
fn poses_converge_on_exact_depth() {
    let case = make_case(&small(false));
    let cfg = MvcgConfig { grid_w: 0, grid_h: 0, ..MvcgConfig::default().scaled_schedule(5) };
    let out = run(&case.views, None, None, &cfg).unwrap();
    let f = evaluate_case(&case, &out).unwrap();
    eprintln!("{f:?}");
    assert!(f.ate_out <= 0.06 * f.ate_in, "ATE {} -> {}", f.ate_in, f.ate_out);
    assert!(f.rot_out_deg <= 0.1 * f.rot_in_deg, "rotation {} -> {}", f.rot_in_deg, f.rot_out_deg);
    assert!(
        f.rel_rot_out_deg <= 0.1 * f.rel_rot_in_deg,
        "relative rotation {} -> {}",
        f.rel_rot_in_deg,
        f.rel_rot_out_deg
    );
    assert!(f.absrel_out < 1e-3, "AbsRel of the kept exact depth {}", f.absrel_out);
    assert!(f.kept_non_outlier > 0.8, "kept {}", f.kept_non_outlier);
    // the interval consistency check ran at every vote after the warm-up and its decisions follow its rule
    let checks: Vec<_> = out.log.iter().filter(|l| l.kept_fraction_checked.is_some()).collect();
    assert_eq!(checks.len(), (cfg.total_steps - cfg.warmup_steps) / cfg.coupling_interval);
    for l in &checks {
        let (start, now) = (l.kept_fraction_interval_start.unwrap(), l.kept_fraction_checked.unwrap());
        assert_eq!(l.interval_reverted, start > now + cfg.revert_margin, "step {}: {start} vs {now}", l.step);
    }
    assert_eq!(out.reverted_intervals, checks.iter().filter(|l| l.interval_reverted).count());
    // the first free interval raises the consistency (the poses improve): measured 0.873 -> 0.915 of the pixels at
    // the first interval's thresholds, held at the wide start (15%, 8 px) through the warm-up
    let first = checks[0];
    assert!(first.kept_fraction_checked.unwrap() > first.kept_fraction_interval_start.unwrap() + 0.02);
}

/// The same with the default correction grid on: the poses still improve several-fold (measured ATE 0.073x,
/// rotation 0.136x at this size and schedule).
#[test]
fn poses_improve_on_exact_depth_with_grid() {
    let case = make_case(&small(false));
    let out = run(&case.views, None, None, &MvcgConfig::default().scaled_schedule(5)).unwrap();
    let f = evaluate_case(&case, &out).unwrap();
    eprintln!("{f:?}");
    assert!(f.ate_out <= 0.15 * f.ate_in, "ATE {} -> {}", f.ate_in, f.ate_out);
    assert!(f.rot_out_deg <= 0.25 * f.rot_in_deg, "rotation {} -> {}", f.rot_in_deg, f.rot_out_deg);
    // the gauge: the gauge view keeps its input pose, and with exact depth the global scale does not drift (the
    // Sim(3) that aligns the refined camera centres to the true ones has scale 1 to 0.5%)
    let g: Vec<usize> = (0..out.views.len()).filter(|&i| out.views[i].gauge).collect();
    assert_eq!(g.len(), 1, "one gauge view in the one connected component");
    assert_eq!(out.poses[g[0]], case.views[g[0]].pose);
    let c = |p: &[nevstereo_geom::Pose]| p.iter().map(|x| x.center()).collect::<Vec<_>>();
    let sim = nevstereo_geom::umeyama(&c(&out.poses), &c(&case.gt_poses), true).unwrap();
    eprintln!("Sim(3) scale {}", sim.s);
    assert!((sim.s - 1.0).abs() < 0.005, "the scale drifted: Sim(3) scale {}", sim.s);
}

/// Bad input: a view without valid depth, a view without neighbour, NaN pixels: handled, flagged, reported.
#[test]
fn bad_input_is_flagged_and_survives() {
    let scene = SynthScene::new(SceneKind::Room, 1);
    let mut poses = scene.trajectory(Trajectory::Orbit, 12, 1);
    // a view looking straight up at the ceiling: no other optical axis within 60 degrees
    let eye = scene.target() + Vector3::new(0.0, 0.0, 0.3);
    poses.push(look_at(&eye, &(eye + Vector3::new(0.05, 0.0, 1.0)), &Vector3::new(0.0, 1.0, 0.0)));
    let mut case = make_case_with_poses(&small(true), poses);
    case.views[3].depth.data.iter_mut().for_each(|d| *d = f32::NAN);
    for k in (0..case.views[5].depth.data.len()).step_by(7) {
        case.views[5].depth.data[k] = if k % 2 == 0 { f32::NAN } else { f32::INFINITY };
    }
    let out = run(&case.views, None, None, &MvcgConfig::default().scaled_schedule(20)).unwrap();
    assert!(out.views[3].flags.contains(&"no_valid_depth".to_string()), "{:?}", out.views[3].flags);
    assert!(!out.views[3].refined && out.views[3].kept_pixels == 0);
    assert_eq!(out.views[12].flags, vec!["no_neighbour".to_string()]);
    assert!(!out.views[12].refined);
    assert_eq!(out.poses[12], case.views[12].pose, "the view without neighbour keeps its pose");
    assert_eq!(out.poses[3], case.views[3].pose);
    assert!(out.views[5].flags.contains(&"nonfinite_depth".to_string()));
    assert!(out.views[5].nonfinite_pixels > 0);
    assert!(out.depth.iter().all(|d| d.data.iter().all(|x| x.is_finite())));
    assert!(out.depth[3].data.iter().all(|&x| !DepthMap::valid_depth(x)));
    assert!(out.poses.iter().all(|p| p.is_finite()));
}

/// A depth map of the wrong size is a clear error naming the view.
#[test]
fn wrong_depth_size_is_an_error() {
    let mut case = make_case(&SynthCaseConfig { num_views: 4, width: 40, height: 30, ..Default::default() });
    case.views[2].depth = DepthMap::filled(10, 10, 1, 1.0);
    let e = run(&case.views, None, None, &MvcgConfig::default()).unwrap_err().to_string();
    assert!(e.contains("view_0002"), "{e}");
}

/// The photometric term through the exact ray tracer (half-pixel finite-difference pose Jacobians): coupling it
/// (Gauss-Newton, held between couplings) does not make the poses worse than the depth-only run on the same case
/// and schedule. (The field's analytic Jacobians are checked against its pose gradient in `nevstereo-field`.)
#[test]
fn photometric_coupling_with_the_exact_renderer_does_not_hurt() {
    let mut sc = small(true);
    sc.images = true;
    let case = make_case(&sc);
    let exact = nevstereo_bench::fixtures::ExactPhotometric(&case.scene);
    let cfg = MvcgConfig::default().scaled_schedule(10);
    let off = run(&case.views, None, None, &cfg).unwrap();
    let on = run(&case.views, None, Some(&exact), &cfg).unwrap();
    assert!(on.photometric, "{}", on.photometric_note);
    let coupled: Vec<_> = on.log.iter().filter(|l| l.coupled).collect();
    let (f0, f1) = (evaluate_case(&case, &off).unwrap(), evaluate_case(&case, &on).unwrap());
    eprintln!("off {f0:?}\non {f1:?}\nreverted intervals: off {} on {}", off.reverted_intervals, on.reverted_intervals);
    for l in on.log.iter().filter(|l| l.revoted || l.coupled) {
        eprintln!(
            "step {} coupled {} reverted {} geo {:.3e} nerf {:?} kept {:.3} accepted {} rot {:.3}",
            l.step,
            l.coupled,
            l.interval_reverted,
            l.loss_geo,
            l.loss_nerf,
            l.kept_fraction,
            l.accepted,
            l.max_rot_update_deg
        );
    }
    assert_eq!(coupled.len(), (cfg.total_steps - cfg.warmup_steps) / cfg.coupling_interval - cfg.nerf_first_coupling);
    assert!(coupled.iter().all(|l| l.nerf_pixels.is_some_and(|n| n > 0)));
    // by default the model acts at its coupling step only
    let first = cfg.warmup_steps + cfg.nerf_first_coupling * cfg.coupling_interval;
    assert!(on.log.iter().filter(|l| l.step >= first).all(|l| l.loss_nerf.is_some() == l.coupled));
    // At this size the depth-only run barely improves the rotations (1.156 -> 1.062 deg) and the coupled run's
    // rotation error is chaotic in the last bits: with all pixels (the default) it was 1.033 deg in the
    // per-crate test build and 1.140 deg in the workspace build of the same code, ATE 0.0430 / 0.0418 (off
    // 0.0455). The 48-view benchmark is the measure (BENCHMARKS.md: ATE 0.1175x / rotation 0.1648x on, 0.1265x /
    // 0.1956x off); here the ATE must not get worse and the rotation not by more than that spread.
    assert!(f1.rot_out_deg <= 1.10 * f0.rot_out_deg, "rotation {} (off) -> {} (on)", f0.rot_out_deg, f1.rot_out_deg);
    assert!(f1.ate_out <= 1.02 * f0.ate_out, "ATE {} (off) -> {} (on)", f0.ate_out, f1.ate_out);
}

/// A renderer that has fitted the input poses, as a field trained on them can: view i's image is rendered at the
/// input pose `P_i` exactly as the truth renders it at the true pose `T_i` (`W(p) = E(T_i P_i^-1 p)` for the view
/// whose input centre is nearest, `E` the exact ray tracer), so its photometric optimum is at the input poses.
struct MemorisingRenderer<'a> {
    exact: nevstereo_bench::fixtures::ExactPhotometric<'a>,
    input: Vec<nevstereo_geom::Pose>,
    truth: Vec<nevstereo_geom::Pose>,
}

impl MemorisingRenderer<'_> {
    fn map(&self, pose: &nevstereo_geom::Pose) -> nevstereo_geom::Pose {
        let i = (0..self.input.len())
            .min_by(|&a, &b| (self.input[a].t - pose.t).norm().total_cmp(&(self.input[b].t - pose.t).norm()))
            .unwrap();
        self.truth[i].compose(&self.input[i].inverse())
    }
}

impl nevstereo_geom::ViewRenderer for MemorisingRenderer<'_> {
    fn render(
        &self,
        cam: &nevstereo_geom::Pinhole,
        pose: &nevstereo_geom::Pose,
    ) -> Result<nevstereo_geom::RenderedView, String> {
        self.exact.render(cam, &self.map(pose).compose(pose))
    }
    fn photometric_pose_jacobians(
        &self,
        cam: &nevstereo_geom::Pinhole,
        pose: &nevstereo_geom::Pose,
        pixels: &[[f64; 2]],
    ) -> Option<Result<Vec<nevstereo_geom::PixelPoseJacobian>, String>> {
        // W(exp(xi) p) = E(A exp(xi) p) = E(exp(Ad_A xi) A p): J_W = J_E(A p) Ad_A
        let a = self.map(pose);
        let ad = a.adjoint();
        let r = self.exact.photometric_pose_jacobians(cam, &a.compose(pose), pixels)?;
        Some(r.map(|v| {
            v.into_iter()
                .map(|mut pj| {
                    for row in pj.jac.iter_mut() {
                        let j = nalgebra::RowVector6::from_row_slice(row) * ad;
                        row.copy_from_slice(j.as_slice());
                    }
                    pj
                })
                .collect()
        }))
    }
}

/// The input-pose test: a renderer whose photometric optimum is at the input poses (a field that fitted them)
/// only pulls the views back, so the coupling must leave the depth-only result as it is; without the test it
/// makes the poses worse (the test can fail).
#[test]
fn a_renderer_that_fitted_the_input_poses_is_switched_off() {
    let mut sc = small(false);
    sc.images = true;
    let case = make_case(&sc);
    let mem = MemorisingRenderer {
        exact: nevstereo_bench::fixtures::ExactPhotometric(&case.scene),
        input: case.views.iter().map(|v| v.pose).collect(),
        truth: case.gt_poses.clone(),
    };
    // the renderer reproduces each view's image at its input pose
    let v0 = &case.views[3];
    let px: Vec<[f64; 2]> = (0..20).map(|k| [10.5 + 3.0 * k as f64, 30.5]).collect();
    let at_input =
        nevstereo_geom::ViewRenderer::photometric_pose_jacobians(&mem, &v0.camera, &v0.pose, &px).unwrap().unwrap();
    let img = v0.image.as_ref().unwrap();
    for (pj, q) in at_input.iter().zip(&px) {
        let t = img.pixel(q[0] as u32, q[1] as u32);
        assert!((0..3).all(|c| (pj.rgb[c] - t[c] as f64).abs() < 1e-5), "{:?} vs {t:?}", pj.rgb);
    }
    // weight 1 and the linearisation held between couplings, the paper's vote start and the corrections free from
    // the first free step (the pipeline's way, presets/*.toml): without the test the term pulls the views back
    // towards their input poses
    let cfg = MvcgConfig {
        grid_w: 0,
        grid_h: 0,
        lambda_nerf: 1.0,
        nerf_hold_linearisation: true,
        tau_depth_start: 0.05,
        tau_reproj_start: 2.0,
        pose_only_intervals: 0,
        ..MvcgConfig::default().scaled_schedule(5)
    };
    let off = run(&case.views, None, None, &cfg).unwrap();
    let on = run(&case.views, None, Some(&mem), &cfg).unwrap();
    let untested = MvcgConfig { nerf_input_pose_test: false, ..cfg.clone() };
    let raw = run(&case.views, None, Some(&mem), &untested).unwrap();
    let (f0, f1, f2) =
        (evaluate_case(&case, &off).unwrap(), evaluate_case(&case, &on).unwrap(), evaluate_case(&case, &raw).unwrap());
    eprintln!("off {f0:?}\non {f1:?}\nwithout the test {f2:?}\n{}", on.photometric_note);
    let ratios: Vec<_> = on.log.iter().filter_map(|l| l.nerf_input_loss_ratio).collect();
    eprintln!("median loss ratios input/current at the couplings: {ratios:?}");
    assert!(on.photometric_note.contains("fitted the input poses"), "{}", on.photometric_note);
    assert!(f1.ate_out <= 1.02 * f0.ate_out, "ATE {} (off) -> {} (on)", f0.ate_out, f1.ate_out);
    assert!(f1.rot_out_deg <= 1.02 * f0.rot_out_deg, "rotation {} (off) -> {} (on)", f0.rot_out_deg, f1.rot_out_deg);
    assert!(f2.ate_out > 2.0 * f0.ate_out, "without the test: ATE {} (off) -> {}", f0.ate_out, f2.ate_out);
}

/// A cell of the robustness matrix (`bench mvcg --matrix-quick`: 24 views, 96x72, seed 1, 1 degree / 1%).
fn quick_cell(scene: &'static str, exact_depth: bool) -> Cell {
    Cell { scene, views: 24, width: 96, height: 72, seed: 1, noise_deg: 1.0, noise_extent: 0.01, exact_depth }
}

/// Runs a matrix cell with Mv-CG's defaults at the matrix's schedule / 10 and asserts the issue's bounds
/// ([`nevstereo_bench::mvcg_matrix::CellResult::meets_bounds`]: exact depth ATE <= 0.05x and rotation <= 0.1x of
/// the input; stereo-like depth ATE <= 0.3x; never worse than the input).
fn assert_cell_meets_the_issue_bounds(cell: Cell) {
    let r = run_cell(&cell, &MvcgConfig::default().scaled_schedule(10)).unwrap();
    eprintln!("{} exact {}: ATE {:.4}x rotation {:.4}x", cell.scene, cell.exact_depth, r.ate_ratio, r.rot_ratio);
    assert!(
        r.meets_bounds(),
        "ATE {} -> {} ({:.3}x), rotation {} -> {} ({:.3}x)",
        r.ate_in,
        r.ate_out,
        r.ate_ratio,
        r.rot_in_deg,
        r.rot_out_deg,
        r.rot_ratio
    );
}

/// The room's exact-depth cell (measured ATE 0.038x, rotation 0.089x, 18 Dec).
#[test]
fn exact_depth_cell_meets_the_issue_bounds() {
    assert_cell_meets_the_issue_bounds(quick_cell("room", true));
}

/// The tabletop's exact-depth cell. With the depth corrections refined jointly with the poses from the first free
/// step, the poses wandered along the pose / correction valley and ended worse than the input (ATE 1.91x, rotation
/// 2.64x, the correction of one view at scale 1.31, offset -0.80 m); refined alone for the first intervals
/// (`MvcgConfig::pose_only_intervals`) from a wider first vote (`tau_depth_start`, `tau_reproj_start`) they
/// converge (measured ATE 0.017x, rotation 0.059x, 18 Dec).
#[test]
fn tabletop_exact_depth_cell_meets_the_issue_bounds() {
    assert_cell_meets_the_issue_bounds(quick_cell("tabletop", true));
}

/// The room's exact-depth cell at 3 degrees / 3% (measured ATE 0.012x, rotation 0.023x, 18 Dec; 0.659x / 0.737x
/// with the thresholds annealed through the warm-up, `MvcgConfig::anneal_after_warmup`).
#[test]
fn exact_depth_three_degree_cell_meets_the_issue_bounds() {
    assert_cell_meets_the_issue_bounds(Cell { noise_deg: 3.0, noise_extent: 0.03, ..quick_cell("room", true) });
}

/// The room's stereo-like-depth cell (measured ATE 0.195x, rotation 0.358x, 18 Dec; 0.361x before the pose-only
/// intervals and the wider start).
#[test]
fn stereo_like_depth_cell_meets_the_issue_bounds() {
    assert_cell_meets_the_issue_bounds(quick_cell("room", false));
}

/// The tabletop's stereo-like-depth cell (measured ATE 0.103x, rotation 0.207x, 18 Dec; 0.967x before).
#[test]
fn tabletop_stereo_like_depth_cell_meets_the_issue_bounds() {
    assert_cell_meets_the_issue_bounds(quick_cell("tabletop", false));
}

/// Exact depth started at the true poses stays near them: the drift is a small fraction of the usual input error
/// (a regression guard: the bound is the measured drift with a margin)
/// (the minimum is biased by correspondences the depth cannot explain; measured drift ATE 0.0030 = 0.037x of the
/// perturbed input, rotation 0.085 deg; with the visibility test `geo_visibility_k` 3 it is 0.0004, but that test
/// slows the convergence from perturbed poses, so it is off by default: BENCHMARKS.md).
#[test]
fn exact_depth_at_the_true_poses_stays_near_them() {
    let mut case = make_case(&quick_cell("room", true).case_config());
    let input: Vec<_> = case.views.iter().map(|v| v.pose).collect();
    let ate_in = nevstereo_mvcg::metrics::pose_errors(&input, &case.gt_poses).unwrap().ate;
    for (v, p) in case.views.iter_mut().zip(&case.gt_poses) {
        v.pose = *p;
    }
    let out = run(&case.views, None, None, &MvcgConfig::default().scaled_schedule(10)).unwrap();
    let f = evaluate_case(&case, &out).unwrap();
    eprintln!(
        "drift ATE {:.2e} ({:.4}x of the perturbed input {ate_in:.4}), rotation {:.4} deg",
        f.ate_out,
        f.ate_out / ate_in,
        f.rot_out_deg
    );
    assert!(f.ate_out <= 0.06 * ate_in, "drift ATE {} vs input {ate_in}", f.ate_out);
    assert!(f.rot_out_deg <= 0.15, "drift rotation {} deg", f.rot_out_deg);
}

/// `revert_to_input`: exact depth and the true poses as the input, and a renderer whose photometric optimum is at
/// decoy poses (each view's pose turned by 3 degrees about its own centre, about a different axis per view: not a
/// motion of the whole set, so the views' depth does not agree there), weighted far above the depth term, with the
/// geometric guard, the input-pose test and the interval checks off. The term drags the views off the true poses
/// (measured: 0.47 deg on average, and no nearer the decoys, the linearisation of a 3-degree offset being poor),
/// so the run ends less consistent than its input by the method's own vote (kept 0.813 against 0.867), and the
/// final check returns the input poses; without the check the run keeps the damaged ones (the test can fail).
#[test]
fn a_run_that_ends_less_consistent_than_its_input_returns_the_input_poses() {
    // the true poses as the input: the depth agrees best there, so any pull away lowers the vote
    let mut sc = SynthCaseConfig { pose_noise_deg: 0.0, pose_noise_extent: 0.0, ..small(false) };
    sc.images = true;
    let case = make_case(&sc);
    let input: Vec<nevstereo_geom::Pose> = case.views.iter().map(|v| v.pose).collect();
    let decoys: Vec<nevstereo_geom::Pose> = input
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let a = i as f64 * 2.4;
            let axis = Vector3::new(a.cos(), a.sin(), 0.5 * (1.7 * a).sin()).normalize();
            let turn = nalgebra::Rotation3::from_scaled_axis(axis * 3f64.to_radians()).into_inner();
            nevstereo_geom::Pose::new(turn * p.r, p.t)
        })
        .collect();
    let decoy = MemorisingRenderer {
        exact: nevstereo_bench::fixtures::ExactPhotometric(&case.scene),
        input: decoys,
        truth: case.gt_poses.clone(),
    };
    let cfg = MvcgConfig {
        grid_w: 0,
        grid_h: 0,
        lambda_nerf: 100.0,
        nerf_hold_linearisation: true,
        nerf_input_pose_test: false,
        nerf_geo_guard: false,
        revert_inconsistent_intervals: false,
        revert_to_input: true,
        nerf_pixels_per_view: 64,
        tau_depth_start: 0.05,
        tau_reproj_start: 2.0,
        pose_only_intervals: 0,
        ..MvcgConfig::default().scaled_schedule(5)
    };
    let on = run(&case.views, None, Some(&decoy), &cfg).unwrap();
    let off = run(&case.views, None, Some(&decoy), &MvcgConfig { revert_to_input: false, ..cfg.clone() }).unwrap();
    let moved = |out: &nevstereo_mvcg::MvcgOutput| {
        out.poses.iter().zip(&input).map(|(a, b)| a.rotation_angle_to(b).to_degrees()).sum::<f64>() / input.len() as f64
    };
    eprintln!(
        "with the check: reverted {} (kept {:.3}, moved {:.3} deg); without: kept {:.3}, moved {:.3} deg; {}",
        on.reverted_to_input,
        on.kept_fraction,
        moved(&on),
        off.kept_fraction,
        moved(&off),
        on.photometric_note
    );
    assert!(on.photometric, "{}", on.photometric_note);
    assert!(!off.reverted_to_input && moved(&off) > 0.2, "the decoy did not move the views: {:.3} deg", moved(&off));
    assert!(on.reverted_to_input, "the run ended less consistent (kept {:.3}) and was kept", off.kept_fraction);
    assert!(on.poses.iter().zip(&input).all(|(a, b)| a.r == b.r && a.t == b.t), "not the input poses");
    assert!(on.kept_fraction > off.kept_fraction, "kept {:.3} vs {:.3}", on.kept_fraction, off.kept_fraction);
}
