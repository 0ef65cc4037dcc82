//! Runs Mv-CG on a synthetic case and prints the metrics (exploration; the benchmark is `nevstereo bench mvcg`).
use nevstereo_mvcg::metrics::{abs_rel_sum, pose_errors};
use nevstereo_mvcg::synthetic::{SynthCaseConfig, make_case};
use nevstereo_mvcg::{MvcgConfig, run};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(16);
    let w: u32 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(80);
    let scale: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(10);
    let photo = args.get(4).map(|s| s == "photo").unwrap_or(false);
    let env = |k: &str, d: f64| std::env::var(k).ok().and_then(|s| s.parse().ok()).unwrap_or(d);
    let sc = SynthCaseConfig {
        num_views: n,
        width: w,
        height: w * 3 / 4,
        pose_rot_deg: env("ROT", 1.0),
        pose_trans_frac: env("TRANS", 0.01),
        depth_noise: env("NOISE", 0.01),
        outlier_frac: env("OUTL", 0.1),
        warp_amp: env("WARP", 0.03),
        ..Default::default()
    };
    let case = make_case(&sc);
    let mut cfg = MvcgConfig::default().scaled_schedule(scale);
    let g = env("GRID", 1.0) as usize;
    if g == 0 {
        cfg.grid_w = 0;
        cfg.grid_h = 0;
    }
    cfg.lambda_vote = env("LVOTE", cfg.lambda_vote);
    cfg.samples_per_view = env("SAMPLES", cfg.samples_per_view as f64) as usize;
    let rend: Option<&dyn nevstereo_geom::ViewRenderer> = if photo { Some(&case.room) } else { None };
    let out = run(&case.views, None, rend, &cfg).unwrap();
    let init: Vec<_> = case.views.iter().map(|v| v.pose).collect();
    let e0 = pose_errors(&init, &case.gt_poses).unwrap();
    let e1 = pose_errors(&out.poses, &case.gt_poses).unwrap();
    let (mut s0, mut n0, mut s1, mut n1) = (0.0, 0, 0.0, 0);
    let (mut good, mut good_kept) = (0usize, 0usize);
    for i in 0..n {
        let (a, b) = abs_rel_sum(&case.views[i].depth, &case.gt_depth[i], None);
        s0 += a;
        n0 += b;
        let (a, b) = abs_rel_sum(&out.depth[i], &case.gt_depth[i], None);
        s1 += a;
        n1 += b;
        for k in 0..case.outlier[i].len() {
            if !case.outlier[i][k] && case.gt_depth[i].data[k].is_finite() {
                good += 1;
                if out.depth[i].data[k] > 0.0 {
                    good_kept += 1;
                }
            }
        }
    }
    let rel = |p: &[nevstereo_geom::Pose]| {
        let mut s = 0.0;
        for i in 0..n {
            let j = (i + 1) % n;
            let a = p[i].inverse().compose(&p[j]);
            let b = case.gt_poses[i].inverse().compose(&case.gt_poses[j]);
            s += a.rotation_angle_to(&b).to_degrees();
        }
        s / n as f64
    };
    println!("relative rot err {:.3} -> {:.3}", rel(&init), rel(&out.poses));
    if std::env::var("PERVIEW").is_ok() {
        per_view(&out, &case);
    }
    for l in
        out.log.iter().filter(|l| l.step % (cfg.coupling_interval / 2).max(1) == 0 || l.step + 1 == cfg.total_steps)
    {
        println!("{}", serde_json::to_string(l).unwrap());
    }
    println!(
        "ate {:.4} -> {:.4} ({:.3}x), rot {:.3} -> {:.3} deg ({:.3}x), absrel {:.4} -> {:.4} ({:.3}x), kept good {:.3}, kept {:.3}, {:.2}s, {:.1} ms/step, photo {}",
        e0.ate,
        e1.ate,
        e1.ate / e0.ate,
        e0.mean_rot_deg,
        e1.mean_rot_deg,
        e1.mean_rot_deg / e0.mean_rot_deg,
        s0 / n0 as f64,
        s1 / n1 as f64,
        (s1 / n1 as f64) / (s0 / n0 as f64),
        good_kept as f64 / good as f64,
        out.kept_fraction,
        out.seconds,
        out.seconds_per_step * 1e3,
        out.photometric
    );
}
#[allow(dead_code)]
fn per_view(out: &nevstereo_mvcg::MvcgOutput, case: &nevstereo_mvcg::synthetic::SynthCase) {
    for i in 0..out.poses.len() {
        let e0 = case.views[i].pose.rotation_angle_to(&case.gt_poses[i]).to_degrees();
        let e1 = out.poses[i].rotation_angle_to(&case.gt_poses[i]).to_degrees();
        let t0 = (case.views[i].pose.t - case.gt_poses[i].t).norm();
        let t1 = (out.poses[i].t - case.gt_poses[i].t).norm();
        println!(
            "view {i}: rot {e0:.3} -> {e1:.3}  tr {t0:.4} -> {t1:.4} gauge {} nb {:?} kept {:.2}",
            out.views[i].gauge, out.views[i].neighbours, out.views[i].kept_fraction
        );
    }
}
