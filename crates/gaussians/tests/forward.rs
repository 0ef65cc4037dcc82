//! The forward pass: closed-form single-Gaussian values, early termination and the alpha clamp, and tile
//! binning against a per-pixel reference over the same tile lists.

mod common;

use common::*;
use nalgebra::Vector3;
use nevstereo_gaussians::Gaussians;
use nevstereo_gaussians::model::logit;
use nevstereo_gaussians::project::{View, project};
use nevstereo_gaussians::raster::{ALPHA_MAX, ALPHA_MIN, T_MIN, TILE, bin, blend};
use nevstereo_gaussians::render::{forward, render};
use nevstereo_gaussians::sh::C0;
use nevstereo_geom::{Pinhole, Pose};

fn one_gaussian(g: &mut Gaussians, p: [f64; 3], s: f64, o: f64, rgb: [f64; 3]) {
    g.means.extend_from_slice(&p);
    g.log_scales.extend_from_slice(&[s.ln(); 3]);
    g.quats.extend_from_slice(&[1.0, 0.0, 0.0, 0.0]);
    g.opacities.push(logit(o));
    g.sh_dc.extend(rgb.map(|c| (c - 0.5) / C0));
    g.sh_rest.extend_from_slice(&[0.0; 45]);
}

fn cam32() -> View {
    View { cam: Pinhole::new(32.0, 32.0, 16.5, 16.5, 32, 32), pose: Pose::identity() }
}

#[test]
fn single_gaussian_matches_closed_form() {
    let mut g = Gaussians::empty(0);
    // centre on the centre of pixel (16, 16): (16.5, 16.5)
    one_gaussian(&mut g, [0.0, 0.0, 2.0], 0.125, 0.5, [0.9, 0.2, 0.4]);
    let v = cam32();
    let s = project(&g, &v)[0];
    let var = (32.0 * 0.125 / 2.0f64).powi(2) + 0.3;
    assert!((s.conic[0] - 1.0 / var).abs() < 1e-12 && s.conic[1].abs() < 1e-12, "conic {:?}", s.conic);
    assert_eq!(s.radius, (3.0 * var.sqrt()).ceil() as u32);
    assert_eq!(s.mean, [16.5, 16.5]);
    let bg = [0.1, 0.1, 0.1];
    let r = render(&g, &v, bg);
    let px = r.rgb.pixel(16, 16);
    for c in 0..3 {
        let want = 0.5 * [0.9, 0.2, 0.4][c] + 0.5 * 0.1;
        assert!((px[c] as f64 - want).abs() < 1e-6, "channel {c}: {} vs {want}", px[c]);
    }
    assert!((r.alpha.get(16, 16, 0) - 0.5).abs() < 1e-6);
    assert!((r.depth.get(16, 16, 0) - 2.0).abs() < 1e-6);
    assert_eq!(r.median_depth.get(16, 16, 0), 2.0, "accumulation reaches 0.5 exactly at the centre");
    // one pixel off: alpha = 0.5 exp(-0.5 / var), below 0.5: no median depth, expected depth still 2
    let a1 = 0.5 * (-0.5 / var).exp();
    assert!((r.alpha.get(17, 16, 0) as f64 - a1).abs() < 1e-6);
    assert_eq!(r.median_depth.get(17, 16, 0), 0.0);
    assert!((r.depth.get(17, 16, 0) - 2.0).abs() < 1e-6);
    // far away: background only
    assert_eq!(r.rgb.pixel(0, 0), &[0.1f32, 0.1, 0.1]);
}

