//! A render request of `nevstereo view` (`POST /render`, a JSON body) and its answer, a PNG:
//!
//! ```json
//! {"c2w": [16 numbers: camera-to-world, row-major, OpenCV axes (x right, y down, z forward)],
//!  "fx": 120, "fy": 120, "cx": 80, "cy": 60, "width": 160, "height": 120,
//!  "output": "rgb" | "depth" | "accumulation"}
//! ```
//!
//! `output` defaults to `rgb`; depth comes back colourised (turbo, the 2nd to 98th percentile of the view),
//! accumulation as grey. A request that is not so (or asks for more than [`MAX_PIXELS`]) is refused before any
//! rendering, with a message that names the value.

use nevstereo_geom::{Image, Matrix3, Matrix4, Pinhole, Pose, RenderedView};
use serde::Deserialize;

/// The most pixels one request may ask for (1920 x 1080).
pub const MAX_PIXELS: u64 = 1920 * 1080;
/// The longest side one request may ask for.
pub const MAX_SIDE: u64 = 4096;

/// What to send back.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Output {
    #[default]
    Rgb,
    Depth,
    Accumulation,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    c2w: Vec<f64>,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    width: u64,
    height: u64,
    #[serde(default)]
    output: Output,
}

/// A checked render request.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderRequest {
    pub pose: Pose,
    pub camera: Pinhole,
    pub output: Output,
}

/// Parses and checks a request body; the error is the message of the 400 answer.
pub fn parse(body: &[u8]) -> Result<RenderRequest, String> {
    let raw: Raw = serde_json::from_slice(body).map_err(|e| {
        format!(
            "the render request is not valid JSON of the \
         form {{\"c2w\": [16 numbers], \"fx\", \"fy\", \"cx\", \"cy\", \"width\", \"height\", \"output\"}}: {e}"
        )
    })?;
    if raw.width == 0 || raw.height == 0 || raw.width > MAX_SIDE || raw.height > MAX_SIDE {
        return Err(format!("width {} x height {}: each side must be in 1..={MAX_SIDE}", raw.width, raw.height));
    }
    if raw.width * raw.height > MAX_PIXELS {
        return Err(format!(
            "{} x {} is {} pixels, more than {MAX_PIXELS}",
            raw.width,
            raw.height,
            raw.width * raw.height
        ));
    }
    for (name, v) in [("fx", raw.fx), ("fy", raw.fy)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(format!("{name} is {v}, not a positive focal length in pixels"));
        }
    }
    for (name, v) in [("cx", raw.cx), ("cy", raw.cy)] {
        if !v.is_finite() {
            return Err(format!("{name} is {v}, not a finite number"));
        }
    }
    if raw.c2w.len() != 16 || raw.c2w.iter().any(|v| !v.is_finite()) {
        return Err(format!("c2w has {} values; it must be 16 finite numbers (row-major 4x4)", raw.c2w.len()));
    }
    let m = Matrix4::from_row_slice(&raw.c2w);
    let r = m.fixed_view::<3, 3>(0, 0).into_owned();
    if (r.transpose() * r - Matrix3::identity()).abs().max() > 1e-3 || r.determinant() <= 0.0 {
        return Err("c2w's top-left 3x3 is not a rotation".into());
    }
    let last = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
    if last != [0.0, 0.0, 0.0, 1.0] {
        return Err(format!("c2w's last row is {last:?}, not [0, 0, 0, 1]"));
    }
    let mut pose = Pose::from_matrix(&m);
    pose.r = nevstereo_geom::so3::orthonormalize(&pose.r);
    let camera = Pinhole::new(raw.fx, raw.fy, raw.cx, raw.cy, raw.width as u32, raw.height as u32);
    Ok(RenderRequest { pose, camera, output: raw.output })
}

/// The rendered view as PNG bytes of the asked output.
pub fn encode(view: &RenderedView, output: Output) -> Result<Vec<u8>, String> {
    use image::ImageEncoder;
    let (w, h) = (view.rgb.width, view.rgb.height);
    let to8 = |v: f32| if v.is_finite() { (v.clamp(0.0, 1.0) * 255.0).round() as u8 } else { 0 };
    let (bytes, colour) = match output {
        Output::Rgb => (view.rgb.data.iter().map(|&v| to8(v)).collect::<Vec<u8>>(), image::ExtendedColorType::Rgb8),
        Output::Accumulation => {
            let acc = view.accumulation.as_ref().ok_or("the renderer has no accumulation")?;
            (acc.data.iter().map(|&v| to8(v)).collect(), image::ExtendedColorType::L8)
        }
        Output::Depth => (colourise(&view.depth), image::ExtendedColorType::Rgb8),
    };
    let mut png = vec![];
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(&bytes, w, h, colour)
        .map_err(|e| format!("PNG encoding failed: {e}"))?;
    Ok(png)
}

/// Depth in turbo over its 2nd to 98th percentile; no depth is black.
fn colourise(d: &Image<f32>) -> Vec<u8> {
    let mut v: Vec<f32> = d.data.iter().copied().filter(|x| x.is_finite() && *x > 0.0).collect();
    v.sort_by(|a, b| a.total_cmp(b));
    let pct = |p: f64| v.get(((v.len().saturating_sub(1)) as f64 * p) as usize).copied().unwrap_or(0.0);
    let (lo, hi) = (pct(0.02), pct(0.98));
    let span = if hi > lo { hi - lo } else { 1.0 };
    d.data
        .iter()
        .flat_map(
            |&x| {
                if x.is_finite() && x > 0.0 { nevstereo_io::image_io::turbo((x - lo) / span) } else { [0, 0, 0] }
            },
        )
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const EYE: &str = "[1,0,0,0, 0,1,0,0, 0,0,1,-3, 0,0,0,1]";

    #[test]
    fn good_requests_parse_and_bad_ones_say_what_is_wrong() {
        let body = format!(
            "{{\"c2w\": {EYE}, \"fx\": 100, \"fy\": 100, \"cx\": 80, \"cy\": 60, \"width\": 160, \"height\": 120}}"
        );
        let r = parse(body.as_bytes()).unwrap();
        assert_eq!((r.camera.width, r.camera.height, r.output), (160, 120, Output::Rgb));
        assert_eq!(r.pose.t.z, -3.0);
        let with = |k: &str, v: &str| {
            let mut j: serde_json::Value = serde_json::from_str(&body).unwrap();
            j[k] = serde_json::from_str(v).unwrap();
            parse(j.to_string().as_bytes()).unwrap_err()
        };
        assert!(parse(b"\x00\x01").unwrap_err().contains("not valid JSON"));
        assert!(parse(b"{\"c2w\": 3}").unwrap_err().contains("not valid JSON"));
        assert!(with("width", "100000").contains("1..=4096"));
        assert!(with("width", "0").contains("1..=4096"));
        let big = body.replace("\"width\": 160, \"height\": 120", "\"width\": 4000, \"height\": 1000");
        assert!(parse(big.as_bytes()).unwrap_err().contains("more than"));
        assert!(with("fx", "-1").contains("fx"));
        assert!(with("c2w", "[1,2,3]").contains("16"));
        assert!(with("c2w", "[2,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]").contains("rotation"));
        assert!(with("c2w", "[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,1,1]").contains("last row"));
        assert!(with("output", "\"normals\"").contains("not valid JSON"));
        assert!(with("extra", "1").contains("unknown field"));
    }
}
