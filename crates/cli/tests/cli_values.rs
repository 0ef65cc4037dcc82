//! The command line as a new user meets it: `--help` lists the values of every option that takes a name, shell
//! completions, colour only where asked for, `convert` and `pairs` summaries, `fuse --trunc` units, and an
//! installed binary that needs nothing of the build tree (presets embedded, no CARGO_MANIFEST_DIR at run time).

use std::path::Path;
use std::process::{Command, Output};

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_nevstereo"));
    c.env_remove("NO_COLOR");
    c
}

fn out(c: &mut Command) -> Output {
    c.output().expect("run nevstereo")
}

fn stdout(c: &mut Command) -> String {
    let o = out(c);
    assert!(o.status.success(), "nevstereo failed: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn help_lists_the_values_of_every_named_option() {
    let cases: [(&[&str], &[&str]); 8] = [
        (&["synth", "--help"], &["tabletop", "room", "textureless-wall", "orbit", "video", "forward"]),
        (&["render", "--help"], &["all", "train", "val"]),
        (&["eval", "depth", "--help"], &["all", "train", "val"]),
        (&["eval", "nvs", "--help"], &["all", "train", "val"]),
        (&["run", "--help"], &["[possible values: cpu, test, paper, nerfacto, gpu]", "tsdf_mesh", "hard", "sym"]),
        (&["export", "--help"], &["nerfstudio", "colmap", "open3d", "ply", "hardlink", "symlink"]),
        (&["fuse", "--help"], &["0.04m", "voxels", "sdf_trunc"]),
        (&["bench", "field", "--help"], &["[possible values: peer, cpu, paper, nerfacto, test, gpu, all]"]),
    ];
    for (args, want) in cases {
        let h = stdout(bin().args(args)).replace('\n', " ");
        let h: String = h.split_whitespace().collect::<Vec<_>>().join(" ");
        for w in want {
            assert!(h.contains(w), "`nevstereo {}` does not list {w}:\n{h}", args.join(" "));
        }
    }
    // the old spellings still parse; other names are refused with the list
    let o = out(bin().args(["synth", "--scene", "nope", "--out", "x"]));
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("invalid value 'nope'") && e.contains("textureless-wall"), "{e}");
    let o = out(bin().args(["synth", "--scene", "textureless_wall", "--views", "0", "--out", "/nonexistent/x"]));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!e.contains("invalid value"), "{e}");
}

#[test]
fn completions_name_the_subcommands_in_every_shell() {
    for sh in ["bash", "zsh", "fish"] {
        let s = stdout(bin().args(["completions", sh]));
        assert!(s.len() > 1000, "{sh}: {} bytes", s.len());
        // fish names long options as `-l color`
        for cmd in ["synth", "export", "completions", "preset", "color", "nerfstudio", "textureless-wall"] {
            assert!(s.contains(cmd), "{sh} completions do not mention {cmd}");
        }
    }
    let o = out(bin().args(["completions", "powershell-x"]));
    assert_eq!(o.status.code(), Some(2));
}

/// A command that logs at the info level (an ingest of a tiny synthetic scene).
fn logging_run(dir: &Path, extra: &[&str], env_no_color: bool) -> String {
    let data = dir.join("d");
    if !data.exists() {
        stdout(bin().args(["--quiet", "synth", "--views", "3", "--width", "16", "--height", "12", "--out"]).arg(&data));
    }
    let mut c = bin();
    c.env("RUST_LOG", "info").args(extra).args(["run", "--preset", "test", "--until", "ingest", "--out"]);
    c.arg(dir.join("r")).arg(&data);
    if env_no_color {
        c.env("NO_COLOR", "1");
    }
    let o = out(&mut c);
    let e = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{e}");
    assert!(e.contains("stage ingest"), "{e}");
    e
}

#[test]
fn colour_codes_only_when_asked_for_or_on_a_terminal() {
    let tmp = tempfile::tempdir().unwrap();
    // stderr is a pipe here: auto means no colour
    assert!(!logging_run(tmp.path(), &[], false).contains('\x1b'));
    assert!(!logging_run(tmp.path(), &["--color", "never"], false).contains('\x1b'));
    assert!(!logging_run(tmp.path(), &["--color", "auto"], true).contains('\x1b'));
    assert!(logging_run(tmp.path(), &["--color", "always"], false).contains("\x1b["));
}

#[test]
fn fuse_trunc_takes_voxels_or_metres() {
    for bad in ["0", "-1m", "3cm", "m"] {
        let o = out(bin().args(["fuse", "x", "--depth", "y", "--out", "z"]).arg(format!("--trunc={bad}")));
        assert_eq!(o.status.code(), Some(2), "--trunc {bad}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(&format!("'{bad}'")), "{e}");
    }
}

#[test]
fn the_binary_runs_from_anywhere_with_its_presets() {
    let tmp = tempfile::tempdir().unwrap();
    let copy = tmp.path().join("nevstereo");
    std::fs::copy(env!("CARGO_BIN_EXE_nevstereo"), &copy).unwrap();
    for p in nevstereo_pipeline::config::PRESETS {
        let o = Command::new(&copy)
            .current_dir(tmp.path())
            .env_remove("NEVSTEREO_SHARED")
            .args(["config", "show", "--json", "--preset", p])
            .output()
            .unwrap();
        assert!(o.status.success(), "preset {p}: {}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["preset"], p);
    }
}

/// Collects the `.rs` files below `dir`.
fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// No library or binary code bakes a build-tree path in: `CARGO_MANIFEST_DIR` is read only by the test-data
/// finder (`io/src/shared.rs`, which `$NEVSTEREO_SHARED` overrides), never by the presets or the pipeline.
#[test]
fn no_runtime_code_reads_cargo_manifest_dir() {
    let crates = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut files = vec![];
    for e in std::fs::read_dir(&crates).unwrap().flatten() {
        if e.path().join("src").is_dir() {
            rust_files(&e.path().join("src"), &mut files);
        }
    }
    assert!(files.len() > 50, "{} source files found", files.len());
    let allowed = Path::new("io/src/shared.rs");
    let offenders: Vec<String> = files
        .iter()
        .filter(|f| !f.ends_with(allowed))
        .filter(|f| std::fs::read_to_string(f).unwrap().contains("CARGO_MANIFEST_DIR"))
        .map(|f| f.display().to_string())
        .collect();
    assert!(offenders.is_empty(), "CARGO_MANIFEST_DIR read at run time in: {offenders:?}");
}
