//! `nevstereo synth` and `nevstereo eval ...` through the built binary: the synthetic data set is a normal
//! data set, and every eval kind gives the known answer on known inputs and a clear error on bad input.

use nevstereo_geom::Image;
use nevstereo_io::image_io;
use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, Output};

fn nevstereo(args: &[&OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_nevstereo")).args(args).env("RUST_LOG", "warn").output().unwrap()
}

fn ok_json(args: &[&OsStr]) -> serde_json::Value {
    let out = nevstereo(args);
    assert!(out.status.success(), "{:?} failed: {}", args, String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(line).unwrap_or_else(|e| panic!("last line is not JSON ({e}): {stdout}"))
}

fn fails_with(args: &[&OsStr], needles: &[&str]) {
    let out = nevstereo(args);
    assert!(!out.status.success(), "{args:?} should fail");
    let err = String::from_utf8_lossy(&out.stderr);
    for n in needles {
        assert!(err.contains(n), "error of {args:?} does not mention '{n}': {err}");
    }
}

fn os(s: &str) -> &OsStr {
    s.as_ref()
}

fn synth(dir: &Path) {
    let v = ok_json(&[
        os("synth"),
        os("--scene"),
        os("tabletop"),
        os("--views"),
        os("6"),
        os("--width"),
        os("48"),
        os("--height"),
        os("36"),
        os("--trajectory"),
        os("video"),
        os("--holdout"),
        os("3"),
        os("--points"),
        os("200"),
        os("--pose-noise-deg"),
        os("1.0"),
        os("--pose-noise-rel"),
        os("0.02"),
        os("--supersampling"),
        os("1"),
        os("--no-photo-textures"),
        os("--out"),
        dir.as_os_str(),
        os("--json"),
    ]);
    assert_eq!(v["views"], 6);
    assert_eq!(v["val"], 2);
    assert_eq!(v["noisy"], true);
}

#[test]
fn synth_data_set_and_every_eval_kind() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    synth(&data);
    for d in ["images", "depth", "sparse/0", "noisy/images", "noisy/sparse/0"] {
        assert!(data.join(d).is_dir(), "{d} missing");
    }
    for f in
        ["transforms.json", "gt_mesh.ply", "split.json", "noisy/transforms.json", "depth/0000.png", "depth/0000.exr"]
    {
        assert!(data.join(f).is_file(), "{f} missing");
    }
    // nevstereo info reads it
    let info = ok_json(&[os("info"), data.as_os_str(), os("--json")]);
    assert_eq!(info["format"], "synth");
    assert_eq!(info["frames"], 6);
    assert_eq!(
        (info["has_poses"].as_bool(), info["has_depth"].as_bool(), info["has_mesh"].as_bool()),
        (Some(true), Some(true), Some(true))
    );
    assert!(info["points"].as_u64().unwrap() > 50);

    // depth: GT against itself, and a prediction 10% too far
    let v = ok_json(&[os("eval"), os("depth"), os("--pred"), os("gt"), os("--gt"), data.as_os_str(), os("--json")]);
    assert_eq!(v["absrel"], 0.0);
    assert_eq!(v["delta_1_05"], 1.0);
    let pred = tmp.path().join("pred_depth");
    for i in 0..6 {
        let d = image_io::read_depth(&data.join(format!("depth/{i:04}.exr")), None).unwrap();
        let far = Image { data: d.data.iter().map(|v| v * 1.1).collect(), ..d };
        image_io::write_depth_exr(&pred.join(format!("{i:04}.exr")), &far).unwrap();
    }
    let figs = tmp.path().join("figs");
    let v = ok_json(&[
        os("eval"),
        os("depth"),
        os("--pred"),
        pred.as_os_str(),
        os("--gt"),
        data.as_os_str(),
        os("--figures"),
        figs.as_os_str(),
        os("--json"),
    ]);
    assert!((v["absrel"].as_f64().unwrap() - 0.1).abs() < 1e-5, "{v}");
    assert!(v["median_scaled"]["absrel"].as_f64().unwrap() < 1e-5, "{v}");
    assert_eq!(v["frames"].as_array().unwrap().len(), 6);
    assert!(figs.join("absrel_0003.png").is_file() && figs.join("absrel_hist.png").is_file());
    // the per-frame values feed eval dist
    let depth_json = tmp.path().join("depth.json");
    std::fs::write(&depth_json, v.to_string()).unwrap();
    let txt = tmp.path().join("ref.txt");
    std::fs::write(&txt, "# reference\n0.1 0.1\n0.1,0.1\n0.1 0.1\n").unwrap();
    let d =
        ok_json(&[os("eval"), os("dist"), os("--a"), depth_json.as_os_str(), os("--b"), txt.as_os_str(), os("--json")]);
    assert!(d["ks"].as_f64().unwrap() <= 1.0 && d["wasserstein"].as_f64().unwrap() < 1e-5, "{d}");
    assert_eq!(d["n_a"], 6);

    // pose: GT against itself, and the noisy copy (1 degree RMS rotation noise)
    let v =
        ok_json(&[os("eval"), os("pose"), os("--pred"), data.as_os_str(), os("--gt"), data.as_os_str(), os("--json")]);
    assert!(v["ate_sim3"].as_f64().unwrap() < 1e-9 && (v["auc_30"].as_f64().unwrap() - 1.0).abs() < 1e-12, "{v}");
    let noisy = data.join("noisy");
    let v =
        ok_json(&[os("eval"), os("pose"), os("--pred"), noisy.as_os_str(), os("--gt"), data.as_os_str(), os("--json")]);
    let rot = v["rot_err_mean"].as_f64().unwrap();
    assert!(v["ate_sim3"].as_f64().unwrap() > 1e-5 && rot > 0.2 && rot < 3.0, "{v}");

    // mesh: the GT mesh against the data set's own
    let mesh = data.join("gt_mesh.ply");
    let v = ok_json(&[
        os("eval"),
        os("mesh"),
        os("--pred"),
        mesh.as_os_str(),
        os("--gt"),
        data.as_os_str(),
        os("--samples"),
        os("20000"),
        os("--thresholds"),
        os("0.05,0.1"),
        os("--json"),
    ]);
    // measured to the other mesh's triangles: a mesh against itself is perfect, at any threshold
    assert!(v["chamfer"].as_f64().unwrap() < 1e-9 && v["distance_to"] == "surface", "{v}");
    assert!(v["f1"]["0.05"] == 1.0 && v["f1"]["0.1"] == 1.0, "{v}");
    // over the GT surface the data set's cameras see (by GT depth, and by ray casting the GT mesh)
    for (mode, n) in [("depth", 6), ("raycast", 6)] {
        let v = ok_json(&[
            os("eval"),
            os("mesh"),
            os("--pred"),
            mesh.as_os_str(),
            os("--gt"),
            data.as_os_str(),
            os("--samples"),
            os("20000"),
            os("--visible-from"),
            data.as_os_str(),
            os("--visibility"),
            os(mode),
            os("--json"),
        ]);
        let vf = v["gt_visible_fraction"].as_f64().unwrap();
        assert!(vf > 0.05 && vf < 1.0 && v["visibility"] == mode && v["cameras"] == n, "{v}");
        assert!(v["f1"]["0.0025"] == 1.0 && v["gt_samples"].as_u64().unwrap() < 20000, "{v}");
    }

    // nvs: darkened copies of the validation views
    let renders = tmp.path().join("renders");
    for name in ["0000", "0003"] {
        let img = image_io::read_rgb(&data.join(format!("images/{name}.png"))).unwrap();
        let dark = Image { data: img.data.iter().map(|v| v * 0.9).collect(), ..img };
        image_io::write_rgb_png(&renders.join(format!("{name}.png")), &dark).unwrap();
    }
    let v = ok_json(&[
        os("eval"),
        os("nvs"),
        os("--pred"),
        renders.as_os_str(),
        os("--gt"),
        data.as_os_str(),
        os("--json"),
    ]);
    assert_eq!(v["n_views"], 2);
    let (psnr, ssim) = (v["psnr"].as_f64().unwrap(), v["ssim"].as_f64().unwrap());
    assert!(psnr > 15.0 && psnr < 40.0 && ssim > 0.8 && ssim < 1.0, "{v}");

    // bad input: missing frames, empty mesh, mismatched sizes
    std::fs::remove_file(pred.join("0002.exr")).unwrap();
    fails_with(
        &[os("eval"), os("depth"), os("--pred"), pred.as_os_str(), os("--gt"), data.as_os_str()],
        &["0002", "1 of 6"],
    );
    let empty = tmp.path().join("empty.ply");
    nevstereo_io::ply::write_mesh(&empty, &nevstereo_io::Mesh::default(), false).unwrap();
    fails_with(
        &[os("eval"), os("mesh"), os("--pred"), empty.as_os_str(), os("--gt"), mesh.as_os_str()],
        &["empty.ply", "no surface"],
    );
    // a prediction at half the GT's resolution: evaluated on its grid against the median-reduced GT, and said
    let gt2 = image_io::read_depth(&data.join("depth/0002.exr"), None).unwrap();
    let half = nevstereo_eval::depth::reduce_depth_median(&gt2, 24, 18);
    let half = Image { data: half.data.iter().map(|v| v * 1.1).collect(), ..half };
    image_io::write_depth_exr(&pred.join("0002.exr"), &half).unwrap();
    let args = [os("eval"), os("depth"), os("--pred"), pred.as_os_str(), os("--gt"), data.as_os_str(), os("--json")];
    let out = nevstereo(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("1 of 6 frames") && err.contains("median") && err.contains("24x18"), "{err}");
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().last().unwrap()).unwrap();
    assert_eq!((v["grid"]["at"].as_str(), v["grid"]["resampled_frames"].as_u64()), (Some("pred"), Some(1)), "{v}");
    assert!((v["absrel"].as_f64().unwrap() - 0.1).abs() < 1e-5, "{v}");
    // or on the GT's grid
    let mut args_gt = args.to_vec();
    args_gt.extend([os("--at"), os("gt")]);
    let v = ok_json(&args_gt);
    assert_eq!(v["grid"]["at"], "gt", "{v}");
    assert!((v["absrel"].as_f64().unwrap() - 0.1).abs() < 0.02, "{v}");
    // another aspect ratio is a crop, not a resolution: that frame fails (scored invalid, named in a warning),
    // the others are scored
    let small = Image::<f32>::filled(24, 12, 1, 2.0);
    image_io::write_depth_exr(&pred.join("0002.exr"), &small).unwrap();
    let args = [os("eval"), os("depth"), os("--pred"), pred.as_os_str(), os("--gt"), data.as_os_str(), os("--json")];
    let out = nevstereo(&args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    for n in ["1 of 6 frames failed", "0002", "24x12", "aspect"] {
        assert!(err.contains(n), "the warning does not mention '{n}': {err}");
    }
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().last().unwrap()).unwrap();
    assert_eq!((v["n_frames"].as_u64(), v["failed_frames"][0]["name"].as_str()), (Some(5), Some("0002")), "{v}");
}

