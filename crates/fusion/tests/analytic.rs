//! TSDF integration, ray casting and marching cubes on scenes with exact, analytic depth.

mod common;

use common::*;
use nevstereo_fusion::*;
use nevstereo_geom::{DepthMap, Pinhole, Pose, Vector3};

fn cam() -> Pinhole {
    Pinhole::new(70.0, 70.0, 48.0, 36.0, 96, 72)
}

fn sphere_scene() -> Scene {
    Scene { spheres: vec![(Vector3::new(0.1, -0.05, 0.2), 0.5)], room: None }
}

fn room_scene() -> Scene {
    Scene {
        spheres: vec![(Vector3::new(0.3, 0.2, 0.1), 0.4), (Vector3::new(-0.6, 0.5, -0.4), 0.3)],
        room: Some((Vector3::new(-2.0, -1.2, -1.8), Vector3::new(2.113, 1.307, 1.919))),
    }
}

fn fuse(scene: &Scene, poses: &[Pose], cfg: TsdfConfig) -> TsdfVolume {
    let cam = cam();
    let mut vol = TsdfVolume::new(cfg).unwrap();
    for p in poses {
        let (d, c) = scene.render(&cam, p);
        vol.integrate(&DepthFrame { cam: &cam, pose: p, depth: &d, color: Some(&c) }).unwrap();
    }
    vol
}

/// View `i` (fractional for in-between views) of `n` on a ring, looking along the tangent.
fn ring_pose(i: f64, n: usize) -> Pose {
    let a = i / n as f64 * std::f64::consts::TAU;
    let eye = Vector3::new(1.2 * a.cos(), -0.3 + 0.2 * (3.0 * a).sin(), 1.1 * a.sin());
    let target = Vector3::new(-1.5 * a.sin(), 0.2, 1.5 * a.cos());
    look_at(eye, target, Vector3::new(0.0, 1.0, 0.0))
}

fn room_poses(n: usize) -> Vec<Pose> {
    (0..n).map(|i| ring_pose(i as f64, n)).collect()
}

#[test]
fn sphere_mesh_is_accurate_watertight_and_without_duplicates() {
    let scene = sphere_scene();
    let voxel = 0.02;
    let poses = sphere_cameras(24, scene.spheres[0].0, 1.6);
    let vol = fuse(&scene, &poses, TsdfConfig { voxel_size: voxel, ..Default::default() });
    assert!(vol.num_blocks() > 50);
    let mesh = extract_mesh(&vol, &MeshConfig::default());
    assert!(mesh.faces.len() > 2000, "faces {}", mesh.faces.len());
    let errs: Vec<f64> = mesh.vertices.iter().map(|v| scene.distance(&v.cast::<f64>())).collect();
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    let max = errs.iter().cloned().fold(0.0, f64::max);
    assert!(mean < 0.2 * voxel, "mean vertex error {mean} m (voxel {voxel})");
    assert!(max < voxel, "max vertex error {max} m");
    assert_eq!(open_or_bad_edges(&mesh.faces), 0, "the sphere mesh must be closed and consistently oriented");
    assert_eq!(duplicate_vertices(&mesh.vertices), 0);
    // Euler characteristic of a sphere.
    let e = mesh.faces.len() * 3 / 2;
    assert_eq!(mesh.vertices.len() as i64 - e as i64 + mesh.faces.len() as i64, 2);
    // Normals point outwards (to the free side), colours are the sphere's.
    let c = scene.spheres[0].0.cast::<f32>();
    let outward = mesh.vertices.iter().zip(&mesh.normals).filter(|(v, n)| (*v - c).normalize().dot(n) > 0.9).count();
    assert!(outward as f64 > 0.99 * mesh.vertices.len() as f64, "{outward} of {} normals outward", mesh.vertices.len());
    let want = surface_color(0).map(|x| (x * 255.0).round() as i32);
    let good = mesh.colors.iter().filter(|c| (0..3).all(|k| (c[k] as i32 - want[k]).abs() <= 2)).count();
    assert!(good as f64 > 0.99 * mesh.colors.len() as f64);
}

