//! Pose metrics: ATE after Umeyama Sim(3) and SE(3) alignment (as `evo_ape -as` / `evo_ape -a`), RPE
//! (consecutive frames, after the Sim(3) alignment, as `evo_rpe -as --delta 1`), per-view rotation error and
//! AUC@30 of the pairwise max(rotation, translation-direction) angular error (VGGT's evaluation).

use crate::{EvalError, Result};
use nalgebra::Vector3;
use nevstereo_geom::{Pose, Sim3, umeyama};
use serde::{Deserialize, Serialize};

/// Pose metrics; distances in the GT's unit, angles in degrees, AUC in [0, 1].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseMetrics {
    /// RMSE of camera centres after Sim(3) alignment of the prediction to the GT.
    pub ate_sim3: f64,
    /// RMSE of camera centres after SE(3) alignment.
    pub ate_se3: f64,
    /// Scale of the Sim(3) alignment.
    pub sim3_scale: f64,
    /// RMSE of the relative translation error between consecutive frames (after Sim(3) alignment).
    pub rpe_trans: f64,
    /// RMSE of the relative rotation error between consecutive frames, degrees.
    pub rpe_rot: f64,
    /// Mean rotation error per view after alignment, degrees.
    pub rot_err_mean: f64,
    /// Median rotation error per view after alignment, degrees.
    pub rot_err_median: f64,
    /// Rotation error of each view after alignment, degrees.
    pub rot_err: Vec<f64>,
    /// Area under the accuracy curve of the pairwise max(rotation, translation-direction) error up to 30
    /// degrees, 1-degree bins.
    pub auc_30: f64,
    /// Number of views.
    pub n_views: usize,
}

fn angle_deg(p: &Pose, q: &Pose) -> f64 {
    p.rotation_angle_to(q).to_degrees()
}

/// Angle in degrees between two directions (0 when either is zero).
fn dir_angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let (na, nb) = (a.norm(), b.norm());
    if na < 1e-12 || nb < 1e-12 {
        return 0.0;
    }
    (a.dot(b) / (na * nb)).clamp(-1.0, 1.0).acos().to_degrees()
}

/// The pairwise relative-pose errors of all pairs i < j: max(rotation error, translation-direction error
/// with the sign ambiguity removed), degrees. Relative poses are `T_i^-1 T_j` (gauge invariant).
pub fn pairwise_errors(pred: &[Pose], gt: &[Pose]) -> Vec<f64> {
    let mut out = Vec::with_capacity(pred.len() * pred.len().saturating_sub(1) / 2);
    for i in 0..pred.len() {
        for j in i + 1..pred.len() {
            let rp = pred[i].inverse().compose(&pred[j]);
            let rg = gt[i].inverse().compose(&gt[j]);
            let er = angle_deg(&rp, &rg);
            let et = dir_angle_deg(&rp.t, &rg.t);
            let et = et.min((180.0 - et).abs());
            out.push(er.max(et));
        }
    }
    out
}

/// AUC of the errors up to `max_deg` with 1-degree bins (as numpy: mean of the cumulative histogram).
pub fn auc(errors: &[f64], max_deg: usize) -> f64 {
    if errors.is_empty() || max_deg == 0 {
        return f64::NAN;
    }
    let mut hist = vec![0usize; max_deg];
    for &e in errors {
        // np.histogram bins [0,1), [1,2), ..., [max-1, max] (last edge inclusive)
        if !(0.0..=max_deg as f64).contains(&e) {
            continue;
        }
        let b = (e.floor() as usize).min(max_deg - 1);
        hist[b] += 1;
    }
    let n = errors.len() as f64;
    let mut cum = 0.0;
    let mut s = 0.0;
    for h in hist {
        cum += h as f64 / n;
        s += cum;
    }
    s / max_deg as f64
}

