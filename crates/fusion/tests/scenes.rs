//! Fusion on the synthetic room and tabletop (exact GT depth and GT mesh from `nevstereo-synth`) and on the
//! real-layout RGB-D frames of `../shared/data/rgbd/open3d_rgbd`.

use nevstereo_eval::mesh::{point_metrics, sample_surface, threshold_key};
use nevstereo_fusion::*;
use nevstereo_geom::{DepthMap, Pinhole, Pose, Vector3};
use nevstereo_synth::{SceneKind, SynthConfig, SynthScene, Trajectory};
use rayon::prelude::*;

/// GT surface samples seen by at least `min_views` frames (within half a voxel of their depth).
fn visible(
    samples: Vec<[f64; 3]>,
    cam: &Pinhole,
    poses: &[Pose],
    depths: &[DepthMap],
    tol: f64,
    min_views: usize,
) -> Vec<[f64; 3]> {
    let inv: Vec<Pose> = poses.iter().map(|p| p.inverse()).collect();
    samples
        .into_par_iter()
        .filter(|p| {
            let x = Vector3::new(p[0], p[1], p[2]);
            let seen = inv
                .iter()
                .zip(depths)
                .filter(|(w2c, d)| {
                    let c = w2c.transform_point(&x);
                    match cam.project(&c) {
                        Some(px) if cam.in_image(&px) => {
                            let z = d.get(px.x as u32, px.y as u32, 0) as f64;
                            z > 0.0 && (z - c.z).abs() < tol
                        }
                        _ => false,
                    }
                })
                .count();
            seen >= min_views
        })
        .collect()
}

/// Pixels whose GT depth differs by more than `rel` from one of their 8 neighbours (or that border a pixel
/// without depth): depth edges, where one pixel sees two surfaces.
fn depth_edges(d: &DepthMap, rel: f32) -> Vec<bool> {
    let (w, h) = (d.width as i64, d.height as i64);
    let mut out = vec![false; d.data.len()];
    for y in 0..h {
        for x in 0..w {
            let v = d.data[(y * w + x) as usize];
            'n: for dy in -1..=1 {
                for dx in -1..=1 {
                    let (qx, qy) = (x + dx, y + dy);
                    if qx < 0 || qy < 0 || qx >= w || qy >= h {
                        continue;
                    }
                    let q = d.data[(qy * w + qx) as usize];
                    if q.is_nan() || q <= 0.0 || ((q - v) / v).abs() > rel {
                        out[(y * w + x) as usize] = true;
                        break 'n;
                    }
                }
            }
        }
    }
    out
}

fn check_scene(kind: SceneKind, voxel: f64, max_depth: f64, frames: usize, exact_accuracy: bool, raycast: bool) {
    let check_mesh = !raycast || exact_accuracy;
    let cfg = SynthConfig { supersampling: 1, shadow_rays: 0, photo_textures: false, ..Default::default() };
    let scene = SynthScene::with_config(kind, 0, cfg);
    let cam = SynthScene::default_camera(160, 120);
    let poses = scene.trajectory(Trajectory::Orbit, frames, 0);
    let depths: Vec<DepthMap> = poses.iter().map(|p| scene.render_depth(&cam, p)).collect();
    let mut vol =
        TsdfVolume::new(TsdfConfig { voxel_size: voxel, color: false, max_depth, ..Default::default() }).unwrap();
    for (p, d) in poses.iter().zip(&depths) {
        vol.integrate(&DepthFrame { cam: &cam, pose: p, depth: d, color: None }).unwrap();
    }
    let mesh = extract_mesh(&vol, &MeshConfig::default());
    assert!(mesh.faces.len() > 1000, "{kind:?}: {} faces", mesh.faces.len());
    if check_mesh {
        mesh_metrics(&scene, &mesh, &cam, &poses, &depths, voxel, max_depth, exact_accuracy);
    }
    if !raycast {
        return;
    }
    let clipped: Vec<DepthMap> = depths
        .iter()
        .map(|d| DepthMap {
            data: d.data.iter().map(|&v| if v as f64 <= max_depth { v } else { 0.0 }).collect(),
            ..d.clone()
        })
        .collect();
    raycast_check(kind, &vol, &cam, &poses, &clipped);
}

