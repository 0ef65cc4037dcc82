//! The tiny analytic scene of the training tests (ray-traced here): a textured sphere in a textured room,
//! cameras on a ring around it.
#![allow(dead_code)]

use nalgebra::{Matrix3, Vector3};
use nevstereo_field::TrainView;
use nevstereo_geom::{Image, Pinhole, Pose};

/// Scene: a textured sphere (radius 0.5) at the origin inside a textured sphere "room" of radius 4.
pub fn trace(o: Vector3<f64>, d: Vector3<f64>) -> ([f32; 3], f64) {
    let hit = |r: f64, inside: bool| -> Option<f64> {
        let b = o.dot(&d);
        let c = o.dot(&o) - r * r;
        let disc = b * b - c;
        if disc < 0.0 {
            return None;
        }
        let t = if inside { -b + disc.sqrt() } else { -b - disc.sqrt() };
        (t > 1e-6).then_some(t)
    };
    if let Some(t) = hit(0.5, false) {
        let p = o + d * t;
        let s = ((p.x * 9.0).sin() * (p.y * 9.0).sin() * (p.z * 9.0).sin() > 0.0) as u8 as f32;
        return ([0.9 * s + 0.1, 0.3 + 0.4 * (p.z as f32 + 0.5), 0.8 - 0.6 * s], t);
    }
    let t = hit(4.0, true).unwrap_or(1e3);
    let p = o + d * t;
    let a = (p.y.atan2(p.x) * 6.0).sin() * (p.z * 2.5).sin();
    let v = 0.5 + 0.4 * a as f32;
    ([v, 0.6 * v + 0.2, 1.0 - v], t)
}

pub fn look_at(c: Vector3<f64>) -> Pose {
    let z = (-c).normalize();
    let up = Vector3::new(0.0, 0.0, 1.0);
    let x = z.cross(&up).normalize();
    let y = z.cross(&x);
    Pose::new(Matrix3::from_columns(&[x, y, z]), c)
}

/// View `i` of `n` on the ring at `w` x `h`, with its ground-truth depth along the optical axis.
pub fn make_view(i: usize, n: usize, w: u32, h: u32) -> (TrainView, Image<f32>) {
    let a = i as f64 / n as f64 * std::f64::consts::TAU;
    let c = Vector3::new(1.8 * a.cos(), 1.8 * a.sin(), 0.4 * (a * 2.0).sin());
    let pose = look_at(c);
    let cam = Pinhole::new(w as f64 * 0.9, w as f64 * 0.9, w as f64 / 2.0, h as f64 / 2.0, w, h);
    let mut rgb = Image::new(w, h, 3);
    let mut depth = Image::new(w, h, 1);
    for y in 0..h {
        for x in 0..w {
            let (o, d) = cam.ray_pixel(&pose, x, y);
            let (col, t) = trace(o, d);
            for k in 0..3 {
                rgb.set(x, y, k, col[k as usize]);
            }
            depth.set(x, y, 0, (t * d.dot(&pose.forward())) as f32);
        }
    }
    (TrainView { cam, pose, rgb, depth_prior: None }, depth)
}
