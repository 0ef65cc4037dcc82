//! SO(3): exponential and logarithm maps, hat operator and the left Jacobian.

use nalgebra::{Matrix3, Vector3};

/// The skew-symmetric matrix `[w]_x` with `[w]_x v = w x v`.
pub fn hat(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// Inverse of [`hat`].
pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(m[(2, 1)] - m[(1, 2)], m[(0, 2)] - m[(2, 0)], m[(1, 0)] - m[(0, 1)]) * 0.5
}

/// Rodrigues' formula: rotation matrix of the axis-angle vector `w`.
pub fn exp(w: &Vector3<f64>) -> Matrix3<f64> {
    let th2 = w.norm_squared();
    let k = hat(w);
    let (a, b) = if th2 < 1e-10 {
        (1.0 - th2 / 6.0, 0.5 - th2 / 24.0)
    } else {
        let th = th2.sqrt();
        (th.sin() / th, (1.0 - th.cos()) / th2)
    };
    Matrix3::identity() + k * a + k * k * b
}

/// Axis-angle vector of a rotation matrix (angle in [0, pi]).
pub fn log(r: &Matrix3<f64>) -> Vector3<f64> {
    let s = vee(r); // sin(th) n
    let cos = ((r.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    // atan2 keeps full precision at small angles, where acos(cos) loses half the digits
    let th = s.norm().atan2(cos);
    if th < 1e-5 {
        // first order: R ~ I + [w]x, w = s th / sin(th)
        return s * (1.0 + th * th / 6.0);
    }
    if std::f64::consts::PI - th < 1e-3 {
        // near pi sin(th) -> 0: take the axis from the symmetric part, (R + R^T)/2 = cos I + (1 - cos) n n^T
        let m = ((r + r.transpose()) * 0.5 - Matrix3::identity() * cos) / (1.0 - cos);
        let mut best = 0;
        for i in 1..3 {
            if m[(i, i)] > m[(best, best)] {
                best = i;
            }
        }
        let mut n = Vector3::new(m[(0, best)], m[(1, best)], m[(2, best)]);
        n.normalize_mut();
        // the sign from the antisymmetric part (sin(th) n)
        if s.dot(&n) < 0.0 {
            n = -n;
        }
        return n * th;
    }
    s * (th / th.sin())
}

/// Left Jacobian of SO(3): `J(w) = I + (1-cos)/th^2 [w] + (th - sin)/th^3 [w]^2`.
pub fn left_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
    let th2 = w.norm_squared();
    let k = hat(w);
    let (a, b) = if th2 < 1e-10 {
        (0.5 - th2 / 24.0, 1.0 / 6.0 - th2 / 120.0)
    } else {
        let th = th2.sqrt();
        ((1.0 - th.cos()) / th2, (th - th.sin()) / (th2 * th))
    };
    Matrix3::identity() + k * a + k * k * b
}

/// Inverse of the left Jacobian of SO(3).
pub fn left_jacobian_inv(w: &Vector3<f64>) -> Matrix3<f64> {
    let th2 = w.norm_squared();
    let k = hat(w);
    let c = if th2 < 1e-10 {
        1.0 / 12.0 + th2 / 720.0
    } else {
        let th = th2.sqrt();
        1.0 / th2 - (1.0 + th.cos()) / (2.0 * th * th.sin())
    };
    Matrix3::identity() - k * 0.5 + k * k * c
}

/// Rotation matrix from a unit quaternion (w, x, y, z), Hamilton convention (as COLMAP).
pub fn from_quaternion(w: f64, x: f64, y: f64, z: f64) -> Matrix3<f64> {
    let n = (w * w + x * x + y * y + z * z).sqrt();
    let (w, x, y, z) = (w / n, x / n, y / n, z / n);
    Matrix3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}

/// Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix.
pub fn to_quaternion(r: &Matrix3<f64>) -> [f64; 4] {
    let q = nalgebra::UnitQuaternion::from_matrix(r);
    let mut v = [q.w, q.i, q.j, q.k];
    if v[0] < 0.0 {
        v.iter_mut().for_each(|c| *c = -*c);
    }
    v
}

/// Projects a near-rotation matrix onto SO(3) (SVD, determinant fixed to +1).
pub fn orthonormalize(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    u * d * vt
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_inverts_exp_at_every_angle_including_near_pi() {
        let axes = [Vector3::new(1.0, 2.0, -0.5), Vector3::new(-0.3, 0.1, 0.9), Vector3::new(0.0, 0.0, 1.0)];
        let angles = [
            0.0,
            1e-9,
            1e-6,
            1e-5,
            3e-5,
            1e-3,
            0.5,
            2.0,
            3.0,
            3.1405,
            std::f64::consts::PI - 1e-4,
            std::f64::consts::PI - 1e-7,
        ];
        for a in axes {
            let n = a.normalize();
            for &th in &angles {
                let w = n * th;
                let back = log(&exp(&w));
                assert!(
                    (back - w).norm() < 1e-9 * (1.0 + th),
                    "th = {th}: |log(exp(w)) - w| = {:e}",
                    (back - w).norm()
                );
            }
        }
        // exactly pi: the axis up to sign
        let w = Vector3::new(0.0, 0.6, 0.8) * std::f64::consts::PI;
        let back = log(&exp(&w));
        assert!((back - w).norm() < 1e-9 || (back + w).norm() < 1e-9);
    }

    #[test]
    fn left_jacobian_matches_finite_differences() {
        // exp(w + dw) ~ exp(J(w) dw) exp(w)
        for w in [Vector3::new(0.3, -0.2, 0.5), Vector3::new(1e-7, 0.0, 2e-7), Vector3::new(2.0, 1.0, -0.5)] {
            let j = left_jacobian(&w);
            let h = 1e-6;
            for k in 0..3 {
                let mut e = Vector3::zeros();
                e[k] = h;
                let d = (log(&(exp(&(w + e)) * exp(&w).transpose())) - log(&(exp(&(w - e)) * exp(&w).transpose())))
                    / (2.0 * h);
                assert!((d - j.column(k)).norm() < 1e-7, "column {k}: {d:?} vs {:?}", j.column(k));
            }
            assert!((left_jacobian_inv(&w) * j - Matrix3::identity()).abs().max() < 1e-10);
        }
    }

    #[test]
    fn quaternion_round_trip() {
        for w in [Vector3::new(0.3, -0.2, 0.5), Vector3::new(0.0, 3.1, 0.1)] {
            let r = exp(&w);
            let q = to_quaternion(&r);
            assert!(q[0] >= 0.0);
            assert!((from_quaternion(q[0], q[1], q[2], q[3]) - r).abs().max() < 1e-14);
        }
    }
}
