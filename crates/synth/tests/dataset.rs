//! The written data set is a normal data set: nevstereo-io reads it back with the same poses, depth,
//! points, mesh and split; the noisy copy has the requested pose noise.

use nevstereo_io::{image_io, ply, read_scene};
use nevstereo_synth::dataset::{DatasetConfig, perturb_poses, write_dataset};
use nevstereo_synth::{SceneKind, SynthConfig, SynthScene, Trajectory};

#[test]
fn dataset_round_trips_through_io() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = DatasetConfig {
        scene: SceneKind::Tabletop,
        views: 6,
        width: 40,
        height: 30,
        trajectory: Trajectory::Orbit,
        seed: 4,
        holdout: 3,
        points: 100,
        pose_noise_deg: 1.0,
        pose_noise_rel: 0.01,
        render: SynthConfig { supersampling: 1, photo_textures: false, segments: 32, ..Default::default() },
    };
    let s = write_dataset(&cfg, dir.path(), &|_| {}).unwrap();
    assert_eq!((s.views, s.train, s.val), (6, 4, 2));
    assert!(s.points > 50, "{s:?}");
    let scene = read_scene(dir.path()).unwrap();
    assert_eq!(scene.format, "synth");
    assert_eq!(scene.frames.len(), 6);
    let split = scene.split.as_ref().unwrap();
    assert_eq!(split.val, vec!["0000.png".to_string(), "0003.png".to_string()]);
    let synth = SynthScene::with_config(cfg.scene, cfg.seed, cfg.render.clone());
    let poses = synth.trajectory(cfg.trajectory, cfg.views, cfg.seed);
    let cam = SynthScene::default_camera(cfg.width, cfg.height);
    assert_eq!(scene.pinhole(0), cam);
    for (f, p) in scene.frames.iter().zip(&poses) {
        let q = f.pose.unwrap();
        assert!((q.r - p.r).norm() < 1e-9 && (q.t - p.t).norm() < 1e-9, "{}: pose changed", f.name);
        assert!(f.image.is_file());
        // GT depth: EXR exact, PNG within half a millimetre
        let exr = image_io::read_depth(&f.depth_gt.as_ref().unwrap().path, None).unwrap();
        let want = synth.render_depth(&cam, p);
        assert_eq!(exr.data, want.data);
        let stem = f.stem();
        let png = image_io::read_depth(&dir.path().join("depth").join(format!("{stem}.png")), None).unwrap();
        assert!(png.data.iter().zip(&want.data).all(|(a, b)| (a - b).abs() <= 0.0005 + 1e-6));
    }
    let pts = scene.points.as_ref().unwrap();
    assert_eq!(pts.points.len(), s.points);
    assert!(pts.points.iter().all(|p| p.track.len() >= 2));
    let mesh = ply::read_mesh(scene.gt_mesh.as_ref().unwrap()).unwrap();
    assert_eq!(mesh.faces.len(), synth.num_triangles());
    // transforms.json holds the same poses
    let tj = read_scene(&dir.path().join("transforms.json")).unwrap();
    for f in &tj.frames {
        let i = scene.frame_index(&f.name).unwrap_or_else(|| panic!("frame {} not in the COLMAP model", f.name));
        let (a, b) = (f.pose.unwrap(), scene.frames[i].pose.unwrap());
        assert!((a.t - b.t).norm() < 1e-9 && (a.r - b.r).norm() < 1e-9);
    }
    // the noisy copy: same images, perturbed poses, no GT depth or mesh
    let noisy = read_scene(&dir.path().join("noisy")).unwrap();
    assert_eq!(noisy.frames.len(), 6);
    assert!(noisy.gt_mesh.is_none());
    assert!(noisy.frames.iter().all(|f| f.image.is_file() && f.depth_gt.is_none()));
    let ang: Vec<f64> =
        noisy.frames.iter().zip(&poses).map(|(f, p)| f.pose.unwrap().rotation_angle_to(p).to_degrees()).collect();
    assert!(ang.iter().all(|&a| a > 0.0 && a < 4.0), "{ang:?}");
}

#[test]
fn pose_noise_has_the_requested_size() {
    let scene =
        SynthScene::with_config(SceneKind::Room, 0, SynthConfig { photo_textures: false, ..Default::default() });
    let poses = scene.trajectory(Trajectory::Orbit, 400, 0);
    let noisy = perturb_poses(&poses, 2.0, 0.05, 1);
    let n = poses.len() as f64;
    let rms_deg =
        (poses.iter().zip(&noisy).map(|(a, b)| a.rotation_angle_to(b).to_degrees().powi(2)).sum::<f64>() / n).sqrt();
    assert!((rms_deg - 2.0).abs() < 0.15, "rms rotation noise {rms_deg}");
    let c = poses.iter().fold(nalgebra::Vector3::zeros(), |a, p| a + p.t) / n;
    let spread = (poses.iter().map(|p| (p.t - c).norm_squared()).sum::<f64>() / n).sqrt();
    let rms_t = (poses.iter().zip(&noisy).map(|(a, b)| (a.t - b.t).norm_squared()).sum::<f64>() / n).sqrt();
    assert!((rms_t / spread - 0.05).abs() < 0.005, "rms translation noise {} of the spread", rms_t / spread);
    assert_eq!(noisy, perturb_poses(&poses, 2.0, 0.05, 1));
}

#[test]
fn bad_settings_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let e = write_dataset(&DatasetConfig { views: 1, ..Default::default() }, dir.path(), &|_| {}).unwrap_err();
    assert!(e.to_string().contains("at least 2 views"), "{e}");
    let e = write_dataset(&DatasetConfig { width: 4, ..Default::default() }, dir.path(), &|_| {}).unwrap_err();
    assert!(e.to_string().contains("too small"), "{e}");
}
