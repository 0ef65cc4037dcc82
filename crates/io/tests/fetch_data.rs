//! `scripts/fetch-data.sh --verify-only` on the local copy of the test data (these machines cannot download), and
//! on a copy with one changed and one missing file, which must fail naming both; data/README.md lists the same
//! checksums as data/SHA256SUMS.

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn sums() -> Vec<(String, String)> {
    std::fs::read_to_string(repo().join("data/SHA256SUMS"))
        .unwrap()
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let (h, p) = l.split_once("  ").expect("sha256sum format: HASH, two spaces, path");
            (h.to_string(), p.to_string())
        })
        .collect()
}

fn verify(dir: &Path) -> (i32, String) {
    let out = Command::new("bash")
        .arg(repo().join("scripts/fetch-data.sh"))
        .arg("--verify-only")
        .arg(dir)
        .output()
        .expect("bash runs");
    let mut s = String::from_utf8_lossy(&out.stdout).into_owned();
    s.push_str(&String::from_utf8_lossy(&out.stderr));
    (out.status.code().unwrap_or(-1), s)
}

fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap().flatten() {
        let (s, d) = (e.path(), dst.join(e.file_name()));
        if s.is_dir() {
            copy_dir(&s, &d);
        } else {
            std::fs::copy(&s, &d).unwrap();
        }
    }
}

#[test]
fn the_local_data_matches_the_manifest() {
    let root = nevstereo_io::shared::data_root();
    let n = sums().len();
    assert!(n >= 90, "the manifest lists {n} files");
    let (code, out) = verify(&root);
    assert_eq!(code, 0, "{out}");
    assert!(out.contains(&format!("all {n} files in {} match data/SHA256SUMS", root.display())), "{out}");
}

#[test]
fn a_changed_or_missing_file_fails_the_check() {
    let root = nevstereo_io::shared::data_root();
    let tmp = tempfile::tempdir().unwrap();
    let copy = tmp.path().join("data");
    copy_dir(&root, &copy);
    // one byte changed, one file removed
    let changed = copy.join("stereo/motorcycle/calib.txt");
    let mut bytes = std::fs::read(&changed).unwrap();
    bytes[0] ^= 1;
    std::fs::write(&changed, bytes).unwrap();
    std::fs::remove_file(copy.join("multiview/kermit/kermit003.jpg")).unwrap();
    let (code, out) = verify(&copy);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("CHANGED  stereo/motorcycle/calib.txt (sha256 "), "{out}");
    assert!(out.contains("MISSING  multiview/kermit/kermit003.jpg"), "{out}");
    assert!(out.contains(&format!("2 of {} files in", sums().len())), "{out}");
    let (code, out) = verify(&tmp.path().join("nowhere"));
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("is not a folder"), "{out}");
}

#[test]
fn the_readme_lists_every_checksum_and_data_set() {
    let readme = std::fs::read_to_string(repo().join("data/README.md")).unwrap();
    for (h, p) in sums() {
        assert!(readme.contains(&format!("{h}  {p}")), "data/README.md lacks the checksum of {p}");
        let set: Vec<&str> = p.split('/').take(2).collect();
        assert!(readme.contains(&format!("| `{}/` |", set.join("/"))), "data/README.md has no row for {p}");
    }
}
