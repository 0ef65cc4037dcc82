//! Renders one view of each scene to PNG files for a visual check:
//! `cargo run --release -p nevstereo-synth --example preview -- OUT_DIR [WIDTH HEIGHT]`.

use nevstereo_synth::{SceneKind, SynthScene, Trajectory};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let out = std::path::PathBuf::from(args.get(1).map(String::as_str).unwrap_or("synth_preview"));
    let w: u32 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(320);
    let h: u32 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(240);
    std::fs::create_dir_all(&out)?;
    let cam = SynthScene::default_camera(w, h);
    for kind in [SceneKind::Tabletop, SceneKind::Room, SceneKind::TexturelessWall] {
        let scene = SynthScene::new(kind, 0);
        for traj in [Trajectory::Orbit, Trajectory::Forward] {
            let pose = scene.trajectory(traj, 8, 0)[1];
            let t = std::time::Instant::now();
            let v = scene.render_view(&cam, &pose);
            println!(
                "{} {:?}: {} triangles, {:.3} s",
                kind.name(),
                traj,
                scene.num_triangles(),
                t.elapsed().as_secs_f64()
            );
            let px: Vec<u8> = v.rgb.data.iter().map(|&c| (c * 255.0).round() as u8).collect();
            let name = format!("{}_{:?}.png", kind.name(), traj).to_lowercase();
            image::save_buffer(out.join(name), &px, w, h, image::ExtendedColorType::Rgb8)?;
        }
    }
    Ok(())
}
