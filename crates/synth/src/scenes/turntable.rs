//! The turntable: one composite object (a vase with a handle and a lid, and a small figure beside it) on a turning
//! disc in a small studio, orbited closely. Depth range about 0.15 to 0.9 m; the vase's glaze is weakly textured
//! (a low-contrast noise), the disc and the studio finely.

use super::{AreaLight, Layout, Mats, ViewSpec, room_shell};
use crate::geometry::{Geometry, Place};
use crate::texture::{Albedo, Layer};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub(crate) fn turntable(seed: u64, seg: u32) -> Layout {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0007_0177_ab1e);
    let mut m = Mats { list: Vec::new(), rng: ChaCha8Rng::seed_from_u64(seed ^ 0xc0108) };
    let mut g = Geometry::default();
    // a small studio: 1.6 x 1.6 x 1.2 m, floor at the disc's base
    let walls: [u16; 6] = std::array::from_fn(|_| m.textured(0.01, 0.6));
    room_shell(&mut g, Vector3::new(-0.8, -0.8, -0.05), Vector3::new(0.8, 0.8, 1.15), walls);
    // the disc
    let disc = m.procedural(0.002);
    g.cylinder(Place::at(Vector3::new(0.0, 0.0, -0.05)), 0.2, 0.05, seg, disc, 1);
    // the vase: a body (sphere), a neck (cylinder), a lip (torus), a lid (small sphere), a handle (torus)
    let tone = m.colour(0.35, 0.75);
    let glaze = m.add(Albedo::Procedural {
        a: tone,
        b: tone.map(|c| (c * 1.25).min(1.0)),
        layers: vec![Layer::Noise { freq: 40.0, amp: 0.25 }, Layer::Noise { freq: 160.0, amp: 0.15 }],
        seed: rng.random::<u32>(),
        offset: [0.0, 0.0],
    });
    let (vx, vy) = (rng.random_range(-0.02..0.02), rng.random_range(-0.02..0.02));
    let body_r = rng.random_range(0.07..0.085);
    g.sphere(Place::at(Vector3::new(vx, vy, body_r)), body_r, seg, glaze, 2);
    g.cylinder(Place::at(Vector3::new(vx, vy, body_r * 1.6)), 0.03, 0.08, seg, glaze, 2);
    let lip_z = body_r * 1.6 + 0.08;
    g.torus(Place::at(Vector3::new(vx, vy, lip_z)), 0.034, 0.008, seg, glaze, 2);
    let lid = m.textured(0.001, 0.05);
    g.sphere(Place::at(Vector3::new(vx, vy, lip_z + 0.012)), 0.022, seg, lid, 3);
    // the handle: a torus standing upright beside the body (its axis along x, its ring in the y-z plane)
    let handle = m.procedural(0.001);
    let hp = Place {
        r: nalgebra::Rotation3::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.0).into_inner(),
        o: Vector3::new(vx, vy - body_r - 0.015, body_r * 1.2),
    };
    g.torus(hp, 0.04, 0.008, seg, handle, 4);
    // a small figure: a box with a ball on top, off the vase's side
    let fig = m.textured(0.001, 0.05);
    let a = rng.random_range(0.0..std::f64::consts::TAU);
    let f = Vector3::new(0.14 * a.cos(), 0.14 * a.sin(), 0.0);
    g.cuboid(Place::yaw(f + Vector3::new(0.0, 0.0, 0.03), a), Vector3::new(0.02, 0.015, 0.03), fig, 5);
    g.sphere(Place::at(f + Vector3::new(0.0, 0.0, 0.075)), 0.016, seg, fig, 5);
    let lights = vec![
        AreaLight {
            corner: Vector3::new(-0.3, -0.4, 1.1),
            eu: Vector3::new(0.4, 0.0, 0.0),
            ev: Vector3::new(0.0, 0.3, 0.0),
            strength: 1.0,
        },
        AreaLight {
            corner: Vector3::new(0.3, 0.2, 0.8),
            eu: Vector3::new(0.2, 0.0, 0.0),
            ev: Vector3::new(0.0, 0.2, 0.0),
            strength: 0.6,
        },
    ];
    let view = ViewSpec {
        target: Vector3::new(0.0, 0.0, 0.08),
        orbit_radius: 0.4,
        orbit_height: 0.22,
        forward_eye: Vector3::new(0.0, -0.4, 0.2),
        forward_target: Vector3::new(0.0, 0.0, 0.08),
        forward_spread: 0.04,
    };
    Layout { geo: g, materials: m.list, lights, view, light_ref: 1.0 }
}
