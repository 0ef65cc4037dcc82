//! An exclusive lock on a run's output folder, held for the whole run.
//!
//! The lock is an advisory lock (`flock(2)` on Unix, `LockFileEx` on Windows, through the standard library's
//! [`std::fs::File::try_lock`]) on `OUT/.nevstereo.lock`. The file holds the holder's pid, start time (UTC) and
//! command line, so that a second run on the same folder can say who holds it. The kernel releases the lock
//! when its process ends, however it ends; a file that still names a holder but can be locked is therefore the
//! stale lock of a process that died (killed, crashed), and it is taken over with a warning. On a normal end
//! the holder empties the file before it releases the lock. The file is never removed: removing a lock file
//! while another process has it open would let two processes hold "the" lock on two different files.

use anyhow::{Context, Result, bail};
use std::fs::{File, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// The lock file's name inside the output folder.
pub const LOCK_FILE: &str = ".nevstereo.lock";

/// The exclusive lock on an output folder; released (and its file emptied) when dropped.
#[derive(Debug)]
pub struct OutLock {
    file: File,
    path: PathBuf,
}

/// Who holds (or held) a lock, as its file says.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Holder {
    pub pid: Option<u32>,
    pub started: String,
    pub command: String,
}

impl Holder {
    fn parse(text: &str) -> Holder {
        let mut h = Holder::default();
        for line in text.lines() {
            if let Some(v) = line.strip_prefix("pid ") {
                h.pid = v.trim().parse().ok();
            } else if let Some(v) = line.strip_prefix("started ") {
                h.started = v.trim().to_string();
            } else if let Some(v) = line.strip_prefix("command ") {
                h.command = v.trim().to_string();
            }
        }
        h
    }

    fn describe(&self) -> String {
        let pid = self.pid.map_or_else(|| "unknown".to_string(), |p| p.to_string());
        let started = if self.started.is_empty() { "at an unknown time" } else { &self.started };
        let mut s = format!("pid {pid}, started {started}");
        if !self.command.is_empty() {
            s.push_str(&format!(" ({})", self.command));
        }
        s
    }
}

/// `YYYY-MM-DD HH:MM:SS UTC` of seconds since the Unix epoch (the civil-from-days algorithm of H. Hinnant).
pub fn format_utc(unix_secs: u64) -> String {
    let days = (unix_secs / 86_400) as i64;
    let rem = unix_secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC", rem / 3600, rem % 3600 / 60, rem % 60)
}

impl OutLock {
    /// Takes the exclusive lock on `out` (which must exist), or fails at once, naming the holder, when another
    /// process holds it. A stale lock file of a process that ended without releasing it is taken over.
    pub fn acquire(out: &Path) -> Result<OutLock> {
        let path = out.join(LOCK_FILE);
        // not truncated on open: the holder's details must survive a failed attempt to take its lock
        let mut file = File::options()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("opening the lock file {}", path.display()))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                bail!(
                    "{} is in use by another nevstereo run: {}; wait for it to end or choose another --out (lock \
                     file {})",
                    out.display(),
                    Holder::parse(&text).describe(),
                    path.display()
                );
            }
            Err(TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("locking {}", path.display()));
            }
        }
        let mut old = String::new();
        let _ = file.read_to_string(&mut old);
        if !old.trim().is_empty() {
            tracing::warn!(
                "{}: taking over the stale lock of a run that ended without releasing it: {}",
                out.display(),
                Holder::parse(&old).describe()
            );
        }
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
        let command: Vec<String> = std::env::args().collect();
        let text = format!("pid {}\nstarted {}\ncommand {}\n", std::process::id(), format_utc(now), command.join(" "));
        let write = |file: &mut File| -> std::io::Result<()> {
            file.set_len(0)?;
            file.rewind()?;
            file.write_all(text.as_bytes())?;
            file.sync_data()
        };
        write(&mut file).with_context(|| format!("writing the lock file {}", path.display()))?;
        Ok(OutLock { file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for OutLock {
    fn drop(&mut self) {
        // emptied while still held, so the next run does not take it for a stale lock; closing the file releases it
        let _ = self.file.set_len(0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_fails_naming_the_holder_and_a_released_lock_is_taken_again() {
        let dir = tempfile::tempdir().unwrap();
        let lock = OutLock::acquire(dir.path()).unwrap();
        let text = std::fs::read_to_string(lock.path()).unwrap();
        assert!(text.starts_with(&format!("pid {}\n", std::process::id())), "{text}");
        assert!(text.contains("started ") && text.contains(" UTC") && text.contains("command "), "{text}");
        // a second open file description conflicts even within one process
        let e = OutLock::acquire(dir.path()).unwrap_err().to_string();
        assert!(e.contains("in use by another nevstereo run") && e.contains(&format!("pid {}", std::process::id())));
        drop(lock);
        assert_eq!(std::fs::read_to_string(dir.path().join(LOCK_FILE)).unwrap(), "");
        let _again = OutLock::acquire(dir.path()).unwrap();
    }

    #[test]
    fn a_stale_lock_file_is_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(LOCK_FILE), "pid 999999\nstarted 2026-01-01 00:00:00 UTC\ncommand x\n").unwrap();
        let lock = OutLock::acquire(dir.path()).unwrap();
        let text = std::fs::read_to_string(lock.path()).unwrap();
        assert!(text.starts_with(&format!("pid {}\n", std::process::id())) && !text.contains("999999"), "{text}");
    }

    #[test]
    fn utc_times_are_formatted() {
        assert_eq!(format_utc(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(format_utc(951_782_400 + 3661), "2000-02-29 01:01:01 UTC");
        assert_eq!(format_utc(1_798_761_599), "2026-12-31 23:59:59 UTC");
    }
}
