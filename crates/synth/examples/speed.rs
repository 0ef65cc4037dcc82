//! Times rendering of the room at 320x240 for a few settings:
//! `cargo run --release -p nevstereo-synth --example speed -- [VIEWS]`.

use nevstereo_synth::{SceneKind, SynthConfig, SynthScene, Trajectory};

fn main() {
    let n: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(6);
    let cam = SynthScene::default_camera(320, 240);
    for (ss, sr) in [(2, 2), (2, 1), (1, 1)] {
        let scene = SynthScene::with_config(
            SceneKind::Room,
            0,
            SynthConfig { supersampling: ss, shadow_rays: sr, ..Default::default() },
        );
        let poses = scene.trajectory(Trajectory::Orbit, n, 0);
        let t = std::time::Instant::now();
        for p in &poses {
            std::hint::black_box(scene.render_view(&cam, p));
        }
        let dt = t.elapsed().as_secs_f64();
        let t2 = std::time::Instant::now();
        for p in &poses {
            std::hint::black_box(scene.render_depth(&cam, p));
        }
        let dd = t2.elapsed().as_secs_f64();
        println!("ss {ss} sr {sr}: {:.3} s/view (depth only {:.3} s/view)", dt / n as f64, dd / n as f64);
    }
}
