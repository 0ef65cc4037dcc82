//! CI-sized `bench nvs`: multi-baseline stereo must beat the paper's single pair, and the final depth rule must
//! not be worse than the field's own depth, on the synthetic tabletop at 96x72 with exact GT (seconds).

use nevstereo_bench::nvs::{Scene, exact_case, field_case};
use nevstereo_geom::{Pinhole, Pose, RenderedView, ViewRenderer};
use nevstereo_pipeline::config::resolve;
use nevstereo_synth::{SceneKind, SynthScene};

/// The exact renderer with its depth corrupted like a field's: a smooth multiplicative warp of +-6% that
/// depends on the viewing direction (so neighbouring views disagree) and a bias of 2% (images exact).
struct WarpedDepth<'a>(&'a SynthScene);

impl ViewRenderer for WarpedDepth<'_> {
    fn render(&self, cam: &Pinhole, pose: &Pose) -> Result<RenderedView, String> {
        let mut v = self.0.render(cam, pose)?;
        let yaw = pose.r.column(2).y.atan2(pose.r.column(2).x);
        let (w, h) = (v.depth.width as f64, v.depth.height as f64);
        for y in 0..v.depth.height {
            for x in 0..v.depth.width {
                let i = v.depth.idx(x, y);
                let (u, t) = (x as f64 / w, y as f64 / h);
                let f = 1.02 + 0.06 * (std::f64::consts::PI * (1.3 * u + 3.0 * yaw)).cos() * (2.0 * t + yaw).sin();
                v.depth.data[i] *= f as f32;
            }
        }
        Ok(v)
    }
}

#[test]
fn multi_baseline_beats_one_pair_and_the_final_depth_beats_the_field() {
    let rc = resolve("test", None, &[]).unwrap();
    let s = Scene::new(SceneKind::Tabletop, 96, 72, 16);
    let c = exact_case(&s, &rc, 4).unwrap();
    eprintln!("exact: K=1 {:?}\nK=4 {:?}", c.k1, c.kn);
    assert!(c.ratio() <= 0.8, "K=4 AbsRel {} against K=1 {}", c.kn.abs_rel, c.k1.abs_rel);
    assert!(c.kn.delta_1_05 > c.k1.delta_1_05 + 0.05, "delta<1.05 K=4 {} K=1 {}", c.kn.delta_1_05, c.k1.delta_1_05);
    assert!(c.kn.valid >= c.k1.valid, "valid K=4 {} K=1 {}", c.kn.valid, c.k1.valid);

    let field = WarpedDepth(&s.scene);
    let c = field_case(&field, &s, &rc, 4).unwrap();
    let (f, fin) = (c.field.unwrap(), c.final_depth.unwrap());
    eprintln!("warped field: own {f:?}\nK=1 {:?}\nK=4 {:?}\nfinal {fin:?}", c.k1, c.kn);
    assert!(f.abs_rel > 0.02, "the field's depth is not corrupted: {}", f.abs_rel);
    assert!(fin.abs_rel <= 0.7 * f.abs_rel, "final AbsRel {} against the field's {}", fin.abs_rel, f.abs_rel);
    assert!(fin.valid >= 0.85, "final valid share {}", fin.valid);
}
