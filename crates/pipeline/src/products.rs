//! The products of a finished stage as its manifest lists them: the path (relative to the stage folder, with
//! `/`), the size and the xxh3-64 checksum of every file the stage wrote. A rerun verifies them before it reuses
//! the stage, so that a product that was deleted, truncated or changed after the stage finished re-runs the stage
//! (and every later one) instead of failing later with a low-level error.
//!
//! The checksum is xxh3 (`xxhash-rust`), streamed through a 1 MiB buffer, the files hashed in parallel: it runs
//! at the speed of the disk, so verifying a finished run costs about as much as reading its stage folders once.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::Read;
use std::path::{Path, PathBuf};

/// The file every stage folder has besides its products.
pub const MANIFEST: &str = "manifest.json";

/// One product file of a stage.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub struct Product {
    /// Relative to the stage folder, `/`-separated.
    pub path: String,
    /// Bytes.
    pub size: u64,
    /// xxh3-64 of the contents, 16 hex digits.
    pub xxh3: String,
}

/// Size and xxh3-64 of a file, streamed.
pub fn hash_file(path: &Path) -> std::io::Result<(u64, u64)> {
    let mut f = std::fs::File::open(path)?;
    let mut h = xxhash_rust::xxh3::Xxh3::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut size = 0u64;
    loop {
        let n = match f.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        h.update(&buf[..n]);
        size += n as u64;
    }
    Ok((size, h.digest()))
}

/// Every file under `dir` (recursively) except its manifest and the temporary files of an atomic write, sorted.
fn files_under(dir: &Path) -> std::io::Result<Vec<(String, PathBuf)>> {
    fn walk(dir: &Path, rel: &str, out: &mut Vec<(String, PathBuf)>) -> std::io::Result<()> {
        for e in std::fs::read_dir(dir)? {
            let e = e?;
            let name = e.file_name().to_string_lossy().into_owned();
            let r = if rel.is_empty() { name.clone() } else { format!("{rel}/{name}") };
            let ty = e.file_type()?;
            if ty.is_dir() {
                walk(&e.path(), &r, out)?;
            } else if (rel.is_empty() && name == MANIFEST) || nevstereo_io::atomic::is_temp_name(&name) {
                continue;
            } else {
                out.push((r, e.path()));
            }
        }
        Ok(())
    }
    let mut out = vec![];
    walk(dir, "", &mut out)?;
    out.sort();
    Ok(out)
}

/// The products of the stage folder `dir`: every file in it but its manifest, with sizes and checksums.
pub fn list_products(dir: &Path) -> std::io::Result<Vec<Product>> {
    files_under(dir)?
        .into_par_iter()
        .map(|(path, abs)| {
            let (size, h) = hash_file(&abs)
                .map_err(|e| std::io::Error::new(e.kind(), format!("hashing {}: {e}", abs.display())))?;
            Ok(Product { path, size, xxh3: format!("{h:016x}") })
        })
        .collect()
}

/// Checks the products of the finished stage folder `dir` against its manifest's list: `Err` with the first
/// product (in the list's order) that is missing, of another size or of other contents, named as
/// `<folder>/<path>` (for example `04_r1_stereo/0003.exr: size 1234, manifest says 5678`).
pub fn verify(dir: &Path, products: &[Product]) -> Result<(), String> {
    let folder = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let problems: Vec<Option<String>> = products
        .par_iter()
        .map(|p| {
            let abs = dir.join(&p.path);
            let what = match std::fs::metadata(&abs) {
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => Some("missing".to_string()),
                Err(e) => Some(format!("cannot be read: {e}")),
                Ok(m) if !m.is_file() => Some("is not a regular file".to_string()),
                Ok(m) if m.len() != p.size => Some(format!("size {}, manifest says {}", m.len(), p.size)),
                Ok(_) => match hash_file(&abs) {
                    Err(e) => Some(format!("cannot be read: {e}")),
                    Ok((size, _)) if size != p.size => Some(format!("size {size}, manifest says {}", p.size)),
                    Ok((_, h)) if format!("{h:016x}") != p.xxh3 => {
                        Some(format!("contents changed (xxh3 {h:016x}, manifest says {})", p.xxh3))
                    }
                    Ok(_) => None,
                },
            };
            what.map(|w| format!("{folder}/{}: {w}", p.path))
        })
        .collect();
    match problems.into_iter().flatten().next() {
        Some(p) => Err(p),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn products_are_listed_and_a_missing_truncated_or_changed_one_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("04_r1_stereo");
        std::fs::create_dir_all(dir.join("preview")).unwrap();
        std::fs::write(dir.join("0003.exr"), vec![7u8; 5678]).unwrap();
        std::fs::write(dir.join("preview/0003.png"), b"png").unwrap();
        std::fs::write(dir.join(MANIFEST), b"{}").unwrap();
        std::fs::write(dir.join(".0004.exr.123.tmp"), b"left by a kill").unwrap();
        let p = list_products(&dir).unwrap();
        let names: Vec<_> = p.iter().map(|p| (p.path.as_str(), p.size)).collect();
        assert_eq!(names, [("0003.exr", 5678), ("preview/0003.png", 3)]);
        assert_eq!(p[1].xxh3, format!("{:016x}", xxhash_rust::xxh3::xxh3_64(b"png")));
        assert_eq!(verify(&dir, &p), Ok(()));

        std::fs::write(dir.join("0003.exr"), vec![7u8; 1234]).unwrap();
        assert_eq!(verify(&dir, &p).unwrap_err(), "04_r1_stereo/0003.exr: size 1234, manifest says 5678");
        std::fs::write(dir.join("0003.exr"), vec![8u8; 5678]).unwrap();
        let e = verify(&dir, &p).unwrap_err();
        assert!(e.starts_with("04_r1_stereo/0003.exr: contents changed (xxh3 ") && e.contains(&p[0].xxh3), "{e}");
        std::fs::write(dir.join("0003.exr"), vec![7u8; 5678]).unwrap();
        std::fs::remove_file(dir.join("preview/0003.png")).unwrap();
        assert_eq!(verify(&dir, &p).unwrap_err(), "04_r1_stereo/preview/0003.png: missing");
    }

    #[test]
    fn a_large_file_is_hashed_in_pieces_as_a_whole() {
        let tmp = tempfile::tempdir().unwrap();
        let bytes: Vec<u8> = (0..3_000_001u32).map(|i| (i * 7 % 251) as u8).collect();
        std::fs::write(tmp.path().join("f"), &bytes).unwrap();
        assert_eq!(hash_file(&tmp.path().join("f")).unwrap(), (bytes.len() as u64, xxhash_rust::xxh3::xxh3_64(&bytes)));
    }
}
