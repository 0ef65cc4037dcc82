//! Atomic file output: write to a temporary file in the same folder, then rename.
//!
//! Only a regular file is ever replaced. An output path that is a symbolic link is followed (through a chain of
//! links) and the file it points to is written, the link itself kept; an output path that exists as anything
//! else (a folder, a FIFO, a socket, a block or character device such as `/dev/null` or `/dev/full`) is refused
//! with an error naming the path and its kind, and left as it was.

use crate::{IoError, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` atomically (temp file + fsync + rename); creates the parent folder. See
/// [`write_atomic_with`] for what `path` may be.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Copies the file `src` to `dst` with [`write_atomic_with`] (so `dst` follows its rules).
pub fn copy_atomic(src: &Path, dst: &Path) -> Result<()> {
    let mut r = std::fs::File::open(src).map_err(|e| IoError::io(src, e))?;
    write_atomic_with(dst, |w| std::io::copy(&mut r, w).map(|_| ()))
}

/// The kind of a file that is not a regular file, in words ("a directory", "a FIFO (named pipe)", ...).
fn special_kind(ft: &std::fs::FileType) -> Option<&'static str> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if ft.is_fifo() {
            return Some("a FIFO (named pipe)");
        }
        if ft.is_socket() {
            return Some("a socket");
        }
        if ft.is_block_device() {
            return Some("a block device");
        }
        if ft.is_char_device() {
            return Some("a character device");
        }
    }
    if ft.is_dir() {
        Some("a directory")
    } else if ft.is_file() || ft.is_symlink() {
        None
    } else {
        Some("not a regular file")
    }
}

/// The file an output path names: `path` itself, or the end of its chain of symbolic links (each relative
/// target resolved against its link's folder). Errors for a loop of links and for an existing file that is not a
/// regular file.
pub fn output_target(path: &Path) -> Result<PathBuf> {
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        let m = match std::fs::symlink_metadata(&p) {
            Ok(m) => m,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(p),
            Err(e) => return Err(IoError::io(&p, e)),
        };
        let ft = m.file_type();
        if ft.is_symlink() {
            let t = std::fs::read_link(&p).map_err(|e| IoError::io(&p, e))?;
            p = if t.is_absolute() { t } else { p.parent().unwrap_or(Path::new(".")).join(t) };
            continue;
        }
        if let Some(kind) = special_kind(&ft) {
            let via = if p == path { String::new() } else { format!(" (the target of the link {})", path.display()) };
            return Err(IoError::format(
                &p,
                format!(
                    "is {kind}{via}, not a regular file: refusing to replace it (choose a file path for the output)"
                ),
            ));
        }
        return Ok(p);
    }
    Err(IoError::format(path, "too many levels of symbolic links"))
}

/// Calls `f` with a buffered writer on a temporary file beside `path`, then renames it to `path`.
/// On error the temporary file is removed and `path` is left as it was.
///
/// `path` must be a new file or a regular file; a symbolic link is followed and its target written (the link
/// is kept); a folder, FIFO, socket or device is refused (see the module's documentation).
pub fn write_atomic_with(path: &Path, f: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> Result<()> {
    let target = output_target(path)?;
    let path = target.as_path();
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| IoError::io(dir, e))?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(temp_name(&name, std::process::id()));
    let res = (|| -> std::io::Result<()> {
        let file = std::fs::File::create(&tmp)?;
        let mut w = std::io::BufWriter::new(file);
        f(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(IoError::io(path, e));
    }
    Ok(())
}

/// The temporary file name of an atomic write of `name` by process `pid`: `.<name>.<pid>.tmp`.
fn temp_name(name: &str, pid: u32) -> String {
    format!(".{name}.{pid}.tmp")
}

/// Whether a file name is a temporary file of [`write_atomic`] (`.<name>.<pid>.tmp`), left by a killed process.
pub fn is_temp_name(name: &str) -> bool {
    name.strip_prefix('.')
        .and_then(|n| n.strip_suffix(".tmp"))
        .and_then(|n| n.rsplit_once('.'))
        .is_some_and(|(file, pid)| !file.is_empty() && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temp_names_are_recognised() {
        assert!(is_temp_name(&temp_name("0008.png", 25387)));
        for other in ["keep.tmp", ".x.tmp", ".a.b.tmp", "0008.png", ".nevstereo.lock"] {
            assert!(!is_temp_name(other), "{other}");
        }
    }

    #[cfg(unix)]
    #[test]
    fn a_symlink_is_followed_and_kept() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("real")).unwrap();
        let target = dir.path().join("real/t.pfm");
        std::fs::write(&target, b"old").unwrap();
        let link = dir.path().join("link.pfm");
        std::os::unix::fs::symlink("real/t.pfm", &link).unwrap();
        // a chain: link2 -> link.pfm -> real/t.pfm
        let link2 = dir.path().join("link2.pfm");
        std::os::unix::fs::symlink(&link, &link2).unwrap();
        write_atomic(&link2, b"new").unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"new");
        for l in [&link, &link2] {
            assert!(std::fs::symlink_metadata(l).unwrap().file_type().is_symlink(), "{}", l.display());
        }
        // a dangling link creates its target
        let dangling = dir.path().join("d.pfm");
        std::os::unix::fs::symlink("real/new.pfm", &dangling).unwrap();
        write_atomic(&dangling, b"x").unwrap();
        assert_eq!(std::fs::read(dir.path().join("real/new.pfm")).unwrap(), b"x");
        assert!(std::fs::symlink_metadata(&dangling).unwrap().file_type().is_symlink());
        copy_atomic(&target, &dangling).unwrap();
        assert_eq!(std::fs::read(dir.path().join("real/new.pfm")).unwrap(), b"new");
    }

    #[cfg(unix)]
    #[test]
    fn a_folder_fifo_or_device_is_refused_and_left_as_it_was() {
        use std::os::unix::fs::FileTypeExt;
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("sub");
        std::fs::create_dir(&sub).unwrap();
        let e = write_atomic(&sub, b"x").unwrap_err().to_string();
        assert!(e.contains("sub: is a directory, not a regular file: refusing to replace it"), "{e}");
        assert!(sub.is_dir());

        let fifo = dir.path().join("f.pfm");
        let st = std::process::Command::new("mkfifo").arg(&fifo).status().unwrap();
        assert!(st.success());
        let e = write_atomic(&fifo, b"x").unwrap_err().to_string();
        assert!(e.contains("f.pfm: is a FIFO (named pipe), not a regular file"), "{e}");
        assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
        // through a link too, naming both
        let link = dir.path().join("l.pfm");
        std::os::unix::fs::symlink(&fifo, &link).unwrap();
        let e = write_atomic(&link, b"x").unwrap_err().to_string();
        assert!(e.contains("is a FIFO (named pipe) (the target of the link ") && e.contains("l.pfm"), "{e}");

        for dev in ["/dev/null", "/dev/full"] {
            let e = write_atomic(Path::new(dev), b"x").unwrap_err().to_string();
            assert_eq!(
                e,
                format!(
                    "{dev}: is a character device, not a regular file: refusing to replace it (choose a file path for \
                     the output)"
                )
            );
            assert!(std::fs::symlink_metadata(dev).unwrap().file_type().is_char_device(), "{dev} was replaced");
        }
        let none =
            std::fs::read_dir("/dev").unwrap().flatten().filter(|e| is_temp_name(&e.file_name().to_string_lossy()));
        assert_eq!(none.count(), 0);
    }
}
