//! Figures as images: a histogram bar chart of per-frame values (e.g. AbsRel). Heat maps of per-pixel
//! errors are the maps of [`crate::depth::absrel_map`] / [`crate::stereo::disparity_error_map`], written
//! with a colour map by the I/O layer.

use crate::{EvalError, Result};
use nevstereo_geom::Image;

/// Settings of [`histogram_image`].
#[derive(Clone, Debug, PartialEq)]
pub struct HistogramStyle {
    /// Image width and height in pixels.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Number of bins.
    pub bins: usize,
    /// Value range; `None` = the data's min and max.
    pub range: Option<(f64, f64)>,
}

impl Default for HistogramStyle {
    fn default() -> Self {
        Self { width: 480, height: 280, bins: 20, range: None }
    }
}

/// Bin counts of `values` over `bins` equal bins of `[lo, hi]` (last bin closed, values outside ignored).
pub fn histogram(values: &[f64], bins: usize, lo: f64, hi: f64) -> Vec<usize> {
    let mut h = vec![0usize; bins.max(1)];
    let w = (hi - lo) / h.len() as f64;
    for &v in values {
        if !v.is_finite() || v < lo || v > hi {
            continue;
        }
        let b = if w > 0.0 { ((v - lo) / w).floor() as usize } else { 0 };
        let n = h.len();
        h[b.min(n - 1)] += 1;
    }
    h
}

/// A bar chart of the histogram of `values` as an RGB image (white background, blue bars, grey axis),
/// and the bin edges used.
pub fn histogram_image(values: &[f64], style: &HistogramStyle) -> Result<(Image<u8>, Vec<f64>)> {
    let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if finite.is_empty() {
        return Err(EvalError::Empty("histogram: no finite values".into()));
    }
    let (lo, hi) = style.range.unwrap_or_else(|| {
        let lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if hi > lo { (lo, hi) } else { (lo - 0.5, lo + 0.5) }
    });
    let bins = style.bins.max(1);
    let h = histogram(&finite, bins, lo, hi);
    let (w, ht) = (style.width.max(bins as u32 + 20), style.height.max(40));
    let mut img = Image::<u8>::filled(w, ht, 3, 255);
    let (m, top) = (10u32, 10u32);
    let (pw, ph) = (w - 2 * m, ht - top - m);
    let maxc = *h.iter().max().unwrap_or(&1).max(&1) as f64;
    for (b, &c) in h.iter().enumerate() {
        let x0 = m + (b as u32 * pw) / bins as u32;
        let x1 = m + ((b as u32 + 1) * pw) / bins as u32;
        let bh = ((c as f64 / maxc) * ph as f64).round() as u32;
        for x in x0..x1.saturating_sub(1).max(x0 + 1).min(w) {
            for y in (top + ph - bh)..(top + ph) {
                let i = img.idx(x, y);
                img.data[i..i + 3].copy_from_slice(&[60, 110, 200]);
            }
        }
    }
    for x in m..m + pw {
        let i = img.idx(x, top + ph);
        img.data[i..i + 3].copy_from_slice(&[90, 90, 90]);
    }
    let edges = (0..=bins).map(|k| lo + (hi - lo) * k as f64 / bins as f64).collect();
    Ok((img, edges))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_counts_and_image() {
        let v = [0.0, 0.1, 0.1, 0.5, 1.0, f64::NAN];
        assert_eq!(histogram(&v, 2, 0.0, 1.0), vec![3, 2]);
        let (img, edges) = histogram_image(&v, &HistogramStyle { bins: 2, ..Default::default() }).unwrap();
        assert_eq!(edges, vec![0.0, 0.5, 1.0]);
        // the left bar (3) is taller than the right one (2): count blue pixels per half
        let blue = |x0: u32, x1: u32| {
            (x0..x1)
                .flat_map(|x| (0..img.height).map(move |y| (x, y)))
                .filter(|&(x, y)| img.pixel(x, y) == [60, 110, 200])
                .count()
        };
        let mid = img.width / 2;
        assert!(blue(0, mid) * 2 > blue(mid, img.width) * 3 - 2 * img.width as usize);
        assert!(blue(0, mid) > blue(mid, img.width));
        assert!(histogram_image(&[f64::NAN], &HistogramStyle::default()).is_err());
    }
}
