//! Wrong inputs named, before work starts: sizes over the memory budget refused in the first seconds with the
//! estimate and the key to change (run, train, synth), cameras with a bad focal length, a one-view model and
//! cameras all at one position refused before training, a TUM sequence with a missing depth file read with
//! the frame skipped, and `eval depth` scoring an unreadable or empty frame as invalid instead of stopping
//! (issue 18, items 4, 5, 6 and 10).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

mod common;
use common::{bin, ok};

/// Runs a command that must fail with exit code 1 (an error, not a signal) within `limit`; returns stderr.
fn refused(c: &mut Command, limit: Duration) -> String {
    let t0 = Instant::now();
    let o: Output = c.output().expect("run nevstereo");
    let took = t0.elapsed();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "expected exit code 1 (no abort), got {:?}: {err}", o.status);
    assert!(took < limit, "the refusal took {took:?} (limit {limit:?}): {err}");
    err
}

/// A tiny synthetic data set (6 views, 64x48) with perturbed poses; returns the data set's folder.
fn synth(dir: &Path) -> PathBuf {
    let data = dir.join("data");
    ok(bin()
        .args(["--quiet", "synth", "--scene", "tabletop", "--views", "6", "--width", "64", "--height", "48"])
        .args(["--seed", "3", "--holdout", "3", "--out"])
        .arg(&data));
    data
}

/// Nothing of a stage was written: no stage folder, no `.partial`, no `.tmp`.
fn nothing_written(out: &Path) {
    let Ok(rd) = std::fs::read_dir(out) else { return };
    for e in rd.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        assert!(n == ".nevstereo.lock", "{} holds {n} after a refused run", out.display());
    }
}

/// A plain COLMAP text model of the synthetic scene (`sparse/0` and `images/`, nothing else), its cameras and
/// images files passed through `cams` and `images` first.
fn colmap_copy(data: &Path, dst: &Path, cams: &dyn Fn(&str) -> String, images: &dyn Fn(&str) -> String) -> PathBuf {
    let sp = dst.join("sparse/0");
    std::fs::create_dir_all(&sp).unwrap();
    std::fs::create_dir_all(dst.join("images")).unwrap();
    for e in std::fs::read_dir(data.join("images")).unwrap().flatten() {
        std::fs::copy(e.path(), dst.join("images").join(e.file_name())).unwrap();
    }
    let src = data.join("sparse/0");
    std::fs::write(sp.join("cameras.txt"), cams(&std::fs::read_to_string(src.join("cameras.txt")).unwrap())).unwrap();
    std::fs::write(sp.join("images.txt"), images(&std::fs::read_to_string(src.join("images.txt")).unwrap())).unwrap();
    dst.to_path_buf()
}

/// The image lines of images.txt (the even data lines), edited by `f(index, fields)`; the 2D points cleared.
fn edit_images(text: &str, f: &dyn Fn(usize, &mut Vec<String>) -> bool) -> String {
    let mut out = String::new();
    let data: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    for (k, pair) in data.chunks(2).enumerate() {
        let mut fields: Vec<String> = pair[0].split_whitespace().map(String::from).collect();
        if f(k, &mut fields) {
            out.push_str(&fields.join(" "));
            out.push_str("\n\n");
        }
    }
    out
}

fn run_cmd(data: &Path, out: &Path) -> Command {
    let mut c = bin();
    c.args(["run", "--preset", "test", "--out"]).arg(out).arg(data);
    c
}

