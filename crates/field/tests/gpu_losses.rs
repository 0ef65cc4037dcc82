//! The GPU twins of proposal resampling and of the losses (colour, distortion, interlevel) against their CPU
//! twins, both run through the [`Backend`] seam (the CPU side calls the real CPU functions per ray) on random
//! rays with the awkward cases mixed in: empty and non-finite weights, zero-width intervals, clipped ends.
//!
//! Tolerances (see gpu_kernels.rs and ../shared/notes/wgpu-on-lavapipe.md): these kernels run the CPU's
//! loops in the CPU's order without atomics, so they are elementwise results: within 1e-6 of the magnitude of
//! their terms (bit-exact on lavapipe; a real GPU may contract to FMA or round divisions and `sqrt` within a
//! few ulp). Resampling under a non-trivial anneal uses `pow`, which a GPU need not round as the CPU does: 1e-5.

use nevstereo_field::backend::gpu::{self, Gpu};
use nevstereo_field::backend::{Backend, Cpu};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn device(name: &str) -> Option<&'static Gpu> {
    let g = gpu::gpu_for_test(name)?;
    eprintln!("{name}: adapter {} ({:?}, {:?})", g.info.name, g.info.backend, g.info.device_type);
    Some(g)
}

/// Sorted edges in [0, 1] for `rays` rays of `n` intervals, some intervals of zero width.
fn edges(rng: &mut ChaCha8Rng, rays: usize, n: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(rays * (n + 1));
    for r in 0..rays {
        let mut v: Vec<f32> = (0..n - 1).map(|_| rng.random_range(0.0..1.0)).collect();
        if r % 5 == 0 {
            v[0] = v[1]; // a zero-width interval
        }
        v.push(0.0);
        v.push(1.0);
        v.sort_by(|a, b| a.total_cmp(b));
        out.extend(v);
    }
    out
}

/// Weights for `rays` rays of `n` intervals: mostly positive, with zeros, all-zero rays and one infinite.
fn weights(rng: &mut ChaCha8Rng, rays: usize, n: usize, lo: f32) -> Vec<f32> {
    (0..rays * n)
        .map(|i| match ((i / n) % 17, i % n) {
            (0, _) => 0.0,
            (1, 3) => f32::INFINITY,
            (1, _) => 0.1,
            _ => {
                if rng.random_range(0.0..1.0) < 0.2 {
                    0.0
                } else {
                    rng.random_range(lo..0.3)
                }
            }
        })
        .collect()
}

/// The worst |got - want| / tol(i) and its index (NaN counts as a failure); passes when <= 1.
fn worst(got: &[f32], want: &[f32], tol: impl Fn(usize) -> f64) -> (f64, usize) {
    assert_eq!(got.len(), want.len());
    let mut w = (0.0f64, 0usize);
    for i in 0..got.len() {
        let r = (got[i] as f64 - want[i] as f64).abs() / tol(i);
        if r > w.0 || r.is_nan() {
            w = (r, i);
        }
    }
    w
}

fn resample<B: Backend>(
    b: &B,
    rays: usize,
    (m, n): (usize, usize),
    s: &[f32],
    w: &[f32],
    anneal: f32,
    jitter: &[f32],
) -> Result<Vec<f32>, B::Error> {
    let (sb, wb, jb) = (b.upload("s", s)?, b.upload("w", w)?, b.upload("jitter", jitter)?);
    let mut out = b.zeros::<f32>("edges", rays * (n + 1))?;
    b.sample_intervals(rays, m, n, &sb, &wb, anneal, &jb, &mut out)?;
    b.read(&out)
}

