//! The scene layouts: geometry, materials and lights of the tabletop, room and textureless-wall scenes (here), the
//! facade (`scenes/facade.rs`) and the turntable (`scenes/turntable.rs`).
//! World frame: metres, z up.

mod facade;
mod turntable;

use crate::SceneKind;
use crate::geometry::{Geometry, Place};
use crate::texture::{Albedo, Layer};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// A rectangular area light facing down (-z): `corner + s eu + t ev`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct AreaLight {
    pub corner: Vector3<f64>,
    pub eu: Vector3<f64>,
    pub ev: Vector3<f64>,
    /// Radiant strength (scales the direct term).
    pub strength: f32,
}

/// Where cameras go: the look-at target, the orbit radius and height, and the forward-facing base.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ViewSpec {
    pub target: Vector3<f64>,
    pub orbit_radius: f64,
    pub orbit_height: f64,
    /// Forward-facing trajectory: centre of the camera positions and the point they all look at.
    pub forward_eye: Vector3<f64>,
    pub forward_target: Vector3<f64>,
    /// Radius of the forward-facing spiral of camera positions.
    pub forward_spread: f64,
}

/// A built scene.
pub(crate) struct Layout {
    pub geo: Geometry,
    pub materials: Vec<Albedo>,
    pub lights: Vec<AreaLight>,
    pub view: ViewSpec,
    /// Typical light distance (for the falloff).
    pub light_ref: f64,
}

struct Mats {
    list: Vec<Albedo>,
    rng: ChaCha8Rng,
}

impl Mats {
    fn add(&mut self, a: Albedo) -> u16 {
        self.list.push(a);
        (self.list.len() - 1) as u16
    }
    fn colour(&mut self, lo: f32, hi: f32) -> [f32; 3] {
        [self.rng.random_range(lo..hi), self.rng.random_range(lo..hi), self.rng.random_range(lo..hi)]
    }
    /// A multi-scale procedural texture whose finest scale is `fine` metres.
    fn procedural(&mut self, fine: f32) -> u16 {
        let a = self.colour(0.1, 0.5);
        let b = self.colour(0.55, 0.95);
        let seed = self.rng.random::<u32>();
        let kind = self.rng.random_range(0..3u32);
        let f = 1.0 / fine;
        let mut layers = vec![
            Layer::Noise { freq: f * 0.05, amp: 0.35 },
            Layer::Noise { freq: f * 0.25, amp: 0.25 },
            Layer::Noise { freq: f, amp: 0.2 },
        ];
        match kind {
            0 => layers.push(Layer::Checker { freq: f * 0.1, amp: 0.35 }),
            1 => layers.push(Layer::Stripes { freq: f * 0.15, amp: 0.4, angle: self.rng.random_range(0.0..3.1) }),
            _ => {
                layers.push(Layer::Checker { freq: f * 0.4, amp: 0.2 });
                layers.push(Layer::Stripes { freq: f * 0.04, amp: 0.3, angle: self.rng.random_range(0.0..3.1) });
            }
        }
        let offset = [self.rng.random_range(0.0..10.0), self.rng.random_range(0.0..10.0)];
        self.add(Albedo::Procedural { a, b, layers, seed, offset })
    }
    /// A photo texture repeating every `size` metres.
    fn photo(&mut self, size: f32) -> u16 {
        let index = self.rng.random_range(0..64usize);
        let tint = self.colour(0.8, 1.0);
        let offset = [self.rng.random_range(0.0..size), self.rng.random_range(0.0..size)];
        self.add(Albedo::Photo { index, size, tint, offset })
    }
    fn textured(&mut self, fine: f32, photo_size: f32) -> u16 {
        if self.rng.random_bool(0.4) { self.photo(photo_size) } else { self.procedural(fine) }
    }
}