#[test]
fn sizes_over_the_memory_budget_are_refused_in_the_first_seconds() {
    let tmp = tempfile::tempdir().unwrap();
    let data = synth(tmp.path());
    for (set, key) in [
        ("field.density_hidden=1000000", "field.density_hidden"),
        ("field.nerf_grid.levels=100000", "field.nerf_grid.levels"),
        ("field.batch_rays=67108864", "field.batch_rays"),
        ("field.nerf_samples=1000000", "field.nerf_samples"),
    ] {
        let out = tmp.path().join(format!("out_{}", key.replace('.', "_")));
        let err = refused(run_cmd(&data, &out).args(["--set", set]), Duration::from_secs(5));
        assert!(err.contains("the run needs about") && err.contains("GiB of memory but the budget is"), "{set}: {err}");
        assert!(err.contains("MemAvailable") && err.contains("--memory-gib"), "{set}: {err}");
        assert!(err.contains(key), "{set}: the message must name {key}: {err}");
        assert!(!err.contains("memory allocation of"), "{set}: {err}");
        nothing_written(&out);
    }
    // an explicit budget: the test preset fits 4 GiB and not 1 MiB
    let out = tmp.path().join("budget");
    let err =
        refused(run_cmd(&data, &out).args(["--memory-gib", "0.001", "--until", "ingest"]), Duration::from_secs(5));
    assert!(err.contains("(--memory-gib 0.001)"), "{err}");
    nothing_written(&out);
    ok(run_cmd(&data, &out).args(["--memory-gib", "4", "--until", "ingest"]));
    let err = refused(run_cmd(&data, &out).args(["--memory-gib", "0"]), Duration::from_secs(5));
    assert!(err.contains("--memory-gib must be a positive number"), "{err}");

    // train and demo refuse the same way
    let out = tmp.path().join("train");
    let err = refused(
        bin()
            .args(["train", "--preset", "test", "--set", "field.density_hidden=1000000", "--out"])
            .arg(&out)
            .arg(&data),
        Duration::from_secs(5),
    );
    assert!(err.contains("training needs about") && err.contains("field.density_hidden"), "{err}");
    assert!(!out.exists(), "train wrote {} before refusing", out.display());
    let out = tmp.path().join("demo");
    let err = refused(
        bin().args(["demo", "--preset", "test", "--set", "field.nerf_grid.levels=100000", "--out"]).arg(&out),
        Duration::from_secs(5),
    );
    assert!(err.contains("field.nerf_grid.levels"), "{err}");
    assert!(!out.join("data").exists(), "the demo generated its scene before refusing");
}

#[test]
fn synth_refuses_an_image_size_over_the_memory_at_once() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("big");
    let err = refused(
        bin().args(["synth", "--views", "4", "--width", "100000", "--height", "100000", "--out"]).arg(&out),
        Duration::from_secs(5),
    );
    assert!(err.contains("--width 100000 --height 100000") && err.contains("choose a smaller image size"), "{err}");
    assert!(!out.join("images").exists(), "{err}");
}

#[test]
fn bad_cameras_are_named_at_read_time_and_before_training() {
    let tmp = tempfile::tempdir().unwrap();
    let data = synth(tmp.path());
    let same = |s: &str| s.to_string();
    // fx = 0 and fx < 0: info and run fail at once, naming the camera id and cameras.txt
    for fx in ["0", "-55.4"] {
        let bad_fx = |s: &str| {
            s.lines()
                .map(|l| {
                    if l.starts_with('#') {
                        return l.to_string();
                    }
                    let mut f: Vec<&str> = l.split_whitespace().collect();
                    f[4] = fx;
                    f.join(" ")
                })
                .collect::<Vec<_>>()
                .join("\n")
        };
        let model = colmap_copy(&data, &tmp.path().join(format!("fx{fx}")), &bad_fx, &|s| edit_images(s, &|_, _| true));
        let err = refused(bin().args(["info"]).arg(&model), Duration::from_secs(5));
        assert!(err.contains("cameras.txt") && err.contains("camera 1 (PINHOLE): focal length fx = "), "{err}");
        assert!(err.contains("must be positive"), "{err}");
        let out = tmp.path().join(format!("out_fx{fx}"));
        let err = refused(&mut run_cmd(&model, &out), Duration::from_secs(5));
        assert!(err.contains("focal length") && !err.contains("diverged"), "{err}");
        nothing_written(&out);
    }
    // one view
    let one = colmap_copy(&data, &tmp.path().join("one"), &same, &|s| edit_images(s, &|k, _| k == 0));
    let out = tmp.path().join("out_one");
    let err = refused(&mut run_cmd(&one, &out), Duration::from_secs(5));
    assert!(err.contains("has 1 view(s); the pipeline needs at least 2"), "{err}");
    nothing_written(&out);
    // every camera at one position (identity rotation, zero translation)
    let stacked = colmap_copy(&data, &tmp.path().join("stacked"), &same, &|s| {
        edit_images(s, &|_, f| {
            for (i, v) in ["1", "0", "0", "0", "0", "0", "0"].iter().enumerate() {
                f[1 + i] = v.to_string();
            }
            true
        })
    });
    let out = tmp.path().join("out_stacked");
    let err = refused(&mut run_cmd(&stacked, &out), Duration::from_secs(5));
    assert!(err.contains("all 6 cameras are at one position") && err.contains("no baseline"), "{err}");
    nothing_written(&out);
    // the untouched copy passes the validation and ingests
    let fine = colmap_copy(&data, &tmp.path().join("fine"), &same, &|s| edit_images(s, &|_, _| true));
    ok(run_cmd(&fine, &tmp.path().join("out_fine")).args(["--until", "ingest"]));
}

