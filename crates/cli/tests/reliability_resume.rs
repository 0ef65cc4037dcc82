//! Nothing lost: a product of a finished stage that is truncated or deleted re-runs that stage and the later
//! ones, naming the file, and the rerun gives the same result as an untouched run (an old layout's folder is
//! re-run too: the unit tests of `nevstereo_pipeline::stage`); an interrupt stops a run at a
//! safe point with exit code 130 and a plain rerun finishes it; leftovers of a kill do not survive a rerun; empty
//! results are errors; outputs never replace a device, a FIFO or a link.
//!
//! One uninterrupted reference run (the `test` preset, shortened, on a small synthetic scene) is shared by the
//! tests: each works on its own copy of the reference's output folder, in the target's temporary folder (removed
//! by the next test process).

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

mod common;
use common::{bin, ok, wait_for_lock};

/// Runs a command that must fail with exit code `code`; returns its standard error.
fn fails(c: &mut Command, code: i32) -> String {
    let o = c.output().expect("run nevstereo");
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(code), "{err}");
    err
}

fn last_json(s: &str) -> Value {
    serde_json::from_str(s.lines().last().expect("output")).expect("JSON on the last line")
}

/// The settings of every run here: the `test` preset, shortened (the tests compare runs, not quality).
const CFG: [&str; 8] =
    ["--preset", "test", "--set", "field.iters=200", "--set", "mvcg.total_steps=30", "--set", "mvcg.warmup_steps=10"];

/// The shared reference: the data set (with GT), its noisy copy, an uninterrupted run's folder and its report.
struct Reference {
    root: PathBuf,
    data: PathBuf,
    input: PathBuf,
    out: PathBuf,
    report: Value,
}

fn run_cmd(r: &Reference, out: &Path) -> Command {
    let mut c = bin();
    c.args(["run", "--json"]).args(CFG).arg("--gt").arg(&r.data).arg("--out").arg(out).arg(&r.input);
    c
}

