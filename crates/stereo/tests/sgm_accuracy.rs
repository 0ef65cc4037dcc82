//! SGM accuracy on data with known ground truth: a synthetic pair (exact disparity) and the two real
//! Middlebury pairs of shared/data/stereo (bad-2 with invalid pixels counted as bad, EPE over valid pixels).

use nevstereo_geom::Image;
use nevstereo_io::image_io;
use nevstereo_stereo::{Disparity, Matcher, PixelState, Sgm, SgmConfig, synthetic_pair};

/// (bad-2 % of GT pixels with invalid predictions counted as bad, EPE over predicted pixels, invalid %).
fn score(pred: &Image<f32>, gt: &Image<f32>) -> (f64, f64, f64) {
    let (mut n, mut bad, mut inv, mut err) = (0usize, 0usize, 0usize, 0f64);
    for (&p, &g) in pred.data.iter().zip(&gt.data) {
        if !(g.is_finite() && g > 0.0) {
            continue;
        }
        n += 1;
        if !p.is_finite() {
            bad += 1;
            inv += 1;
            continue;
        }
        let e = (p - g).abs() as f64;
        err += e;
        bad += (e > 2.0) as usize;
    }
    (100.0 * bad as f64 / n as f64, err / (n - inv).max(1) as f64, 100.0 * inv as f64 / n as f64)
}

fn check_states(d: &Disparity) {
    for (i, (&v, &s)) in d.disp.data.iter().zip(&d.state.data).enumerate() {
        match d.state_at(i) {
            PixelState::Invalid => assert!(v.is_nan(), "invalid pixel {i} has value {v}"),
            _ => assert!(v.is_finite() && s > 0, "pixel {i} state {s} value {v}"),
        }
    }
}

#[test]
fn synthetic_pair_is_matched_to_sub_pixel_accuracy() {
    let p = synthetic_pair(320, 240, 64, 7);
    let d = Sgm::default().compute(&p.left, &p.right, 64).unwrap();
    check_states(&d);
    let (bad, epe, inv) = score(&d.to_image(false), &p.disp);
    eprintln!("synthetic raw: bad2 {bad:.2}% epe {epe:.3} invalid {inv:.1}%");
    // invalid = occlusions and the left border band (about 10% here); wrong valid pixels must be rare
    assert!(bad - inv < 1.0 && epe < 0.35 && inv < 14.0, "bad2 {bad} epe {epe} invalid {inv}");
    let (badf, epef, invf) = score(&d.to_image(true), &p.disp);
    eprintln!("synthetic filled: bad2 {badf:.2}% epe {epef:.3} invalid {invf:.1}%");
    assert!(badf < bad && invf == 0.0, "filled bad2 {badf} invalid {invf}");
}

#[test]
fn without_fill_nothing_is_marked_filled() {
    let p = synthetic_pair(160, 120, 32, 3);
    let d = Sgm::new(SgmConfig { fill: false, ..Default::default() }).compute(&p.left, &p.right, 32).unwrap();
    let (_, filled, invalid) = d.fractions();
    assert_eq!(filled, 0.0);
    assert!(invalid > 0.0, "occlusions and the left border must stay invalid");
    check_states(&d);
}

#[test]
fn sgm_is_deterministic_across_thread_counts() {
    let p = synthetic_pair(200, 100, 48, 11);
    let a = Sgm::default().compute(&p.left, &p.right, 48).unwrap();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let b = pool.install(|| Sgm::default().compute(&p.left, &p.right, 48).unwrap());
    assert_eq!(a.state.data, b.state.data);
    assert!(a.disp.data.iter().zip(&b.disp.data).all(|(x, y)| x == y || (x.is_nan() && y.is_nan())));
}

fn gt_png8(path: &std::path::Path) -> Image<f32> {
    let g = image_io::read_rgb8(path).unwrap();
    let data = g.data.chunks_exact(3).map(|p| if p[0] == 0 { f32::INFINITY } else { p[0] as f32 }).collect();
    Image::from_vec(g.width, g.height, 1, data).unwrap()
}

/// The targets of the stereo issue: better than OpenCV's StereoSGBM (bad-2 20.3% / 34.1%, EPE 1.10 / 1.73 px)
/// with a margin: bad-2 <= 16% / 27% with invalid pixels counted as bad, EPE <= OpenCV's.
#[test]
fn middlebury_pairs_beat_opencv_targets() {
    let root = nevstereo_io::shared::shared_data("stereo");
    let cases = [
        ("motorcycle", "motorcycle/motorcycle_left.png", "motorcycle/motorcycle_right.png", 80, 16.0, 1.10),
        ("aloe", "aloe/aloeL.jpg", "aloe/aloeR.jpg", 272, 27.0, 1.73),
    ];
    for (name, l, r, nd, max_bad, max_epe) in cases {
        let left = image_io::read_rgb(&root.join(l)).unwrap();
        let right = image_io::read_rgb(&root.join(r)).unwrap();
        let gt = if name == "aloe" {
            gt_png8(&root.join("aloe/aloeGT.png"))
        } else {
            image_io::read_pfm(&root.join("motorcycle/disp0GT.pfm")).unwrap()
        };
        let d = Sgm::default().compute(&left, &right, nd).unwrap();
        check_states(&d);
        let (bad, epe, inv) = score(&d.to_image(false), &gt);
        let (badf, epef, _) = score(&d.to_image(true), &gt);
        eprintln!(
            "{name}: valid only bad2 {bad:.2}% epe {epe:.3} invalid {inv:.1}%; filled bad2 {badf:.2}% epe {epef:.3}"
        );
        assert!(bad <= max_bad, "{name}: bad-2 {bad:.2}% > {max_bad}%");
        assert!(epe <= max_epe, "{name}: EPE {epe:.3} > {max_epe}");
        assert!(badf < bad, "{name}: filling must lower bad-2 ({badf} vs {bad})");
    }
}