/// Root mean square.
fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// All pose metrics of `pred` against `gt` (same order, camera-to-world, at least 3 views).
pub fn pose_metrics(pred: &[Pose], gt: &[Pose]) -> Result<PoseMetrics> {
    if pred.len() != gt.len() {
        return Err(EvalError::Size { what: "pose count".into(), a: pred.len().to_string(), b: gt.len().to_string() });
    }
    if pred.len() < 3 {
        return Err(EvalError::Invalid(format!("pose metrics need at least 3 views, got {}", pred.len())));
    }
    if let Some(i) = pred.iter().chain(gt).position(|p| !p.is_finite()) {
        return Err(EvalError::Invalid(format!("pose {i} is not finite")));
    }
    let cp: Vec<Vector3<f64>> = pred.iter().map(|p| p.t).collect();
    let cg: Vec<Vector3<f64>> = gt.iter().map(|p| p.t).collect();
    let align = |scale: bool| -> Result<Sim3> {
        umeyama(&cp, &cg, scale).map_err(|e| EvalError::Invalid(format!("trajectory alignment failed: {e}")))
    };
    let (s3, se3) = (align(true)?, align(false)?);
    let ate = |s: &Sim3| rms(&cp.iter().zip(&cg).map(|(p, g)| (s.transform_point(p) - g).norm()).collect::<Vec<_>>());
    let aligned: Vec<Pose> = pred.iter().map(|p| s3.transform_pose(p)).collect();
    let (mut rt, mut rr) = (Vec::new(), Vec::new());
    for k in 0..pred.len() - 1 {
        let dp = aligned[k].inverse().compose(&aligned[k + 1]);
        let dg = gt[k].inverse().compose(&gt[k + 1]);
        let e = dg.inverse().compose(&dp);
        rt.push(e.t.norm());
        rr.push(e.rotation_angle_to(&Pose::identity()).to_degrees());
    }
    let rot_err: Vec<f64> = aligned.iter().zip(gt).map(|(a, g)| angle_deg(a, g)).collect();
    Ok(PoseMetrics {
        ate_sim3: ate(&s3),
        ate_se3: ate(&se3),
        sim3_scale: s3.s,
        rpe_trans: rms(&rt),
        rpe_rot: rms(&rr),
        rot_err_mean: crate::mean(&rot_err),
        rot_err_median: crate::median(&rot_err),
        rot_err,
        auc_30: auc(&pairwise_errors(pred, gt), 30),
        n_views: pred.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector6;

    fn circle(n: usize) -> Vec<Pose> {
        (0..n)
            .map(|i| {
                let a = i as f64 * 0.4;
                let xi = Vector6::new(2.0 * a.cos(), 2.0 * a.sin(), 0.3 * a, 0.1 * a, a, 0.05);
                Pose::exp(&xi)
            })
            .collect()
    }

    #[test]
    fn sim3_transformed_trajectory_has_zero_error() {
        let gt = circle(12);
        let s = Sim3::new(2.5, nevstereo_geom::so3::exp(&Vector3::new(0.3, -0.2, 1.0)), Vector3::new(1.0, -4.0, 2.0));
        let pred: Vec<Pose> = gt.iter().map(|p| s.transform_pose(p)).collect();
        let m = pose_metrics(&pred, &gt).unwrap();
        assert!(m.ate_sim3 < 1e-9 && m.rpe_trans < 1e-9 && m.rpe_rot < 1e-6, "{m:?}");
        assert!((m.sim3_scale - 1.0 / 2.5).abs() < 1e-9);
        assert!(m.rot_err_mean < 1e-6);
        assert!((m.auc_30 - 1.0).abs() < 1e-12);
        // SE(3) alignment cannot undo the scale
        assert!(m.ate_se3 > 0.1);
    }

    #[test]
    fn known_offset_gives_known_ate() {
        // centres displaced by +d and -d alternately along z (perpendicular to the plane of the circle
        // with z-rotation only): the best alignment cannot remove it, ATE = d
        let gt: Vec<Pose> = (0..16)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 16.0;
                Pose::new(nevstereo_geom::so3::exp(&Vector3::new(0.0, 0.0, a)), Vector3::new(a.cos(), a.sin(), 0.0))
            })
            .collect();
        let d = 0.01;
        let pred: Vec<Pose> = gt
            .iter()
            .enumerate()
            .map(|(i, p)| Pose::new(p.r, p.t + Vector3::new(0.0, 0.0, if i % 2 == 0 { d } else { -d })))
            .collect();
        let m = pose_metrics(&pred, &gt).unwrap();
        assert!((m.ate_se3 - d).abs() < 1e-6, "{m:?}");
        assert!((m.ate_sim3 - d).abs() < 1e-4, "{m:?}");
        // consecutive relative translation error is 2d
        assert!((m.rpe_trans - 2.0 * d).abs() < 1e-4, "{m:?}");
        assert!(m.rpe_rot < 1e-6);
    }

    #[test]
    fn auc_bins() {
        // errors 0.5 (bin 0) and 10.5 (bin 10): cumulative 0.5 for bins 0..9, 1.0 for 10..29
        let a = auc(&[0.5, 10.5], 30);
        assert!((a - (10.0 * 0.5 + 20.0) / 30.0).abs() < 1e-12);
        assert_eq!(auc(&[45.0], 30), 0.0);
    }

    #[test]
    fn bad_input() {
        let gt = circle(5);
        assert!(pose_metrics(&gt[..4], &gt).unwrap_err().to_string().contains("pose count"));
        assert!(pose_metrics(&gt[..2], &gt[..2]).unwrap_err().to_string().contains("at least 3"));
    }
}
