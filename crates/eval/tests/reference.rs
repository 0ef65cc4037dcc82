//! Metrics checked against independent implementations run as Python subprocesses on fixed inputs
//! written by the test: scikit-image (PSNR, SSIM), scipy (KS, Wasserstein), evo (ATE, RPE).
//! A test prints a clear SKIP message and returns when python3 or the package is missing (CI installs them:
//! `pip install numpy scipy scikit-image evo`).

use nalgebra::{Vector3, Vector6};
use nevstereo_eval::{dist, nvs, pose};
use nevstereo_geom::{Image, Pose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::process::Command;

/// Runs `script` with python3 in `dir`; `None` (after printing SKIP) when python3 or a module is missing.
fn python(dir: &Path, modules: &[&str], script: &str) -> Option<serde_json::Value> {
    let probe = format!("import {}", modules.join(", "));
    match Command::new("python3").arg("-c").arg(&probe).output() {
        Err(e) => {
            println!("SKIP: python3 not available ({e})");
            return None;
        }
        Ok(o) if !o.status.success() => {
            println!(
                "SKIP: python module(s) {} missing: {}",
                modules.join(", "),
                String::from_utf8_lossy(&o.stderr).lines().last().unwrap_or("")
            );
            return None;
        }
        Ok(_) => {}
    }
    let out = Command::new("python3").arg("-c").arg(script).current_dir(dir).output().expect("python3 runs");
    assert!(out.status.success(), "python reference failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    Some(serde_json::from_str(text.lines().last().expect("python printed JSON")).expect("valid JSON"))
}

fn write_lines(path: &Path, rows: impl Iterator<Item = String>) {
    std::fs::write(path, rows.collect::<Vec<_>>().join("\n") + "\n").unwrap();
}

#[test]
fn psnr_ssim_match_scikit_image() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (37u32, 29u32);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    // a smooth pattern plus noise, and a degraded copy
    let gt: Vec<f32> = (0..w * h * 3)
        .map(|i| {
            let (p, c) = (i / 3, i % 3);
            let (x, y) = ((p % w) as f32, (p / w) as f32);
            (0.5 + 0.3 * (x * 0.3 + c as f32).sin() * (y * 0.2).cos() + rng.random_range(-0.05..0.05)).clamp(0.0, 1.0)
        })
        .collect();
    let pred: Vec<f32> = gt.iter().map(|v| (v * 0.9 + 0.05 + rng.random_range(-0.08..0.08)).clamp(0.0, 1.0)).collect();
    write_lines(&dir.path().join("gt.txt"), gt.iter().map(|v| format!("{v:.9e}")));
    write_lines(&dir.path().join("pred.txt"), pred.iter().map(|v| format!("{v:.9e}")));
    let script = format!(
        r#"
import json, numpy as np
from skimage.metrics import peak_signal_noise_ratio, structural_similarity
g = np.loadtxt('gt.txt', dtype=np.float32).astype(np.float64).reshape({h}, {w}, 3)
p = np.loadtxt('pred.txt', dtype=np.float32).astype(np.float64).reshape({h}, {w}, 3)
psnr = peak_signal_noise_ratio(g, p, data_range=1.0)
ssim = structural_similarity(g, p, gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=1.0, channel_axis=2)
print(json.dumps({{"psnr": psnr, "ssim": ssim}}))
"#
    );
    let Some(r) = python(dir.path(), &["numpy", "skimage"], &script) else { return };
    let gi = Image::from_vec(w, h, 3, gt).unwrap();
    let pi = Image::from_vec(w, h, 3, pred).unwrap();
    let m = nvs::nvs_metrics(&pi, &gi).unwrap();
    let (rp, rs) = (r["psnr"].as_f64().unwrap(), r["ssim"].as_f64().unwrap());
    println!("psnr ours {} skimage {rp}; ssim ours {} skimage {rs}", m.psnr, m.ssim);
    assert!((m.psnr - rp).abs() < 1e-6, "PSNR {} vs scikit-image {rp}", m.psnr);
    assert!((m.ssim - rs).abs() < 1e-6, "SSIM {} vs scikit-image {rs}", m.ssim);
}

#[test]
fn ks_wasserstein_match_scipy() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let a: Vec<f64> = (0..37).map(|_| rng.random_range(0.0..1.0f64).powi(2) * 0.3).collect();
    // with ties (rounded values) and a different size
    let b: Vec<f64> = (0..53).map(|_| (rng.random_range(0.02..0.3f64) * 100.0).round() / 100.0).collect();
    write_lines(&dir.path().join("a.txt"), a.iter().map(|v| format!("{v:.17e}")));
    write_lines(&dir.path().join("b.txt"), b.iter().map(|v| format!("{v:.17e}")));
    let script = r#"
import json, numpy as np
from scipy.stats import ks_2samp, wasserstein_distance
a = np.loadtxt('a.txt'); b = np.loadtxt('b.txt')
print(json.dumps({"ks": ks_2samp(a, b).statistic, "w": wasserstein_distance(a, b),
                  "md": float(np.median(a) - np.median(b)), "sa": float(np.std(a)), "sb": float(np.std(b))}))
"#;
    let Some(r) = python(dir.path(), &["numpy", "scipy"], script) else { return };
    let s = dist::dist_stats(&a, &b).unwrap();
    println!("ours {s:?}\nscipy {r}");
    assert!((s.ks - r["ks"].as_f64().unwrap()).abs() < 1e-12);
    assert!((s.wasserstein - r["w"].as_f64().unwrap()).abs() < 1e-12);
    assert!((s.median_diff - r["md"].as_f64().unwrap()).abs() < 1e-12);
    assert!((s.std_a - r["sa"].as_f64().unwrap()).abs() < 1e-12);
    assert!((s.std_b - r["sb"].as_f64().unwrap()).abs() < 1e-12);
}

