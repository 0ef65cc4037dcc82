//! The exact mesh metric on a fused room: TSDF fusion of the exact GT depth of a synthetic room at 3 cm voxels
//! lies within 3 cm of the GT surface the cameras see (F1 >= 0.95 at 3 cm), and the GT mesh against itself is
//! perfect. Library functions on the data set `nevstereo synth --scene room --views 40 --width 160 --height 120
//! --seed 5` writes; `nevstereo fuse R --depth R/depth --voxel 0.03` fuses the same way.

use nevstereo_eval::mesh::{
    MeshConfig, Visibility, VisibilityTolerance, VisibilityView, mesh_metrics, mesh_metrics_visible,
};
use nevstereo_fusion::{DepthFrame, MeshConfig as FuseMeshConfig, TsdfConfig, TsdfVolume, extract_mesh};
use nevstereo_synth::SceneKind;
use nevstereo_synth::dataset::{DatasetConfig, write_dataset};

#[test]
fn fused_room_within_a_voxel_of_the_visible_gt() {
    let dir = tempfile::tempdir().unwrap();
    let cfg =
        DatasetConfig { scene: SceneKind::Room, views: 40, width: 160, height: 120, seed: 5, ..Default::default() };
    write_dataset(&cfg, dir.path(), &|_| {}).unwrap();
    let scene = nevstereo_io::read_scene(dir.path()).unwrap();
    let mut views = vec![];
    for i in 0..scene.frames.len() {
        let d = nevstereo_io::load_depth_gt(&scene, i).unwrap().unwrap();
        views.push((scene.pinhole(i), scene.frames[i].pose.unwrap(), d));
    }
    let voxel = 0.03;
    let mut vol = TsdfVolume::new(TsdfConfig { voxel_size: voxel, ..Default::default() }).unwrap();
    for (cam, pose, depth) in &views {
        vol.integrate(&DepthFrame { cam, pose, depth, color: None }).unwrap();
    }
    let fused = extract_mesh(&vol, &FuseMeshConfig::default());
    let gt = nevstereo_io::ply::read_mesh(&dir.path().join("gt_mesh.ply")).unwrap();
    let mc = MeshConfig { samples: 200_000, thresholds: vec![voxel, 0.5 * voxel], seed: 0 };
    let vv: Vec<VisibilityView> = views.iter().map(|(cam, pose, depth)| VisibilityView { cam, pose, depth }).collect();
    let tol = VisibilityTolerance { abs: 0.0, rel: 0.01 };
    let vis = mesh_metrics_visible(&fused, &gt, Visibility::Depth(&vv), tol, 1, &mc).unwrap();
    let cams: Vec<_> = views.iter().map(|(c, p, _)| (*c, *p)).collect();
    let ray = mesh_metrics_visible(&fused, &gt, Visibility::Raycast(&cams), tol, 1, &mc).unwrap();
    let whole = mesh_metrics(&fused, &gt, &mc).unwrap();
    // the surface at least 3 cameras see (the TSDF mesh keeps voxels observed about 3 times)
    let three = mesh_metrics_visible(&fused, &gt, Visibility::Raycast(&cams), tol, 3, &mc).unwrap();
    let k = nevstereo_eval::mesh::threshold_key(voxel);
    eprintln!("visible (depth maps):  {vis:?}");
    eprintln!("visible (ray casts):   {ray:?}");
    eprintln!("whole GT:              {whole:?}");
    eprintln!("seen by >= 3 cameras:  {three:?}");
    assert!(vis.f1[&k] >= 0.95, "F1 at 3 cm against the visible GT {}: {vis:?}", vis.f1[&k]);
    assert!(ray.f1[&k] >= 0.95, "F1 at 3 cm against the ray-cast visible GT {}: {ray:?}", ray.f1[&k]);
    // the mask only removes GT the cameras do not see: precision is the same, recall not lower
    assert_eq!(vis.precision, whole.precision);
    assert!(vis.recall[&k] >= whole.recall[&k]);
    assert!(three.recall[&k] >= ray.recall[&k] && three.gt_visible_fraction < ray.gt_visible_fraction, "{three:?}");
    // the GT mesh against itself: perfect, through the visibility mask too
    let s = mesh_metrics_visible(&gt, &gt, Visibility::Depth(&vv), tol, 1, &mc).unwrap();
    assert!(s.chamfer < 1e-9 && s.f1.values().all(|&f| f == 1.0), "{s:?}");
}
