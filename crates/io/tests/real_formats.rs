//! Readers on the real files in ../shared/data: frame counts and geometric checks that fail on a wrong convention.

use nevstereo_geom::{CameraModel, Vector2};
use nevstereo_io::shared::shared_data;
use nevstereo_io::{formats, load_depth_gt, load_rgb, ply, read_scene};

fn median(mut v: Vec<f64>) -> f64 {
    assert!(!v.is_empty());
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Vesta fills more than the whole image (f = 10715 px at 4050 km, radius 262 km -> ~690 px), so only about half
/// of the mesh vertices can project inside; the check is that > 90% of those that do land on lit pixels (the
/// data README's 96%), with at least 40% inside.
#[test]
fn astrovision_mesh_projects_onto_lit_pixels() {
    let dir = shared_data("formats/astrovision");
    let s = read_scene(&dir).unwrap();
    let mesh = ply::read_mesh(&dir.join("vesta_5002.ply")).unwrap();
    assert!(mesh.vertices.len() > 1000);
    for i in 0..s.frames.len() {
        let f = &s.frames[i];
        let cam = s.camera(f);
        let img = load_rgb(&s, i).unwrap();
        let w2c = f.pose.unwrap().inverse();
        let (mut inside, mut lit) = (0usize, 0usize);
        for v in &mesh.vertices {
            let xc = w2c.transform_point(&v.cast::<f64>());
            let Some(p) = cam.project(&xc) else { continue };
            if p.x >= 0.0 && p.y >= 0.0 && p.x < cam.width as f64 && p.y < cam.height as f64 {
                inside += 1;
                let px = img.pixel(p.x as u32, p.y as u32);
                if (px[0] + px[1] + px[2]) / 3.0 > 20.0 / 255.0 {
                    lit += 1;
                }
            }
        }
        let fin = inside as f64 / mesh.vertices.len() as f64;
        let flit = lit as f64 / inside.max(1) as f64;
        eprintln!(
            "astrovision {}: {:.1}% of the vertices inside, {:.1}% of those on lit pixels",
            f.name,
            100.0 * fin,
            100.0 * flit
        );
        assert!(fin > 0.4, "{}: only {:.1}% of the mesh vertices project inside", f.name, 100.0 * fin);
        assert!(flit > 0.9, "{}: only {:.1}% of the projected vertices land on lit pixels", f.name, 100.0 * flit);
    }
}

#[test]
fn open3d_rgbd_redwood_log_reprojects_depth() {
    let s = read_scene(&shared_data("rgbd/open3d_rgbd")).unwrap();
    assert_eq!(s.format, "redwood");
    assert_eq!(s.frames.len(), 5);
    assert!(s.has_depth());
    let c = &s.cameras[0];
    assert_eq!(c.params, vec![525.0, 525.0, 320.0, 240.0], "PrimeSense intrinsics, pixel centres at +0.5");
    let pin = s.pinhole(0);
    let d0 = load_depth_gt(&s, 0).unwrap().unwrap();
    let d4 = load_depth_gt(&s, 4).unwrap().unwrap();
    let (p0, p4) = (s.frames[0].pose.unwrap(), s.frames[4].pose.unwrap());
    let median_rel = |to4: nevstereo_geom::Pose| -> (f64, usize) {
        let mut rel = Vec::new();
        for y in (0..d0.height).step_by(4) {
            for x in (0..d0.width).step_by(4) {
                let z = d0.get(x, y, 0);
                if !nevstereo_geom::DepthMap::valid_depth(z) {
                    continue;
                }
                let x4 = to4.transform_point(&pin.unproject_pixel(x, y, z as f64));
                let Some(q) = pin.project(&x4) else { continue };
                if !pin.in_image(&q) {
                    continue;
                }
                let d = d4.get(q.x as u32, q.y as u32, 0) as f64;
                if d > 0.0 {
                    rel.push((d - x4.z).abs() / x4.z);
                }
            }
        }
        let n = rel.len();
        (median(rel), n)
    };
    let (m, n) = median_rel(p4.inverse().compose(&p0));
    eprintln!("open3d_rgbd: median relative depth difference frame 0 -> 4: {m:.5} over {n} pixels");
    assert!(n > 5000, "{n} correspondences");
    // the .log read as world-to-camera (the wrong convention) is far off
    let (wrong, _) = median_rel(p4.compose(&p0.inverse()));
    eprintln!("open3d_rgbd: the same with the poses inverted: {wrong:.5}");
    assert!(wrong > 3.0 * m.max(0.003), "the check cannot tell the conventions apart: {wrong} vs {m}");
    assert!(m < 0.01, "median relative depth difference frame 0 -> 4: {m}");
}

#[test]
fn kermit_bundler_reprojects_its_points() {
    let s = read_scene(&shared_data("multiview/kermit")).unwrap();
    assert_eq!(s.format, "bundler");
    assert_eq!(s.frames.len(), 11);
    assert!(s.cameras.iter().all(|c| c.model == CameraModel::Radial));
    let pts = s.points.as_ref().unwrap();
    assert_eq!(pts.points.len(), 634);
    let mut errs = Vec::new();
    for p in &pts.points {
        for &(fi, xy) in &p.track {
            let f = &s.frames[fi];
            let Some(pose) = f.pose else { continue };
            let px =
                s.camera(f).project(&pose.inverse().transform_point(&p.xyz)).expect("point in front of the camera");
            errs.push((px - Vector2::new(xy[0], xy[1])).norm());
        }
    }
    let m = median(errs);
    eprintln!("kermit: median reprojection error {m:.4} px");
    assert!(m < 1.0, "median reprojection error {m} px");
}

#[test]
fn mobilebrick_reads_poses_and_intrinsics() {
    let dir = shared_data("formats/mobilebrick");
    let s = read_scene(&dir).unwrap();
    assert_eq!(s.format, "mobilebrick");
    assert_eq!(s.frames.len(), 5);
    let f = &s.frames[0];
    assert_eq!(f.name, "000000.jpg");
    let c = s.camera(f);
    assert_eq!((c.width, c.height), (1920, 1440));
    // intrinsic/000000.txt: fx = 1459.52795410, cx = 962.14691162 (+0.5 for pixel centres at +0.5)
    assert_eq!(c.params[0], 1459.52795410);
    assert_eq!(c.params[2], 962.14691162 + 0.5);
    // pose/000000.txt is camera-to-world: the translation column is the camera centre
    let p = f.pose.unwrap();
    assert!((p.t - nevstereo_geom::Vector3::new(-0.22408816, 0.32383028, 0.34980530)).norm() < 1e-12);
}

#[test]
fn tanks_and_temples_log_has_410_poses() {
    let dir = shared_data("formats/tanks_and_temples_barn");
    let poses = formats::read_log(&dir.join("Barn_COLMAP_SfM.log")).unwrap();
    assert_eq!(poses.len(), 410);
    for p in &poses {
        assert!((p.r.transpose() * p.r - nevstereo_geom::Matrix3::identity()).abs().max() < 1e-6);
    }
    // the three frames come with no intrinsics: a clear error, not a guess
    let msg = read_scene(&dir).unwrap_err().to_string();
    assert!(msg.contains("camera json") && msg.contains("1920x1080"), "{msg}");
}

#[test]
fn lund_door_and_lego_frame_counts_via_read_scene() {
    assert_eq!(read_scene(&shared_data("multiview/lund_door/colmap_ground_truth")).unwrap().frames.len(), 12);
    assert_eq!(read_scene(&shared_data("formats/blender_lego_tiny/transforms_train.json")).unwrap().frames.len(), 1);
    // a folder of images without poses
    let s = read_scene(&shared_data("multiview/lund_door/images")).unwrap();
    assert_eq!(s.format, "images");
    assert_eq!(s.frames.len(), 12);
    assert!(!s.has_poses());
}
