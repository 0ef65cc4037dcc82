use nevstereo_mvcg::synthetic::*;
use nevstereo_mvcg::*;
fn main() {
    let sc = SynthCaseConfig { num_views: 24, width: 80, height: 60, pose_rot_deg: 1.0, pose_trans_frac: 0.0, depth_noise: 0.0, outlier_frac: 0.0, warp_amp: 0.0, ..Default::default() };
    let case = make_case(&sc);
    let n: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(2);
    let mut views: Vec<ViewInput> = case.views[..n].to_vec();
    for i in 0..n { views[i].depth = case.gt_depth[i].clone(); if i != 1 || std::env::var("ALLGT").is_ok() { views[i].pose = case.gt_poses[i]; } }
    let mut cfg = MvcgConfig::default().scaled_schedule(10);
    cfg.gauge_view = Some(0);
    cfg.grid_w = 0; cfg.grid_h = 0;
    let out = run(&views, None, None, &cfg).unwrap();
    for l in out.log.iter().step_by(5) { println!("{} {} {:.3e} {} rot {:.3}", l.step, l.num_geo, l.loss_geo, l.accepted, l.max_rot_update_deg); }
    for i in 0..n {
        println!("view {i} rot err {:.3} -> {:.3}, tr {:.4}", views[i].pose.rotation_angle_to(&case.gt_poses[i]).to_degrees(), out.poses[i].rotation_angle_to(&case.gt_poses[i]).to_degrees(), (out.poses[i].t - case.gt_poses[i].t).norm());
    }
}