#[allow(clippy::too_many_arguments)]
fn mesh_metrics(
    scene: &SynthScene,
    mesh: &nevstereo_io::Mesh,
    cam: &Pinhole,
    poses: &[Pose],
    depths: &[DepthMap],
    voxel: f64,
    max_depth: f64,
    exact_accuracy: bool,
) {
    let kind = scene.kind();
    let gt_all = sample_surface(&scene.mesh(), 1_000_000, 7).unwrap();
    // The surface the frames see within the maximum depth.
    let clipped: Vec<DepthMap> = depths
        .iter()
        .map(|d| DepthMap {
            data: d.data.iter().map(|&v| if v as f64 <= max_depth { v } else { 0.0 }).collect(),
            ..d.clone()
        })
        .collect();
    let gt = visible(gt_all, cam, poses, &clipped, 0.5 * voxel, 3);
    // Recall / completeness: visible GT samples against dense samples of the predicted mesh (eval).
    let pred = sample_surface(mesh, 1_000_000, 1).unwrap();
    let m = point_metrics(&pred, &gt, &[voxel]).unwrap();
    let recall = m.recall[&threshold_key(voxel)];
    // Accuracy / precision: the distance of predicted samples to the exact GT surface, measured along the
    // viewing rays of the fused views (the smallest over every 4th view that sees the point): an upper bound
    // of the point-to-surface distance, free of the sampling floor of sample-to-sample distances.
    let views: Vec<(Pose, Pose)> = poses.iter().step_by(4).map(|p| (*p, p.inverse())).collect();
    let acc_d: Vec<f64> = pred
        .par_iter()
        .step_by(if exact_accuracy { 4 } else { 1000 })
        .filter_map(|q| {
            let x = Vector3::new(q[0], q[1], q[2]);
            views
                .iter()
                .filter_map(|(p, inv)| {
                    let c = inv.transform_point(&x);
                    let px = cam.project(&c)?;
                    if !cam.in_image(&px) {
                        return None;
                    }
                    let z = scene.depth_at(cam, p, px.x, px.y)?;
                    Some((z - c.z).abs())
                })
                .reduce(f64::min)
        })
        .collect();
    let (accuracy, precision) = if exact_accuracy {
        (
            acc_d.iter().sum::<f64>() / acc_d.len() as f64,
            acc_d.iter().filter(|d| **d <= voxel).count() as f64 / acc_d.len() as f64,
        )
    } else {
        (m.accuracy, m.precision[&threshold_key(voxel)])
    };
    let f1 = 2.0 * precision * recall / (precision + recall);
    eprintln!(
        "{kind:?}: voxel {voxel} m, {} faces, accuracy {:.2} mm ({:.3} voxel; sample-based {:.2} mm), completeness {:.2} mm, precision {precision:.4} recall {recall:.4} F1@1voxel {f1:.4}",
        mesh.faces.len(),
        accuracy * 1e3,
        accuracy / voxel,
        m.accuracy * 1e3,
        m.completeness * 1e3
    );
    assert!(!exact_accuracy || acc_d.len() > 100_000);
    assert!(accuracy <= 0.5 * voxel, "{kind:?}: accuracy {accuracy} m > half a voxel");
    assert!(f1 >= 0.95, "{kind:?}: F1 at 1 voxel {f1}");
}

