//! Finding the real test data (data/README.md lists every data set, scripts/fetch-data.sh fetches them) and the
//! shared folder of the peers.
//!
//! The data sets are looked for in `$NEVSTEREO_DATA` (a folder laid out as `scripts/fetch-data.sh` writes it),
//! then `$NEVSTEREO_SHARED/data`, then `../shared/data` beside the repository, then the folder the fetch script
//! writes by default (`${XDG_CACHE_HOME:-~/.cache}/nevstereo/data`).

use std::path::PathBuf;

/// The shared folder (peers' scripts): `$NEVSTEREO_SHARED`, else `../shared` beside the workspace root.
pub fn shared_dir() -> PathBuf {
    if let Ok(p) = std::env::var("NEVSTEREO_SHARED") {
        return PathBuf::from(p);
    }
    // CARGO_MANIFEST_DIR of this crate is <root>/crates/io
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared")
}

/// The folders that may hold the test data sets, in the order they are searched.
pub fn data_roots() -> Vec<PathBuf> {
    roots_with(std::env::var_os("NEVSTEREO_DATA"))
}

fn roots_with(env: Option<std::ffi::OsString>) -> Vec<PathBuf> {
    let mut v = vec![];
    if let Some(p) = env.filter(|p| !p.is_empty()) {
        v.push(PathBuf::from(p));
    }
    v.push(shared_dir().join("data"));
    if let Some(c) = fetch_default() {
        v.push(c);
    }
    v
}

/// The folder `scripts/fetch-data.sh` writes when neither an argument nor `$NEVSTEREO_DATA` names one.
fn fetch_default() -> Option<PathBuf> {
    let cache = match std::env::var_os("XDG_CACHE_HOME").filter(|p| !p.is_empty()) {
        Some(c) => PathBuf::from(c),
        None => PathBuf::from(std::env::var_os("HOME").filter(|p| !p.is_empty())?).join(".cache"),
    };
    Some(cache.join("nevstereo/data"))
}

/// The first of [`data_roots`] that exists (the last one when none does).
pub fn data_root() -> PathBuf {
    let roots = data_roots();
    roots.iter().find(|p| p.is_dir()).cloned().unwrap_or_else(|| roots[roots.len() - 1].clone())
}

/// The data set a path inside the data folder belongs to: its first two components (`multiview/lund_door`).
fn data_set_of(rel: &str) -> String {
    rel.split('/').filter(|c| !c.is_empty()).take(2).collect::<Vec<_>>().join("/")
}

/// Where `rel` (a path inside the data folder, e.g. `multiview/lund_door/images`) is, or the one-line message
/// saying how to fetch its data set.
pub fn find_data(rel: &str) -> Result<PathBuf, String> {
    find_in(&data_roots(), rel)
}

fn find_in(roots: &[PathBuf], rel: &str) -> Result<PathBuf, String> {
    if let Some(p) = roots.iter().map(|r| r.join(rel)).find(|p| p.exists()) {
        return Ok(p);
    }
    let env = match std::env::var_os("NEVSTEREO_DATA") {
        Some(p) if !p.is_empty() => PathBuf::from(p).display().to_string(),
        _ => "unset".into(),
    };
    let cache = fetch_default().map_or("no HOME".into(), |c| c.display().to_string());
    Err(format!(
        "test data set {} not found in $NEVSTEREO_DATA ({env}), ../shared/data ({}) or the fetch script's folder \
         ({cache}): run scripts/fetch-data.sh",
        data_set_of(rel),
        shared_dir().join("data").display()
    ))
}

/// The path of `rel` in the test data (tests and benchmarks); panics with one line saying how to fetch the data
/// set when it is absent.
pub fn shared_data(rel: &str) -> PathBuf {
    find_data(rel).unwrap_or_else(|msg| panic!("{msg}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_data_set_names_itself_and_the_fetch_script_in_one_line() {
        let e = find_data("multiview/no_such_set/images").unwrap_err();
        assert!(e.starts_with("test data set multiview/no_such_set not found in $NEVSTEREO_DATA ("), "{e}");
        assert!(e.ends_with(": run scripts/fetch-data.sh"), "{e}");
        assert!(!e.contains('\n'), "{e}");
        let p = std::panic::catch_unwind(|| shared_data("stereo/no_such_pair")).unwrap_err();
        let msg = p.downcast_ref::<String>().unwrap();
        assert!(msg.starts_with("test data set stereo/no_such_pair not found"), "{msg}");
    }

    #[test]
    fn nevstereo_data_is_searched_before_the_shared_folder_and_the_fetch_scripts_folder_last() {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(d.path().join("stereo/aloe")).unwrap();
        let roots = roots_with(Some(d.path().as_os_str().to_owned()));
        assert_eq!(roots[0], d.path());
        assert_eq!(roots[1], shared_dir().join("data"));
        assert_eq!(find_in(&roots, "stereo/aloe").unwrap(), d.path().join("stereo/aloe"));
        // then the fetch script's default folder; an empty NEVSTEREO_DATA is unset
        assert_eq!(roots[2..].to_vec(), fetch_default().into_iter().collect::<Vec<_>>());
        let unset = roots_with(Some("".into()));
        assert_eq!(unset[0], shared_dir().join("data"));
        assert_eq!(unset.len(), roots.len() - 1);
        let other = tempfile::tempdir().unwrap();
        let only = [other.path().to_path_buf()];
        assert!(find_in(&only, "stereo/aloe").unwrap_err().contains("test data set stereo/aloe not found"));
    }

    #[test]
    fn data_set_names_are_the_first_two_components() {
        assert_eq!(data_set_of("multiview/lund_door/images/DSC_0001.JPG"), "multiview/lund_door");
        assert_eq!(data_set_of("stereo"), "stereo");
    }
}
