//! Small evaluation helpers for the Mv-CG tests and benchmark (pose error after Sim(3) alignment, AbsRel).
//! The project-wide metrics live in `nevstereo-eval`; these follow the same conventions (docs/method.md section 12).

use nevstereo_geom::{DepthMap, GeomError, Pose, Sim3, umeyama};
use serde::{Deserialize, Serialize};

/// Pose errors of an estimate against ground truth.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct PoseErrors {
    /// RMSE of camera centres after Umeyama Sim(3) alignment (as `evo_ape -as`).
    pub ate: f64,
    /// Mean rotation error (degrees) after the alignment's rotation.
    pub mean_rot_deg: f64,
}

/// ATE (Sim(3)-aligned) and mean rotation error of `est` against `gt`.
pub fn pose_errors(est: &[Pose], gt: &[Pose]) -> Result<PoseErrors, GeomError> {
    let src: Vec<_> = est.iter().map(|p| p.center()).collect();
    let dst: Vec<_> = gt.iter().map(|p| p.center()).collect();
    let s: Sim3 = umeyama(&src, &dst, true)?;
    let n = est.len() as f64;
    let ate = (src.iter().zip(&dst).map(|(a, b)| (s.transform_point(a) - b).norm_squared()).sum::<f64>() / n).sqrt();
    let rot = est.iter().zip(gt).map(|(e, g)| g.rotation_angle_to(&s.transform_pose(e)).to_degrees()).sum::<f64>() / n;
    Ok(PoseErrors { ate, mean_rot_deg: rot })
}

/// Sum of `|d - d_gt| / d_gt` and the pixel count over pixels where both are valid (and `mask`, when given, is true).
pub fn abs_rel_sum(pred: &DepthMap, gt: &DepthMap, mask: Option<&[bool]>) -> (f64, usize) {
    let mut s = 0.0;
    let mut n = 0;
    for (k, (&p, &g)) in pred.data.iter().zip(&gt.data).enumerate() {
        if DepthMap::valid_depth(p) && DepthMap::valid_depth(g) && mask.is_none_or(|m| m[k]) {
            s += ((p - g).abs() / g) as f64;
            n += 1;
        }
    }
    (s, n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector6;

    /// The metric of the true poses is zero, also when they are given in another frame and scale (a similarity
    /// of the whole trajectory), and a one-degree turn of every camera about its centre reads one degree.
    #[test]
    fn pose_errors_are_zero_up_to_a_similarity() {
        let gt: Vec<Pose> = (0..12)
            .map(|k| {
                let a = k as f64 * 0.5;
                Pose::exp(&Vector6::new(a.cos(), a.sin(), 0.1 * a.sin(), 0.2 * a.cos(), 0.3, a))
            })
            .collect();
        let s =
            Sim3::new(1.7, nevstereo_geom::so3::exp(&nalgebra::Vector3::new(0.3, -0.5, 1.1)), [0.4, -2.0, 0.7].into());
        let moved: Vec<Pose> = gt.iter().map(|p| s.transform_pose(p)).collect();
        let e = pose_errors(&moved, &gt).unwrap();
        assert!(e.ate < 1e-9 && e.mean_rot_deg < 1e-5, "{e:?}");
        let turn = nevstereo_geom::so3::exp(&nalgebra::Vector3::new(0.0, 1f64.to_radians(), 0.0));
        let turned: Vec<Pose> = gt.iter().map(|p| Pose { r: p.r * turn, t: p.t }).collect();
        let e = pose_errors(&turned, &gt).unwrap();
        assert!(e.ate < 1e-9 && (e.mean_rot_deg - 1.0).abs() < 1e-6, "{e:?}");
    }
}
