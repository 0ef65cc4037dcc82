//! The pipeline with the 3DGS backbone (`--set backbone.kind=3dgs`) at the `test` preset's size on a tiny
//! synthetic tabletop with perturbed poses: the field stages train Gaussians (written as 3DGS PLY), the stereo
//! pairs, Mv-CG's photometric term and the held-out renders use them, and the metrics against the exact GT
//! meet bounds that untrained Gaussians do not.

use nevstereo_pipeline::{RunOptions, resolve, run};
use nevstereo_synth::SceneKind;
use nevstereo_synth::dataset::{DatasetConfig, write_dataset};

#[test]
fn pipeline_with_the_3dgs_backbone_meets_depth_and_nvs_bounds() {
    let t0 = std::time::Instant::now();
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    let dc = DatasetConfig {
        scene: SceneKind::Tabletop,
        views: 24,
        width: 64,
        height: 48,
        holdout: 8,
        seed: 3,
        pose_noise_deg: 1.0,
        pose_noise_rel: 0.01,
        ..Default::default()
    };
    write_dataset(&dc, &data, &|_| {}).unwrap();
    let cfg = resolve("test", None, &["backbone.kind=3dgs".into()]).unwrap();
    let out = tmp.path().join("out");
    let report = run(&data.join("noisy"), &out, &cfg, &RunOptions::default()).unwrap();
    assert_eq!(report.stages.len(), 11);
    // the Gaussians of both field stages, as 3DGS PLY that reads back; no field checkpoint
    for d in ["02_coarse_field", "07_refined_field"] {
        let g = nevstereo_gaussians::ply::read(&out.join(d).join("gaussians.ply")).unwrap();
        assert!(g.len() > 1000, "{d}: {} Gaussians", g.len());
        assert!(!out.join(d).join("field").exists());
    }
    assert!(out.join("gaussians.ply").is_file() && !out.join("field").exists());
    let mvcg = report.stages.iter().find(|s| s.name == "mvcg").unwrap();
    assert!(!mvcg.notes.iter().any(|n| n.contains("cannot differentiate")), "{:?}", mvcg.notes);
    let (m, _) = nevstereo_pipeline::evaluate::evaluate_run(&out, &data).unwrap();
    let f = |p: &str, k: &str| m[p][k].as_f64().unwrap_or_else(|| panic!("metric {p}.{k} missing: {m:?}"));
    eprintln!(
        "coarse NVS {:.2} dB, refined NVS {:.2} dB; depth AbsRel coarse {:.4} r1 {:.4} refined {:.4} final {:.4} \
         (valid {:.3}); {:.1} s",
        f("coarse_nvs", "psnr"),
        f("refined_nvs", "psnr"),
        f("coarse_depth", "absrel"),
        f("r1_stereo_depth", "absrel"),
        f("refined_field_depth", "absrel"),
        f("final_depth", "absrel"),
        f("final_depth", "valid_fraction"),
        t0.elapsed().as_secs_f64()
    );
    // Measured (18 Dec, loaded 2-core machine, 112 s): coarse NVS 17.25 dB, refined 19.70 dB; depth AbsRel coarse
    // 0.0534, R1 stereo 0.0670, refined 0.0585, final 0.0571 at a valid share of 0.982 (the field backbone's CI
    // case: 17.05 / 17.21 dB, R1 0.128, final 0.133). Untrained Gaussians render about 10 dB (tests of the
    // gaussians crate); a pose Jacobian or depth loss of the wrong sign would move the poses or the refined depth
    // away from the truth and fail the refined bounds.
    assert!(f("coarse_nvs", "psnr") > 15.5, "{m:?}");
    assert!(f("refined_nvs", "psnr") > 17.5, "{m:?}");
    assert!(f("coarse_depth", "absrel") < 0.075, "{m:?}");
    assert!(f("refined_field_depth", "absrel") < 0.08, "{m:?}");
    assert!(f("final_depth", "absrel") < 0.08 && f("final_depth", "valid_fraction") > 0.9, "{m:?}");
}