/// A TUM RGB-D sequence of `n` frames (64x48, 16-bit depth), the camera at a small orbit.
fn tum(dir: &Path, n: usize) {
    std::fs::create_dir_all(dir.join("rgb")).unwrap();
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    let (mut rgb, mut depth, mut gt) = (String::new(), String::new(), String::new());
    for k in 0..n {
        let t = 1.0 + k as f64 * 0.1;
        image::RgbImage::from_fn(64, 48, |x, y| image::Rgb([(x * 3 + k as u32) as u8, (y * 5) as u8, 90]))
            .save(dir.join(format!("rgb/{k}.png")))
            .unwrap();
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(64, 48, image::Luma([5000 + 100 * k as u16]))
            .save(dir.join(format!("depth/{k}.png")))
            .unwrap();
        rgb.push_str(&format!("{t:.6} rgb/{k}.png\n"));
        depth.push_str(&format!("{:.6} depth/{k}.png\n", t + 0.001));
        gt.push_str(&format!("{t:.6} {} 0 0 0 0 0 1\n", 0.1 * k as f64));
    }
    std::fs::write(dir.join("rgb.txt"), rgb).unwrap();
    std::fs::write(dir.join("depth.txt"), depth).unwrap();
    std::fs::write(dir.join("groundtruth.txt"), gt).unwrap();
}

#[test]
fn a_tum_frame_without_its_depth_file_is_skipped_with_a_warning() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = tmp.path().join("rgbd_dataset_freiburg1_test");
    tum(&seq, 4);
    std::fs::remove_file(seq.join("depth/2.png")).unwrap();
    let (out, err) = ok(bin().args(["info"]).arg(&seq));
    assert!(
        err.contains("1 colour frame(s) skipped, their depth file is missing") && err.contains("depth/2.png"),
        "{err}"
    );
    assert!(out.contains("frames     3 (3 with a pose, 3 with GT depth)") && out.contains("missing    none"), "{out}");
    let run = tmp.path().join("out");
    let (_, err) = ok(run_cmd(&seq, &run).args(["--until", "ingest"]));
    assert!(err.contains("their depth file is missing"), "{err}");
    let n = std::fs::read_dir(run.join("00_ingest/images")).unwrap().count();
    assert_eq!(n, 3, "the ingested frames");
}

#[test]
fn eval_depth_scores_an_unreadable_or_empty_frame_as_invalid() {
    let tmp = tempfile::tempdir().unwrap();
    let data = synth(tmp.path());
    let pred = tmp.path().join("pred");
    std::fs::create_dir_all(&pred).unwrap();
    for k in 0..6 {
        std::fs::copy(data.join(format!("depth/{k:04}.exr")), pred.join(format!("{k:04}.exr"))).unwrap();
    }
    // frame 1: all zero; frame 3: a colour photo among the depth maps
    let zero = nevstereo_geom::Image::<f32>::filled(64, 48, 1, 0.0);
    nevstereo_io::image_io::write_depth_exr(&pred.join("0001.exr"), &zero).unwrap();
    std::fs::remove_file(pred.join("0003.exr")).unwrap();
    std::fs::copy(data.join("images/0003.png"), pred.join("0003.png")).unwrap();
    let o = bin().args(["eval", "depth", "--json", "--pred"]).arg(&pred).arg("--gt").arg(&data).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("warning: eval depth: 2 of 6 frames failed and are scored as invalid (0% valid)"), "{err}");
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&o.stdout).lines().last().unwrap()).unwrap();
    assert_eq!(v["n_frames"], 4, "{v}");
    let failed = v["failed_frames"].as_array().unwrap();
    assert_eq!(failed.len(), 2, "{v}");
    assert_eq!(failed[0]["name"], "0001");
    assert!(failed[0]["reason"].as_str().unwrap().contains("no valid pixel"), "{v}");
    assert_eq!(failed[1]["name"], "0003");
    let r = failed[1]["reason"].as_str().unwrap();
    assert!(
        r.contains("0003.png") && r.contains("is an 8-bit RGB image; depth PNGs must be 16-bit single-channel"),
        "{r}"
    );
    // the GT against itself is 100% valid on the 4 scored frames, so 4 of 6 overall
    assert!((v["valid_fraction"].as_f64().unwrap() - 4.0 / 6.0).abs() < 1e-9, "{v}");
    // nothing scored: an error
    for k in [0, 2, 4, 5] {
        nevstereo_io::image_io::write_depth_exr(&pred.join(format!("{k:04}.exr")), &zero).unwrap();
    }
    let err =
        refused(bin().args(["eval", "depth", "--pred"]).arg(&pred).arg("--gt").arg(&data), Duration::from_secs(30));
    assert!(err.contains("no frame could be scored (6 of 6 failed)"), "{err}");
}