#[test]
fn room_mesh_accuracy_and_raycast_absrel() {
    let scene = room_scene();
    let voxel = 0.03;
    let poses = room_poses(16);
    let vol = fuse(&scene, &poses, TsdfConfig { voxel_size: voxel, ..Default::default() });
    let mesh = extract_mesh(&vol, &MeshConfig::default());
    let errs: Vec<f64> = mesh.vertices.iter().map(|v| scene.distance(&v.cast::<f64>())).collect();
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    assert!(mean < 0.5 * voxel, "mean vertex error {mean} m");
    assert!(mean < 0.15 * voxel, "mean vertex error {mean} m (expected well under a voxel)");
    assert_eq!(duplicate_vertices(&mesh.vertices), 0);
    // Ray casting from a camera between the training views.
    let cam = cam();
    let pose = ring_pose(3.5, 16);
    let (gt, _) = scene.render(&cam, &pose);
    let rc = vol.raycast(&cam, &pose, &RaycastConfig::default());
    let (mut sum, mut n) = (0.0, 0);
    for (d, g) in rc.depth.data.iter().zip(&gt.data) {
        if *d > 0.0 && *g > 0.0 {
            sum += ((d - g) / g).abs() as f64;
            n += 1;
        }
    }
    let absrel = sum / n as f64;
    assert!(n as f64 > 0.9 * gt.num_pixels() as f64, "only {n} valid ray-cast pixels");
    assert!(absrel < 0.005, "ray-cast AbsRel {absrel}");
    // Normals: unit length and facing the camera.
    let nm = rc.normals.unwrap();
    let mut facing = 0;
    for y in 0..cam.height {
        for x in 0..cam.width {
            if rc.depth.get(x, y, 0) > 0.0 {
                let nv = Vector3::new(nm.get(x, y, 0), nm.get(x, y, 1), nm.get(x, y, 2)).cast::<f64>();
                let (_, d) = cam.ray_pixel(&pose, x, y);
                if nv.dot(&d) < -0.05 && (nv.norm() - 1.0).abs() < 1e-3 {
                    facing += 1;
                }
            }
        }
    }
    assert!(facing as f64 > 0.97 * n as f64, "{facing} of {n} normals face the camera");
}

#[test]
fn integration_is_deterministic_across_thread_counts() {
    let scene = room_scene();
    let poses = room_poses(4);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let vol = fuse(&scene, &poses, TsdfConfig { voxel_size: 0.05, ..Default::default() });
            extract_mesh(&vol, &MeshConfig { min_weight: 0.0, ..Default::default() })
        })
    };
    let a = run(1);
    let b = run(3);
    assert!(!a.faces.is_empty());
    assert_eq!(a, b);
}

#[test]
fn bad_pixels_are_skipped_and_counted_and_wrong_sizes_refused() {
    let scene = sphere_scene();
    let cam = cam();
    let pose = sphere_cameras(1, scene.spheres[0].0, 1.6)[0];
    let (mut d, _) = scene.render(&cam, &pose);
    let valid0 = d.data.iter().filter(|v| **v > 0.0).count() as u64;
    d.data[0] = f32::NAN;
    d.data[1] = -1.0;
    d.data[2] = f32::INFINITY;
    let centre = d.idx(48, 36);
    d.data[centre] = f32::NAN; // a pixel on the sphere
    d.data[centre + 1] = 50.0; // beyond max depth
    let mut vol = TsdfVolume::new(TsdfConfig { voxel_size: 0.02, ..Default::default() }).unwrap();
    let st = vol.integrate(&DepthFrame { cam: &cam, pose: &pose, depth: &d, color: None }).unwrap();
    assert_eq!(st.out_of_range_pixels, 1);
    assert_eq!(st.valid_pixels, valid0 - 2);
    assert_eq!(st.invalid_pixels, cam.width as u64 * cam.height as u64 - valid0 + 1);
    assert!(vol.num_blocks() > 0);
    let small = DepthMap::new(cam.width - 1, cam.height, 1);
    let err = vol.integrate(&DepthFrame { cam: &cam, pose: &pose, depth: &small, color: None }).unwrap_err();
    assert!(matches!(err, FusionError::DepthSize { .. }), "{err}");
    assert!(err.to_string().contains("95x72"));
}

