//! SE(3) and Sim(3): exp/log round trips, adjoints and point Jacobians against finite differences, Umeyama.

use nalgebra::{Matrix4, Vector3, Vector6};
use nevstereo_geom::{Pose, Sim3, Vector7, so3, umeyama};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn rand_vec<const N: usize>(rng: &mut ChaCha8Rng, scale: f64) -> nalgebra::SVector<f64, N> {
    nalgebra::SVector::<f64, N>::from_fn(|_, _| rng.random_range(-scale..scale))
}

/// Tangent vectors of every size class: tiny, small, ordinary, near pi.
fn se3_samples(rng: &mut ChaCha8Rng) -> Vec<Vector6<f64>> {
    let mut v = vec![Vector6::zeros()];
    for scale in [1e-9, 1e-6, 1e-4, 1e-2, 0.5, 1.5] {
        for _ in 0..5 {
            v.push(rand_vec::<6>(rng, scale));
        }
    }
    let axis = Vector3::new(0.2, -0.7, 0.4).normalize() * (std::f64::consts::PI - 1e-6);
    v.push(Vector6::new(1.0, -2.0, 0.5, axis.x, axis.y, axis.z));
    v
}

fn sim3_samples(rng: &mut ChaCha8Rng) -> Vec<Vector7> {
    let mut out = vec![Vector7::zeros()];
    for x in se3_samples(rng) {
        for sigma in [0.0, 1e-10, 1e-5, 0.3, -1.2] {
            let mut v = Vector7::zeros();
            v.fixed_rows_mut::<6>(0).copy_from(&x);
            v[6] = sigma;
            out.push(v);
        }
    }
    out
}

fn mat_exp(m: &Matrix4<f64>) -> Matrix4<f64> {
    // scaling and squaring with a Taylor series: an independent reference for the closed forms
    let k = 10;
    let a = m / f64::powi(2.0, k);
    let mut term = Matrix4::identity();
    let mut sum = Matrix4::identity();
    for i in 1..30 {
        term = term * a / i as f64;
        sum += term;
    }
    for _ in 0..k {
        sum = sum * sum;
    }
    sum
}

#[test]
fn se3_exp_log_round_trip_and_matrix_exponential() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for xi in se3_samples(&mut rng) {
        let t = Pose::exp(&xi);
        let back = t.log();
        assert!((back - xi).norm() < 1e-9, "{xi:?} -> {back:?}");
        let mut g = Matrix4::zeros();
        g.fixed_view_mut::<3, 3>(0, 0).copy_from(&so3::hat(&Vector3::new(xi[3], xi[4], xi[5])));
        g.fixed_view_mut::<3, 1>(0, 3).copy_from(&Vector3::new(xi[0], xi[1], xi[2]));
        let d = (mat_exp(&g) - t.to_matrix()).abs().max();
        assert!(d < 1e-9, "exp differs from the matrix exponential by {d}");
    }
}

#[test]
fn sim3_exp_log_round_trip_and_matrix_exponential() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for xi in sim3_samples(&mut rng) {
        let t = Sim3::exp(&xi);
        let back = t.log();
        assert!((back - xi).norm() < 1e-9, "{xi:?} -> {back:?}");
        let mut g = Matrix4::zeros();
        g.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(so3::hat(&Vector3::new(xi[3], xi[4], xi[5])) + nalgebra::Matrix3::identity() * xi[6]));
        g.fixed_view_mut::<3, 1>(0, 3).copy_from(&Vector3::new(xi[0], xi[1], xi[2]));
        let d = (mat_exp(&g) - t.to_matrix()).abs().max();
        assert!(d < 1e-9 * (1.0 + t.s), "Sim3 exp differs from the matrix exponential by {d} at {xi:?}");
    }
}

#[test]
fn se3_adjoint_and_point_jacobian_by_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let h = 1e-6;
    for _ in 0..10 {
        let t = Pose::exp(&rand_vec::<6>(&mut rng, 1.0));
        let ad = t.adjoint();
        // algebraic identity at a finite xi
        let xi = rand_vec::<6>(&mut rng, 0.3);
        let lhs = t.compose(&Pose::exp(&xi)).compose(&t.inverse());
        assert!((lhs.log() - ad * xi).norm() < 1e-9);
        // derivative of log(T exp(h e_k) T^-1) at 0
        for k in 0..6 {
            let mut e = Vector6::zeros();
            e[k] = h;
            let f = |e: &Vector6<f64>| t.compose(&Pose::exp(e)).compose(&t.inverse()).log();
            let d = (f(&e) - f(&-e)) / (2.0 * h);
            assert!((d - ad.column(k)).norm() < 1e-7, "adjoint column {k}");
        }
        let p = rand_vec::<3>(&mut rng, 2.0);
        let j = Pose::point_jacobian(&p);
        for k in 0..6 {
            let mut e = Vector6::zeros();
            e[k] = h;
            let d = (Pose::exp(&e).transform_point(&p) - Pose::exp(&-e).transform_point(&p)) / (2.0 * h);
            assert!((d - j.column(k)).norm() < 1e-7, "point Jacobian column {k}");
        }
        // retract is the left increment
        assert!((t.retract(&xi).to_matrix() - Pose::exp(&xi).to_matrix() * t.to_matrix()).abs().max() < 1e-12);
    }
}