#[test]
fn resampling_matches_cpu() {
    let Some(g) = device("resampling_matches_cpu") else { return };
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    for (rays, m, n) in [(4096usize, 64usize, 32usize), (1024, 32, 64), (512, 8, 1)] {
        let s = edges(&mut rng, rays, m);
        let w = weights(&mut rng, rays, m, 0.02);
        let jitter: Vec<f32> = (0..rays).map(|r| if r % 7 == 0 { 0.5 } else { rng.random_range(0.0..1.0) }).collect();
        for anneal in [1.0f32, 0.0, 0.37] {
            let want = resample(&Cpu, rays, (m, n), &s, &w, anneal, &jitter).unwrap();
            let got = resample(g, rays, (m, n), &s, &w, anneal, &jitter).unwrap();
            assert!(want.iter().all(|v| (0.0..=1.0).contains(v)), "CPU edges outside [0, 1]");
            let tol = if anneal == 0.37 { 1e-5 } else { 1e-6 };
            let (wr, i) = worst(&got, &want, |_| tol);
            eprintln!("resample {rays} rays {m} -> {n}, anneal {anneal}: worst {wr:.3} of the tolerance {tol:e}");
            assert!(wr <= 1.0, "edge {i} (ray {}): gpu {} cpu {}", i / (n + 1), got[i], want[i]);
            // the rays whose weights sum to infinity or to zero fall back to uniform sampling on both
            let r = 17 + 1;
            assert!(want[r * (n + 1)..(r + 1) * (n + 1)].windows(2).all(|e| e[1] >= e[0]));
        }
    }
}

fn losses<B: Backend>(
    b: &B,
    rays: usize,
    (n, m): (usize, usize),
    (pred, target): (&[f32], &[f32]),
    (sn, wn, sp, wp): (&[f32], &[f32], &[f32], &[f32]),
) -> Result<[Vec<f32>; 6], B::Error> {
    let (pb, tb) = (b.upload("pred", pred)?, b.upload("target", target)?);
    let (mut g_rgb, mut l_rgb) = (b.zeros::<f32>("g_rgb", rays * 3)?, b.zeros::<f32>("rgb loss", rays * 2)?);
    b.rgb_losses(rays, &pb, &tb, 1e-3, 0.25, &mut g_rgb, &mut l_rgb)?;
    let (snb, wnb, spb, wpb) =
        (b.upload("s_nerf", sn)?, b.upload("w_nerf", wn)?, b.upload("s_prop", sp)?, b.upload("w_prop", wp)?);
    // gradients are added into: start from non-zero values
    let g0n: Vec<f32> = (0..rays * n).map(|i| (i % 7) as f32 * 0.01).collect();
    let g0m: Vec<f32> = (0..rays * m).map(|i| (i % 5) as f32 * 0.01).collect();
    let (mut g_d, mut l_d) = (b.upload("g_w nerf", &g0n)?, b.zeros::<f32>("distortion", rays)?);
    b.distortion(rays, n, &snb, &wnb, 0.5, &mut g_d, &mut l_d)?;
    let (mut g_i, mut l_i) = (b.upload("g_w prop", &g0m)?, b.zeros::<f32>("interlevel", rays)?);
    b.interlevel(rays, n, m, &snb, &wnb, &spb, &wpb, 0.03, f32::EPSILON, 0.5, &mut g_i, &mut l_i)?;
    Ok([b.read(&g_rgb)?, b.read(&l_rgb)?, b.read(&g_d)?, b.read(&l_d)?, b.read(&g_i)?, b.read(&l_i)?])
}