#[test]
fn a_voxel_size_over_the_memory_limit_is_refused_before_allocating() {
    let scene = room_scene();
    let cam = cam();
    let poses = room_poses(3);
    let frames: Vec<_> = poses.iter().map(|p| scene.render(&cam, p)).collect();
    let views: Vec<DepthFrame> =
        frames.iter().zip(&poses).map(|((d, _), p)| DepthFrame { cam: &cam, pose: p, depth: d, color: None }).collect();
    let cfg = TsdfConfig { voxel_size: 0.0005, memory_limit_bytes: 64 << 20, color: false, ..Default::default() };
    let mut vol = TsdfVolume::new(cfg.clone()).unwrap();
    let err = vol.check_memory(&views).unwrap_err();
    match &err {
        FusionError::Memory { needed_bytes, limit_bytes, .. } => assert!(needed_bytes > limit_bytes),
        e => panic!("unexpected {e}"),
    }
    assert!(err.to_string().contains("GiB"), "{err}");
    let err2 = vol.integrate(&views[0]).unwrap_err();
    assert!(matches!(err2, FusionError::Memory { .. }));
    assert_eq!(vol.num_blocks(), 0, "nothing may be allocated for a refused frame");
    // A sane voxel size passes, and the estimate matches what integration allocates.
    let mut ok = TsdfVolume::new(TsdfConfig { voxel_size: 0.04, ..cfg }).unwrap();
    let est = ok.check_memory(&views).unwrap();
    for v in &views {
        ok.integrate(v).unwrap();
    }
    assert!(est.complete);
    assert_eq!(est.blocks, ok.num_blocks() as u64);
    assert_eq!(est.bytes, ok.memory_bytes());
}

#[test]
fn small_fragments_are_removed() {
    let scene =
        Scene { spheres: vec![(Vector3::new(0.0, 0.0, 0.0), 0.5), (Vector3::new(0.0, 0.9, 0.0), 0.08)], room: None };
    let poses = sphere_cameras(20, Vector3::zeros(), 1.8);
    let vol = fuse(&scene, &poses, TsdfConfig { voxel_size: 0.02, ..Default::default() });
    let all = extract_mesh(&vol, &MeshConfig { min_weight: 0.0, ..Default::default() });
    let big = extract_mesh(&vol, &MeshConfig { min_weight: 0.0, min_fragment_faces: 2000, ..Default::default() });
    assert!(big.faces.len() < all.faces.len());
    let small_left = big.vertices.iter().filter(|v| v.y > 0.55).count();
    assert_eq!(small_left, 0, "the small sphere must be gone");
    let small_before = all.vertices.iter().filter(|v| v.y > 0.55).count();
    assert!(small_before > 20);
    assert_eq!(open_or_bad_edges(&big.faces), 0);
    let pc = extract_points(&vol, &MeshConfig { min_weight: 0.0, ..Default::default() });
    assert_eq!(pc.points.len(), all.vertices.len());
    assert_eq!(pc.colors.len(), pc.points.len());
}

#[test]
fn dense_marching_cubes_of_a_sphere_is_closed_and_accurate() {
    let n = 40;
    let (c, r) = ([19.3f32, 20.1, 18.7], 13.2f32);
    let grid = DenseGrid::from_fn([n, n + 3, n - 2], |i, j, k| {
        ((i as f32 - c[0]).powi(2) + (j as f32 - c[1]).powi(2) + (k as f32 - c[2]).powi(2)).sqrt() - r
    });
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let m = pool.install(|| marching_cubes_dense(&grid, 0.0));
        assert_eq!(open_or_bad_edges(&m.faces), 0);
        assert_eq!(duplicate_vertices(&m.vertices), 0);
        let e = m.faces.len() * 3 / 2;
        assert_eq!(m.vertices.len() as i64 - e as i64 + m.faces.len() as i64, 2);
        let max = m
            .vertices
            .iter()
            .map(|v| (((v.x - c[0]).powi(2) + (v.y - c[1]).powi(2) + (v.z - c[2]).powi(2)).sqrt() - r).abs())
            .fold(0.0f32, f32::max);
        assert!(max < 0.02, "max error {max} voxels");
        // Normals of the triangles point outwards (towards increasing values).
        let out = m
            .faces
            .iter()
            .filter(|f| {
                let [a, b, cc] = f.map(|i| m.vertices[i as usize]);
                let nrm = (b - a).cross(&(cc - a));
                let mid = (a + b + cc) / 3.0 - Vector3::new(c[0], c[1], c[2]);
                nrm.dot(&mid) > 0.0
            })
            .count();
        assert_eq!(out, m.faces.len());
    }
}