#[test]
fn alpha_is_clamped_and_blending_stops_early() {
    let mut g = Gaussians::empty(0);
    for k in 0..10 {
        one_gaussian(&mut g, [0.0, 0.0, 2.0 + 0.1 * k as f64], 0.2, 0.99999, [0.8, 0.6, 0.3]);
    }
    let v = cam32();
    let fwd = forward(&g, &v, [0.0; 3]);
    let p = (16 * 32 + 16) as usize;
    // every alpha is clamped to 0.99; in f64 (1 - 0.99)^2 is just above T_MIN, so two splats are blended
    // and the third, which would bring T to 1e-6, stops the pixel
    let t1 = 1.0 - ALPHA_MAX;
    assert!(t1 * t1 > T_MIN && t1 * t1 * t1 <= T_MIN);
    assert_eq!(fwd.blended.n_contrib[p], 2);
    assert!((fwd.blended.final_t[p] - t1 * t1).abs() < 1e-15);
    assert!((fwd.blended.color[p][0] - 0.8 * (1.0 - t1 * t1)).abs() < 1e-12);
    assert!((fwd.blended.depth[p] - (0.99 * 2.0 + 0.99 * t1 * 2.1)).abs() < 1e-12);
    let _ = ALPHA_MIN;
}

#[test]
fn tiles_give_the_per_pixel_reference() {
    // many Gaussians on an image of several full and partial tiles
    let view = View { cam: Pinhole::new(30.0, 30.0, 20.3, 17.8, 41, 35), pose: Pose::identity() };
    let mut g = tiny(60, 11);
    // tiny() places them for view8's field of view; stretch them over this one
    for i in 0..g.len() {
        let m = g.mean(i);
        let p = Vector3::new(m.x * 1.6, m.y * 1.5, m.z);
        g.means[3 * i..3 * i + 3].copy_from_slice(p.as_slice());
    }
    let splats = project(&g, &view);
    let tiles = bin(&splats, 41, 35);
    assert_eq!((tiles.tiles_x, tiles.tiles_y), (3, 3));
    let visible = splats.iter().filter(|s| s.radius > 0).count();
    assert!(visible > 40, "{visible} visible");
    assert!(tiles.ids.len() > visible, "some splats cover several tiles");
    let bg = [0.3, 0.2, 0.1];
    let out = blend(&splats, &tiles, bg);
    let mut max_full = 0.0f64;
    for y in 0..35u32 {
        for x in 0..41u32 {
            let t = ((y / TILE) * 3 + x / TILE) as usize;
            let [a, b] = tiles.ranges[t];
            // reference: the splats whose rectangle covers this tile, sorted by depth, blended by the rules
            let mut list: Vec<usize> = tiles.ids[a..b].iter().map(|&i| i as usize).collect();
            list.sort_by(|&i, &j| splats[i].depth.partial_cmp(&splats[j].depth).unwrap());
            let mut all: Vec<usize> = (0..splats.len()).filter(|&i| splats[i].radius > 0).collect();
            all.sort_by(|&i, &j| splats[i].depth.partial_cmp(&splats[j].depth).unwrap());
            let reference = |list: &[usize]| {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let (mut t_, mut c) = (1.0, [0.0; 3]);
                for &i in list {
                    let s = &splats[i];
                    let (dx, dy) = (s.mean[0] - px, s.mean[1] - py);
                    let sig = 0.5 * (s.conic[0] * dx * dx + s.conic[2] * dy * dy) + s.conic[1] * dx * dy;
                    let al = (s.opacity * (-sig).exp()).min(ALPHA_MAX);
                    if sig < 0.0 || al < ALPHA_MIN {
                        continue;
                    }
                    if t_ * (1.0 - al) <= T_MIN {
                        break;
                    }
                    (0..3).for_each(|k| c[k] += s.color[k] * al * t_);
                    t_ *= 1.0 - al;
                }
                (0..3).for_each(|k| c[k] += t_ * bg[k]);
                c
            };
            let want = reference(&list);
            let got = out.color[(y * 41 + x) as usize];
            for k in 0..3 {
                assert!((want[k] - got[k]).abs() < 1e-12, "pixel ({x}, {y}) channel {k}: {} vs {}", got[k], want[k]);
            }
            let full = reference(&all);
            (0..3).for_each(|k| max_full = max_full.max((full[k] - got[k]).abs()));
        }
    }
    // the 3-sigma cut only drops faint tails
    assert!(max_full < 0.02, "tile culling changed a pixel by {max_full}");
}