#[test]
fn losses_match_cpu() {
    let Some(g) = device("losses_match_cpu") else { return };
    let mut rng = ChaCha8Rng::seed_from_u64(32);
    let (rays, n, m) = (4096usize, 32usize, 64usize);
    let pred: Vec<f32> = (0..rays * 3).map(|_| rng.random_range(-0.2..1.2)).collect();
    let target: Vec<f32> =
        pred.iter().enumerate().map(|(i, p)| if i % 11 == 0 { *p } else { rng.random_range(0.0..1.0) }).collect();
    let sn = edges(&mut rng, rays, n);
    let sp = edges(&mut rng, rays, m);
    // finite weights only: the losses have no non-finite fallback (training refuses a non-finite step)
    let wn: Vec<f32> = weights(&mut rng, rays, n, 0.0).iter().map(|w| w.min(0.3)).collect();
    let wp: Vec<f32> = weights(&mut rng, rays, m, 0.0).iter().map(|w| w.min(0.3) * 0.2).collect();
    let input = (&sn[..], &wn[..], &sp[..], &wp[..]);
    let want = losses(&Cpu, rays, (n, m), (&pred, &target), input).unwrap();
    let got = losses(g, rays, (n, m), (&pred, &target), input).unwrap();
    let names = [
        "charbonnier gradient",
        "colour losses",
        "distortion gradient",
        "distortion",
        "interlevel gradient",
        "interlevel",
    ];
    // magnitudes of the terms: colour |r| + eps per channel; distortion 4 (sum w m + max s sum w) per ray plus
    // the gradient's start; interlevel the value itself and its ray's largest gradient (the cancellation in
    // the blurred CDF is amplified by 1 / (2 radius) and 1 / (w + eps) alike on both)
    let tot = |w: &[f32], s: &[f32], r: usize, k: usize| -> f64 {
        (0..k).map(|i| w[r * k + i] as f64 * (1.0 + s[r * (k + 1) + i + 1] as f64)).sum::<f64>()
    };
    for (j, name) in names.iter().enumerate() {
        let (wr, i) = match j {
            0 => worst(&got[0], &want[0], |i| 1e-6 * 0.25 + 1e-6 * want[0][i].abs() as f64),
            1 => worst(&got[1], &want[1], |i| 1e-6 * (want[1][i].abs() as f64 + 1e-3)),
            2 => worst(&got[2], &want[2], |i| 1e-6 * (0.5 * 4.0 * tot(&wn, &sn, i / n, n) + 0.07) + 1e-12),
            3 => worst(&got[3], &want[3], |r| 1e-6 * 4.0 * tot(&wn, &sn, r, n).powi(2) + 1e-12),
            4 => {
                let gmax: Vec<f64> = (0..rays)
                    .map(|r| want[4][r * m..(r + 1) * m].iter().fold(0.0f64, |a, v| a.max(v.abs() as f64)))
                    .collect();
                worst(&got[4], &want[4], |i| 1e-6 * (want[4][i].abs() as f64 + gmax[i / m]) + 1e-12)
            }
            _ => worst(&got[5], &want[5], |r| 1e-6 * want[5][r].abs() as f64 + 1e-12),
        };
        eprintln!("{name}: worst {wr:.3} of the tolerance");
        assert!(wr <= 1.0, "{name} [{i}]: gpu {} cpu {}", got[j][i], want[j][i]);
    }
    // the case exercises the kernels: losses and gradients that are not all zero
    for j in [2, 3, 4, 5] {
        let nz = want[j].iter().filter(|v| **v != 0.0).count();
        assert!(nz > want[j].len() / 4, "{}: only {nz} non-zero values", names[j]);
    }
}

#[test]
fn loss_and_resampling_arguments_are_checked() {
    let Some(g) = device("loss_and_resampling_arguments_are_checked") else { return };
    let s = g.upload("s", &[0.0f32, 0.5, 1.0]).unwrap();
    let w = g.upload("w", &[0.5f32, 0.5]).unwrap();
    let j = g.upload("jitter", &[0.5f32]).unwrap();
    let out = g.zeros::<f32>("short edges", 4).unwrap();
    let e = gpu::resample::sample_intervals(g, 1, 2, 4, &s, &w, 1.0, &j, &out).unwrap_err();
    assert!(e.to_string().contains("`short edges` holds 4 values, needs 5"), "{e}");
    let loss = g.zeros::<f32>("loss", 1).unwrap();
    let gw = g.zeros::<f32>("g", 2).unwrap();
    let e = gpu::losses::distortion(g, 2, 2, &s, &w, 1.0, &gw, &loss).unwrap_err();
    assert!(e.to_string().contains("`s` holds 3 values, needs 6"), "{e}");
}
