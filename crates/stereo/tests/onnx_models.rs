//! The ONNX path tested for real: tiny models built with the `onnx` Python package, whose output is a known
//! function of the inputs, run through ONNX Runtime (the installed `onnxruntime` wheel). Checks the 0..255 input
//! range, the NCHW channel order, padding to a multiple of 32 (the models fail otherwise) and cropping, the
//! fixed-size pad and resize paths (disparity scaled back), FP16 models and the CREStereo / RAFT-Stereo adapters.
//! Needs `python3` with `onnx` and `onnxruntime` (`pip install onnx onnxruntime`).

use nevstereo_geom::Image;
use nevstereo_stereo::{Adapter, Matcher, OnnxConfig, OnnxMatcher, PixelState};
use rand::{Rng, SeedableRng};
use std::path::Path;

/// disp = sum_k W[k] * channel_k(concat(left, right)) + B, inputs in 0..255.
const W: [f32; 6] = [0.02, 0.01, 0.005, 0.004, 0.002, 0.001];
const B: f32 = 1.0;

const BUILD: &str = r#"
import sys, numpy as np, onnx
from onnx import helper as h, TensorProto as T, numpy_helper as nh
out = sys.argv[1]
W = np.array([0.02, 0.01, 0.005, 0.004, 0.002, 0.001], np.float32)
def model(path, H='H', Wd='W', fp16=False, names=('left', 'right'), out_name='disp', channels=1, negate=False):
    ty = T.FLOAT16 if fp16 else T.FLOAT
    npty = np.float16 if fp16 else np.float32
    w = W.reshape(1, 6, 1, 1)
    b = np.array([1.0], np.float32)
    if negate:
        w, b = -w, -b
    if channels == 2:
        w = np.concatenate([w, np.zeros_like(w)], 0)
        b = np.array([b[0], 100.0], np.float32)
    inits = [nh.from_array(w.astype(npty), 'w'), nh.from_array(b.astype(npty), 'b')]
    nodes = [h.make_node('Concat', list(names), ['x'], axis=1),
             h.make_node('Conv', ['x', 'w', 'b'], ['y']),
             # only sizes divisible by 32 pass through these two
             h.make_node('SpaceToDepth', ['y'], ['s'], blocksize=32),
             h.make_node('DepthToSpace', ['s'], [out_name], blocksize=32)]
    g = h.make_graph(nodes, 'stereo', [h.make_tensor_value_info(n, ty, [1, 3, H, Wd]) for n in names],
                     [h.make_tensor_value_info(out_name, ty, [1, channels, H, Wd])], inits)
    m = h.make_model(g, opset_imports=[h.make_opsetid('', 16)])
    m.ir_version = 8
    onnx.checker.check_model(m)
    onnx.save(m, out + '/' + path)
model('fs_dyn.onnx')
model('fs_fixed.onnx', H=64, Wd=96)
model('fs_fp16.onnx', fp16=True)
model('cre.onnx', names=('input_left', 'input_right'), out_name='output', channels=2)
model('raft.onnx', names=('image1', 'image2'), out_name='flow_up', negate=True)
"#;

fn build_models(dir: &Path) {
    let out = std::process::Command::new("python3")
        .arg("-c")
        .arg(BUILD)
        .arg(dir)
        .output()
        .expect("python3 must be installed for this test");
    assert!(
        out.status.success(),
        "building the test models needs python3 with numpy and onnx (pip install onnx): {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn f(l: &[f32], r: &[f32]) -> f32 {
    let v = [l[0], l[1], l[2], r[0], r[1], r[2]];
    B + v.iter().zip(W).map(|(a, w)| a * 255.0 * w).sum::<f32>()
}

fn random_image(w: u32, h: u32, seed: u64) -> Image<f32> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let data = (0..w * h * 3).map(|_| rng.random::<f32>()).collect();
    Image::from_vec(w, h, 3, data).unwrap()
}

/// Checks the disparity against `expected(x, y)` where valid, and validity against `x - d >= 0`.
fn check(d: &nevstereo_stereo::Disparity, expected: impl Fn(u32, u32) -> f32, tol: f32, interior: u32) -> usize {
    let (w, h) = (d.width(), d.height());
    let mut checked = 0;
    for y in interior..h - interior {
        for x in interior..w - interior {
            let i = (y * w + x) as usize;
            let e = expected(x, y);
            if (x as f32) - e >= 0.5 {
                assert_eq!(d.state_at(i), PixelState::Valid, "({x}, {y}) expected valid, disparity {e}");
                let got = d.disp.data[i];
                assert!((got - e).abs() <= tol * e.abs().max(1.0), "({x}, {y}): got {got}, expected {e}");
                checked += 1;
            } else if (x as f32) - e < -0.5 {
                assert_eq!(d.state_at(i), PixelState::Invalid, "({x}, {y}) looks outside the right image");
            }
        }
    }
    checked
}

