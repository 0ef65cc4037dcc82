//! Nothing lost, nothing clobbered: the exclusive lock on a run's output folder (a second run fails at once
//! naming the first, a dead run's lock is taken over), the leftovers of an interrupted run removed, an output
//! folder inside the data set left out of the data's key, `--threads` capped, a closed stdout not a panic.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

mod common;
use common::{bin, ok, wait_for_lock};

/// A tiny synthetic data set with perturbed poses; returns the folder of its noisy copy.
fn scene(dir: &Path) -> PathBuf {
    let data = dir.join("data");
    ok(bin()
        .args(["--quiet", "synth", "--scene", "tabletop", "--views", "24", "--width", "64", "--height", "48"])
        .args(["--seed", "3", "--pose-noise-deg", "1", "--pose-noise-rel", "0.01", "--holdout", "8", "--out"])
        .arg(&data));
    data.join("noisy")
}

#[test]
fn a_second_run_on_a_locked_folder_fails_at_once_and_a_dead_runs_lock_is_taken_over() {
    let tmp = tempfile::tempdir().unwrap();
    let input = scene(tmp.path());
    let out = tmp.path().join("c1");
    let lock = out.join(".nevstereo.lock");
    let mut first = bin()
        .args(["--quiet", "run", "--preset", "test", "--out"])
        .arg(&out)
        .arg(&input)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let pid = first.id();
    wait_for_lock(&mut first, &lock);

    let t1 = Instant::now();
    let second = bin().args(["--quiet", "run", "--preset", "test", "--out"]).arg(&out).arg(&input).output().unwrap();
    let took = t1.elapsed();
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(!second.status.success(), "the second run must fail: {err}");
    assert!(took < Duration::from_secs(1), "the second run took {took:?}: {err}");
    assert!(err.contains("in use by another nevstereo run") && err.contains(&format!("pid {pid}, started ")), "{err}");
    assert!(err.contains(" UTC"), "{err}");
    assert!(first.try_wait().unwrap().is_none(), "the first run must go on");

    // the first run dies holding the lock; what it and an earlier crash left is cleared by the next run
    first.kill().unwrap();
    first.wait().unwrap();
    std::fs::create_dir_all(out.join("09_r2_stereo.partial/depth")).unwrap();
    std::fs::write(out.join("09_r2_stereo.partial/depth/0.exr"), b"x").unwrap();
    std::fs::write(out.join(".report.json.12345.tmp"), b"x").unwrap();
    let (_, err) = ok(bin().args(["run", "--preset", "test", "--until", "ingest", "--out"]).arg(&out).arg(&input));
    assert!(err.contains("taking over the stale lock") && err.contains(&format!("pid {pid}, ")), "{err}");
    assert!(err.contains("removed what an interrupted run left in"), "{err}");
    assert!(!out.join("09_r2_stereo.partial").exists() && !out.join(".report.json.12345.tmp").exists());
    assert!(std::fs::read_dir(&out).unwrap().flatten().all(|e| !e.file_name().to_string_lossy().ends_with(".partial")));
    assert_eq!(std::fs::read_to_string(&lock).unwrap(), "", "a finished run empties its lock file");
}

#[test]
fn an_output_folder_inside_the_data_set_does_not_change_its_key() {
    let tmp = tempfile::tempdir().unwrap();
    let input = scene(tmp.path());
    let out = input.join("out");
    let run = || {
        let (stdout, err) =
            ok(bin().args(["run", "--preset", "test", "--until", "ingest", "--json", "--out"]).arg(&out).arg(&input));
        let report: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
        (report["stages"][0]["skipped"].as_bool().unwrap(), err)
    };
    let (skipped, err) = run();
    assert!(!skipped);
    assert!(err.contains("lies inside the data set"), "{err}");
    let (skipped, _) = run();
    assert!(skipped, "the second run must reuse the ingest stage");

    let o = bin().args(["run", "--preset", "test", "--out"]).arg(&input).arg(&input).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("is the data set's own folder"), "{err}");
}

#[test]
fn threads_are_capped_and_zero_is_an_error() {
    let cap = 4 * std::thread::available_parallelism().unwrap().get();
    let t0 = Instant::now();
    let (stdout, err) = ok(bin().args(["--threads", "5000", "config", "show"]));
    assert!(t0.elapsed() < Duration::from_secs(10), "took {:?}", t0.elapsed());
    assert!(stdout.contains("[field]"), "{stdout}");
    assert!(err.contains(&format!("--threads 5000 is more than 4 per core; using {cap} threads")), "{err}");

    let o = bin().args(["--threads", "0", "config", "show"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("at least 1"), "{err}");
}

#[test]
fn a_closed_stdout_ends_the_program_quietly() {
    for args in [&["config", "show"][..], &["version"][..]] {
        let mut child = bin().args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
        // the reading end closed before the program writes: every write fails with EPIPE
        drop(child.stdout.take());
        let mut err = String::new();
        child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
        let status = child.wait().unwrap();
        #[cfg(unix)]
        let by_sigpipe = std::os::unix::process::ExitStatusExt::signal(&status) == Some(13);
        #[cfg(not(unix))]
        let by_sigpipe = false;
        assert!(status.success() || by_sigpipe, "{args:?}: {status}: {err}");
        assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "{args:?}: {err}");
    }
}
