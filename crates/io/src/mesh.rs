//! Triangle meshes and point clouds.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A triangle mesh; `colors` and `normals` are either empty or one per vertex.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Mesh {
    pub vertices: Vec<Vector3<f32>>,
    pub faces: Vec<[u32; 3]>,
    pub colors: Vec<[u8; 3]>,
    pub normals: Vec<Vector3<f32>>,
}

/// A point cloud; `colors` and `normals` are either empty or one per point.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PointCloud {
    pub points: Vec<Vector3<f32>>,
    pub colors: Vec<[u8; 3]>,
    pub normals: Vec<Vector3<f32>>,
}

impl Mesh {
    /// Total surface area.
    pub fn area(&self) -> f64 {
        self.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| self.vertices[i as usize].cast::<f64>());
                (b - a).cross(&(c - a)).norm() * 0.5
            })
            .sum()
    }
}
