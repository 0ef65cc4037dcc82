//! Camera-frame normals of the kept depth (the point-to-plane direction of the dense BA's residual).

use nevstereo_geom::{DepthMap, Pinhole};

/// Camera-frame unit normals (facing the camera) from the box-smoothed kept depth; NaN where unknown.
pub(super) fn normals_from_depth(
    cam: &Pinhole,
    depth: &DepthMap,
    mask: &[bool],
    r: usize,
    min_frac: f64,
) -> Vec<[f32; 3]> {
    let (w, h) = (depth.width as usize, depth.height as usize);
    let nan = [f32::NAN; 3];
    let mut out = vec![nan; w * h];
    if w == 0 || h == 0 {
        return out;
    }
    // integral images of the kept depth and of the count
    let mut s = vec![0.0f64; (w + 1) * (h + 1)];
    let mut c = vec![0u32; (w + 1) * (h + 1)];
    for y in 0..h {
        let (mut rs, mut rc) = (0.0, 0u32);
        for x in 0..w {
            let d = depth.data[y * w + x];
            if mask[y * w + x] && DepthMap::valid_depth(d) {
                rs += d as f64;
                rc += 1;
            }
            s[(y + 1) * (w + 1) + x + 1] = s[y * (w + 1) + x + 1] + rs;
            c[(y + 1) * (w + 1) + x + 1] = c[y * (w + 1) + x + 1] + rc;
        }
    }
    let r = r.max(1);
    let smooth = |x: usize, y: usize| -> Option<f64> {
        let (x0, y0, x1, y1) = (x.saturating_sub(r), y.saturating_sub(r), (x + r + 1).min(w), (y + r + 1).min(h));
        let at = |xx: usize, yy: usize| yy * (w + 1) + xx;
        let n = c[at(x1, y1)] + c[at(x0, y0)] - c[at(x0, y1)] - c[at(x1, y0)];
        let area = ((x1 - x0) * (y1 - y0)) as u32;
        if n < 3 || (n as f64) < min_frac * area as f64 {
            return None;
        }
        let sum = s[at(x1, y1)] + s[at(x0, y0)] - s[at(x0, y1)] - s[at(x1, y0)];
        Some(sum / n as f64)
    };
    let pt = |x: usize, y: usize, d: f64| cam.unproject(x as f64 + 0.5, y as f64 + 0.5, d);
    for y in r..h.saturating_sub(r) {
        for x in r..w.saturating_sub(r) {
            let Some(dc) = smooth(x, y) else { continue };
            let (Some(dl), Some(dr), Some(du), Some(dd)) =
                (smooth(x - r, y), smooth(x + r, y), smooth(x, y - r), smooth(x, y + r))
            else {
                continue;
            };
            let lo = dc.min(dl).min(dr).min(du).min(dd);
            let hi = dc.max(dl).max(dr).max(du).max(dd);
            if hi > 1.3 * lo {
                continue;
            }
            let tx = pt(x + r, y, dr) - pt(x - r, y, dl);
            let ty = pt(x, y + r, dd) - pt(x, y - r, du);
            let mut n = tx.cross(&ty);
            let len = n.norm();
            if len <= 0.0 || !len.is_finite() {
                continue;
            }
            n /= len;
            if n.dot(&pt(x, y, dc)) > 0.0 {
                n = -n;
            }
            out[y * w + x] = [n.x as f32, n.y as f32, n.z as f32];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nevstereo_geom::Vector3;

    #[test]
    fn normals_of_a_tilted_plane() {
        let cam = Pinhole::new(60.0, 60.0, 40.0, 30.0, 80, 60);
        // plane n . X = 3 in camera coordinates, n tilted
        let n = Vector3::new(0.3, -0.4, -1.0).normalize();
        let mut d = DepthMap::new(80, 60, 1);
        for y in 0..60 {
            for x in 0..80 {
                let r = cam.unproject(x as f64 + 0.5, y as f64 + 0.5, 1.0);
                d.set(x, y, 0, (-3.0 / n.dot(&r)) as f32);
            }
        }
        let mask = vec![true; 80 * 60];
        let nm = normals_from_depth(&cam, &d, &mask, 3, 0.2);
        let mut worst = 0.0f64;
        for y in 5..55 {
            for x in 5..75 {
                let v = nm[y * 80 + x];
                let m = Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64);
                worst = worst.max(m.dot(&n).clamp(-1.0, 1.0).acos().to_degrees());
            }
        }
        // box-smoothed depth is not exactly planar on a tilted plane (depth is not affine in pixels): a few degrees
        assert!(worst < 4.0, "normal error {worst} deg");
    }
}
