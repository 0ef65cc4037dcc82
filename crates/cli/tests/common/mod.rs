//! What the CLI's integration tests share: the binary, with the log level the messages looked for need, and a
//! run that must succeed, and waiting for a run to take its output folder's lock.
// each test binary includes this module and uses a part of it
#![allow(dead_code)]

use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// The `nevstereo` binary; the messages looked for are logged at the info and warn levels, whatever the caller's
/// RUST_LOG.
pub fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_nevstereo"));
    c.env("RUST_LOG", "info");
    c
}

/// Runs a command that must succeed; returns its standard output and standard error.
pub fn ok(c: &mut Command) -> (String, String) {
    let o = c.output().expect("run nevstereo");
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "nevstereo failed: {err}");
    (String::from_utf8_lossy(&o.stdout).into_owned(), err)
}

/// Waits (at most a minute) until the spawned run `child` holds the lock file `lock`; panics if it ends first.
pub fn wait_for_lock(child: &mut Child, lock: &Path) {
    let pid = child.id();
    let t0 = Instant::now();
    while !std::fs::read_to_string(lock).is_ok_and(|t| t.starts_with(&format!("pid {pid}\n"))) {
        assert!(t0.elapsed() < Duration::from_secs(60), "the first run did not take the lock");
        if let Ok(Some(s)) = child.try_wait() {
            panic!("the first run ended early: {s}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}
