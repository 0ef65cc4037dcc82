//! `nevstereo run` on TIFF photos: the JPEG photos of `multiview/lund_door`, converted here to TIFF with the `image`
//! crate (every other one 16-bit), register through SfM exactly as the JPEGs do; `info` reads the folder; the SfM
//! flags reach COLMAP's command lines (`--mapper global` on COLMAP 3.8 is the clear error naming the version).
//!
//! The comparison stops after the `sfm` stage (`--until sfm`): the whole pipeline on these 12 photos at 400 px
//! took 1419 s (JPEG) and 1296 s (TIFF) on the 2 shared cores of a development machine (both registered 12 of 12
//! images; meshes of 44,436 and 45,548 vertices), too long for CI; the stages after SfM read the same PINHOLE
//! images and model whatever the input format was.

use std::path::Path;
use std::process::Command;

fn nevstereo(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_nevstereo")).arg("--quiet").args(args).env("RUST_LOG", "warn").output().unwrap()
}

fn os(s: &str) -> &std::ffi::OsStr {
    s.as_ref()
}

fn sfm_report(out: &Path) -> serde_json::Value {
    let p = out.join("01_sfm/sfm_report.json");
    serde_json::from_slice(&std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

/// The JPEGs of `src` as TIFFs in `dst`, the even-numbered ones 16-bit (`v * 257`, which reads back as `v`).
fn to_tiff(src: &Path, dst: &Path) -> usize {
    std::fs::create_dir_all(dst).unwrap();
    let mut jpgs: Vec<_> = std::fs::read_dir(src)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("jpg")))
        .collect();
    jpgs.sort();
    for (k, p) in jpgs.iter().enumerate() {
        let rgb = image::open(p).unwrap().into_rgb8();
        let name = dst.join(p.with_extension("tif").file_name().unwrap());
        if k % 2 == 0 {
            let wide = image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_fn(rgb.width(), rgb.height(), |x, y| {
                image::Rgb(rgb.get_pixel(x, y).0.map(|v| v as u16 * 257))
            });
            image::DynamicImage::ImageRgb16(wide).save(&name).unwrap();
        } else {
            rgb.save(&name).unwrap();
        }
    }
    jpgs.len()
}

#[test]
fn tiff_photos_of_lund_door_register_like_the_jpegs() {
    if !nevstereo_pipeline::sfm::colmap_available("colmap") {
        eprintln!("COLMAP not installed: skipping (CI installs it)");
        return;
    }
    let jpg = nevstereo_io::shared::shared_data("multiview/lund_door/images");
    let tmp = tempfile::tempdir().unwrap();
    let tif = tmp.path().join("tif");
    assert_eq!(to_tiff(&jpg, &tif), 12);
    // info reads the folder of TIFFs
    let out = nevstereo(&[os("info"), tif.as_os_str(), os("--json")]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let line = String::from_utf8_lossy(&out.stdout).lines().last().unwrap_or_default().to_string();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!((v["format"].as_str(), v["frames"].as_u64()), (Some("images"), Some(12)), "{v}");
    assert_eq!((v["width"].as_u64(), v["height"].as_u64()), (Some(1296), Some(1936)), "{v}");

    let mut registered = vec![];
    for (name, input) in [("jpg", &jpg), ("tif", &tif)] {
        let out_dir = tmp.path().join(format!("run_{name}"));
        let out = nevstereo(&[
            os("run"),
            input.as_os_str(),
            os("--out"),
            out_dir.as_os_str(),
            os("--preset"),
            os("test"),
            os("--set"),
            os("ingest.max_width=400"),
            os("--until"),
            os("sfm"),
        ]);
        assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
        let r = sfm_report(&out_dir);
        assert_eq!(r["images"], 12, "{name}: {r}");
        registered.push(r["registered"].as_u64().unwrap());
        // the undistorted images COLMAP wrote, one per registered image, named as the inputs
        let ext = if name == "tif" { "tif" } else { "JPG" };
        let n = std::fs::read_dir(out_dir.join("01_sfm/images"))
            .unwrap()
            .flatten()
            .filter(|e| e.path().extension().is_some_and(|e| e == ext))
            .count();
        assert_eq!(n as u64, registered[registered.len() - 1], "{name}");
    }
    // measured: 12 of 12 for both
    assert!(registered[0] >= 11, "the JPEGs registered {} of 12", registered[0]);
    assert_eq!(registered[1], registered[0], "TIFF registered {} of 12, JPEG {}", registered[1], registered[0]);
}

#[test]
fn sfm_flags_reach_the_configuration_and_fail_clearly() {
    let tmp = tempfile::tempdir().unwrap();
    let imgs = tmp.path().join("imgs");
    std::fs::create_dir_all(&imgs).unwrap();
    for k in 0..3 {
        image::RgbImage::from_fn(64, 48, |x, y| image::Rgb([(x * 4) as u8, (y * 5) as u8, (k * 80) as u8]))
            .save(imgs.join(format!("frame_{k:05}.png")))
            .unwrap();
    }
    // vocab-tree without a tree: the clear error, before COLMAP runs anything
    if nevstereo_pipeline::sfm::colmap_available("colmap") {
        let out = nevstereo(&[
            os("run"),
            imgs.as_os_str(),
            os("--out"),
            tmp.path().join("o1").as_os_str(),
            os("--preset"),
            os("test"),
            os("--sfm-matcher"),
            os("vocab-tree"),
            os("--until"),
            os("sfm"),
        ]);
        assert_eq!(out.status.code(), Some(1));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--sfm-matcher vocab-tree needs a vocabulary tree file: pass --vocab-tree PATH"), "{err}");
        let probe = nevstereo_pipeline::sfm::colmap::probe("colmap").unwrap();
        if !probe.global_mapper {
            let out = nevstereo(&[
                os("run"),
                imgs.as_os_str(),
                os("--out"),
                tmp.path().join("o2").as_os_str(),
                os("--preset"),
                os("test"),
                os("--mapper"),
                os("global"),
                os("--until"),
                os("sfm"),
            ]);
            assert_eq!(out.status.code(), Some(1));
            let err = String::from_utf8_lossy(&out.stderr);
            let want = format!("the installed COLMAP {} has none", probe.version);
            assert!(err.contains("needs COLMAP's global_mapper") && err.contains(&want), "{err}");
        }
    }
    // an unknown value is refused by the parser, listing the values
    let out = nevstereo(&[
        os("run"),
        imgs.as_os_str(),
        os("--out"),
        tmp.path().join("o3").as_os_str(),
        os("--mapper"),
        os("fast"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("incremental") && err.contains("global") && err.contains("hierarchical"), "{err}");
}