#[test]
fn onnx_models_follow_the_contract() {
    let dir = tempfile::tempdir().unwrap();
    build_models(dir.path());
    let cfg = OnnxConfig::default();

    // dynamic size, FoundationStereo names: 70x50 is padded to 96x64 (else SpaceToDepth fails), then cropped
    let (l, r) = (random_image(70, 50, 1), random_image(70, 50, 2));
    let m = OnnxMatcher::new(&dir.path().join("fs_dyn.onnx"), cfg.clone()).unwrap();
    assert_eq!(m.adapter(), Adapter::FoundationStereo);
    assert_eq!(m.fixed_size(), None);
    let d = m.compute(&l, &r, 32).unwrap();
    let n = check(&d, |x, y| f(l.pixel(x, y), r.pixel(x, y)), 1e-4, 0);
    assert!(n > 2000, "{n} pixels checked");

    // grey input: replicated to the three channels
    let g = Image::from_vec(70, 50, 1, l.data.chunks(3).map(|p| p[0]).collect()).unwrap();
    let dg = m.compute(&g, &g, 32).unwrap();
    check(&dg, |x, y| B + g.get(x, y, 0) * 255.0 * W.iter().sum::<f32>(), 1e-4, 0);

    // fixed 96x64 model, smaller pair: padded, exact
    let mf = OnnxMatcher::new(&dir.path().join("fs_fixed.onnx"), cfg.clone()).unwrap();
    assert_eq!(mf.fixed_size(), Some((64, 96)));
    let d = mf.compute(&l, &r, 32).unwrap();
    check(&d, |x, y| f(l.pixel(x, y), r.pixel(x, y)), 1e-4, 0);

    // fixed model, larger pair (192x128): resized to 96x64, disparity resized back and scaled by 192 / 96 = 2.
    // Linear ramps survive bilinear down- and up-sampling exactly away from the borders.
    let ramp = |w: u32, h: u32, a: [f32; 3], b: [f32; 3]| {
        let mut im = Image::new(w, h, 3);
        for y in 0..h {
            for x in 0..w {
                for c in 0..3 {
                    let v = a[c] * (x as f32 + 0.5) / w as f32 + b[c] * (y as f32 + 0.5) / h as f32;
                    im.set(x, y, c as u32, v.clamp(0.0, 1.0));
                }
            }
        }
        im
    };
    let (lr, rr) =
        (ramp(192, 128, [0.9, 0.3, 0.1], [0.05, 0.5, 0.8]), ramp(192, 128, [0.2, 0.6, 0.1], [0.3, 0.2, 0.7]));
    let d = mf.compute(&lr, &rr, 64).unwrap();
    let n = check(&d, |x, y| 2.0 * f(lr.pixel(x, y), rr.pixel(x, y)), 1e-3, 4);
    assert!(n > 10000, "{n} pixels checked");

    // FP16 model
    let mh = OnnxMatcher::new(&dir.path().join("fs_fp16.onnx"), cfg.clone()).unwrap();
    assert!(mh.is_fp16());
    let d = mh.compute(&l, &r, 32).unwrap();
    check(&d, |x, y| f(l.pixel(x, y), r.pixel(x, y)), 5e-3, 0);

    // CREStereo-style: positional inputs, channel 0 of a 2-channel output (channel 1 is 100 everywhere)
    let mc = OnnxMatcher::new(&dir.path().join("cre.onnx"), cfg.clone()).unwrap();
    assert_eq!(mc.adapter(), Adapter::CreStereo);
    let d = mc.compute(&l, &r, 32).unwrap();
    check(&d, |x, y| f(l.pixel(x, y), r.pixel(x, y)), 1e-4, 0);

    // RAFT-Stereo: the output is the x flow, minus the disparity
    let raft = OnnxConfig { adapter: Adapter::RaftStereo, ..cfg.clone() };
    let mr = OnnxMatcher::new(&dir.path().join("raft.onnx"), raft).unwrap();
    let d = mr.compute(&l, &r, 32).unwrap();
    check(&d, |x, y| f(l.pixel(x, y), r.pixel(x, y)), 1e-4, 0);

    // the FoundationStereo adapter refuses a model without its names
    let fs = OnnxConfig { adapter: Adapter::FoundationStereo, ..cfg.clone() };
    let e = OnnxMatcher::new(&dir.path().join("cre.onnx"), fs).unwrap_err().to_string();
    assert!(e.contains("'left', 'right'") && e.contains("'disp'"), "{e}");

    // bad pairs
    let e = m.compute(&l, &random_image(71, 50, 3), 32).unwrap_err().to_string();
    assert!(e.contains("differ in size"), "{e}");
    let e = m.compute(&l, &r, 0).unwrap_err().to_string();
    assert!(e.contains("must be positive"), "{e}");
}

#[test]
fn a_file_that_is_not_onnx_runtime_is_a_clear_error() {
    // `find_ort_library` accepts any existing file; loading a non-library must fail cleanly, not panic.
    // (Only meaningful when no library was loaded in this process before: each test binary is its own process,
    // and this file's other test may already have loaded the real one, in which case the bad path is ignored
    // with a warning and the model error below is what we see.)
    let dir = tempfile::tempdir().unwrap();
    let fake = dir.path().join("libonnxruntime.so.0");
    std::fs::write(&fake, b"not a library").unwrap();
    let model = dir.path().join("m.onnx");
    std::fs::write(&model, b"not a model").unwrap();
    let cfg = OnnxConfig { ort_lib: Some(fake.clone()), ..Default::default() };
    let e = OnnxMatcher::new(&model, cfg).unwrap_err().to_string();
    assert!((e.contains("cannot load") && e.contains("libonnxruntime.so.0")) || e.contains("cannot load model"), "{e}");
}