/// An axis-aligned room box `lo..hi` seen from inside: floor, ceiling and four walls (object 0).
fn room_shell(g: &mut Geometry, lo: Vector3<f64>, hi: Vector3<f64>, mats: [u16; 6]) {
    let d = hi - lo;
    let (x, y, z) = (Vector3::new(d.x, 0.0, 0.0), Vector3::new(0.0, d.y, 0.0), Vector3::new(0.0, 0.0, d.z));
    // normals point inwards
    g.quad(lo, x, y, mats[0], 0); // floor, +z
    g.quad(lo + z, y, x, mats[1], 0); // ceiling, -z
    g.quad(lo, z, x, mats[2], 0); // front wall y = lo.y, normal +y... (z x x = +y)
    g.quad(lo + y, x, z, mats[3], 0); // back wall y = hi.y, normal -y
    g.quad(lo, y, z, mats[4], 0); // left wall x = lo.x, normal +x
    g.quad(lo + x, z, y, mats[5], 0); // right wall x = hi.x, normal -x
}

/// A table: top slab and four legs.
fn table(g: &mut Geometry, c: Vector3<f64>, half: (f64, f64), height: f64, thick: f64, mats: (u16, u16), obj: u16) {
    let (top, legs) = mats;
    g.cuboid(
        Place::at(c + Vector3::new(0.0, 0.0, height - thick * 0.5)),
        Vector3::new(half.0, half.1, thick * 0.5),
        top,
        obj,
    );
    let lw = thick.max(0.02);
    let lh = (height - thick) * 0.5;
    for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
        let p = c + Vector3::new(sx * (half.0 - lw * 2.0), sy * (half.1 - lw * 2.0), lh);
        g.cuboid(Place::at(p), Vector3::new(lw, lw, lh), legs, obj);
    }
}

pub(crate) fn build(kind: SceneKind, seed: u64, seg: u32) -> Layout {
    match kind {
        SceneKind::Tabletop => tabletop(seed, seg),
        SceneKind::Room => room(seed, seg, false),
        SceneKind::TexturelessWall => room(seed, seg, true),
        SceneKind::Facade => facade::facade(seed, seg),
        SceneKind::Turntable => turntable::turntable(seed, seg),
    }
}

fn tabletop(seed: u64, seg: u32) -> Layout {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7ab1e);
    let mut m = Mats { list: Vec::new(), rng: ChaCha8Rng::seed_from_u64(seed ^ 0xc0105) };
    let mut g = Geometry::default();
    // studio around the table: floor at -0.75 (table height), 4 x 4 x 2.5 m
    let walls: [u16; 6] = std::array::from_fn(|_| m.textured(0.02, 1.0));
    room_shell(&mut g, Vector3::new(-2.0, -2.0, -0.75), Vector3::new(2.0, 2.0, 1.75), walls);
    // the table: top surface at z = 0
    let top = m.textured(0.004, 0.3);
    let legs = m.procedural(0.01);
    table(&mut g, Vector3::new(0.0, 0.0, -0.75), (0.45, 0.32), 0.75, 0.03, (top, legs), 1);
    // objects on the table, placed without overlap
    let mut placed: Vec<(f64, f64, f64)> = Vec::new();
    let mut place = |rng: &mut ChaCha8Rng, r: f64| -> (f64, f64) {
        for _ in 0..200 {
            let (x, y) = (rng.random_range(-0.22..0.22), rng.random_range(-0.15..0.15));
            if placed.iter().all(|&(px, py, pr)| ((px - x).powi(2) + (py - y).powi(2)).sqrt() > pr + r + 0.01) {
                placed.push((x, y, r));
                return (x, y);
            }
        }
        // dense fallback: stack it beside the others (deterministic)
        let x = -0.3 + 0.07 * placed.len() as f64;
        placed.push((x, 0.25, r));
        (x, 0.25)
    };
    let mut obj = 2u16;
    for k in 0..3 {
        let h = Vector3::<f64>::new(
            rng.random_range(0.025..0.05),
            rng.random_range(0.02..0.04),
            rng.random_range(0.02..0.045),
        );
        let (x, y) = place(&mut rng, h.x.hypot(h.y));
        let mat = m.textured(0.002, 0.1);
        let yaw = rng.random_range(0.0..PI);
        g.cuboid(Place::yaw(Vector3::new(x, y, h.z), yaw), h, mat, obj);
        obj += 1;
        if k == 0 {
            // a small box stacked on the first
            let h2 = h * 0.5;
            let mat = m.textured(0.002, 0.1);
            g.cuboid(Place::yaw(Vector3::new(x, y, 2.0 * h.z + h2.z), yaw + 0.4), h2, mat, obj);
            obj += 1;
        }
    }
    for _ in 0..2 {
        let r = rng.random_range(0.02..0.04);
        let (x, y) = place(&mut rng, r);
        let mat = m.textured(0.002, 0.1);
        g.sphere(Place::at(Vector3::new(x, y, r)), r, seg, mat, obj);
        obj += 1;
    }
    for _ in 0..2 {
        let (r, h) = (rng.random_range(0.015..0.03), rng.random_range(0.04..0.09));
        let (x, y) = place(&mut rng, r);
        let mat = m.textured(0.002, 0.1);
        g.cylinder(Place::at(Vector3::new(x, y, 0.0)), r, h, seg, mat, obj);
        obj += 1;
    }
    {
        let (big, small) = (rng.random_range(0.03..0.04), rng.random_range(0.008..0.012));
        let (x, y) = place(&mut rng, big + small);
        let mat = m.textured(0.002, 0.1);
        g.torus(Place::at(Vector3::new(x, y, small)), big, small, seg, mat, obj);
    }
    let lights = vec![
        AreaLight {
            corner: Vector3::new(-0.5, -0.6, 1.2),
            eu: Vector3::new(0.6, 0.0, 0.0),
            ev: Vector3::new(0.0, 0.4, 0.0),
            strength: 1.0,
        },
        AreaLight {
            corner: Vector3::new(0.6, 0.3, 0.9),
            eu: Vector3::new(0.3, 0.0, 0.0),
            ev: Vector3::new(0.0, 0.3, 0.0),
            strength: 0.5,
        },
    ];
    let view = ViewSpec {
        target: Vector3::new(0.0, 0.0, 0.03),
        orbit_radius: 0.55,
        orbit_height: 0.35,
        forward_eye: Vector3::new(0.0, -0.55, 0.3),
        forward_target: Vector3::new(0.0, 0.0, 0.03),
        forward_spread: 0.06,
    };
    Layout { geo: g, materials: m.list, lights, view, light_ref: 1.2 }
}

