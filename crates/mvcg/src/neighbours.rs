//! Neighbour selection N(i): by shared sparse points when the scene has them, else by camera distance
//! among views with similar viewing directions (docs/method.md section 7).

use nevstereo_geom::Pose;
use nevstereo_io::SparsePoints;

/// How the neighbours of a view were chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NeighbourSource {
    /// Most shared sparse points.
    SharedPoints,
    /// Nearest camera centres among views with optical axes within the angle limit.
    Geometric,
    /// The view is not usable (no valid depth) or nothing qualified.
    None,
}

/// Selects up to `n` neighbours of every view. `usable[j] = false` excludes view j both as a view and as a
/// neighbour (e.g. a view without valid depth). Neighbour lists are sorted best first; ties go to the lower index.
pub fn select_neighbours(
    poses: &[Pose],
    usable: &[bool],
    points: Option<&SparsePoints>,
    n: usize,
    max_axis_angle_deg: f64,
    min_shared_points: usize,
) -> (Vec<Vec<usize>>, Vec<NeighbourSource>) {
    let v = poses.len();
    let cos_max = max_axis_angle_deg.to_radians().cos();
    // co-visibility counts from the sparse tracks
    let covis: Option<Vec<Vec<u32>>> = points.filter(|p| !p.points.is_empty()).map(|pts| {
        let mut m = vec![vec![0u32; v]; v];
        for p in &pts.points {
            let mut views: Vec<usize> = p.track.iter().map(|t| t.0).filter(|&i| i < v).collect();
            views.sort_unstable();
            views.dedup();
            for (a, &i) in views.iter().enumerate() {
                for &j in &views[a + 1..] {
                    m[i][j] += 1;
                    m[j][i] += 1;
                }
            }
        }
        m
    });
    let mut out = Vec::with_capacity(v);
    let mut src = Vec::with_capacity(v);
    for i in 0..v {
        if !usable[i] {
            out.push(vec![]);
            src.push(NeighbourSource::None);
            continue;
        }
        if let Some(m) = &covis {
            let mut c: Vec<(u32, usize)> = (0..v)
                .filter(|&j| j != i && usable[j] && m[i][j] as usize >= min_shared_points.max(1))
                .map(|j| (m[i][j], j))
                .collect();
            if !c.is_empty() {
                c.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
                out.push(c.into_iter().take(n).map(|x| x.1).collect());
                src.push(NeighbourSource::SharedPoints);
                continue;
            }
            tracing::warn!("view {i}: no view shares sparse points with it; falling back to geometric neighbours");
        }
        let fi = poses[i].forward();
        let mut c: Vec<(f64, usize)> = (0..v)
            .filter(|&j| j != i && usable[j] && fi.dot(&poses[j].forward()) > cos_max)
            .map(|j| ((poses[j].center() - poses[i].center()).norm(), j))
            .collect();
        c.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let list: Vec<usize> = c.into_iter().take(n).map(|x| x.1).collect();
        src.push(if list.is_empty() { NeighbourSource::None } else { NeighbourSource::Geometric });
        out.push(list);
    }
    (out, src)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nevstereo_geom::{Matrix3, Vector3};
    use nevstereo_io::SparsePoint;

    fn yaw(deg: f64, x: f64) -> Pose {
        let (s, c) = deg.to_radians().sin_cos();
        // rotation about the y axis (camera y points down): forward = (s, 0, c)
        Pose::new(Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c), Vector3::new(x, 0.0, 0.0))
    }

    #[test]
    fn geometric_neighbours_respect_angle_and_distance() {
        let poses = vec![yaw(0.0, 0.0), yaw(10.0, 1.0), yaw(0.0, 3.0), yaw(90.0, 0.5), yaw(0.0, 2.0)];
        let usable = vec![true, true, true, true, false];
        let (nb, src) = select_neighbours(&poses, &usable, None, 2, 60.0, 1);
        assert_eq!(nb[0], vec![1, 2]); // 3 looks 90 deg away, 4 unusable
        assert_eq!(nb[3], Vec::<usize>::new());
        assert_eq!(src[3], NeighbourSource::None);
        assert_eq!(src[4], NeighbourSource::None);
        assert_eq!(src[0], NeighbourSource::Geometric);
    }

    #[test]
    fn shared_points_rank_by_count() {
        let poses = vec![yaw(0.0, 0.0), yaw(0.0, 1.0), yaw(0.0, 2.0)];
        let p = |views: &[usize]| SparsePoint {
            xyz: Vector3::zeros(),
            rgb: [0; 3],
            error: 0.0,
            track: views.iter().map(|&i| (i, [0.0, 0.0])).collect(),
        };
        let pts = SparsePoints { points: vec![p(&[0, 2]), p(&[0, 2]), p(&[0, 1])] };
        let (nb, src) = select_neighbours(&poses, &[true; 3], Some(&pts), 5, 60.0, 1);
        assert_eq!(nb[0], vec![2, 1]);
        assert_eq!(nb[1], vec![0]);
        assert_eq!(src[1], NeighbourSource::SharedPoints);
    }
}
