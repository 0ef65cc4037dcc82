//! What the CLI's integration tests share: the binary, with the log level the messages looked for need, and a
//! run that must succeed.

use std::process::Command;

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
