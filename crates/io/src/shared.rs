//! Finding `../shared/data` for tests and benchmarks.

use std::path::PathBuf;

/// The shared folder: `$NEVSTEREO_SHARED`, else `../shared` beside the workspace root.
pub fn shared_dir() -> PathBuf {
    if let Ok(p) = std::env::var("NEVSTEREO_SHARED") {
        return PathBuf::from(p);
    }
    // CARGO_MANIFEST_DIR of this crate is <root>/crates/io
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared")
}

/// `shared/data/<rel>`; panics with a clear message when the shared data is absent (tests only).
pub fn shared_data(rel: &str) -> PathBuf {
    let p = shared_dir().join("data").join(rel);
    assert!(
        p.exists(),
        "shared test data not found at {} (set NEVSTEREO_SHARED to the folder that holds data/)",
        p.display()
    );
    p
}
