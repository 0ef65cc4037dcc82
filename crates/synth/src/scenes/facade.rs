//! The facade: a street-scale building front seen by forward-facing cameras (LLFF-like), with pillars, balconies,
//! window frames and street furniture in front of it. Depth range about 2 to 9 m (the other scenes: 0.2 to 6 m).

use super::{AreaLight, Layout, Mats, ViewSpec, room_shell};
use crate::geometry::{Geometry, Place};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The facade's plane (y) and its width and height.
const FACADE_Y: f64 = 6.0;
const HALF_WIDTH: f64 = 5.0;
const HEIGHT: f64 = 7.5;

pub(crate) fn facade(seed: u64, seg: u32) -> Layout {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x00fa_cade);
    let mut m = Mats { list: Vec::new(), rng: ChaCha8Rng::seed_from_u64(seed ^ 0xc0107) };
    let mut g = Geometry::default();
    // the street: paving, a pale sky (ceiling), far side walls; the back wall is the facade (object 0)
    let paving = m.procedural(0.02);
    let sky = m.procedural(0.5);
    let wall = m.textured(0.01, 2.0);
    let side = m.textured(0.05, 3.0);
    let behind = m.textured(0.05, 3.0);
    room_shell(
        &mut g,
        Vector3::new(-9.0, -8.0, 0.0),
        Vector3::new(9.0, FACADE_Y, 14.0),
        [paving, sky, behind, wall, side, side],
    );
    let mut obj = 1u16;
    // pillars between the window bays
    let pillar = m.textured(0.01, 1.0);
    let bays = 4;
    let bay_w = 2.0 * HALF_WIDTH / bays as f64;
    for k in 0..=bays {
        let x = -HALF_WIDTH + bay_w * k as f64;
        g.cuboid(
            Place::at(Vector3::new(x, FACADE_Y - 0.2, HEIGHT * 0.5)),
            Vector3::new(0.2, 0.2, HEIGHT * 0.5),
            pillar,
            obj,
        );
    }
    obj += 1;
    // two floors of windows: a dark pane set in a protruding frame; balconies on the first floor
    let frame = m.procedural(0.008);
    let balcony = m.textured(0.01, 0.8);
    for floor in 0..2 {
        let z = 1.4 + 2.9 * floor as f64;
        for k in 0..bays {
            let x = -HALF_WIDTH + bay_w * (k as f64 + 0.5) + rng.random_range(-0.1..0.1);
            let pane = m.textured(0.004, 0.5);
            g.cuboid(Place::at(Vector3::new(x, FACADE_Y - 0.03, z + 0.9)), Vector3::new(0.6, 0.03, 0.8), pane, obj);
            // frame: sill, lintel, jambs (deeper than the pane)
            g.cuboid(Place::at(Vector3::new(x, FACADE_Y - 0.12, z + 0.05)), Vector3::new(0.75, 0.12, 0.05), frame, obj);
            g.cuboid(Place::at(Vector3::new(x, FACADE_Y - 0.1, z + 1.75)), Vector3::new(0.75, 0.1, 0.05), frame, obj);
            for s in [-1.0, 1.0] {
                g.cuboid(
                    Place::at(Vector3::new(x + s * 0.68, FACADE_Y - 0.08, z + 0.9)),
                    Vector3::new(0.07, 0.08, 0.8),
                    frame,
                    obj,
                );
            }
            if floor == 1 && k % 2 == 0 {
                g.cuboid(
                    Place::at(Vector3::new(x, FACADE_Y - 0.55, z - 0.08)),
                    Vector3::new(0.9, 0.55, 0.08),
                    balcony,
                    obj,
                );
                g.cuboid(
                    Place::at(Vector3::new(x, FACADE_Y - 1.05, z + 0.45)),
                    Vector3::new(0.9, 0.04, 0.45),
                    balcony,
                    obj,
                );
            }
            obj += 1;
        }
    }
    // a door with a canopy in the middle bay of the ground floor
    let door = m.textured(0.004, 0.6);
    g.cuboid(Place::at(Vector3::new(0.0, FACADE_Y - 0.05, 1.1)), Vector3::new(0.6, 0.05, 1.1), door, obj);
    g.cuboid(Place::at(Vector3::new(0.0, FACADE_Y - 0.6, 2.4)), Vector3::new(0.9, 0.6, 0.06), balcony, obj);
    obj += 1;
    // street furniture: bollards, a bench, a planter with a shrub
    let bollard = m.procedural(0.005);
    for k in 0..4 {
        let x = -2.4 + 1.6 * k as f64 + rng.random_range(-0.2..0.2);
        g.cylinder(Place::at(Vector3::new(x, 3.2, 0.0)), 0.1, 0.9, seg, bollard, obj);
        g.sphere(Place::at(Vector3::new(x, 3.2, 0.9)), 0.1, seg, bollard, obj);
    }
    obj += 1;
    let bench = m.textured(0.005, 0.5);
    let bx = -2.0 + rng.random_range(-0.3..0.3);
    g.cuboid(Place::yaw(Vector3::new(bx, 4.4, 0.45), 0.1), Vector3::new(0.8, 0.22, 0.04), bench, obj);
    for s in [-1.0, 1.0] {
        g.cuboid(Place::yaw(Vector3::new(bx + s * 0.65, 4.4, 0.22), 0.1), Vector3::new(0.05, 0.2, 0.22), bench, obj);
    }
    obj += 1;
    let planter = m.textured(0.005, 0.5);
    let shrub = m.procedural(0.004);
    let px = 2.2 + rng.random_range(-0.3..0.3);
    g.cuboid(Place::at(Vector3::new(px, 4.6, 0.3)), Vector3::new(0.4, 0.4, 0.3), planter, obj);
    g.sphere(Place::at(Vector3::new(px, 4.6, 0.95)), 0.45, seg, shrub, obj);
    let lights = vec![
        // a high, wide "sky" light and a lower fill from the street side
        AreaLight {
            corner: Vector3::new(-4.0, -4.0, 13.5),
            eu: Vector3::new(8.0, 0.0, 0.0),
            ev: Vector3::new(0.0, 6.0, 0.0),
            strength: 1.0,
        },
        AreaLight {
            corner: Vector3::new(3.0, -6.0, 6.0),
            eu: Vector3::new(2.0, 0.0, 0.0),
            ev: Vector3::new(0.0, 2.0, 0.0),
            strength: 0.5,
        },
    ];
    let view = ViewSpec {
        target: Vector3::new(0.0, 3.0, 1.0),
        orbit_radius: 2.5,
        orbit_height: 1.7,
        forward_eye: Vector3::new(0.0, -1.5, 1.7),
        forward_target: Vector3::new(0.0, FACADE_Y, 2.6),
        forward_spread: 0.45,
    };
    Layout { geo: g, materials: m.list, lights, view, light_ref: 10.0 }
}
