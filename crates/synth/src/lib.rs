//! nevstereo-synth: procedural scenes with exact ground truth, rendered by a CPU ray tracer.
//!
//! A [`SynthScene`] is a triangulated scene (table-top objects, a furnished room, or a room with a bare
//! white back wall). Every primitive (boxes, spheres, cylinders, tori, walls) is tessellated once into
//! triangles, and the ray tracer traces exactly these triangles (BVH, f32 traversal, f64 refinement of
//! the depth), so the rendered depth, the sparse points and the exported [`SynthScene::mesh`] agree to
//! floating-point precision.
//!
//! World frame: metres, z up. Poses are camera-to-world in OpenCV axes (see `nevstereo-geom`).
//!
//! ```no_run
//! use nevstereo_synth::{SceneKind, SynthScene, Trajectory};
//! use nevstereo_geom::ViewRenderer;
//! let scene = SynthScene::new(SceneKind::Room, 0);
//! let poses = scene.trajectory(Trajectory::Orbit, 10, 0);
//! let cam = SynthScene::default_camera(320, 240);
//! let view = scene.render(&cam, &poses[0]).unwrap();
//! assert_eq!(view.depth.width, 320);
//! ```

mod bvh;
pub mod dataset;
mod geometry;
mod render;
mod scenes;
mod sparse;
mod texture;
mod trajectory;

pub use trajectory::look_at;

use nalgebra::Vector3;
use nevstereo_geom::Pinhole;
use serde::{Deserialize, Serialize};

/// Errors of the generator.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A name that is not a scene kind or trajectory.
    #[error("unknown {what} '{name}' (expected one of: {expected})")]
    UnknownName {
        /// What was named (scene, trajectory).
        what: &'static str,
        /// The name given.
        name: String,
        /// The valid names.
        expected: &'static str,
    },
    /// Bad parameters (image size, view count).
    #[error("invalid parameter: {0}")]
    Invalid(String),
}

/// Which procedural scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SceneKind {
    /// A textured table with boxes, spheres, cylinders and a torus, at object scale (like MobileBrick / HOPE),
    /// inside a textured studio box so that every pixel has depth.
    Tabletop,
    /// A furnished room (like Redwood): walls, floor, ceiling, table, sofa, cabinet, shelf, chair, ...
    Room,
    /// The room with a uniform white back wall and nothing in front of it (the paper's textureless failure case).
    TexturelessWall,
    /// A building front with pillars, window frames, balconies and street furniture (2 to 9 m), made for the
    /// forward-facing trajectory.
    Facade,
    /// One composite object (a weakly textured vase with a handle and a lid, and a small figure) on a turntable
    /// disc in a small studio, orbited closely (0.15 to 0.9 m).
    Turntable,
}

impl SceneKind {
    /// The command-line names.
    pub const NAMES: &'static str = "tabletop, room, textureless-wall, facade, turntable";
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            SceneKind::Tabletop => "tabletop",
            SceneKind::Room => "room",
            SceneKind::TexturelessWall => "textureless-wall",
            SceneKind::Facade => "facade",
            SceneKind::Turntable => "turntable",
        }
    }
}

impl std::str::FromStr for SceneKind {
    type Err = SynthError;
    fn from_str(s: &str) -> Result<Self, SynthError> {
        match s {
            "tabletop" => Ok(SceneKind::Tabletop),
            "room" => Ok(SceneKind::Room),
            "textureless-wall" | "textureless_wall" | "textureless" => Ok(SceneKind::TexturelessWall),
            "facade" => Ok(SceneKind::Facade),
            "turntable" => Ok(SceneKind::Turntable),
            _ => Err(SynthError::UnknownName { what: "scene", name: s.to_string(), expected: SceneKind::NAMES }),
        }
    }
}

/// Camera trajectories.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Trajectory {
    /// A full circle around the content, looking at it (object-centric capture).
    Orbit,
    /// A smooth, sequential hand-held-like sweep over part of a circle with varying height (video capture).
    Video,
    /// Forward-facing captures (LLFF-like): positions on a small spiral, all looking at the same point.
    Forward,
}

impl Trajectory {
    /// The command-line names.
    pub const NAMES: &'static str = "orbit, video, forward";
}

impl std::str::FromStr for Trajectory {
    type Err = SynthError;
    fn from_str(s: &str) -> Result<Self, SynthError> {
        match s {
            "orbit" => Ok(Trajectory::Orbit),
            "video" => Ok(Trajectory::Video),
            "forward" => Ok(Trajectory::Forward),
            _ => Err(SynthError::UnknownName { what: "trajectory", name: s.to_string(), expected: Trajectory::NAMES }),
        }
    }
}