fn raycast_check(kind: SceneKind, vol: &TsdfVolume, cam: &Pinhole, poses: &[Pose], clipped: &[DepthMap]) {
    // Ray casting of fused views (Eq. 20 back-projects the volume into the views it was fused from).
    let (mut sum, mut n, mut total) = (0.0, 0usize, 0usize);
    let (mut sum_all, mut n_all, mut disc) = (0.0, 0usize, 0u64);
    for (p, gt) in poses.iter().zip(clipped).step_by(10) {
        let r = vol.raycast(cam, p, &RaycastConfig { normals: false, ..Default::default() });
        disc += r.discontinuity_pixels;
        let edge = depth_edges(gt, 0.05);
        for (i, (d, g)) in r.depth.data.iter().zip(&gt.data).enumerate() {
            if *g > 0.0 {
                total += 1;
                if *d > 0.0 {
                    let e = ((d - g) / g).abs() as f64;
                    sum_all += e;
                    n_all += 1;
                    if !edge[i] {
                        sum += e;
                        n += 1;
                    }
                }
            }
        }
    }
    let absrel = sum / n as f64;
    let absrel_all = sum_all / n_all as f64;
    eprintln!(
        "{kind:?}: ray-cast AbsRel {absrel:.5} over {n} pixels off GT depth edges, {absrel_all:.5} over all {n_all} valid of {total} ({disc} invalidated at ray-cast discontinuities)"
    );
    assert!(n_all as f64 > 0.9 * total as f64, "{kind:?}: only {n_all} of {total} ray-cast pixels valid");
    assert!(n as f64 > 0.9 * n_all as f64);
    assert!(absrel <= 0.005, "{kind:?}: ray-cast AbsRel {absrel} off depth edges");
    // The figure: over every valid pixel (hits at the ray-cast map's own discontinuities are invalid).
    assert!(absrel_all <= 0.005, "{kind:?}: ray-cast AbsRel {absrel_all} over all valid pixels");
}

#[test]
fn synthetic_room_mesh_meets_the_targets() {
    // At 4 cm the sample-based metric of nevstereo-eval (1M GT samples) is far from its sampling floor.
    check_scene(SceneKind::Room, 0.04, 6.0, 40, false, false);
}

#[test]
fn synthetic_room_raycast_meets_the_target() {
    check_scene(SceneKind::Room, 0.02, 6.0, 40, false, true);
}

#[test]
fn synthetic_tabletop_mesh_and_raycast_meet_the_targets() {
    check_scene(SceneKind::Tabletop, 0.005, 1.5, 40, true, true);
}

#[test]
fn open3d_rgbd_mesh_lies_on_the_input_depth() {
    let root = nevstereo_io::shared::shared_data("rgbd/open3d_rgbd");
    let s = nevstereo_io::read_scene(&root).unwrap();
    assert_eq!(s.frames.len(), 5);
    let voxel = 0.01;
    let mut vol = TsdfVolume::new(TsdfConfig { voxel_size: voxel, max_depth: 4.0, ..Default::default() }).unwrap();
    let mut inputs = Vec::new();
    for i in 0..s.frames.len() {
        let cam = s.pinhole(i);
        let pose = s.frames[i].pose.unwrap();
        let d = nevstereo_io::load_depth_gt(&s, i).unwrap().unwrap();
        let c = nevstereo_io::image_io::read_rgb(&s.frames[i].image).unwrap();
        let st = vol.integrate(&DepthFrame { cam: &cam, pose: &pose, depth: &d, color: Some(&c) }).unwrap();
        assert!(st.valid_pixels > 100_000);
        inputs.push((cam, pose, d));
    }
    let mesh = extract_mesh(&vol, &MeshConfig::default());
    assert!(mesh.faces.len() > 10_000, "{} faces", mesh.faces.len());
    assert_eq!(mesh.colors.len(), mesh.vertices.len());
    // Distance of each vertex to the input depth surface: along the viewing ray of the nearest-in-depth view
    // that sees it (|z - D(pixel)| scaled by the surface slant is an upper bound of the distance; we take the
    // smallest over the views).
    let mut dist: Vec<f64> = mesh
        .vertices
        .par_iter()
        .map(|v| {
            let x = v.cast::<f64>();
            inputs
                .iter()
                .filter_map(|(cam, pose, d)| {
                    let c = pose.inverse().transform_point(&x);
                    let px = cam.project(&c)?;
                    if !cam.in_image(&px) {
                        return None;
                    }
                    let z = d.get(px.x as u32, px.y as u32, 0) as f64;
                    (z > 0.0).then(|| (z - c.z).abs())
                })
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    dist.sort_by(|a, b| a.total_cmp(b));
    let median = dist[dist.len() / 2];
    eprintln!("open3d_rgbd: {} vertices, median distance to the input depth {:.2} mm", dist.len(), median * 1e3);
    assert!(median < 2.0 * voxel, "median distance {median} m");
    assert!(median < 0.5 * voxel, "median distance {median} m (expected well under a voxel on exact depth)");
}
