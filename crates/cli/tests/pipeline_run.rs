//! End to end: `nevstereo run` with the `test` preset on a tiny synthetic scene with perturbed poses; a run
//! killed after the R1 stereo stage resumes, skips the finished stages and produces the same outputs as an
//! uninterrupted run; the metrics against the exact GT are checked.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_nevstereo"));
    c.arg("--quiet");
    c
}

fn ok(c: &mut Command) -> String {
    let o = c.output().expect("run nevstereo");
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "nevstereo failed: {err}");
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn last_json(s: &str) -> serde_json::Value {
    serde_json::from_str(s.lines().last().expect("output")).expect("JSON on the last line")
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter(|e| e.path().is_file())
        .map(|e| (e.file_name().to_string_lossy().into_owned(), std::fs::read(e.path()).unwrap()))
        .collect();
    v.sort();
    v
}

#[test]
fn run_resumes_after_a_kill_and_meets_the_metric_bounds() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    ok(bin()
        .args(["synth", "--scene", "tabletop", "--views", "24", "--width", "64", "--height", "48", "--seed", "3"])
        .args(["--pose-noise-deg", "1", "--pose-noise-rel", "0.01", "--holdout", "8", "--out"])
        .arg(&data));
    let input = data.join("noisy");

    // A: killed while Mv-CG runs (after the R1 stereo stage finished), then resumed
    let a = tmp.path().join("a");
    let mut child =
        bin().args(["run", "--preset", "test", "--out"]).arg(&a).arg(&input).stderr(Stdio::null()).spawn().unwrap();
    let t0 = Instant::now();
    while !a.join("04_r1_stereo/manifest.json").exists() {
        assert!(t0.elapsed() < Duration::from_secs(1200), "the R1 stereo stage did not finish");
        if let Ok(Some(s)) = child.try_wait() {
            panic!("run ended early: {s}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!a.join("report.json").exists());
    let resumed = last_json(&ok(bin()
        .args(["run", "--preset", "test", "--json", "--gt"])
        .arg(&data)
        .arg("--out")
        .arg(&a)
        .arg(&input)));
    let stages = resumed["stages"].as_array().unwrap();
    assert_eq!(stages.len(), 11);
    for s in &stages[..5] {
        assert_eq!(s["skipped"], true, "stage {} should have been reused", s["name"]);
    }
    for s in &stages[5..] {
        assert_eq!(s["skipped"], false, "stage {} should have run", s["name"]);
    }

    // B: uninterrupted; the same outputs
    let b = tmp.path().join("b");
    ok(bin().args(["run", "--preset", "test", "--out"]).arg(&b).arg(&input));
    assert_eq!(files(&a.join("depth")), files(&b.join("depth")), "final depth differs after resume");
    assert_eq!(std::fs::read(a.join("mesh.ply")).unwrap(), std::fs::read(b.join("mesh.ply")).unwrap());
    assert_eq!(files(&a.join("poses/sparse/0")), files(&b.join("poses/sparse/0")));

    // a rerun reuses every stage
    let again = last_json(&ok(bin().args(["run", "--preset", "test", "--json", "--out"]).arg(&b).arg(&input)));
    assert!(again["stages"].as_array().unwrap().iter().all(|s| s["skipped"] == true));
    // a setting that only the refined field uses re-runs the refined field and what follows, nothing before it
    let guided = last_json(&ok(bin()
        .args(["run", "--preset", "test", "--json", "--set", "field.guided_share=0.5", "--out"])
        .arg(&b)
        .arg(&input)));
    let st = guided["stages"].as_array().unwrap();
    let first = st.iter().position(|s| s["name"] == "refined_field").unwrap();
    assert!(st[..first].iter().all(|s| s["skipped"] == true), "{st:?}");
    assert!(st[first..].iter().all(|s| s["skipped"] == false), "{st:?}");

    // outputs and metrics
    for p in [
        "poses/sparse/0/images.txt",
        "poses/transforms.json",
        "mesh.ply",
        "points.ply",
        "field/field.json",
        "report.html",
    ] {
        assert!(a.join(p).exists(), "missing {p}");
    }
    let m = &resumed["metrics"];
    let f = |p: &str, k: &str| m[p][k].as_f64().unwrap_or_else(|| panic!("metric {p}.{k} missing: {m}"));
    // Mv-CG keeps the consistent part of the stereo depth: clearly better than the unfiltered R1 depth
    assert!(f("mvcg_depth", "absrel") < 0.5 * f("r1_stereo_depth", "absrel"), "{m}");
    assert!(f("final_depth", "valid_fraction") > 0.5, "{m}");
    assert!(f("input_poses", "ate_sim3").is_finite() && f("refined_poses", "ate_sim3").is_finite());
    assert!(f("mesh", "chamfer").is_finite());
    // the info command reads the pose output as a data set
    let info = last_json(&ok(bin().args(["info", "--json"]).arg(a.join("poses"))));
    assert_eq!(info["frames"], 24);
}

#[test]
fn run_on_an_empty_folder_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(tmp.path().join("empty")).unwrap();
    let o = bin()
        .args(["run", "--preset", "test", "--out"])
        .arg(tmp.path().join("o"))
        .arg(tmp.path().join("empty"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("empty") && (e.contains("no images") || e.contains("no ")), "{e}");
}

/// Bad input: a folder of photos where one file is not a decodable image: the error names the file.
#[test]
fn run_with_an_unreadable_image_names_it() {
    let tmp = tempfile::tempdir().unwrap();
    let photos = tmp.path().join("photos");
    std::fs::create_dir_all(&photos).unwrap();
    for k in 0..3 {
        let img = image::RgbImage::from_fn(40, 30, |x, y| image::Rgb([(x * 6) as u8, (y * 8) as u8, (k * 80) as u8]));
        img.save(photos.join(format!("ok_{k}.png"))).unwrap();
    }
    std::fs::write(photos.join("broken.png"), b"\x89PNG\r\n\x1a\n this is not a PNG body").unwrap();
    let o = bin().args(["run", "--preset", "test", "--out"]).arg(tmp.path().join("o")).arg(&photos).output().unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("broken.png"), "the error does not name the broken file: {e}");
}

/// Bad input: the disk fills up during a stage (simulated with a file-size limit: a write beyond it fails with
/// EFBIG instead of killing the process). The error says what failed, the finished stages are kept, nothing
/// half-written is taken for a finished stage, and a rerun with space resumes after the last finished stage.
#[cfg(unix)]
#[test]
fn a_disk_full_during_a_stage_loses_no_finished_stage_and_the_rerun_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    ok(bin()
        .args(["synth", "--scene", "tabletop", "--views", "8", "--width", "48", "--height", "36", "--seed", "5"])
        .arg("--out")
        .arg(&data));
    // the run does not need the GT mesh (a few MB, larger than the limit below)
    std::fs::remove_file(data.join("gt_mesh.ply")).unwrap();
    let out = tmp.path().join("o");
    // 1.25 MiB per file: the ingested images, depth and sparse model (0.8 MB) fit, the coarse field's checkpoint
    // (2 MB) does not
    let o = Command::new("sh")
        .arg("-c")
        .arg("trap '' XFSZ; ulimit -f 2560; exec \"$0\" \"$@\"")
        .arg(env!("CARGO_BIN_EXE_nevstereo"))
        .args(["--quiet", "run", "--preset", "test", "--until", "coarse_field", "--set", "field.iters=20", "--out"])
        .arg(&out)
        .arg(&data)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "the run should fail when a write fails");
    assert!(e.contains("stage 'coarse_field' failed") && e.to_lowercase().contains("too large"), "unclear error: {e}");
    let ingest_manifest = out.join("00_ingest/manifest.json");
    assert!(ingest_manifest.exists(), "the finished ingest stage was lost");
    let before = std::fs::read(&ingest_manifest).unwrap();
    assert!(!out.join("02_coarse_field/manifest.json").exists(), "a failed stage looks finished");
    // with space again: ingest (and sfm) reused, the coarse field runs
    let j = last_json(&ok(bin()
        .args(["run", "--preset", "test", "--until", "coarse_field", "--set", "field.iters=20", "--json", "--out"])
        .arg(&out)
        .arg(&data)));
    let st = j["stages"].as_array().unwrap();
    assert_eq!(st[0]["name"], "ingest");
    assert_eq!(st[0]["skipped"], true, "{j}");
    assert_eq!(st[2]["name"], "coarse_field");
    assert_eq!(st[2]["skipped"], false, "{j}");
    assert_eq!(std::fs::read(&ingest_manifest).unwrap(), before);
    assert!(out.join("02_coarse_field/manifest.json").exists());
}

/// The README's quick demo (`demo --preset test`) runs end to end and its coarse field has learned the scene (a
/// 12-view version of this scene gave a coarse depth AbsRel of 1.9: too few views for the field).
#[test]
fn the_quick_demo_runs_and_its_field_learns_the_scene() {
    let tmp = tempfile::tempdir().unwrap();
    let r = last_json(&ok(bin().args(["demo", "--preset", "test", "--json", "--out"]).arg(tmp.path())));
    let m = &r["metrics"];
    let f = |p: &str, k: &str| m[p][k].as_f64().unwrap_or_else(|| panic!("metric {p}.{k} missing: {m}"));
    assert!(f("coarse_depth", "absrel") < 0.2, "coarse depth AbsRel {}", f("coarse_depth", "absrel"));
    assert!(f("coarse_nvs", "psnr") > 17.0, "coarse held-out PSNR {}", f("coarse_nvs", "psnr"));
    assert!(f("refined_poses", "ate_sim3").is_finite() && f("mesh", "f1_at_1pct").is_finite());
    assert!(tmp.path().join("run/report.html").exists() && tmp.path().join("run/mesh.ply").exists());
}
