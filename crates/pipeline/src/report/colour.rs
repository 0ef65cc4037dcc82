//! Colour scales of the report's maps: turbo over a range shared by a row, and its colour bar as inline SVG.

use nevstereo_geom::Image;
use nevstereo_io::image_io::turbo;

/// Colour of the pixels a map has no value for.
pub const INVALID: [u8; 3] = [48, 48, 48];

/// A value range shown with one colour scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scale {
    pub lo: f32,
    pub hi: f32,
}

impl Scale {
    /// The `p_lo` / `p_hi` quantiles of the valid values of `maps` (finite and > 0); `None` when there are none.
    pub fn of_quantiles<'a>(maps: impl IntoIterator<Item = &'a Image<f32>>, p_lo: f64, p_hi: f64) -> Option<Scale> {
        let mut v: Vec<f32> =
            maps.into_iter().flat_map(|m| m.data.iter().copied()).filter(|x| x.is_finite() && *x > 0.0).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(|a, b| a.total_cmp(b));
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        let (lo, hi) = (q(p_lo), q(p_hi));
        Some(if hi > lo { Scale { lo, hi } } else { Scale { lo, hi: lo + 1e-3_f32.max(lo.abs() * 1e-3) } })
    }

    /// Colourises the first channel of `img`: valid values (finite, and > 0 when `positive`) by turbo over the
    /// range, clamped; the others [`INVALID`].
    pub fn colourise(&self, img: &Image<f32>, positive: bool) -> Image<u8> {
        let c = img.channels.max(1) as usize;
        let span = self.hi - self.lo;
        let mut data = Vec::with_capacity(img.num_pixels() * 3);
        for v in img.data.iter().step_by(c) {
            let ok = v.is_finite() && (!positive || *v > 0.0);
            data.extend_from_slice(&if ok { turbo((v - self.lo) / span) } else { INVALID });
        }
        Image { width: img.width, height: img.height, channels: 3, data }
    }

    /// A vertical colour bar (`height` pixels) with five labelled ticks, as inline SVG; `id` names its gradient
    /// uniquely in the page.
    pub fn colour_bar(&self, id: &str, unit: &str, height: u32) -> String {
        let mut stops = String::new();
        for k in 0..=10 {
            let [r, g, b] = turbo(k as f32 / 10.0);
            stops.push_str(&format!("<stop offset=\"{}%\" stop-color=\"rgb({r},{g},{b})\"/>", k * 10));
        }
        let (top, bar_h) = (8.0, height as f64 - 26.0);
        let mut ticks = String::new();
        for k in 0..=4 {
            let f = k as f64 / 4.0;
            let y = top + bar_h * (1.0 - f);
            let v = self.lo as f64 + f * (self.hi - self.lo) as f64;
            ticks.push_str(&format!(
                "<line x1=\"18\" x2=\"22\" y1=\"{y:.1}\" y2=\"{y:.1}\" stroke=\"#333\"/><text x=\"24\" y=\"{:.1}\" \
                 font-size=\"10\">{}</text>",
                y + 3.5,
                tick_label(v, (self.hi - self.lo) as f64)
            ));
        }
        format!(
            "<svg class=\"cbar\" width=\"78\" height=\"{height}\" viewBox=\"0 0 78 {height}\" role=\"img\" \
             aria-label=\"colour bar {lo} to {hi} {unit}\"><defs><linearGradient id=\"{id}\" x1=\"0\" y1=\"1\" x2=\"0\" \
             y2=\"0\">{stops}</linearGradient></defs><rect x=\"4\" y=\"{top}\" width=\"14\" height=\"{bar_h}\" \
             fill=\"url(#{id})\" stroke=\"#333\" stroke-width=\"0.5\"/>{ticks}<text x=\"4\" y=\"{}\" \
             font-size=\"9\" fill=\"#555\">{unit}</text></svg>",
            height - 1,
            lo = self.lo,
            hi = self.hi,
        )
    }
}

/// A tick label with as many decimals as the span needs.
fn tick_label(v: f64, span: f64) -> String {
    let decimals = if span <= 0.0 { 3 } else { (2.0 - span.log10().floor()).clamp(0.0, 6.0) as usize };
    format!("{v:.decimals$}")
}

/// An 8-bit RGB copy of a float image in [0, 1] (1, 3 or 4 channels; grey is repeated, alpha dropped).
pub fn rgb8(img: &Image<f32>) -> Image<u8> {
    let c = img.channels.max(1) as usize;
    let q = |v: f32| if v.is_finite() { (v.clamp(0.0, 1.0) * 255.0).round() as u8 } else { 0 };
    let mut data = Vec::with_capacity(img.num_pixels() * 3);
    for px in img.data.chunks(c) {
        if c >= 3 {
            data.extend_from_slice(&[q(px[0]), q(px[1]), q(px[2])]);
        } else {
            data.extend_from_slice(&[q(px[0]); 3]);
        }
    }
    Image { width: img.width, height: img.height, channels: 3, data }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scale_spans_the_valid_values_and_invalid_pixels_are_grey() {
        let img = Image { width: 4, height: 1, channels: 1, data: vec![1.0, 3.0, 0.0, f32::NAN] };
        let s = Scale::of_quantiles([&img], 0.0, 1.0).unwrap();
        assert_eq!(s, Scale { lo: 1.0, hi: 3.0 });
        let c = s.colourise(&img, true);
        assert_eq!(&c.data[0..3], &turbo(0.0));
        assert_eq!(&c.data[3..6], &turbo(1.0));
        assert_eq!(&c.data[6..9], &INVALID);
        assert_eq!(&c.data[9..12], &INVALID);
        let bar = s.colour_bar("g1", "m", 120);
        assert!(bar.contains("id=\"g1\"") && bar.contains(">1.00<") && bar.contains(">3.00<"), "{bar}");
        assert!(Scale::of_quantiles([&Image::<f32>::new(2, 2, 1)], 0.0, 1.0).is_none());
    }
}
