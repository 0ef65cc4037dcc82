//! Triangulated scene geometry: every primitive (quad, box, sphere, cylinder, torus) is turned into
//! triangles with per-vertex normals and metric texture coordinates. The ray tracer traces exactly these
//! triangles, so the rendered depth and the exported GT mesh agree to floating-point precision.

use nalgebra::{Matrix3, Vector3};
use std::f64::consts::PI;

/// Triangle soup with per-vertex attributes and a material per triangle.
#[derive(Clone, Debug, Default)]
pub(crate) struct Geometry {
    /// Vertex positions (world, metres), f64 so that exact depth can be recomputed.
    pub pos: Vec<Vector3<f64>>,
    /// Shading normals (unit).
    pub nrm: Vec<Vector3<f32>>,
    /// Texture coordinates in metres along the surface.
    pub uv: Vec<[f32; 2]>,
    /// Vertex indices.
    pub tris: Vec<[u32; 3]>,
    /// Material index of each triangle.
    pub mat: Vec<u16>,
    /// Object index of each triangle (0 = environment: walls, floor, ceiling).
    pub obj: Vec<u16>,
}

/// A rigid placement of a primitive: local frame (columns = local x, y, z in world) and origin.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Place {
    pub r: Matrix3<f64>,
    pub o: Vector3<f64>,
}

impl Place {
    /// Translation only.
    pub fn at(o: Vector3<f64>) -> Self {
        Self { r: Matrix3::identity(), o }
    }
    /// Rotation by `yaw` radians about the world z axis, then translation.
    pub fn yaw(o: Vector3<f64>, yaw: f64) -> Self {
        let (s, c) = yaw.sin_cos();
        Self { r: Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0), o }
    }
    fn p(&self, l: Vector3<f64>) -> Vector3<f64> {
        self.r * l + self.o
    }
    fn n(&self, l: Vector3<f64>) -> Vector3<f32> {
        (self.r * l).normalize().cast::<f32>()
    }
}

impl Geometry {
    fn vertex(&mut self, p: Vector3<f64>, n: Vector3<f32>, uv: [f32; 2]) -> u32 {
        self.pos.push(p);
        self.nrm.push(n);
        self.uv.push(uv);
        (self.pos.len() - 1) as u32
    }
    fn tri(&mut self, a: u32, b: u32, c: u32, mat: u16, obj: u16) {
        self.tris.push([a, b, c]);
        self.mat.push(mat);
        self.obj.push(obj);
    }

    /// A planar rectangle `corner + s eu + t ev`, s in [0, |eu|], t in [0, |ev|], split into two triangles.
    /// The geometric normal is `eu x ev`.
    pub fn quad(&mut self, corner: Vector3<f64>, eu: Vector3<f64>, ev: Vector3<f64>, mat: u16, obj: u16) {
        let n = eu.cross(&ev).normalize().cast::<f32>();
        let (lu, lv) = (eu.norm() as f32, ev.norm() as f32);
        let a = self.vertex(corner, n, [0.0, 0.0]);
        let b = self.vertex(corner + eu, n, [lu, 0.0]);
        let c = self.vertex(corner + eu + ev, n, [lu, lv]);
        let d = self.vertex(corner + ev, n, [0.0, lv]);
        self.tri(a, b, c, mat, obj);
        self.tri(a, c, d, mat, obj);
    }

    /// A box with half sizes `h` centred at the placement's origin, outward normals.
    pub fn cuboid(&mut self, pl: Place, h: Vector3<f64>, mat: u16, obj: u16) {
        let x = pl.r.column(0) * h.x;
        let y = pl.r.column(1) * h.y;
        let z = pl.r.column(2) * h.z;
        let c = pl.o;
        // each face: corner, eu, ev with eu x ev pointing outwards
        self.quad(c - x - y + z, x * 2.0, y * 2.0, mat, obj); // +z
        self.quad(c - x + y - z, x * 2.0, -y * 2.0, mat, obj); // -z
        self.quad(c + x - y - z, y * 2.0, z * 2.0, mat, obj); // +x
        self.quad(c - x + y - z, -y * 2.0, z * 2.0, mat, obj); // -x
        self.quad(c + x + y - z, -x * 2.0, z * 2.0, mat, obj); // +y
        self.quad(c - x - y - z, x * 2.0, z * 2.0, mat, obj); // -y
    }

