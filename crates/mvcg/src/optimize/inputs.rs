//! The input checks and the fixed part of the problem: invalid depth masked, neighbours, refinable views, gauges,
//! the scene scale.

use super::Problem;
use super::gauge::choose_gauges;
use crate::config::MvcgConfig;
use crate::geo::block_size;
use crate::neighbours::select_neighbours;
use crate::{MvcgError, ViewInput};
use nevstereo_geom::{DepthMap, Pose};
use nevstereo_io::SparsePoints;

/// Checks the views (sizes, channels, finite poses) and builds the problem: the raw depth with every invalid value
/// set to NaN, the valid and non-finite pixel counts, the neighbours at the initial poses, the refinable views
/// (valid depth and a neighbour) and one gauge per connected component.
pub(super) fn build_problem<'a>(
    views: &[ViewInput],
    init_poses: &[Pose],
    points: Option<&SparsePoints>,
    cfg: &'a MvcgConfig,
) -> Result<Problem<'a>, MvcgError> {
    let v = views.len();
    let mut raw = Vec::with_capacity(v);
    let mut valid = vec![0usize; v];
    let mut nonfinite = vec![0usize; v];
    for (i, view) in views.iter().enumerate() {
        let d = &view.depth;
        if d.width != view.camera.width || d.height != view.camera.height || d.channels != 1 {
            return Err(MvcgError::Input(format!(
                "view {} ('{}'): depth is {}x{}x{}, camera is {}x{} (1 channel expected)",
                i, view.name, d.width, d.height, d.channels, view.camera.width, view.camera.height
            )));
        }
        if d.data.len() != (d.width * d.height) as usize {
            return Err(MvcgError::Input(format!("view {} ('{}'): depth buffer has the wrong length", i, view.name)));
        }
        if let Some(img) = &view.image
            && (!img.same_size(d) || img.channels != 3)
        {
            return Err(MvcgError::Input(format!(
                "view {} ('{}'): image is {}x{}x{}, depth is {}x{} (RGB expected)",
                i, view.name, img.width, img.height, img.channels, d.width, d.height
            )));
        }
        if !view.pose.is_finite() {
            return Err(MvcgError::Input(format!("view {} ('{}'): pose is not finite", i, view.name)));
        }
        let mut r = d.clone();
        for x in r.data.iter_mut() {
            if !x.is_finite() {
                nonfinite[i] += 1;
            }
            if DepthMap::valid_depth(*x) {
                valid[i] += 1;
            } else {
                *x = f32::NAN;
            }
        }
        if nonfinite[i] > 0 {
            tracing::warn!("view '{}': {} non-finite depth values treated as invalid", view.name, nonfinite[i]);
        }
        if valid[i] == 0 {
            tracing::warn!("view '{}': no valid depth; kept in the output but not refined", view.name);
        }
        raw.push(r);
    }
    let usable: Vec<bool> = valid.iter().map(|&n| n > 0).collect();
    let (nbrs, nsrc) = select_neighbours(
        init_poses,
        &usable,
        points,
        cfg.num_neighbors,
        cfg.max_axis_angle_deg,
        cfg.min_shared_points,
    );
    let refinable: Vec<bool> = (0..v).map(|i| usable[i] && !nbrs[i].is_empty()).collect();
    for i in 0..v {
        if usable[i] && nbrs[i].is_empty() {
            tracing::warn!("view '{}': no neighbour; kept, flagged, pose left unrefined", views[i].name);
        }
    }
    let gauge = choose_gauges(&nbrs, &refinable, cfg.gauge_view)?;
    let scale = median_depth(&raw);
    Ok(Problem {
        cams: views.iter().map(|x| x.camera).collect(),
        raw,
        nbrs,
        nsrc,
        refinable,
        gauge,
        total_valid: valid.iter().sum(),
        valid,
        nonfinite,
        scale,
        bsz: block_size(cfg.grid_w * cfg.grid_h),
        cfg,
    })
}

/// Median of the valid depths (subsampled), 1.0 when there is none.
fn median_depth(raw: &[DepthMap]) -> f64 {
    let mut d: Vec<f32> =
        raw.iter().flat_map(|m| m.data.iter().step_by(7).copied().filter(|x| DepthMap::valid_depth(*x))).collect();
    if d.is_empty() {
        return 1.0;
    }
    let k = d.len() / 2;
    d.select_nth_unstable_by(k, f32::total_cmp);
    d[k] as f64
}
