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

fn check_scene(kind: SceneKind, voxel: f64, max_depth: f64, frames: usize) {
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
    let gt_all = sample_surface(&scene.mesh(), 1_000_000, 7).unwrap();
    // The surface the frames see within the maximum depth.
    let clipped: Vec<DepthMap> = depths
        .iter()
        .map(|d| DepthMap {
            data: d.data.iter().map(|&v| if v as f64 <= max_depth { v } else { 0.0 }).collect(),
            ..d.clone()
        })
        .collect();
    let gt = visible(gt_all, &cam, &poses, &clipped, 0.5 * voxel, 3);
    let pred = sample_surface(&mesh, 300_000, 1).unwrap();
    let m = point_metrics(&pred, &gt, &[voxel]).unwrap();
    let f1 = m.f1[&threshold_key(voxel)];
    eprintln!(
        "{kind:?}: voxel {voxel} m, {} faces, accuracy {:.2} mm ({:.3} voxel), completeness {:.2} mm, F1@1voxel {f1:.4}",
        mesh.faces.len(),
        m.accuracy * 1e3,
        m.accuracy / voxel,
        m.completeness * 1e3
    );
    assert!(m.accuracy <= 0.5 * voxel, "{kind:?}: accuracy {} m > half a voxel", m.accuracy);
    assert!(f1 >= 0.95, "{kind:?}: F1 at 1 voxel {f1}");
    // Ray casting of fused views (Eq. 20 back-projects the volume into the views it was fused from).
    let (mut sum, mut n, mut total) = (0.0, 0usize, 0usize);
    for (p, gt) in poses.iter().zip(&clipped).step_by(10) {
        let r = vol.raycast(&cam, p, &RaycastConfig { normals: false, ..Default::default() });
        for (d, g) in r.depth.data.iter().zip(&gt.data) {
            if *g > 0.0 {
                total += 1;
                if *d > 0.0 {
                    sum += ((d - g) / g).abs() as f64;
                    n += 1;
                }
            }
        }
    }
    let absrel = sum / n as f64;
    eprintln!("{kind:?}: ray-cast AbsRel {absrel:.5} over {n} of {total} pixels");
    assert!(n as f64 > 0.8 * total as f64, "{kind:?}: only {n} of {total} ray-cast pixels valid");
    assert!(absrel <= 0.005, "{kind:?}: ray-cast AbsRel {absrel}");
}

#[test]
fn synthetic_room_mesh_and_raycast_meet_the_targets() {
    check_scene(SceneKind::Room, 0.02, 6.0, 40);
}

#[test]
fn synthetic_tabletop_mesh_and_raycast_meet_the_targets() {
    check_scene(SceneKind::Tabletop, 0.005, 1.5, 40);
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
