//! Profiling helper: times the parts of TSDF integration on an analytic room (not a benchmark; see
//! `nevstereo bench fusion`).
#[path = "../tests/common/mod.rs"]
mod common;
use common::*;
use nevstereo_fusion::*;
use nevstereo_geom::{Pinhole, Vector3};
use std::time::Instant;

fn main() {
    let scene = Scene {
        spheres: vec![(Vector3::new(0.3, 0.2, 0.1), 0.4), (Vector3::new(-0.6, 0.5, -0.4), 0.3)],
        room: Some((Vector3::new(-2.0, -1.4, -2.0), Vector3::new(2.0, 1.4, 2.0))),
    };
    let cam = Pinhole::new(277.0, 277.0, 160.0, 120.0, 320, 240);
    let poses: Vec<_> = (0..100)
        .map(|i| {
            let a = i as f64 / 100.0 * std::f64::consts::TAU;
            look_at(
                Vector3::new(0.8 * a.cos(), 0.0, 0.7 * a.sin()),
                Vector3::new(-2.0 * a.sin(), 0.2, 2.0 * a.cos()),
                Vector3::new(0.0, 1.0, 0.0),
            )
        })
        .collect();
    let frames: Vec<_> = poses.iter().map(|p| scene.render(&cam, p)).collect();
    for _ in 0..3 {
        let mut vol =
            TsdfVolume::new(TsdfConfig { voxel_size: 4.0 / 256.0, min_depth: 0.0, ..Default::default() }).unwrap();
        let t = Instant::now();
        let mut upd = 0;
        for (p, (d, c)) in poses.iter().zip(&frames) {
            upd += vol.integrate(&DepthFrame { cam: &cam, pose: p, depth: d, color: Some(c) }).unwrap().updated_blocks;
        }
        let ti = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let m = extract_mesh(&vol, &MeshConfig::default());
        println!(
            "integrate {ti:.3} s ({} blocks, {upd} block updates), extract {:.3} s ({} faces)",
            vol.num_blocks(),
            t.elapsed().as_secs_f64(),
            m.faces.len()
        );
    }
}