    /// A UV sphere of radius `r` about the placement's origin with `seg` segments around and `seg / 2` from pole to pole.
    pub fn sphere(&mut self, pl: Place, r: f64, seg: u32, mat: u16, obj: u16) {
        let (nu, nv) = (seg.max(8), (seg / 2).max(4));
        let base = self.pos.len() as u32;
        for j in 0..=nv {
            let th = PI * j as f64 / nv as f64;
            for i in 0..=nu {
                let ph = 2.0 * PI * i as f64 / nu as f64;
                let l = Vector3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos());
                self.vertex(pl.p(l * r), pl.n(l), [(ph * r) as f32, (th * r) as f32]);
            }
        }
        let row = nu + 1;
        for j in 0..nv {
            for i in 0..nu {
                let (a, b, c, d) = (
                    base + j * row + i,
                    base + j * row + i + 1,
                    base + (j + 1) * row + i + 1,
                    base + (j + 1) * row + i,
                );
                if j != 0 {
                    self.tri(a, c, b, mat, obj);
                }
                if j != nv - 1 {
                    self.tri(a, d, c, mat, obj);
                }
            }
        }
    }

    /// A closed cylinder of radius `r` and height `h` standing on the placement's origin along its local z.
    pub fn cylinder(&mut self, pl: Place, r: f64, h: f64, seg: u32, mat: u16, obj: u16) {
        let nu = seg.max(8);
        let base = self.pos.len() as u32;
        for k in 0..2 {
            let z = h * k as f64;
            for i in 0..=nu {
                let ph = 2.0 * PI * i as f64 / nu as f64;
                let d = Vector3::new(ph.cos(), ph.sin(), 0.0);
                self.vertex(pl.p(d * r + Vector3::new(0.0, 0.0, z)), pl.n(d), [(ph * r) as f32, z as f32]);
            }
        }
        let row = nu + 1;
        for i in 0..nu {
            let (a, b, c, d) = (base + i, base + i + 1, base + row + i + 1, base + row + i);
            self.tri(a, b, c, mat, obj);
            self.tri(a, c, d, mat, obj);
        }
        // caps (flat normals)
        for (k, sign) in [(0.0, -1.0), (h, 1.0)] {
            let nz = pl.n(Vector3::new(0.0, 0.0, sign));
            let centre = self.vertex(pl.p(Vector3::new(0.0, 0.0, k)), nz, [0.0, 0.0]);
            let first = self.pos.len() as u32;
            for i in 0..=nu {
                let ph = 2.0 * PI * i as f64 / nu as f64;
                let (x, y) = (ph.cos() * r, ph.sin() * r);
                self.vertex(pl.p(Vector3::new(x, y, k)), nz, [x as f32, y as f32]);
            }
            for i in 0..nu {
                if sign > 0.0 {
                    self.tri(centre, first + i, first + i + 1, mat, obj);
                } else {
                    self.tri(centre, first + i + 1, first + i, mat, obj);
                }
            }
        }
    }

    /// A torus about the placement's local z axis: major radius `big`, tube radius `small`.
    pub fn torus(&mut self, pl: Place, big: f64, small: f64, seg: u32, mat: u16, obj: u16) {
        let nu = seg.max(8);
        let nv = (seg / 2).max(8);
        let base = self.pos.len() as u32;
        for j in 0..=nv {
            let th = 2.0 * PI * j as f64 / nv as f64;
            for i in 0..=nu {
                let ph = 2.0 * PI * i as f64 / nu as f64;
                let d = Vector3::new(ph.cos(), ph.sin(), 0.0);
                let n = d * th.cos() + Vector3::new(0.0, 0.0, th.sin());
                let p = d * big + n * small;
                self.vertex(pl.p(p), pl.n(n), [(ph * big) as f32, (th * small) as f32]);
            }
        }
        let row = nu + 1;
        for j in 0..nv {
            for i in 0..nu {
                let (a, b, c, d) = (
                    base + j * row + i,
                    base + j * row + i + 1,
                    base + (j + 1) * row + i + 1,
                    base + (j + 1) * row + i,
                );
                self.tri(a, b, c, mat, obj);
                self.tri(a, c, d, mat, obj);
            }
        }
    }

    /// Axis-aligned bounds of the triangles of the objects `obj >= first_obj` (all when 0).
    pub fn bounds(&self, first_obj: u16) -> (Vector3<f64>, Vector3<f64>) {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for (t, &o) in self.tris.iter().zip(&self.obj) {
            if o < first_obj {
                continue;
            }
            for &v in t {
                let p = self.pos[v as usize];
                lo = lo.inf(&p);
                hi = hi.sup(&p);
            }
        }
        (lo, hi)
    }
}
