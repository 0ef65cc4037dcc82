//! `nevstereo info` and `nevstereo convert` through the built binary.

use std::path::Path;
use std::process::Command;

fn nevstereo(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_nevstereo")).args(args).env("RUST_LOG", "warn").output().unwrap()
}

fn last_json(out: &std::process::Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(line).unwrap_or_else(|e| panic!("last line is not JSON ({e}): {stdout}"))
}

fn os(s: &str) -> &std::ffi::OsStr {
    s.as_ref()
}

#[test]
fn info_json_on_a_colmap_model() {
    let data = nevstereo_io::shared::shared_data("multiview/lund_door");
    let out = nevstereo(&[os("info"), data.as_os_str(), os("--json")]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = last_json(&out);
    assert_eq!(v["format"], "colmap-text");
    assert_eq!(v["frames"], 12);
    assert_eq!(v["cameras"], 1);
    assert_eq!((v["width"].as_u64(), v["height"].as_u64()), (Some(1296), Some(1936)));
    assert_eq!(v["has_poses"], true);
    assert_eq!(v["has_depth"], false);
    assert_eq!(v["has_mesh"], false);
    assert_eq!(v["missing"].as_array().unwrap().len(), 0);
}

#[test]
fn convert_to_every_format_and_read_back() {
    let data = nevstereo_io::shared::shared_data("formats/astrovision");
    let tmp = tempfile::tempdir().unwrap();
    for (to, fmt) in [("colmap-text", "colmap-text"), ("colmap-bin", "colmap-bin"), ("transforms", "transforms")] {
        let out_dir = tmp.path().join(to);
        let out = nevstereo(&[os("convert"), data.as_os_str(), os("--to"), os(to), out_dir.as_os_str()]);
        assert!(out.status.success(), "{to}: {}", String::from_utf8_lossy(&out.stderr));
        let out = nevstereo(&[os("info"), out_dir.as_os_str(), os("--json")]);
        assert!(out.status.success(), "{to}: {}", String::from_utf8_lossy(&out.stderr));
        let v = last_json(&out);
        assert_eq!(v["format"], fmt);
        assert_eq!(v["frames"], 4);
        assert_eq!(v["missing"].as_array().unwrap().len(), 0, "{to}: images found: {v}");
    }
}

#[test]
fn corrupt_input_fails_with_the_file_name() {
    let tmp = tempfile::tempdir().unwrap();
    let src = nevstereo_io::shared::shared_data("formats/astrovision");
    for f in ["cameras.bin", "images.bin", "points3D.bin"] {
        std::fs::copy(src.join(f), tmp.path().join(f)).unwrap();
    }
    let bytes = std::fs::read(src.join("images.bin")).unwrap();
    std::fs::write(tmp.path().join("images.bin"), &bytes[..bytes.len() / 2]).unwrap();
    for args in [
        vec![os("info"), tmp.path().as_os_str()],
        vec![
            os("convert"),
            tmp.path().as_os_str(),
            os("--to"),
            os("transforms"),
            Path::new("/nonexistent/out").as_os_str(),
        ],
    ] {
        let out = nevstereo(&args);
        assert!(!out.status.success());
        assert_eq!(out.status.code(), Some(1));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("images.bin") && err.contains("unexpected end of file"), "{err}");
    }
    // a data set that does not exist
    let out = nevstereo(&[os("info"), os("/nonexistent/data")]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/data"));
    // no poses: convert refuses with a clear message
    let imgs = nevstereo_io::shared::shared_data("multiview/lund_door/images");
    let out =
        nevstereo(&[os("convert"), imgs.as_os_str(), os("--to"), os("colmap-text"), tmp.path().join("o").as_os_str()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no poses"));
}

#[test]
fn convert_perturbs_poses_by_the_requested_amount() {
    let data = nevstereo_io::shared::shared_data("multiview/lund_door");
    let tmp = tempfile::tempdir().unwrap();
    let eval = |dir: &Path| {
        let out = nevstereo(&[
            os("eval"),
            os("pose"),
            os("--pred"),
            dir.as_os_str(),
            os("--gt"),
            data.as_os_str(),
            os("--json"),
        ]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        last_json(&out)
    };
    // no perturbation: the model itself
    let same = tmp.path().join("same");
    let out = nevstereo(&[os("convert"), data.as_os_str(), os("--to"), os("colmap-text"), same.as_os_str()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = eval(&same);
    assert!(v["ate_sim3"].as_f64().unwrap() < 1e-6 && v["rot_err_median"].as_f64().unwrap() < 1e-3, "{v}");
    // 2 degrees / 2%: every view turned, the centres moved
    let noisy = tmp.path().join("noisy");
    let out = nevstereo(&[
        os("convert"),
        data.as_os_str(),
        os("--to"),
        os("colmap-text"),
        noisy.as_os_str(),
        os("--perturb-deg"),
        os("2"),
        os("--perturb-rel"),
        os("0.02"),
        os("--seed"),
        os("1"),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v = eval(&noisy);
    let rot = v["rot_err"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect::<Vec<_>>();
    assert!(rot.iter().all(|&r| r > 0.05), "every view is turned: {rot:?}");
    let med = v["rot_err_median"].as_f64().unwrap();
    assert!((0.8..6.0).contains(&med), "median rotation error {med} deg for a 2-degree RMS perturbation");
    assert!(v["ate_sim3"].as_f64().unwrap() > 1e-3, "{v}");
    // a negative amount is refused by name
    let out = nevstereo(&[
        os("convert"),
        data.as_os_str(),
        os("--to"),
        os("transforms"),
        tmp.path().join("bad").as_os_str(),
        os("--perturb-deg=-1"),
    ]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--perturb-deg -1"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