#[test]
fn eval_stereo_on_pfm_and_middlebury_png() {
    let tmp = tempfile::tempdir().unwrap();
    // GT 20 px with an unknown column; prediction off by 3 px on a quarter, invalid on another quarter
    let (w, h) = (16u32, 8u32);
    let gt =
        Image::from_vec(w, h, 1, (0..w * h).map(|i| if i % w == 0 { f32::INFINITY } else { 20.0 }).collect()).unwrap();
    let pred = Image::from_vec(
        w,
        h,
        1,
        (0..w * h)
            .map(|i| match (i / w) % 4 {
                0 => 23.0,
                1 => f32::INFINITY,
                _ => 20.2,
            })
            .collect(),
    )
    .unwrap();
    let (gp, pp) = (tmp.path().join("gt.pfm"), tmp.path().join("pred.pfm"));
    image_io::write_pfm(&gp, &gt).unwrap();
    image_io::write_pfm(&pp, &pred).unwrap();
    let fig = tmp.path().join("err.png");
    let v = ok_json(&[
        os("eval"),
        os("stereo"),
        os("--disp"),
        pp.as_os_str(),
        os("--gt"),
        gp.as_os_str(),
        os("--figure"),
        fig.as_os_str(),
        os("--json"),
    ]);
    assert_eq!(v["valid_gt_pixels"], 15 * 8);
    assert!((v["bad_2"].as_f64().unwrap() - 50.0).abs() < 1e-9, "{v}");
    assert!((v["bad_4"].as_f64().unwrap() - 25.0).abs() < 1e-9, "{v}");
    assert!((v["invalid"].as_f64().unwrap() - 25.0).abs() < 1e-9, "{v}");
    assert!((v["bad_0_5"].as_f64().unwrap() - 50.0).abs() < 1e-9, "{v}");
    assert!((v["epe"].as_f64().unwrap() - (3.0 * 2.0 + 0.2 * 4.0) / 6.0).abs() < 1e-5, "{v}");
    assert!(fig.is_file());
    // an 8-bit Middlebury GT PNG keeps its raw values (0 = unknown): the GT against itself is perfect
    let aloe = nevstereo_io::shared::shared_data("stereo/aloe/aloeGT.png");
    let v = ok_json(&[
        os("eval"),
        os("stereo"),
        os("--disp"),
        aloe.as_os_str(),
        os("--gt"),
        aloe.as_os_str(),
        os("--json"),
    ]);
    assert_eq!(v["bad_0_5"], 0.0);
    let raw = image_io::read_disparity(&aloe, Some(1.0)).unwrap();
    let max = raw.data.iter().copied().fold(0.0f32, f32::max);
    assert!(max > 50.0 && max < 256.0, "8-bit disparity read as {max}");
    // mismatched sizes
    let other = tmp.path().join("small.pfm");
    image_io::write_pfm(&other, &Image::<f32>::filled(8, 8, 1, 1.0)).unwrap();
    fails_with(
        &[os("eval"), os("stereo"), os("--disp"), other.as_os_str(), os("--gt"), gp.as_os_str()],
        &["8x8", "16x8"],
    );
}
