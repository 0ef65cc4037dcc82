//! The fidelity matrix in its reduced CI form: `bench fidelity` on two scenes (tabletop and room) at 96x72 with
//! the `test` preset and perturbed poses, with bounds a regression cannot pass. The full matrix (six scenes, two
//! sizes, exact and perturbed poses, the cpu preset) is a benchmark (BENCHMARKS.md).

mod common;

use common::{bin, ok};

#[test]
fn the_reduced_fidelity_matrix_meets_its_bounds_in_every_cell() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("fid");
    let (stdout, _) = ok(bin()
        .args(["--quiet", "bench", "fidelity", "--scenes", "tabletop,room", "--sizes", "96x72"])
        .args(["--poses", "perturbed", "--views", "16", "--preset", "test", "--json", "--out"])
        .arg(&out));
    let v: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    let cells = v["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 2, "{v}");
    for c in cells {
        assert!(c["error"].is_null(), "cell failed: {c}");
        for p in
            ["coarse_depth", "r1_stereo_depth", "mvcg_depth", "completion_depth", "refined_field_depth", "final_depth"]
        {
            assert!(c["depth"][p]["absrel"].is_f64(), "{p} missing in {c}");
        }
    }
    let w = &v["worst"];
    let g = |k: &str| w[k].as_f64().unwrap_or_else(|| panic!("worst.{k} missing: {w}"));
    // measured on 18 Dec (K = 4 views, the confident-stereo rule with its 15% agreement test): final/refined
    // 0.989 (room; 1.043 without the agreement test, 1.945 with the paper's raw R2 stereo as the final depth)
    assert!(g("final_over_coarse") <= 0.7, "final depth AbsRel over the coarse field's: {w}");
    assert!(g("final_over_refined") <= 1.0, "final depth AbsRel over the refined field's own: {w}");
    assert!(g("final_valid") >= 0.95, "final depth valid share: {w}");
    assert!(g("psnr_gain") >= 0.0, "refined field's held-out PSNR over the coarse field's: {w}");
    assert!(g("ate_ratio") <= 1.0, "refined poses' ATE over the input's: {w}");
    assert!(g("mesh_f1") >= 0.35, "mesh F1 at 1%: {w}");
    assert_eq!(w["failed_cells"], 0);
    // the table and the JSON are kept beside the cells
    let table = std::fs::read_to_string(out.join("fidelity.md")).unwrap();
    assert!(table.contains("| tabletop | 96x72 | perturbed |") && table.contains("worst cell:"), "{table}");
}