fn room(seed: u64, seg: u32, textureless: bool) -> Layout {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x400e);
    let mut m = Mats { list: Vec::new(), rng: ChaCha8Rng::seed_from_u64(seed ^ 0xc0106) };
    let mut g = Geometry::default();
    let (lo, hi) = (Vector3::new(-3.0, -2.5, 0.0), Vector3::new(3.0, 2.5, 2.6));
    let floor = m.textured(0.01, 1.0);
    let ceiling = m.procedural(0.05);
    let front = m.textured(0.02, 1.5);
    let back = if textureless { m.add(Albedo::Solid([0.92, 0.92, 0.92])) } else { m.textured(0.02, 1.5) };
    let left = m.textured(0.02, 1.5);
    let right = m.textured(0.02, 1.5);
    room_shell(&mut g, lo, hi, [floor, ceiling, front, back, left, right]);
    let jit = |rng: &mut ChaCha8Rng, s: f64| rng.random_range(-s..s);
    let mut obj = 1u16;
    // central table with things on it
    let top = m.textured(0.005, 0.5);
    let legs = m.procedural(0.01);
    let tc = Vector3::new(jit(&mut rng, 0.2), jit(&mut rng, 0.2), 0.0);
    table(&mut g, tc, (0.6, 0.4), 0.75, 0.04, (top, legs), obj);
    obj += 1;
    let mat = m.textured(0.003, 0.2);
    g.sphere(Place::at(tc + Vector3::new(-0.3, 0.1, 0.75 + 0.12)), 0.12, seg, mat, obj);
    obj += 1;
    let mat = m.textured(0.003, 0.2);
    g.cylinder(Place::at(tc + Vector3::new(0.25, -0.1, 0.75)), 0.07, 0.3, seg, mat, obj);
    obj += 1;
    let mat = m.textured(0.003, 0.2);
    g.torus(Place::at(tc + Vector3::new(0.1, 0.22, 0.75 + 0.03)), 0.1, 0.03, seg, mat, obj);
    obj += 1;
    let mat = m.textured(0.003, 0.2);
    g.cuboid(Place::yaw(tc + Vector3::new(-0.05, -0.2, 0.75 + 0.06), 0.5), Vector3::new(0.12, 0.08, 0.06), mat, obj);
    obj += 1;
    // sofa along the left wall: base, back rest, arm rests
    let sofa = m.textured(0.005, 0.6);
    let sy = jit(&mut rng, 0.4);
    g.cuboid(Place::at(Vector3::new(-2.5, sy, 0.22)), Vector3::new(0.4, 0.9, 0.22), sofa, obj);
    g.cuboid(Place::at(Vector3::new(-2.85, sy, 0.55)), Vector3::new(0.12, 0.9, 0.3), sofa, obj);
    for s in [-1.0, 1.0] {
        g.cuboid(Place::at(Vector3::new(-2.5, sy + s * 0.85, 0.5)), Vector3::new(0.4, 0.08, 0.12), sofa, obj);
    }
    obj += 1;
    // cabinet and bookshelf: against the back wall, or against the right wall when the back wall must stay bare
    let cab = m.textured(0.004, 0.8);
    let shelf = m.textured(0.004, 0.8);
    if textureless {
        g.cuboid(Place::at(Vector3::new(2.75, -1.2, 0.5)), Vector3::new(0.25, 0.5, 0.5), cab, obj);
        obj += 1;
        g.cuboid(Place::at(Vector3::new(2.8, 0.8, 1.0)), Vector3::new(0.2, 0.6, 1.0), shelf, obj);
    } else {
        g.cuboid(Place::at(Vector3::new(1.6 + jit(&mut rng, 0.3), 2.25, 0.5)), Vector3::new(0.6, 0.25, 0.5), cab, obj);
        obj += 1;
        g.cuboid(Place::at(Vector3::new(-1.2, 2.3, 1.0)), Vector3::new(0.5, 0.2, 1.0), shelf, obj);
        for k in 0..4 {
            let mat = m.textured(0.002, 0.2);
            let z = 0.3 + 0.45 * k as f64;
            g.cuboid(
                Place::at(Vector3::new(-1.2 + jit(&mut rng, 0.2), 2.05, z)),
                Vector3::new(0.2, 0.05, 0.1),
                mat,
                obj,
            );
        }
    }
    obj += 1;
    // a chair, a cylindrical bin and a ball
    let chair = m.textured(0.004, 0.4);
    let cp = Vector3::new(1.3 + jit(&mut rng, 0.2), -1.0 + jit(&mut rng, 0.2), 0.0);
    let yaw = rng.random_range(0.0..PI);
    g.cuboid(Place::yaw(cp + Vector3::new(0.0, 0.0, 0.45), yaw), Vector3::new(0.22, 0.22, 0.03), chair, obj);
    g.cuboid(Place::yaw(cp + Vector3::new(0.0, 0.0, 0.21), yaw), Vector3::new(0.04, 0.04, 0.21), chair, obj);
    obj += 1;
    let mat = m.textured(0.004, 0.4);
    g.cylinder(Place::at(Vector3::new(2.3, -1.9, 0.0)), 0.18, 0.5, seg, mat, obj);
    obj += 1;
    let mat = m.textured(0.004, 0.4);
    g.sphere(Place::at(Vector3::new(-1.4 + jit(&mut rng, 0.3), -1.5, 0.15)), 0.15, seg, mat, obj);
    let lights = vec![
        AreaLight {
            corner: Vector3::new(-0.6, -0.6, 2.55),
            eu: Vector3::new(1.2, 0.0, 0.0),
            ev: Vector3::new(0.0, 1.2, 0.0),
            strength: 1.0,
        },
        AreaLight {
            corner: Vector3::new(-2.4, 1.4, 2.55),
            eu: Vector3::new(0.8, 0.0, 0.0),
            ev: Vector3::new(0.0, 0.8, 0.0),
            strength: 0.5,
        },
    ];
    let view = ViewSpec {
        target: tc + Vector3::new(0.0, 0.0, 0.7),
        orbit_radius: 1.7,
        orbit_height: 1.5,
        forward_eye: Vector3::new(0.0, -1.6, 1.4),
        forward_target: Vector3::new(0.0, 2.5, 1.2),
        forward_spread: 0.25,
    };
    Layout { geo: g, materials: m.list, lights, view, light_ref: 2.5 }
}