#[test]
fn ate_rpe_match_evo() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let n = 25;
    let gt: Vec<Pose> = (0..n)
        .map(|i| {
            let a = i as f64 * 0.25;
            Pose::exp(&Vector6::new(3.0 * a.cos(), 2.0 * a.sin(), 0.2 * a, 0.1 * a.sin(), a, 0.05 * a))
        })
        .collect();
    // prediction: GT in another similarity frame, with noise on positions and rotations
    let s = nevstereo_geom::Sim3::new(
        0.7,
        nevstereo_geom::so3::exp(&Vector3::new(0.2, 0.5, -0.3)),
        Vector3::new(1.0, 2.0, -1.0),
    );
    let pred: Vec<Pose> = gt
        .iter()
        .map(|p| {
            let noise = Vector6::from_fn(|k, _| rng.random_range(-1.0..1.0) * if k < 3 { 0.05 } else { 0.01 });
            s.transform_pose(&p.retract(&noise))
        })
        .collect();
    let rows = |ps: &[Pose]| {
        ps.iter()
            .map(|p| p.to_matrix().iter().map(|v| format!("{v:.17e}")).collect::<Vec<_>>().join(" "))
            .collect::<Vec<_>>()
    };
    // nalgebra iterates column-major: numpy reads each row with order='F'
    write_lines(&dir.path().join("gt.txt"), rows(&gt).into_iter());
    write_lines(&dir.path().join("pred.txt"), rows(&pred).into_iter());
    let script = r#"
import json, copy, numpy as np
from evo.core.trajectory import PoseTrajectory3D
from evo.core import metrics
def load(f):
    m = np.loadtxt(f)
    return [r.reshape(4, 4, order='F') for r in m]
g = load('gt.txt'); p = load('pred.txt')
ts = np.arange(len(g), dtype=float)
ref = PoseTrajectory3D(poses_se3=g, timestamps=ts)
out = {}
for key, scale in (("sim3", True), ("se3", False)):
    est = PoseTrajectory3D(poses_se3=p, timestamps=ts)
    est.align(ref, correct_scale=scale)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    out["ate_" + key] = ape.get_statistic(metrics.StatisticsType.rmse)
    if scale:
        for name, rel in (("rpe_trans", metrics.PoseRelation.translation_part), ("rpe_rot", metrics.PoseRelation.rotation_angle_deg)):
            rpe = metrics.RPE(rel, delta=1, delta_unit=metrics.Unit.frames, all_pairs=False)
            rpe.process_data((ref, est))
            out[name] = rpe.get_statistic(metrics.StatisticsType.rmse)
print(json.dumps(out))
"#;
    let Some(r) = python(dir.path(), &["numpy", "evo"], script) else { return };
    let m = pose::pose_metrics(&pred, &gt).unwrap();
    println!(
        "ours ate_sim3 {} ate_se3 {} rpe_trans {} rpe_rot {}\nevo {r}",
        m.ate_sim3, m.ate_se3, m.rpe_trans, m.rpe_rot
    );
    for (ours, key) in
        [(m.ate_sim3, "ate_sim3"), (m.ate_se3, "ate_se3"), (m.rpe_trans, "rpe_trans"), (m.rpe_rot, "rpe_rot")]
    {
        let theirs = r[key].as_f64().unwrap();
        assert!((ours - theirs).abs() < 1e-6 * (1.0 + theirs), "{key}: ours {ours} vs evo {theirs}");
    }
}
