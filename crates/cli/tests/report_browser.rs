//! The report in a real browser: a small run's `report.html`, opened from disk in headless Chromium, has no console
//! error, a 3D canvas that is not blank, one frustum per view for the input and for the refined poses, and every
//! `<img>`/`<video>` loaded from an existing file; its screenshot is kept as `target/report-screenshot.png`.
//! Without Chromium the test fails when `CI` is set and is skipped (with a message) otherwise.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::{bin, ok};

/// Views of the tiny scene.
const VIEWS: usize = 24;

/// The Chromium binary: `NEVSTEREO_CHROMIUM`, else `chromium` or `chromium-browser` on the PATH.
fn chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("NEVSTEREO_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).flat_map(|d| ["chromium", "chromium-browser"].map(|n| d.join(n))).find(|p| p.is_file())
}

/// Runs headless Chromium (closed network, a fresh profile) with `args` on `url`; returns its standard output.
fn headless(chrome: &Path, profile: &Path, args: &[&str], url: &str) -> String {
    let o = Command::new(chrome)
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"])
        .args(["--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update"])
        .args(["--disable-sync", "--hide-scrollbars", "--window-size=1280,1800"])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .arg(url)
        .output()
        .unwrap_or_else(|e| panic!("running {}: {e}", chrome.display()));
    assert!(o.status.success(), "chromium failed: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The JSON the page's self-test wrote into `<pre id="selftest">` of the dumped DOM.
fn selftest(dom: &str) -> Value {
    let start = dom.rfind("<pre id=\"selftest\">").unwrap_or_else(|| panic!("no self-test in the page: {dom:.2000}"));
    let body = &dom[start + "<pre id=\"selftest\">".len()..];
    let body = &body[..body.find("</pre>").expect("an unclosed <pre>")];
    let text = body.replace("&lt;", "<").replace("&gt;", ">").replace("&quot;", "\"").replace("&amp;", "&");
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("the self-test is not JSON ({e}): {text}"))
}

#[test]
fn the_report_opens_from_disk_in_chromium_with_its_3d_view_and_every_picture() {
    let Some(chrome) = chromium() else {
        if std::env::var_os("CI").is_some() {
            panic!("chromium is not installed (CI is set; .ci/run installs the Debian package `chromium`)");
        }
        eprintln!("skipped: chromium is not installed (install Debian's `chromium` to run this test)");
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    ok(bin()
        .args(["--quiet", "synth", "--scene", "tabletop", "--views", &VIEWS.to_string(), "--width", "64"])
        .args(["--height", "48", "--seed", "3", "--pose-noise-deg", "1", "--pose-noise-rel", "0.01"])
        .args(["--holdout", "8", "--out"])
        .arg(&data));
    let out = tmp.path().join("run");
    ok(bin()
        .args(["--quiet", "run", "--preset", "test", "--set", "field.iters=200", "--gt"])
        .arg(&data)
        .arg("--out")
        .arg(&out)
        .arg(data.join("noisy")));
    let report = out.join("report.html");
    let html = std::fs::read_to_string(&report).unwrap();
    // self-contained: nothing fetched from a server
    for bad in ["src=\"http", "href=\"http", "url(http", "<link ", "import(", "fetch("] {
        assert!(!html.contains(bad), "report.html refers to {bad}");
    }

    let url = format!("file://{}#selftest", report.display());
    let dom = headless(&chrome, &tmp.path().join("profile1"), &["--virtual-time-budget=5000", "--dump-dom"], &url);
    let t = selftest(&dom);
    assert_eq!(t["errors"], Value::Array(vec![]), "console errors: {t}");
    let variance = t["canvas"]["variance"].as_f64().unwrap();
    assert!(variance > 20.0, "the 3D canvas is blank: luminance variance {variance} ({t})");
    assert_eq!(t["views"], VIEWS, "{t}");
    assert_eq!(t["frustaCount"], VIEWS, "input-pose frusta drawn: {t}");
    assert_eq!(t["refinedFrustaCount"], VIEWS, "refined-pose frusta drawn: {t}");
    let images = t["images"].as_array().unwrap();
    eprintln!(
        "report in Chromium: canvas luminance variance {variance:.1}, {} views, frusta {} input / {} refined, {} images \
         and {} videos loaded",
        t["views"],
        t["frustaCount"],
        t["refinedFrustaCount"],
        images.len(),
        t["videos"].as_array().map_or(0, |v| v.len())
    );
    // the 3D view's thumbnails and panel, and the per-view and held-out pictures
    assert!(images.len() > 2 * VIEWS, "only {} images: {t}", images.len());
    for img in images.iter().chain(t["videos"].as_array().unwrap()) {
        let src = img["src"].as_str().unwrap();
        assert!(img["ok"] == true, "{src} did not load");
        assert!(out.join(src).is_file(), "{src} is not a file beside the report");
    }

    let target = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target");
    std::fs::create_dir_all(&target).unwrap();
    let shot = target.join("report-screenshot.png");
    let _ = std::fs::remove_file(&shot);
    let shot_arg = format!("--screenshot={}", shot.display());
    headless(&chrome, &tmp.path().join("profile2"), &["--virtual-time-budget=5000", &shot_arg], &url);
    let png = image::open(&shot).unwrap_or_else(|e| panic!("{}: {e}", shot.display())).to_rgb8();
    assert_eq!(png.dimensions(), (1280, 1800));
    // the screenshot is not one flat colour
    let first = *png.get_pixel(0, 0);
    assert!(png.pixels().filter(|p| **p != first).count() > 10_000, "the screenshot is flat");
}
