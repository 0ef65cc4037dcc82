use super::*;
use nalgebra::Vector3;
use nevstereo_geom::{Image, Pose, ViewRenderer};

const KINDS: [SceneKind; 5] =
    [SceneKind::Tabletop, SceneKind::Room, SceneKind::TexturelessWall, SceneKind::Facade, SceneKind::Turntable];

fn fast() -> SynthConfig {
    SynthConfig { supersampling: 1, shadow_rays: 1, photo_textures: false, segments: 48, ..Default::default() }
}

/// Closest point on triangle (a, b, c) to p (Ericson, Real-Time Collision Detection 5.1.5).
fn closest_on_tri(p: Vector3<f64>, a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>) -> Vector3<f64> {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

fn mesh_distance(mesh: &nevstereo_io::Mesh, p: Vector3<f64>) -> f64 {
    let mut best = f64::INFINITY;
    for f in &mesh.faces {
        let [a, b, c] = f.map(|i| mesh.vertices[i as usize].cast::<f64>());
        // cheap reject on the bounding sphere
        let centre = (a + b + c) / 3.0;
        let r = (a - centre).norm().max((b - centre).norm()).max((c - centre).norm());
        if (p - centre).norm() - r > best {
            continue;
        }
        best = best.min((closest_on_tri(p, a, b, c) - p).norm());
    }
    best
}

fn median(mut v: Vec<f64>) -> f64 {
    assert!(!v.is_empty());
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

#[test]
fn gt_depth_is_multi_view_consistent() {
    for kind in KINDS {
        let scene = SynthScene::with_config(kind, 3, fast());
        let cam = SynthScene::default_camera(64, 48);
        for traj in [Trajectory::Orbit, Trajectory::Forward] {
            let poses = scene.trajectory(traj, 6, 1);
            let depths: Vec<_> = poses.iter().map(|p| scene.render_depth(&cam, p)).collect();
            for (i, j) in [(0usize, 1usize), (2, 3), (4, 5)] {
                let (pi, pj) = (&poses[i], &poses[j]);
                let wj = pj.inverse();
                let mut rel_map = Vec::new();
                let mut rel_exact = Vec::new();
                for y in 0..cam.height {
                    for x in 0..cam.width {
                        let d = depths[i].get(x, y, 0) as f64;
                        assert!(d > 0.0, "{kind:?}: invalid GT depth at ({x},{y}) in an enclosed scene");
                        let xw = pi.transform_point(&cam.unproject_pixel(x, y, d));
                        let xc = wj.transform_point(&xw);
                        let Some(px) = cam.project(&xc) else { continue };
                        if !cam.in_image(&px) {
                            continue;
                        }
                        let exact = scene.depth_at(&cam, pj, px.x, px.y).unwrap();
                        // visible in j: the exact ray of j through the projection hits this point
                        if ((exact - xc.z) / xc.z).abs() > 1e-4 {
                            continue;
                        }
                        rel_exact.push(((exact - xc.z) / xc.z).abs());
                        let m = depths[j].sample_bilinear(px.x, px.y, 0) as f64;
                        rel_map.push(((m - xc.z) / xc.z).abs());
                    }
                }
                assert!(
                    rel_map.len() > 500,
                    "{kind:?} {traj:?} {i}->{j}: too few co-visible pixels ({})",
                    rel_map.len()
                );
                let (me, mm) = (median(rel_exact), median(rel_map));
                assert!(me < 1e-6, "{kind:?} {traj:?}: exact reprojection median rel error {me}");
                assert!(mm < 1e-3, "{kind:?} {traj:?}: depth-map reprojection median rel error {mm}");
            }
        }
    }
}

#[test]
fn gt_mesh_matches_backprojected_depth() {
    for kind in KINDS {
        let scene = SynthScene::with_config(kind, 5, fast());
        let mesh = scene.mesh();
        assert_eq!(mesh.faces.len(), scene.num_triangles());
        assert!(mesh.area() > 1.0);
        let cam = SynthScene::default_camera(40, 30);
        let poses = scene.trajectory(Trajectory::Video, 3, 2);
        let tol = 1e-4 * scene.extent();
        let mut worst: f64 = 0.0;
        for p in &poses {
            let d = scene.render_depth(&cam, p);
            for y in (0..cam.height).step_by(3) {
                for x in (0..cam.width).step_by(3) {
                    let z = d.get(x, y, 0) as f64;
                    let xw = p.transform_point(&cam.unproject_pixel(x, y, z));
                    worst = worst.max(mesh_distance(&mesh, xw));
                }
            }
        }
        assert!(worst < tol, "{kind:?}: back-projected GT depth is {worst} m from the GT mesh (tolerance {tol})");
    }
}

#[test]
fn tessellation_is_close_to_analytic_surfaces() {
    // the largest curved primitives of the room with the default segments: every point of every triangle
    // (checked at the centroid and edge midpoints, where the chord sag is largest) lies within 1e-4 of the
    // scene size of the analytic surface
    use crate::geometry::{Geometry, Place};
    let seg = SynthConfig::default().segments;
    let tol = 1e-4 * SynthScene::with_config(SceneKind::Room, 0, fast()).extent();
    let c = Vector3::new(0.3, -0.2, 0.5);
    let (r, big, small, h) = (0.18, 0.1, 0.03, 0.5);
    let mut worst = [0.0f64; 3];
    for (k, g) in [
        {
            let mut g = Geometry::default();
            g.sphere(Place::at(c), r, seg, 0, 0);
            g
        },
        {
            let mut g = Geometry::default();
            g.torus(Place::at(c), big, small, seg, 0, 0);
            g
        },
        {
            let mut g = Geometry::default();
            g.cylinder(Place::at(c), r, h, seg, 0, 0);
            g
        },
    ]
    .iter()
    .enumerate()
    {
        for t in &g.tris {
            let [a, b, q] = t.map(|v| g.pos[v as usize]);
            for p in [(a + b + q) / 3.0, (a + b) * 0.5, (b + q) * 0.5, (a + q) * 0.5] {
                let l = p - c;
                let d = match k {
                    0 => (l.norm() - r).abs(),
                    1 => ((l.x.hypot(l.y) - big).hypot(l.z) - small).abs(),
                    // all tessellated points are inside or on the closed cylinder
                    _ => (r - l.x.hypot(l.y)).abs().min(l.z.abs()).min((l.z - h).abs()),
                };
                worst[k] = worst[k].max(d);
            }
        }
    }
    assert!(worst.iter().all(|&w| w < tol), "tessellation error {worst:?} vs tolerance {tol}");
    assert!(worst[0] > 0.0, "the test must see the chord sag");
}

#[test]
fn render_is_deterministic_valid_and_textured() {
    let scene = SynthScene::new(SceneKind::Room, 7);
    let cam = SynthScene::default_camera(48, 36);
    let pose = scene.trajectory(Trajectory::Orbit, 4, 0)[1];
    let a = scene.render(&cam, &pose).unwrap();
    let b = scene.render(&cam, &pose).unwrap();
    assert_eq!(a.rgb.data, b.rgb.data);
    assert_eq!(a.depth.data, b.depth.data);
    assert_eq!(a.rgb.channels, 3);
    assert!(a.rgb.data.iter().all(|v| (0.0..=1.0).contains(v)));
    assert!(a.depth.data.iter().all(|&d| Image::valid_depth(d)));
    assert_eq!(a.expected_depth.as_ref().unwrap().data, a.depth.data);
    assert!(a.accumulation.as_ref().unwrap().data.iter().all(|&v| v == 1.0));
    let mean = a.rgb.data.iter().map(|&v| v as f64).sum::<f64>() / a.rgb.data.len() as f64;
    let var = a.rgb.data.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / a.rgb.data.len() as f64;
    assert!(mean > 0.1 && mean < 0.9, "mean intensity {mean}");
    assert!(var.sqrt() > 0.05, "image too flat: std {}", var.sqrt());
    // bad input
    assert!(scene.render(&Pinhole::new(10.0, 10.0, 0.0, 0.0, 0, 5), &pose).is_err());
}

fn back_wall_texture(kind: SceneKind) -> f64 {
    let scene = SynthScene::with_config(kind, 1, SynthConfig { photo_textures: false, ..Default::default() });
    let cam = SynthScene::default_camera(64, 48);
    // look straight at the upper back wall (y = 2.5) from 2.5 m away: above the furniture
    let pose = look_at(&Vector3::new(0.0, 0.0, 1.9), &Vector3::new(0.0, 2.5, 1.9), &Vector3::new(0.0, 0.0, 1.0));
    let v = scene.render_view(&cam, &pose);
    // high-pass: second differences along rows (smooth shading has almost none, texture has), centre crop
    let mut diffs = Vec::new();
    for y in 12..36 {
        for x in 16..48 {
            assert!((v.depth.get(x, y, 0) - 2.5).abs() < 0.5, "not looking at the back wall");
            let g = |x: u32| v.rgb.get(x, y, 1) as f64;
            diffs.push((g(x + 1) - 2.0 * g(x) + g(x - 1)).abs());
        }
    }
    diffs.iter().sum::<f64>() / diffs.len() as f64
}

#[test]
fn textureless_wall_is_textureless() {
    let bare = back_wall_texture(SceneKind::TexturelessWall);
    let textured = back_wall_texture(SceneKind::Room);
    assert!(bare < 1e-3, "textureless back wall has texture {bare}");
    assert!(textured > 10.0 * bare && textured > 0.01, "room back wall texture {textured} vs bare {bare}");
}

#[test]
fn sparse_points_have_exact_tracks() {
    let scene = SynthScene::with_config(SceneKind::Tabletop, 2, fast());
    let cam = SynthScene::default_camera(64, 48);
    let poses = scene.trajectory(Trajectory::Orbit, 8, 3);
    let sp = scene.sparse_points(&poses, &cam, 200);
    assert!(sp.points.len() >= 150, "only {} points", sp.points.len());
    for p in &sp.points {
        assert!(p.track.len() >= 2);
        for &(vi, px) in &p.track {
            let pose = &poses[vi];
            let xc = pose.inverse().transform_point(&p.xyz);
            let q = cam.project(&xc).unwrap();
            assert!((q.x - px[0]).abs() < 1e-9 && (q.y - px[1]).abs() < 1e-9);
            let d = scene.depth_at(&cam, pose, px[0], px[1]).unwrap();
            assert!(((d - xc.z) / xc.z).abs() < 1e-4, "track observation occluded: {d} vs {}", xc.z);
        }
    }
    // deterministic
    assert_eq!(sp, scene.sparse_points(&poses, &cam, 200));
}

#[test]
fn trajectories_look_at_the_content() {
    for kind in KINDS {
        let scene = SynthScene::with_config(kind, 0, fast());
        let cam = SynthScene::default_camera(64, 48);
        for traj in [Trajectory::Orbit, Trajectory::Video, Trajectory::Forward] {
            let poses = scene.trajectory(traj, 12, 4);
            assert_eq!(poses.len(), 12);
            for p in &poses {
                assert!((p.r.transpose() * p.r - nalgebra::Matrix3::identity()).norm() < 1e-9);
                assert!((p.r.determinant() - 1.0).abs() < 1e-9);
                let (lo, hi) = scene.bounds();
                assert!(
                    (0..3).all(|k| p.t[k] > lo[k] && p.t[k] < hi[k]),
                    "{kind:?} {traj:?}: camera outside the scene"
                );
                if traj != Trajectory::Forward {
                    let px = cam.project(&p.inverse().transform_point(&scene.target())).unwrap();
                    assert!(
                        (px.x - 32.0).abs() < 8.0 && (px.y - 24.0).abs() < 8.0,
                        "{kind:?} {traj:?}: target at {px:?}"
                    );
                }
            }
            // distinct views
            assert!(poses[0].t != poses[1].t);
        }
        // orbit is a closed loop around the target, video is sequential (small steps)
        let orbit = scene.trajectory(Trajectory::Orbit, 12, 4);
        let video = scene.trajectory(Trajectory::Video, 12, 4);
        let step = |ps: &[Pose]| ps.windows(2).map(|w| (w[1].t - w[0].t).norm()).fold(0.0, f64::max);
        assert!(step(&video) < step(&orbit));
    }
}

#[test]
fn names_parse() {
    assert_eq!("textureless-wall".parse::<SceneKind>().unwrap(), SceneKind::TexturelessWall);
    assert_eq!("video".parse::<Trajectory>().unwrap(), Trajectory::Video);
    let e = "kitchen".parse::<SceneKind>().unwrap_err().to_string();
    assert!(e.contains("kitchen") && e.contains("tabletop"), "{e}");
}

#[test]
fn the_scenes_span_different_depth_ranges() {
    // (scene, trajectory, median depth range): street scale for the facade, close range for the turntable
    let cam = SynthScene::default_camera(64, 48);
    let median_depth = |kind, traj| {
        let scene = SynthScene::with_config(kind, 2, fast());
        let d: Vec<f64> = scene
            .trajectory(traj, 4, 1)
            .iter()
            .flat_map(|p| scene.render_depth(&cam, p).data.into_iter().map(|z| z as f64))
            .collect();
        median(d)
    };
    let facade = median_depth(SceneKind::Facade, Trajectory::Forward);
    let turntable = median_depth(SceneKind::Turntable, Trajectory::Orbit);
    let tabletop = median_depth(SceneKind::Tabletop, Trajectory::Orbit);
    assert!((4.0..9.0).contains(&facade), "facade median depth {facade} m");
    assert!((0.2..0.6).contains(&turntable), "turntable median depth {turntable} m");
    assert!(turntable < tabletop && tabletop < facade, "{turntable} {tabletop} {facade}");
}
