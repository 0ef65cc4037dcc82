//! Development harness: SGM on the Middlebury pairs in shared/data/stereo, bad-2 / EPE (invalid counted as bad).
//! `cargo run --release -p nevstereo-stereo --example middlebury [-- CONFIG.json]`

use nevstereo_geom::Image;
use nevstereo_stereo::{Matcher, Sgm, SgmConfig};
use std::path::Path;

fn load_rgb(p: &Path) -> Image<f32> {
    let im = image::open(p).expect("image").to_rgb8();
    let (w, h) = im.dimensions();
    Image::from_vec(w, h, 3, im.into_raw().into_iter().map(|v| v as f32 / 255.0).collect()).unwrap()
}

fn read_pfm(p: &Path) -> Image<f32> {
    let b = std::fs::read(p).unwrap();
    let mut parts = Vec::new();
    let mut i = 0;
    while parts.len() < 4 {
        while b[i].is_ascii_whitespace() {
            i += 1;
        }
        let s = i;
        while !b[i].is_ascii_whitespace() {
            i += 1;
        }
        parts.push(String::from_utf8_lossy(&b[s..i]).to_string());
    }
    i += 1;
    let (w, h): (usize, usize) = (parts[1].parse().unwrap(), parts[2].parse().unwrap());
    let le = parts[3].parse::<f32>().unwrap() < 0.0;
    let mut data = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let o = i + ((h - 1 - y) * w + x) * 4;
            let a = [b[o], b[o + 1], b[o + 2], b[o + 3]];
            data[y * w + x] = if le { f32::from_le_bytes(a) } else { f32::from_be_bytes(a) };
        }
    }
    Image::from_vec(w as u32, h as u32, 1, data).unwrap()
}

fn score(pred: &Image<f32>, gt: &Image<f32>) -> (f64, f64, f64) {
    let (mut n, mut bad, mut err, mut inv) = (0usize, 0usize, 0f64, 0usize);
    for (&p, &g) in pred.data.iter().zip(&gt.data) {
        if !g.is_finite() || g <= 0.0 {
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
        if e > 2.0 {
            bad += 1;
        }
    }
    (100.0 * bad as f64 / n as f64, err / (n - inv).max(1) as f64, 100.0 * inv as f64 / n as f64)
}

/// Process CPU time (user + system) in seconds, from /proc/self/stat (Linux; 0 elsewhere).
fn cpu_time() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let rest = s.rsplit_once(')').map(|r| r.1).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let v = |i: usize| f.get(i).and_then(|s| s.parse::<f64>().ok()).unwrap_or(0.0);
    (v(11) + v(12)) / 100.0
}

fn main() {
    let cfg: SgmConfig = match std::env::args().nth(1) {
        Some(s) => serde_json::from_str(&s).expect("config json"),
        None => SgmConfig::default(),
    };
    let root = nevstereo_io::shared::shared_data("stereo");
    let m = Sgm::new(cfg);
    for (name, l, r, gt, nd) in [
        (
            "motorcycle",
            "motorcycle/motorcycle_left.png",
            "motorcycle/motorcycle_right.png",
            "motorcycle/disp0GT.pfm",
            80,
        ),
        ("aloe", "aloe/aloeL.jpg", "aloe/aloeR.jpg", "aloe/aloeGT.png", 272),
    ] {
        if std::env::var("MB_ONLY").is_ok_and(|o| o != name) {
            continue;
        }
        let (li, ri) = (load_rgb(&root.join(l)), load_rgb(&root.join(r)));
        let g = if gt.ends_with(".pfm") {
            read_pfm(&root.join(gt))
        } else {
            let im = image::open(root.join(gt)).unwrap().to_luma8();
            let (w, h) = im.dimensions();
            Image::from_vec(
                w,
                h,
                1,
                im.into_raw().into_iter().map(|v| if v == 0 { f32::INFINITY } else { v as f32 }).collect(),
            )
            .unwrap()
        };
        let _ = m.compute(&li, &ri, nd).unwrap();
        let mut ts = vec![];
        let mut out = None;
        let c0 = cpu_time();
        let iters: usize = std::env::var("MB_ITERS").ok().and_then(|v| v.parse().ok()).unwrap_or(5);
        for _ in 0..iters {
            let t = std::time::Instant::now();
            out = Some(m.compute(&li, &ri, nd).unwrap());
            ts.push(t.elapsed().as_secs_f64());
        }
        let cpu = (cpu_time() - c0) / iters as f64;
        ts.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let d = out.unwrap();
        let (v, f, i) = d.fractions();
        let raw = score(&d.to_image(false), &g);
        let dense = score(&d.to_image(true), &g);
        println!(
            "{name}: time {:.1} ms cpu {:.1} ms | raw bad2 {:.2}% epe {:.2} inv {:.1}% | filled bad2 {:.2}% epe {:.2} inv {:.1}% | valid {:.3} filled {:.3} invalid {:.3}",
            ts[0] * 1e3,
            cpu * 1e3,
            raw.0,
            raw.1,
            raw.2,
            dense.0,
            dense.1,
            dense.2,
            v,
            f,
            i
        );
    }
}
