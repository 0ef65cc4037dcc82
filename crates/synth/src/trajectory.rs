//! Camera trajectories: orbit, video-like sweep and forward-facing captures.

use crate::{SynthScene, Trajectory};
use nalgebra::{Matrix3, Vector3};
use nevstereo_geom::Pose;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// Camera-to-world pose (OpenCV axes) of a camera at `eye` looking at `target`, with `up` (world) pointing
/// up in the image. Falls back to another up vector when `up` is parallel to the viewing direction.
pub fn look_at(eye: &Vector3<f64>, target: &Vector3<f64>, up: &Vector3<f64>) -> Pose {
    let z = (target - eye).normalize();
    let mut x = z.cross(up);
    if x.norm() < 1e-9 {
        x = z.cross(&Vector3::new(0.0, 1.0, 0.0));
        if x.norm() < 1e-9 {
            x = z.cross(&Vector3::new(1.0, 0.0, 0.0));
        }
    }
    let x = x.normalize();
    let y = z.cross(&x);
    Pose::new(Matrix3::from_columns(&[x, y, z]), *eye)
}

impl SynthScene {
    /// `n_views` camera-to-world poses (OpenCV axes) looking at the scene's content; `seed` draws the
    /// phase and the small jitter of positions and targets.
    pub fn trajectory(&self, kind: Trajectory, n_views: usize, seed: u64) -> Vec<Pose> {
        let v = self.layout.view;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x007e_a10c);
        let up = Vector3::new(0.0, 0.0, 1.0);
        let phase = rng.random_range(0.0..2.0 * PI);
        let n = n_views.max(1) as f64;
        let r0 = v.orbit_radius;
        (0..n_views)
            .map(|i| {
                let fi = i as f64;
                match kind {
                    Trajectory::Orbit => {
                        let a = phase + 2.0 * PI * fi / n;
                        let r = r0 * (1.0 + rng.random_range(-0.05..0.05));
                        let z = v.orbit_height + r0 * rng.random_range(-0.05..0.05);
                        let eye = Vector3::new(v.target.x + r * a.cos(), v.target.y + r * a.sin(), z);
                        let tj = Vector3::new(
                            rng.random_range(-1.0..1.0),
                            rng.random_range(-1.0..1.0),
                            rng.random_range(-1.0..1.0),
                        );
                        look_at(&eye, &(v.target + tj * 0.02 * r0), &up)
                    }
                    Trajectory::Video => {
                        // 150 degrees of arc, smooth radius / height / target changes, sequential frames
                        let s = if n_views > 1 { fi / (n - 1.0) } else { 0.0 };
                        let a = phase + s * 150f64.to_radians();
                        let r = r0 * (1.0 + 0.08 * (2.0 * PI * s * 1.5).sin());
                        let z = v.orbit_height + 0.1 * r0 * (2.0 * PI * s * 2.0 + phase).sin();
                        let eye = Vector3::new(v.target.x + r * a.cos(), v.target.y + r * a.sin(), z);
                        let drift =
                            Vector3::new((2.0 * PI * s).sin(), (2.0 * PI * s).cos(), 0.3 * (PI * s).sin()) * 0.05 * r0;
                        look_at(&eye, &(v.target + drift), &up)
                    }
                    Trajectory::Forward => {
                        let fwd = (v.forward_target - v.forward_eye).normalize();
                        let right = fwd.cross(&up).normalize();
                        let upv = right.cross(&fwd);
                        let rho = ((fi + 0.5) / n).sqrt() * v.forward_spread;
                        let th = phase + fi * PI * (3.0 - 5f64.sqrt());
                        let along = rng.random_range(-0.2..0.2) * v.forward_spread;
                        let eye = v.forward_eye + right * (rho * th.cos()) + upv * (rho * th.sin()) + fwd * along;
                        look_at(&eye, &v.forward_target, &up)
                    }
                }
            })
            .collect()
    }
}