/// Rendering and tessellation settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SynthConfig {
    /// Supersampling: `n x n` samples per pixel on a rotated grid (1 = one sample at the pixel centre).
    pub supersampling: u32,
    /// Shadow rays per sub-sample, stratified over the area lights (soft shadows, deterministic).
    pub shadow_rays: u32,
    /// Ambient light level (fraction of the albedo seen in full shadow).
    pub ambient: f32,
    /// Gain of the direct light.
    pub light_gain: f32,
    /// Use photo textures cut from the images in `../shared/data` (warned and replaced by procedural
    /// textures when the folder is absent).
    pub photo_textures: bool,
    /// Segments per full turn of the tessellated spheres, cylinders and tori.
    pub segments: u32,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self { supersampling: 2, shadow_rays: 2, ambient: 0.3, light_gain: 1.1, photo_textures: true, segments: 96 }
    }
}

/// A procedural scene with exact ground truth; renders through [`nevstereo_geom::ViewRenderer`].
pub struct SynthScene {
    kind: SceneKind,
    seed: u64,
    config: SynthConfig,
    layout: scenes::Layout,
    bvh: bvh::Bvh,
    /// Geometric normal of each triangle (unit, f32).
    tri_normal: Vec<[f32; 3]>,
    photos: &'static [nevstereo_geom::Image<f32>],
}

impl SynthScene {
    /// Builds scene `kind` with the layout, colours and textures drawn from `seed`, default settings.
    pub fn new(kind: SceneKind, seed: u64) -> Self {
        Self::with_config(kind, seed, SynthConfig::default())
    }

    /// Builds scene `kind` with explicit settings.
    pub fn with_config(kind: SceneKind, seed: u64, config: SynthConfig) -> Self {
        let layout = scenes::build(kind, seed, config.segments.max(8));
        let bvh = bvh::Bvh::build(&layout.geo);
        let g = &layout.geo;
        let tri_normal = g
            .tris
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|v| g.pos[v as usize]);
                let n = (b - a).cross(&(c - a)).normalize().cast::<f32>();
                [n.x, n.y, n.z]
            })
            .collect();
        let photos: &'static [nevstereo_geom::Image<f32>] = if config.photo_textures { texture::photos() } else { &[] };
        Self { kind, seed, config, layout, bvh, tri_normal, photos }
    }

    /// The scene kind.
    pub fn kind(&self) -> SceneKind {
        self.kind
    }
    /// The seed the scene was built from.
    pub fn seed(&self) -> u64 {
        self.seed
    }
    /// The settings.
    pub fn config(&self) -> &SynthConfig {
        &self.config
    }
    /// Number of triangles of the scene.
    pub fn num_triangles(&self) -> usize {
        self.layout.geo.tris.len()
    }

    /// Axis-aligned bounds (min, max) of the whole scene (room or studio shell included), metres.
    pub fn bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        self.layout.geo.bounds(0)
    }
    /// Axis-aligned bounds of the content (every object except the enclosing floor, walls and ceiling).
    pub fn content_bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        self.layout.geo.bounds(1)
    }
    /// The scene size: the length of the diagonal of [`SynthScene::bounds`], metres.
    pub fn extent(&self) -> f64 {
        let (lo, hi) = self.bounds();
        (hi - lo).norm()
    }
    /// The point the trajectories look at.
    pub fn target(&self) -> Vector3<f64> {
        self.layout.view.target
    }

    /// A pinhole camera with a 60-degree horizontal field of view, principal point at the image centre.
    pub fn default_camera(width: u32, height: u32) -> Pinhole {
        let f = 0.5 * width as f64 / (30f64).to_radians().tan();
        Pinhole::new(f, f, width as f64 * 0.5, height as f64 * 0.5, width, height)
    }

    /// The exact GT mesh: every triangle the ray tracer traces (shell included), with per-vertex normals
    /// and albedo colours.
    pub fn mesh(&self) -> nevstereo_io::Mesh {
        self.mesh_of(0)
    }
    /// The GT mesh of the content only (floor, walls and ceiling of the shell left out), for object-level
    /// mesh metrics (MobileBrick-style).
    pub fn content_mesh(&self) -> nevstereo_io::Mesh {
        self.mesh_of(1)
    }

    fn mesh_of(&self, first_obj: u16) -> nevstereo_io::Mesh {
        let g = &self.layout.geo;
        let mut map = vec![u32::MAX; g.pos.len()];
        let mut mesh = nevstereo_io::Mesh::default();
        for (i, t) in g.tris.iter().enumerate() {
            if g.obj[i] < first_obj {
                continue;
            }
            let mat = &self.layout.materials[g.mat[i] as usize];
            let mut f = [0u32; 3];
            for (k, &v) in t.iter().enumerate() {
                let v = v as usize;
                if map[v] == u32::MAX {
                    map[v] = mesh.vertices.len() as u32;
                    mesh.vertices.push(g.pos[v].cast::<f32>());
                    mesh.normals.push(g.nrm[v]);
                    let c = mat.eval(g.uv[v], self.photos);
                    mesh.colors.push(c.map(|x| (x.clamp(0.0, 1.0) * 255.0).round() as u8));
                }
                f[k] = map[v];
            }
            mesh.faces.push(f);
        }
        mesh
    }
}

#[cfg(test)]
mod tests;