#[test]
fn sim3_adjoint_and_point_jacobian_by_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let h = 1e-6;
    for _ in 0..10 {
        let t = Sim3::exp(&rand_vec::<7>(&mut rng, 1.0));
        let ad = t.adjoint();
        let xi = rand_vec::<7>(&mut rng, 0.3);
        let lhs = t.compose(&Sim3::exp(&xi)).compose(&t.inverse());
        assert!((lhs.log() - ad * xi).norm() < 1e-9, "T exp(xi) T^-1 = exp(Ad xi)");
        for k in 0..7 {
            let mut e = Vector7::zeros();
            e[k] = h;
            let f = |e: &Vector7| t.compose(&Sim3::exp(e)).compose(&t.inverse()).log();
            let d = (f(&e) - f(&-e)) / (2.0 * h);
            assert!((d - ad.column(k)).norm() < 1e-7, "adjoint column {k}");
        }
        let p = rand_vec::<3>(&mut rng, 2.0);
        let j = Sim3::point_jacobian(&p);
        for k in 0..7 {
            let mut e = Vector7::zeros();
            e[k] = h;
            let d = (Sim3::exp(&e).transform_point(&p) - Sim3::exp(&-e).transform_point(&p)) / (2.0 * h);
            assert!((d - j.column(k)).norm() < 1e-7, "point Jacobian column {k}");
        }
        let m = t.to_matrix() * t.inverse().to_matrix();
        assert!((m - Matrix4::identity()).abs().max() < 1e-12);
    }
}

#[test]
fn umeyama_recovers_a_known_similarity() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let truth = Sim3::exp(&Vector7::from_column_slice(&[0.5, -1.0, 2.0, 0.3, -0.8, 1.9, 0.7]));
    let src: Vec<Vector3<f64>> = (0..50).map(|_| rand_vec::<3>(&mut rng, 3.0)).collect();
    let dst: Vec<Vector3<f64>> = src.iter().map(|p| truth.transform_point(p)).collect();
    let est = umeyama(&src, &dst, true).unwrap();
    assert!((est.s - truth.s).abs() < 1e-10, "scale {} vs {}", est.s, truth.s);
    assert!((est.r - truth.r).abs().max() < 1e-10);
    assert!((est.t - truth.t).norm() < 1e-9);
    // with noise: still close
    let noisy: Vec<Vector3<f64>> = dst.iter().map(|p| p + rand_vec::<3>(&mut rng, 1e-3)).collect();
    let est = umeyama(&src, &noisy, true).unwrap();
    assert!((est.s / truth.s - 1.0).abs() < 1e-3 && (est.r - truth.r).abs().max() < 1e-3);
    // SE(3) alignment of a rigidly moved set, including a reflection-prone planar configuration
    let rigid = Pose::exp(&Vector6::new(1.0, 2.0, 3.0, -0.4, 0.2, 2.5));
    let planar: Vec<Vector3<f64>> = (0..20).map(|i| Vector3::new(i as f64 % 5.0, (i / 5) as f64, 0.0)).collect();
    let moved: Vec<Vector3<f64>> = planar.iter().map(|p| rigid.transform_point(p)).collect();
    let est = umeyama(&planar, &moved, false).unwrap();
    assert_eq!(est.s, 1.0);
    assert!((est.r - rigid.r).abs().max() < 1e-10 && est.r.determinant() > 0.0);
    assert!((est.t - rigid.t).norm() < 1e-9);
    // degenerate inputs are errors, not panics
    assert!(umeyama(&src[..2], &dst[..2], true).is_err());
    assert!(umeyama(&[Vector3::zeros(); 5], &dst[..5], true).is_err());
    let mut nan = dst[..5].to_vec();
    nan[3].y = f64::NAN;
    assert!(umeyama(&src[..5], &nan, true).is_err(), "NaN input is an error, not a panic");
}
