//! Why a fused mesh came out empty: the reason an empty result's error gives, so that a 0-face mesh is never
//! written as if it were a result.

use crate::mesh::{MeshConfig, extract_mesh};
use crate::tsdf::{DepthFrame, TsdfVolume};
use nevstereo_geom::DepthMap;

/// The median footprint of a depth pixel (depth / focal length, metres) over a sample of the frames' valid
/// pixels; `None` without valid depth.
pub fn median_pixel_footprint(frames: &[DepthFrame]) -> Option<f64> {
    let mut fp: Vec<f64> = vec![];
    for f in frames {
        let step = (f.depth.data.len() / 4096).max(1);
        let focal = 0.5 * (f.cam.fx + f.cam.fy);
        fp.extend(f.depth.data.iter().step_by(step).filter(|&&z| DepthMap::valid_depth(z)).map(|&z| z as f64 / focal));
    }
    if fp.is_empty() {
        return None;
    }
    let mid = fp.len() / 2;
    Some(*fp.select_nth_unstable_by(mid, f64::total_cmp).1)
}

/// Why `extract_mesh(vol, cfg)` has no face, for a volume that integrated `frames`: no depth in the volume's
/// range, every face in a fragment below `min_fragment_faces`, voxels much smaller than a depth pixel's
/// footprint (so almost no voxel is seen by enough views), or depth maps that do not agree.
pub fn empty_mesh_reason(vol: &TsdfVolume, cfg: &MeshConfig, frames: &[DepthFrame]) -> String {
    let st = vol.stats();
    let t = vol.config();
    if st.valid_pixels == 0 {
        return format!(
            "no depth pixel was fused ({} invalid, {} outside the depth range [{:.3e}, {:.3e}])",
            st.invalid_pixels, st.out_of_range_pixels, t.min_depth, t.max_depth
        );
    }
    if cfg.min_fragment_faces > 0 {
        let all =
            extract_mesh(vol, &MeshConfig { min_fragment_faces: 0, normals: false, colors: false, ..cfg.clone() });
        if !all.faces.is_empty() {
            return format!(
                "all {} faces lie in fragments of fewer than min_fragment_faces = {} faces",
                all.faces.len(),
                cfg.min_fragment_faces
            );
        }
    }
    let fused = format!("{} depth pixels were fused into {} blocks", st.valid_pixels, vol.num_blocks());
    if let Some(fp) = median_pixel_footprint(frames)
        && t.voxel_size < 0.5 * fp
    {
        return format!(
            "{fused}, but the voxel ({:.3e}) is {:.0} times smaller than a depth pixel's footprint ({fp:.3e} at the \
             median depth), so almost no voxel is seen by more views than min_weight = {} asks for",
            t.voxel_size,
            fp / t.voxel_size,
            cfg.min_weight
        );
    }
    format!(
        "{fused}, but no surface was seen with a weight above min_weight = {}: the depth maps or their poses do not \
         agree",
        cfg.min_weight
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tsdf::TsdfConfig;
    use nevstereo_geom::{Image, Pinhole, Pose};

    #[test]
    fn the_reason_names_missing_depth_and_too_small_voxels() {
        let cam = Pinhole { fx: 50.0, fy: 50.0, cx: 16.0, cy: 12.0, width: 32, height: 24 };
        let pose = Pose::default();
        let mut depth: DepthMap = Image::new(32, 24, 1);
        let cfg = MeshConfig::default();
        let mut vol = TsdfVolume::new(TsdfConfig { voxel_size: 0.01, ..Default::default() }).unwrap();
        let frames = [DepthFrame { cam: &cam, pose: &pose, depth: &depth, color: None }];
        vol.integrate(&frames[0]).unwrap();
        let r = empty_mesh_reason(&vol, &cfg, &frames);
        assert!(r.starts_with("no depth pixel was fused (768 invalid, 0 outside the depth range"), "{r}");

        depth.data.fill(2.0);
        let frames = [DepthFrame { cam: &cam, pose: &pose, depth: &depth, color: None }];
        let mut vol = TsdfVolume::new(TsdfConfig { voxel_size: 1e-4, ..Default::default() }).unwrap();
        vol.integrate(&frames[0]).unwrap();
        assert!(extract_mesh(&vol, &cfg).faces.is_empty());
        let r = empty_mesh_reason(&vol, &cfg, &frames);
        assert_eq!(median_pixel_footprint(&frames), Some(2.0 / 50.0));
        assert!(r.starts_with("768 depth pixels were fused into "), "{r}");
        assert!(r.contains(" is 400 times smaller than a depth pixel's footprint (4.000e-2"), "{r}");
    }
}
