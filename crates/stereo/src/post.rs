//! Disparity post-processing: speckle removal and background-side filling of invalid pixels.

use crate::{Disparity, PixelState};

/// Removes connected regions (4-neighbours whose disparities differ by at most `range`) of at most `max_size`
/// pixels, setting them to NaN (OpenCV's `filterSpeckles`). NaN pixels are invalid and never join a region.
/// Returns the number of pixels removed.
pub fn speckle_filter(disp: &mut [f32], w: usize, h: usize, max_size: usize, range: f32) -> usize {
    let n = w * h;
    let mut label = vec![0u32; n]; // 0 = unvisited
    let mut stack: Vec<usize> = Vec::new();
    let mut region: Vec<usize> = Vec::new();
    let mut next = 1u32;
    let mut removed = 0;
    for start in 0..n {
        if label[start] != 0 || !disp[start].is_finite() {
            continue;
        }
        region.clear();
        stack.clear();
        stack.push(start);
        label[start] = next;
        while let Some(p) = stack.pop() {
            region.push(p);
            let (x, y) = (p % w, p / w);
            let dp = disp[p];
            let mut visit = |q: usize| {
                if label[q] == 0 && disp[q].is_finite() && (disp[q] - dp).abs() <= range {
                    label[q] = next;
                    stack.push(q);
                }
            };
            if x > 0 {
                visit(p - 1);
            }
            if x + 1 < w {
                visit(p + 1);
            }
            if y > 0 {
                visit(p - w);
            }
            if y + 1 < h {
                visit(p + w);
            }
        }
        if region.len() <= max_size {
            for &p in &region {
                disp[p] = f32::NAN;
            }
            removed += region.len();
        }
        next += 1;
    }
    removed
}

/// Fills every run of invalid pixels along a row with the smaller (background) of the nearest valid disparities
/// on its left and right; a run touching the left or right image border takes the value of its one valid
/// neighbour. Filled pixels get [`PixelState::Filled`]. Rows without any valid pixel stay invalid.
/// Returns the number of pixels filled.
pub fn fill_background(d: &mut Disparity) -> usize {
    let w = d.width() as usize;
    let mut filled = 0;
    for (row, st) in d.disp.data.chunks_exact_mut(w).zip(d.state.data.chunks_exact_mut(w)) {
        let mut x = 0;
        while x < w {
            if st[x] != PixelState::Invalid as u8 {
                x += 1;
                continue;
            }
            let a = x;
            while x < w && st[x] == PixelState::Invalid as u8 {
                x += 1;
            }
            let left = (a > 0).then(|| row[a - 1]);
            let right = (x < w).then(|| row[x]);
            let v = match (left, right) {
                (Some(l), Some(r)) => l.min(r),
                (Some(l), None) => l,
                (None, Some(r)) => r,
                (None, None) => continue,
            };
            for i in a..x {
                row[i] = v;
                st[i] = PixelState::Filled as u8;
            }
            filled += x - a;
        }
    }
    filled
}

#[cfg(test)]
mod tests {
    use super::*;
    use nevstereo_geom::Image;

    #[test]
    fn speckles_are_removed_and_large_regions_kept() {
        let (w, h) = (10, 10);
        let mut d = vec![5.0f32; w * h];
        // a 2x2 island at disparity 20
        for (x, y) in [(3, 3), (4, 3), (3, 4), (4, 4)] {
            d[y * w + x] = 20.0;
        }
        let removed = speckle_filter(&mut d, w, h, 4, 1.0);
        assert_eq!(removed, 4);
        assert!(d[3 * w + 3].is_nan() && d[0] == 5.0);
        let mut d2 = vec![5.0f32; w * h];
        assert_eq!(speckle_filter(&mut d2, w, h, 4, 1.0), 0);
    }

    #[test]
    fn fill_takes_the_background_side() {
        let mut d = Disparity::invalid(7, 1);
        let v = [f32::NAN, 9.0, f32::NAN, f32::NAN, 3.0, f32::NAN, f32::NAN];
        d.disp = Image::from_vec(7, 1, 1, v.to_vec()).unwrap();
        for (s, x) in d.state.data.iter_mut().zip(v) {
            *s = if x.is_finite() { 1 } else { 0 };
        }
        assert_eq!(fill_background(&mut d), 5);
        assert_eq!(d.disp.data, vec![9.0, 9.0, 3.0, 3.0, 3.0, 3.0, 3.0]);
        assert_eq!(d.state.data, vec![2, 1, 2, 2, 1, 2, 2]);
    }
}