fn reference() -> &'static Reference {
    static REF: OnceLock<Reference> = OnceLock::new();
    REF.get_or_init(|| {
        let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
        // the folders of earlier test processes that have ended
        for e in std::fs::read_dir(tmp).into_iter().flatten().flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if let Some(pid) = name.strip_prefix("reliability_resume.")
                && !Path::new("/proc").join(pid).exists()
            {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
        let root = tmp.join(format!("reliability_resume.{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let data = root.join("data");
        ok(bin()
            .args(["--quiet", "synth", "--scene", "tabletop", "--views", "24", "--width", "64", "--height", "48"])
            .args(["--seed", "3", "--pose-noise-deg", "1", "--pose-noise-rel", "0.01", "--holdout", "8", "--out"])
            .arg(&data));
        let mut r = Reference { input: data.join("noisy"), out: root.join("ref"), data, root, report: Value::Null };
        let (stdout, _) = ok(&mut run_cmd(&r, &r.out));
        r.report = last_json(&stdout);
        assert!(r.report["metrics"]["mesh"]["chamfer"].as_f64().is_some_and(f64::is_finite), "{}", r.report);
        r
    })
}

fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap().flatten() {
        let (p, d) = (e.path(), dst.join(e.file_name()));
        if e.file_type().unwrap().is_dir() {
            copy_dir(&p, &d);
        } else {
            std::fs::copy(&p, &d).unwrap();
        }
    }
}

/// A copy of the reference's output folder, for one test to damage.
fn copy_of_reference(name: &str) -> PathBuf {
    let r = reference();
    let out = r.root.join(name);
    let _ = std::fs::remove_dir_all(&out);
    copy_dir(&r.out, &out);
    out
}

/// Which stages a report reused.
fn skipped(report: &Value) -> Vec<bool> {
    report["stages"].as_array().unwrap().iter().map(|s| s["skipped"].as_bool().unwrap()).collect()
}

const STAGES: [&str; 11] = [
    "ingest",
    "sfm",
    "coarse_field",
    "r1_pairs",
    "r1_stereo",
    "mvcg",
    "completion",
    "refined_field",
    "r2_pairs",
    "r2_stereo",
    "tsdf_mesh",
];

/// The size the manifest of `out/<folder>` lists for its product `path`.
fn manifest_size(out: &Path, folder: &str, path: &str) -> u64 {
    let m: Value = serde_json::from_slice(&std::fs::read(out.join(folder).join("manifest.json")).unwrap()).unwrap();
    let p = m["products"].as_array().unwrap().iter().find(|p| p["path"] == path).expect("product listed");
    p["size"].as_u64().unwrap()
}

/// Damages a product, reruns plainly and checks: the message names the file, the stages before are reused, the
/// damaged one and every later one re-run, and the final metrics and mesh are those of the reference.
fn damage_and_recover(out: &Path, stage: usize, path: &str, delete: bool) {
    let r = reference();
    let folder = format!("{stage:02}_{}", STAGES[stage]);
    let file = out.join(&folder).join(path);
    let size = std::fs::metadata(&file).unwrap().len();
    assert_eq!(manifest_size(out, &folder, path), size);
    let what = if delete {
        std::fs::remove_file(&file).unwrap();
        "missing".to_string()
    } else {
        let bytes = std::fs::read(&file).unwrap();
        std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
        format!("size {}, manifest says {size}", size / 2)
    };
    let (stdout, err) = ok(&mut run_cmd(r, out));
    let msg = format!("{folder}/{path}: {what}: re-running {} and later stages", STAGES[stage]);
    assert!(err.contains(&msg), "expected '{msg}' in: {err}");
    let report = last_json(&stdout);
    let want: Vec<bool> = (0..11).map(|i| i < stage || i == 1).collect(); // sfm: not needed, always "skipped"
    assert_eq!(skipped(&report), want, "{path}");
    assert_eq!(report["stages"][stage]["rerun_reason"], format!("{folder}/{path}: {what}"));
    assert_eq!(report["metrics"], r.report["metrics"], "{path}: the metrics differ from the untouched run's");
    assert_eq!(std::fs::read(out.join("mesh.ply")).unwrap(), std::fs::read(r.out.join("mesh.ply")).unwrap());
    assert_eq!(std::fs::metadata(&file).unwrap().len(), size, "{path} is whole again");
}

#[test]
fn truncated_or_deleted_products_of_finished_stages_are_rerun_to_the_same_result() {
    let out = copy_of_reference("damaged");
    // the field checkpoint, a depth map, the mesh; then a deleted product
    damage_and_recover(&out, 2, "field/field.safetensors", false);
    damage_and_recover(&out, 4, "0003.exr", false);
    damage_and_recover(&out, 10, "mesh.ply", false);
    damage_and_recover(&out, 9, "confidence/0005.exr", true);
    // a plain rerun now reuses everything
    let (stdout, _) = ok(&mut run_cmd(reference(), &out));
    assert!(skipped(&last_json(&stdout)).iter().all(|s| *s));
}

#[test]
fn an_interrupted_run_stops_with_130_and_a_plain_rerun_finishes_it() {
    let r = reference();
    let out = r.root.join("interrupted");
    let _ = std::fs::remove_dir_all(&out);
    let log = r.root.join("interrupted.log");
    let mut cmd = run_cmd(r, &out);
    let mut child = cmd.stdout(Stdio::null()).stderr(std::fs::File::create(&log).unwrap()).spawn().unwrap();
    // signalled while the coarse field trains (its stage folder is being written)
    let t0 = Instant::now();
    while !out.join("02_coarse_field.partial").exists() {
        assert!(t0.elapsed() < Duration::from_secs(600), "the coarse field did not start");
        if let Ok(Some(s)) = child.try_wait() {
            panic!("the run ended early: {s}: {}", std::fs::read_to_string(&log).unwrap());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let t1 = Instant::now();
    assert!(Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
    let status = child.wait().unwrap();
    let err = std::fs::read_to_string(&log).unwrap();
    assert_eq!(status.code(), Some(130), "{err}");
    assert!(t1.elapsed() < Duration::from_secs(30), "it took {:?} to stop", t1.elapsed());
    assert!(err.contains("interrupted: stopping at the next safe point"), "{err}");
    // the stage it stopped in (or before), and how many stages were finished
    let line = err.lines().find(|l| l.starts_with("interrupted during stage ") || l.starts_with("interrupted before"));
    let line = line.unwrap_or_else(|| panic!("no message: {err}"));
    let words: Vec<&str> = line.split(' ').collect();
    let (stage, n): (&str, usize) = (words[3], words[5].parse().unwrap());
    assert!(n >= 2 && STAGES[n] == stage, "{line}");
    let mut args: Vec<String> = vec![env!("CARGO_BIN_EXE_nevstereo").into(), "run".into(), "--json".into()];
    args.extend(CFG.iter().map(|s| s.to_string()));
    args.extend(["--gt".into(), r.data.display().to_string(), "--out".into(), out.display().to_string()]);
    args.push(r.input.display().to_string());
    let tail = format!(
        "after {n} of 11 stages; finished stages are kept; resume with: {}",
        args.join(" ") // the test's paths need no quoting
    );
    assert!(line.ends_with(&tail), "{line}\nexpected the end: {tail}");
    assert!(!out.join(format!("{n:02}_{stage}.partial")).exists(), "the unfinished stage folder is abandoned");
    for (i, s) in STAGES.iter().enumerate().take(n) {
        assert!(out.join(format!("{i:02}_{s}/manifest.json")).exists(), "{s} is kept");
    }
    assert!(!out.join(format!("{n:02}_{stage}")).exists() && !out.join("report.json").exists());

    let (stdout, _) = ok(&mut run_cmd(r, &out));
    let report = last_json(&stdout);
    assert_eq!(skipped(&report), (0..11).map(|i| i < n || i == 1).collect::<Vec<_>>());
    assert_eq!(report["metrics"], r.report["metrics"], "the resumed run's metrics differ");
    assert_eq!(std::fs::read(out.join("mesh.ply")).unwrap(), std::fs::read(r.out.join("mesh.ply")).unwrap());
}

#[test]
fn leftovers_of_a_kill_in_product_folders_do_not_survive_a_rerun() {
    let out = copy_of_reference("leftovers");
    let left = [
        "04_r1_stereo/.0008.exr.25387.tmp",
        "04_r1_stereo/preview/.0008.png.25387.tmp",
        "depth/.0008.png.25387.tmp",
        "08_r2_pairs.partial/0000_left.png",
        "04_r1_stereo.partial/0000.exr",
    ];
    for f in left {
        std::fs::create_dir_all(out.join(f).parent().unwrap()).unwrap();
        std::fs::write(out.join(f), b"left by a kill").unwrap();
    }
    let t0 = Instant::now();
    let (stdout, err) = ok(&mut run_cmd(reference(), &out));
    eprintln!("a rerun of a finished run (verifying every product) took {:?}", t0.elapsed());
    assert!(err.contains("2 unfinished stage folder(s) (*.partial), 3 temporary file(s) (*.tmp)"), "{err}");
    assert!(skipped(&last_json(&stdout)).iter().all(|s| *s), "the temporary files are not products: {err}");
    for f in left {
        assert!(!out.join(f).exists(), "{f} survived");
    }
    assert!(!out.join("08_r2_pairs.partial").exists() && !out.join("04_r1_stereo.partial").exists());
}

#[test]
fn an_empty_mesh_is_an_error_naming_the_reason_and_the_old_mesh_is_kept() {
    let r = reference();
    let out = copy_of_reference("empty_mesh");
    let mut c = run_cmd(r, &out);
    c.args(["--set", "mesh.voxels_per_extent=100000"]);
    let err = fails(&mut c, 1);
    assert!(err.contains("stage 'tsdf_mesh' failed: the TSDF mesh is empty (0 faces, voxel "), "{err}");
    assert!(err.contains("/ mesh.voxels_per_extent 100000): "), "{err}");
    assert!(err.contains("times smaller than a depth pixel's footprint"), "{err}");
    assert!(err.contains("(a lower mesh.voxels_per_extent gives larger voxels); nothing written"), "{err}");
    assert_eq!(std::fs::read(out.join("mesh.ply")).unwrap(), std::fs::read(r.out.join("mesh.ply")).unwrap());
}

#[test]
fn fuse_with_a_tiny_voxel_fails_quickly_and_standalone_complete_refuses_empty_depth() {
    let r = reference();
    let out = r.root.join("fuse_tiny");
    let t0 = Instant::now();
    let err = fails(bin().args(["fuse", "--depth", "gt", "--voxel", "0.00001", "--out"]).arg(&out).arg(&r.data), 1);
    assert!(t0.elapsed() < Duration::from_secs(20), "took {:?}: {err}", t0.elapsed());
    assert!(err.contains("the fused mesh is empty (0 faces at voxel 0.00001 m): "), "{err}");
    assert!(err.contains("times smaller than a depth pixel's footprint"), "{err}");
    assert!(!out.join("mesh.ply").exists(), "{err}");

    // all-empty filtered depth: 16-bit PNGs of zeros (invalid) for every frame
    let empty = r.root.join("empty_depth");
    std::fs::create_dir_all(&empty).unwrap();
    for e in std::fs::read_dir(r.data.join("depth")).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(stem) = name.strip_suffix(".png") {
            image::ImageBuffer::<image::Luma<u16>, _>::new(64, 48).save(empty.join(format!("{stem}.png"))).unwrap();
        }
    }
    let out = r.root.join("complete_empty");
    let mut c = bin();
    c.arg("complete").arg("--filtered").arg(&empty).arg("--dense").arg(r.data.join("depth"));
    let err = fails(c.arg("--out").arg(&out).arg(&r.data), 1);
    assert!(err.contains("no valid depth to complete: all 24 filtered depth maps in "), "{err}");
    assert!(err.contains("are empty (every pixel invalid)"), "{err}");
    assert!(!out.join("completion.json").exists());
}

#[test]
fn outputs_follow_links_and_never_replace_a_fifo_or_a_device() {
    use std::os::unix::fs::FileTypeExt;
    let r = reference();
    let dir = r.root.join("outputs");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (left, right) = (r.data.join("images/0000.png"), r.data.join("images/0001.png"));
    let stereo = |out: &Path| {
        let mut c = bin();
        c.arg("stereo").arg(&left).arg(&right).args(["--max-disp", "16", "--out"]).arg(out);
        c
    };
    // a link: its target is written, the link kept
    std::fs::write(dir.join("target.pfm"), b"old").unwrap();
    std::os::unix::fs::symlink("target.pfm", dir.join("link.pfm")).unwrap();
    ok(&mut stereo(&dir.join("link.pfm")));
    assert!(std::fs::read(dir.join("target.pfm")).unwrap().starts_with(b"Pf\n"));
    assert!(std::fs::symlink_metadata(dir.join("link.pfm")).unwrap().file_type().is_symlink());
    // a FIFO is refused (and not opened: that would block)
    let fifo = dir.join("fifo.pfm");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let err = fails(&mut stereo(&fifo), 1);
    assert!(err.contains("fifo.pfm: is a FIFO (named pipe), not a regular file: refusing to replace it"), "{err}");
    assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
    // a device is never written nor replaced
    for dev in ["/dev/null", "/dev/full"] {
        let err = fails(&mut stereo(Path::new(dev)), 1);
        assert!(err.contains(&format!("{dev}: is a character device, not a regular file")), "{err}");
        assert!(std::fs::symlink_metadata(dev).unwrap().file_type().is_char_device(), "{dev} was replaced");
    }
}

#[test]
fn an_out_that_is_a_file_and_stages_in_the_wrong_order_are_refused() {
    let r = reference();
    let file = r.root.join("a_file");
    std::fs::write(&file, b"x").unwrap();
    let err = fails(bin().args(["run"]).args(CFG).arg("--out").arg(&file).arg(&r.input), 1);
    assert!(err.contains(&format!("--out {} is a file, not a folder", file.display())), "{err}");
    let err = fails(bin().args(["demo", "--preset", "test", "--out"]).arg(&file), 1);
    assert!(err.contains(&format!("--out {} is a file, not a folder", file.display())), "{err}");
    let out = r.root.join("order");
    let mut c = bin();
    c.args(["run", "--from", "tsdf_mesh", "--until", "ingest"]).args(CFG).arg("--out").arg(&out).arg(&r.input);
    let err = fails(&mut c, 1);
    assert!(err.contains("--until ingest comes before --from tsdf_mesh: nothing would run"), "{err}");
    assert!(!out.join("00_ingest").exists());
}

#[test]
fn of_two_concurrent_runs_on_one_folder_the_second_is_refused_at_once_and_the_first_gives_a_single_runs_result() {
    let r = reference();
    let out = r.root.join("concurrent");
    let _ = std::fs::remove_dir_all(&out);
    let lock = out.join(".nevstereo.lock");
    let mut first = run_cmd(r, &out).stdout(Stdio::piped()).stderr(Stdio::null()).spawn().unwrap();
    let pid = first.id();
    wait_for_lock(&mut first, &lock);
    let t1 = Instant::now();
    let err = fails(&mut run_cmd(r, &out), 1);
    assert!(t1.elapsed() < Duration::from_secs(1), "the second run took {:?}: {err}", t1.elapsed());
    assert!(err.contains("in use by another nevstereo run") && err.contains(&format!("pid {pid}, started ")), "{err}");
    assert!(first.try_wait().unwrap().is_none(), "the first run must go on");

    let o = first.wait_with_output().unwrap();
    assert!(o.status.success(), "the first run must finish normally");
    let report = last_json(&String::from_utf8_lossy(&o.stdout));
    assert!(skipped(&report).iter().enumerate().all(|(i, s)| *s == (i == 1)), "every stage ran once");
    assert_eq!(report["metrics"], r.report["metrics"], "the metrics differ from a single run's");
    assert_eq!(std::fs::read(out.join("mesh.ply")).unwrap(), std::fs::read(r.out.join("mesh.ply")).unwrap());
    assert_eq!(std::fs::read(out.join("points.ply")).unwrap(), std::fs::read(r.out.join("points.ply")).unwrap());
}
