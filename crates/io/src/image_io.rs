//! Images and arrays: 8-bit PNG/JPEG, 16-bit PNG depth (mm), float EXR, PFM, NPY, and turbo previews.
//!
//! Every reader names the file in its error; every writer is atomic (temp file + rename).

use crate::{IoError, Result, write_atomic};
use nevstereo_geom::{DepthMap, Image};
use std::io::Cursor;
use std::path::{Path, PathBuf};

fn decode_err(path: &Path, e: impl std::fmt::Display) -> IoError {
    IoError::Decode { path: path.to_path_buf(), msg: e.to_string() }
}

fn open_dynamic(path: &Path) -> Result<image::DynamicImage> {
    let bytes = std::fs::read(path).map_err(|e| IoError::io(path, e))?;
    crate::jpeg_check::check_complete(path, &bytes)?;
    image::ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| decode_err(path, e))?
        .decode()
        .map_err(|e| decode_err(path, e))
}

/// Reads an image as RGB in [0, 1] (3 channels); 16-bit images keep their precision, alpha is dropped.
pub fn read_rgb(path: &Path) -> Result<Image<f32>> {
    let img = open_dynamic(path)?.into_rgb32f();
    let (w, h) = img.dimensions();
    Ok(Image { width: w, height: h, channels: 3, data: img.into_raw() })
}

/// Reads an image as 8-bit RGB (3 channels).
pub fn read_rgb8(path: &Path) -> Result<Image<u8>> {
    let img = open_dynamic(path)?.into_rgb8();
    let (w, h) = img.dimensions();
    Ok(Image { width: w, height: h, channels: 3, data: img.into_raw() })
}

/// Reads an image with an alpha channel (RGBA in [0, 1], 4 channels; opaque when the file has no alpha).
pub fn read_rgba(path: &Path) -> Result<Image<f32>> {
    let img = open_dynamic(path)?.into_rgba32f();
    let (w, h) = img.dimensions();
    Ok(Image { width: w, height: h, channels: 4, data: img.into_raw() })
}

/// Size (width, height) of an image file without decoding its pixels.
pub fn image_size(path: &Path) -> Result<(u32, u32)> {
    image::ImageReader::open(path)
        .map_err(|e| IoError::io(path, e))?
        .with_guessed_format()
        .map_err(|e| decode_err(path, e))?
        .into_dimensions()
        .map_err(|e| decode_err(path, e))
}

fn encode_png(path: &Path, w: u32, h: u32, c: u32, bytes: &[u8], sixteen: bool) -> Result<()> {
    use image::ImageEncoder;
    let ct = match (c, sixteen) {
        (1, false) => image::ExtendedColorType::L8,
        (3, false) => image::ExtendedColorType::Rgb8,
        (4, false) => image::ExtendedColorType::Rgba8,
        (1, true) => image::ExtendedColorType::L16,
        (3, true) => image::ExtendedColorType::Rgb16,
        _ => return Err(IoError::format(path, format!("cannot write a {c}-channel PNG"))),
    };
    let mut buf = Vec::new();
    image::codecs::png::PngEncoder::new(&mut buf)
        .write_image(bytes, w, h, ct)
        .map_err(|e| IoError::format(path, format!("PNG encoding failed: {e}")))?;
    write_atomic(path, &buf)
}

/// Writes an 8-bit PNG (1, 3 or 4 channels).
pub fn write_png8(path: &Path, img: &Image<u8>) -> Result<()> {
    encode_png(path, img.width, img.height, img.channels, &img.data, false)
}

/// Writes a float image in [0, 1] (1, 3 or 4 channels; clamped, NaN -> 0) as an 8-bit PNG, or as JPEG
/// (quality 95) when the extension is `.jpg`/`.jpeg`.
pub fn write_rgb_png(path: &Path, img: &Image<f32>) -> Result<()> {
    let bytes: Vec<u8> =
        img.data.iter().map(|&v| if v.is_finite() { (v.clamp(0.0, 1.0) * 255.0).round() as u8 } else { 0 }).collect();
    let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    if ext == "jpg" || ext == "jpeg" {
        use image::ImageEncoder;
        if img.channels != 3 {
            return Err(IoError::format(path, "JPEG output needs 3 channels"));
        }
        let mut buf = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, 95)
            .write_image(&bytes, img.width, img.height, image::ExtendedColorType::Rgb8)
            .map_err(|e| IoError::format(path, format!("JPEG encoding failed: {e}")))?;
        return write_atomic(path, &buf);
    }
    encode_png(path, img.width, img.height, img.channels, &bytes, false)
}

/// Writes depth in metres as a 16-bit PNG in millimetres (invalid -> 0, clamped to 65.535 m).
pub fn write_depth_png16(path: &Path, depth: &DepthMap) -> Result<()> {
    let mut bytes = Vec::with_capacity(depth.data.len() * 2);
    for &d in depth.data.iter().step_by(depth.channels.max(1) as usize) {
        let v: u16 = if DepthMap::valid_depth(d) { (d as f64 * 1000.0).round().clamp(0.0, 65535.0) as u16 } else { 0 };
        bytes.extend_from_slice(&v.to_ne_bytes());
    }
    encode_png(path, depth.width, depth.height, 1, &bytes, true)
}

/// Reads a depth map in metres. By extension: `.png` (16-bit single-channel, values x `scale`, default 0.001 =
/// mm; 0 stays 0 = invalid; an 8-bit or colour PNG is an error naming what it is), `.exr` (first of the
/// channels Z, Y, R, or the first channel), `.pfm`, `.npy` (metres, x `scale` when given). Multi-channel EXR,
/// PFM and NPY files give their first channel.
pub fn read_depth(path: &Path, scale: Option<f64>) -> Result<DepthMap> {
    let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    let mut img = match ext.as_str() {
        "png" => {
            let dynimg = open_dynamic(path)?;
            if dynimg.color() != image::ColorType::L16 {
                return Err(IoError::format(
                    path,
                    format!("is {} image; depth PNGs must be 16-bit single-channel", describe_color(dynimg.color())),
                ));
            }
            let (w, h) = (dynimg.width(), dynimg.height());
            let s = scale.unwrap_or(0.001) as f32;
            let data = dynimg.into_luma16().into_raw().into_iter().map(|v| v as f32 * s).collect();
            return Ok(Image { width: w, height: h, channels: 1, data });
        }
        "exr" => read_exr(path)?,
        "pfm" => read_pfm(path)?,
        "npy" => read_npy(path)?,
        _ => return Err(IoError::format(path, "unknown depth format (expected .png, .exr, .pfm or .npy)")),
    };
    if img.channels > 1 {
        let c = img.channels as usize;
        img = Image {
            width: img.width,
            height: img.height,
            channels: 1,
            data: img.data.iter().step_by(c).copied().collect(),
        };
    }
    if let Some(s) = scale {
        img.data.iter_mut().for_each(|v| *v *= s as f32);
    }
    Ok(img)
}

/// "an 8-bit RGB", "a 16-bit grayscale", ...: a PNG's colour type in words.
fn describe_color(c: image::ColorType) -> String {
    use image::ColorType::*;
    let (bits, kind) = match c {
        L8 => (8, "grayscale"),
        La8 => (8, "grayscale+alpha"),
        Rgb8 => (8, "RGB"),
        Rgba8 => (8, "RGBA"),
        L16 => (16, "grayscale"),
        La16 => (16, "grayscale+alpha"),
        Rgb16 => (16, "RGB"),
        Rgba16 => (16, "RGBA"),
        other => return format!("a {other:?}"),
    };
    format!("a{} {bits}-bit {kind}", if bits == 8 { "n" } else { "" })
}

/// Reads a disparity map: like [`read_depth`], but an 8-bit single-channel PNG (Middlebury's ground truth)
/// keeps its raw values (x `scale`).
pub fn read_disparity(path: &Path, scale: Option<f64>) -> Result<DepthMap> {
    let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    if ext == "png" {
        let dynimg = open_dynamic(path)?;
        if dynimg.color() == image::ColorType::L8 {
            let (w, h) = (dynimg.width(), dynimg.height());
            let s = scale.unwrap_or(1.0) as f32;
            let data = dynimg.into_luma8().into_raw().into_iter().map(|v| v as f32 * s).collect();
            return Ok(Image { width: w, height: h, channels: 1, data });
        }
    }
    read_depth(path, scale)
}

/// Reads a depth map and checks its size against the camera's.
pub fn read_depth_sized(path: &Path, scale: Option<f64>, width: u32, height: u32) -> Result<DepthMap> {
    let d = read_depth(path, scale)?;
    if d.width != width || d.height != height {
        return Err(IoError::Size {
            path: path.to_path_buf(),
            got_w: d.width,
            got_h: d.height,
            want_w: width,
            want_h: height,
        });
    }
    Ok(d)
}

/// The depth file for an image stem in a folder: `stem.exr`, `stem.pfm`, `stem.npy` or `stem.png`, first found.
pub fn find_depth(dir: &Path, stem: &str) -> Option<PathBuf> {
    ["exr", "pfm", "npy", "png"].iter().map(|e| dir.join(format!("{stem}.{e}"))).find(|p| p.is_file())
}

/// Writes a single-channel float map as OpenEXR (channel `Y`, f32; invalid depth stays as it is).
pub fn write_depth_exr(path: &Path, depth: &DepthMap) -> Result<()> {
    write_exr(path, depth)
}

/// Writes a float image (1 channel `Y`, 3 channels `R G B`) as OpenEXR.
pub fn write_exr(path: &Path, img: &nevstereo_geom::Image<f32>) -> Result<()> {
    use exr::prelude::*;
    let (w, h, c) = (img.width as usize, img.height as usize, img.channels as usize);
    let names: &[&str] = match c {
        1 => &["Y"],
        3 => &["R", "G", "B"],
        4 => &["R", "G", "B", "A"],
        _ => return Err(IoError::format(path, format!("cannot write a {c}-channel EXR"))),
    };
    let chans: SmallVec<[AnyChannel<FlatSamples>; 4]> = names
        .iter()
        .enumerate()
        .map(|(k, n)| AnyChannel::new(*n, FlatSamples::F32(img.data.iter().skip(k).step_by(c).copied().collect())))
        .collect();
    let image = exr::image::Image::from_channels((w, h), AnyChannels::sort(chans));
    let mut buf = Cursor::new(Vec::new());
    image.write().to_buffered(&mut buf).map_err(|e| IoError::format(path, format!("EXR encoding failed: {e}")))?;
    write_atomic(path, buf.get_ref())
}

/// Reads an OpenEXR file as float: one channel when it has Z, Y or a single channel; else R, G, B (+A).
pub fn read_exr(path: &Path) -> Result<nevstereo_geom::Image<f32>> {
    use exr::prelude::*;
    check_exr_size(path)?;
    let img = read_first_flat_layer_from_file(path).map_err(|e| decode_err(path, e))?;
    let layer = img.layer_data;
    let (w, h) = (layer.size.0 as u32, layer.size.1 as u32);
    let list = &layer.channel_data.list;
    let find = |n: &str| list.iter().find(|c| c.name.to_string() == n);
    let pick: Vec<&AnyChannel<FlatSamples>> = if let Some(c) = find("Z").or_else(|| find("Y")) {
        vec![c]
    } else if let (Some(r), Some(g), Some(b)) = (find("R"), find("G"), find("B")) {
        vec![r, g, b]
    } else if let Some(c) = list.first() {
        vec![c]
    } else {
        return Err(IoError::format(path, "EXR file has no channels"));
    };
    let cols: Vec<Vec<f32>> = pick.iter().map(|c| c.sample_data.values_as_f32().collect()).collect();
    let n = w as usize * h as usize;
    if cols.iter().any(|c| c.len() != n) {
        return Err(IoError::format(path, "EXR channel size mismatch"));
    }
    let c = cols.len();
    let mut data = vec![0f32; n * c];
    for (k, col) in cols.iter().enumerate() {
        for (i, v) in col.iter().enumerate() {
            data[i * c + k] = *v;
        }
    }
    Ok(nevstereo_geom::Image { width: w, height: h, channels: c as u32, data })
}

/// The most samples (pixels x channels, all layers) an EXR may claim: 2^28 (1 GiB of f32); the decoder
/// allocates what the header claims before it reads the data, so a damaged header is refused here first.
const MAX_EXR_SAMPLES: u64 = 1 << 28;

/// Reads the EXR's headers only and refuses a claimed size over [`MAX_EXR_SAMPLES`].
fn check_exr_size(path: &Path) -> Result<()> {
    let file = std::fs::File::open(path).map_err(|e| IoError::io(path, e))?;
    let meta = exr::meta::MetaData::read_from_buffered(std::io::BufReader::new(file), false)
        .map_err(|e| decode_err(path, e))?;
    let mut samples = 0u64;
    for h in meta.headers.iter() {
        let px = (h.layer_size.0 as u64).saturating_mul(h.layer_size.1 as u64);
        samples = samples.saturating_add(px.saturating_mul(h.channels.list.len() as u64));
    }
    if samples > MAX_EXR_SAMPLES {
        return Err(IoError::format(
            path,
            format!("EXR header claims {samples} samples (more than {MAX_EXR_SAMPLES}): damaged or too large"),
        ));
    }
    Ok(())
}

/// Writes a PFM (1 or 3 channels, little-endian, rows bottom-up as the format requires).
pub fn write_pfm(path: &Path, img: &Image<f32>) -> Result<()> {
    let tag = match img.channels {
        1 => "Pf",
        3 => "PF",
        c => return Err(IoError::format(path, format!("cannot write a {c}-channel PFM"))),
    };
    let mut buf = format!("{tag}\n{} {}\n-1.0\n", img.width, img.height).into_bytes();
    let row = (img.width * img.channels) as usize;
    for y in (0..img.height as usize).rev() {
        for v in &img.data[y * row..(y + 1) * row] {
            buf.extend_from_slice(&v.to_le_bytes());
        }
    }
    write_atomic(path, &buf)
}

/// Reads a PFM (`Pf` grey or `PF` colour); the sign of the scale gives the endianness (negative = little).
pub fn read_pfm(path: &Path) -> Result<Image<f32>> {
    let bytes = std::fs::read(path).map_err(|e| IoError::io(path, e))?;
    let mut pos = 0usize;
    let mut token = || -> Result<String> {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err(IoError::Truncated { path: path.to_path_buf(), what: "PFM header".into() });
        }
        Ok(String::from_utf8_lossy(&bytes[start..pos]).into_owned())
    };
    let tag = token()?;
    let c: u32 = match tag.as_str() {
        "Pf" => 1,
        "PF" => 3,
        t => return Err(IoError::format(path, format!("not a PFM file (header '{t}')"))),
    };
    let parse_u =
        |s: String, what: &str| s.parse::<u32>().map_err(|_| IoError::format(path, format!("bad PFM {what} '{s}'")));
    let w = parse_u(token()?, "width")?;
    let h = parse_u(token()?, "height")?;
    let s = token()?;
    let scale: f64 = s.parse().map_err(|_| IoError::format(path, format!("bad PFM scale '{s}'")))?;
    pos += 1; // the single whitespace byte after the scale
    let n = (w as usize)
        .checked_mul(h as usize)
        .and_then(|n| n.checked_mul(c as usize))
        .filter(|n| n.checked_mul(4).is_some_and(|b| b <= bytes.len()))
        .ok_or_else(|| IoError::Truncated {
            path: path.to_path_buf(),
            what: format!("PFM data ({w}x{h}x{c} floats; the file has {} bytes)", bytes.len()),
        })?;
    if bytes.len() < pos + n * 4 {
        return Err(IoError::Truncated { path: path.to_path_buf(), what: format!("PFM data ({w}x{h}x{c} floats)") });
    }
    let little = scale < 0.0;
    let row = w as usize * c as usize;
    let mut data = vec![0f32; n];
    for y in 0..h as usize {
        let src_row = h as usize - 1 - y;
        for i in 0..row {
            let o = pos + (src_row * row + i) * 4;
            let b = [bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]];
            data[y * row + i] = if little { f32::from_le_bytes(b) } else { f32::from_be_bytes(b) };
        }
    }
    Ok(Image { width: w, height: h, channels: c, data })
}

/// Writes an NPY array of f32 with shape (H, W) or (H, W, C).
pub fn write_npy(path: &Path, img: &Image<f32>) -> Result<()> {
    let shape = if img.channels == 1 {
        format!("({}, {})", img.height, img.width)
    } else {
        format!("({}, {}, {})", img.height, img.width, img.channels)
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut buf = b"\x93NUMPY\x01\x00".to_vec();
    buf.extend_from_slice(&(header.len() as u16).to_le_bytes());
    buf.extend_from_slice(header.as_bytes());
    for v in &img.data {
        buf.extend_from_slice(&v.to_le_bytes());
    }
    write_atomic(path, &buf)
}

/// Reads an NPY array (C order; `<f4`, `<f8`, `<u2`, `|u1`, `<i4`) of shape (H, W) or (H, W, C) as f32.
pub fn read_npy(path: &Path) -> Result<Image<f32>> {
    let bytes = std::fs::read(path).map_err(|e| IoError::io(path, e))?;
    let trunc = |what: &str| IoError::Truncated { path: path.to_path_buf(), what: what.into() };
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(IoError::format(path, "not an NPY file"));
    }
    let (hlen, hstart) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(trunc("NPY header"));
            }
            (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)
        }
        v => return Err(IoError::format(path, format!("unsupported NPY version {v}"))),
    };
    if bytes.len() < hstart + hlen {
        return Err(trunc("NPY header"));
    }
    let header = String::from_utf8_lossy(&bytes[hstart..hstart + hlen]).into_owned();
    let field = |key: &str| -> Option<String> {
        let i = header.find(&format!("'{key}'"))?;
        let rest = &header[i + key.len() + 2..];
        let rest = rest[rest.find(':')? + 1..].trim_start();
        Some(rest.to_string())
    };
    let descr = field("descr")
        .and_then(|s| s.split('\'').nth(1).map(str::to_string))
        .ok_or_else(|| IoError::format(path, "NPY header has no descr"))?;
    if field("fortran_order").is_some_and(|s| s.starts_with("True")) {
        return Err(IoError::format(path, "Fortran-ordered NPY arrays are not supported"));
    }
    let shape_s = field("shape").ok_or_else(|| IoError::format(path, "NPY header has no shape"))?;
    let inner = shape_s
        .strip_prefix('(')
        .and_then(|r| r.find(')').map(|e| &r[..e]))
        .ok_or_else(|| IoError::format(path, format!("bad NPY shape {shape_s:?}")))?;
    let dims: Vec<usize> = inner
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse::<usize>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| IoError::format(path, format!("bad NPY shape ({inner})")))?;
    let (h, w, c) = match dims.as_slice() {
        [h, w] => (*h, *w, 1),
        [h, w, c] => (*h, *w, *c),
        _ => return Err(IoError::format(path, format!("NPY array of shape {dims:?}: expected (H, W) or (H, W, C)"))),
    };
    let too_large = || IoError::format(path, format!("NPY array of shape {dims:?}: shape too large"));
    if h > u32::MAX as usize || w > u32::MAX as usize || c > u32::MAX as usize {
        return Err(too_large());
    }
    let n = h.checked_mul(w).and_then(|n| n.checked_mul(c)).ok_or_else(too_large)?;
    let body = &bytes[hstart + hlen..];
    let size = match descr.as_str() {
        "<f4" | "<i4" => 4,
        "<f8" => 8,
        "<u2" => 2,
        "|u1" => 1,
        d => return Err(IoError::format(path, format!("unsupported NPY dtype {d}"))),
    };
    if n.checked_mul(size).is_none_or(|b| body.len() < b) {
        return Err(trunc(&format!("NPY data ({n} values of {descr})")));
    }
    let data: Vec<f32> = (0..n)
        .map(|i| {
            let b = &body[i * size..(i + 1) * size];
            match descr.as_str() {
                "<f4" => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
                "<i4" => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
                "<f8" => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32,
                "<u2" => u16::from_le_bytes([b[0], b[1]]) as f32,
                _ => b[0] as f32,
            }
        })
        .collect();
    Ok(Image { width: w as u32, height: h as u32, channels: c as u32, data })
}

/// The turbo colour map (Google's polynomial fit), `x` in [0, 1].
pub fn turbo(x: f32) -> [u8; 3] {
    let x = x.clamp(0.0, 1.0) as f64;
    let r =
        0.13572138 + x * (4.61539260 + x * (-42.66032258 + x * (132.13108234 + x * (-152.94239396 + x * 59.28637943))));
    let g = 0.09140261 + x * (2.19418839 + x * (4.84296658 + x * (-14.18503333 + x * (4.27729857 + x * 2.82956604))));
    let b =
        0.10667330 + x * (12.64194608 + x * (-60.58204836 + x * (110.36276771 + x * (-89.90310912 + x * 27.34824973))));
    [r, g, b].map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// Colourises a single-channel map (depth, error, confidence) with turbo and writes it as PNG. Values that are not
/// finite (and, for depth, not > 0 when `lo` is not given) are black. `lo`/`hi` default to the 2nd / 98th
/// percentiles of the finite values.
pub fn write_preview(path: &Path, img: &Image<f32>, lo: Option<f32>, hi: Option<f32>) -> Result<()> {
    let c = img.channels.max(1) as usize;
    let vals: Vec<f32> = img.data.iter().step_by(c).copied().collect();
    let skip_nonpositive = lo.is_none();
    let ok = |v: f32| v.is_finite() && (!skip_nonpositive || v > 0.0);
    let mut finite: Vec<f32> = vals.iter().copied().filter(|&v| ok(v)).collect();
    finite.sort_by(|a, b| a.total_cmp(b));
    let pct = |p: f64| finite.get(((finite.len().saturating_sub(1)) as f64 * p) as usize).copied().unwrap_or(0.0);
    let lo = lo.unwrap_or_else(|| pct(0.02));
    let hi = hi.unwrap_or_else(|| pct(0.98));
    let span = if hi > lo { hi - lo } else { 1.0 };
    let mut out = Vec::with_capacity(vals.len() * 3);
    for v in vals {
        out.extend_from_slice(&if ok(v) { turbo((v - lo) / span) } else { [0, 0, 0] });
    }
    encode_png(path, img.width, img.height, 3, &out, false)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: u32, h: u32, c: u32) -> Image<f32> {
        let data = (0..w * h * c).map(|i| 0.25 + (i % 97) as f32 * 0.0137).collect();
        Image { width: w, height: h, channels: c, data }
    }

    #[test]
    fn float_formats_round_trip_exactly() {
        let dir = tempfile::tempdir().unwrap();
        for c in [1, 3] {
            let mut img = ramp(7, 5, c);
            img.data[3] = f32::INFINITY;
            let p = dir.path().join(format!("a{c}.pfm"));
            write_pfm(&p, &img).unwrap();
            assert_eq!(read_pfm(&p).unwrap(), img);
            let p = dir.path().join(format!("a{c}.npy"));
            write_npy(&p, &img).unwrap();
            assert_eq!(read_npy(&p).unwrap(), img);
            let p = dir.path().join(format!("a{c}.exr"));
            write_exr(&p, &img).unwrap();
            assert_eq!(read_exr(&p).unwrap(), img);
        }
    }

    #[test]
    fn png16_depth_is_millimetres() {
        let dir = tempfile::tempdir().unwrap();
        let mut d = ramp(6, 4, 1);
        d.data[0] = f32::NAN;
        d.data[1] = -1.0;
        let p = dir.path().join("d.png");
        write_depth_png16(&p, &d).unwrap();
        let r = read_depth(&p, None).unwrap();
        assert_eq!(r.data[0], 0.0);
        assert_eq!(r.data[1], 0.0);
        for (a, b) in d.data.iter().zip(&r.data).skip(2) {
            assert!((a - b).abs() <= 0.0005 + 1e-6, "{a} vs {b}");
        }
        assert_eq!(find_depth(dir.path(), "d"), Some(p));
    }

    #[test]
    fn rgb_png_round_trip_and_preview() {
        let dir = tempfile::tempdir().unwrap();
        let img = ramp(9, 3, 3);
        let p = dir.path().join("c.png");
        write_rgb_png(&p, &img).unwrap();
        let r = read_rgb(&p).unwrap();
        assert_eq!((r.width, r.height, r.channels), (9, 3, 3));
        for (a, b) in img.data.iter().zip(&r.data) {
            assert!((a.clamp(0.0, 1.0) - b).abs() <= 0.5 / 255.0 + 1e-6);
        }
        let q = dir.path().join("p.png");
        write_preview(&q, &ramp(9, 3, 1), None, None).unwrap();
        assert_eq!(read_rgb8(&q).unwrap().width, 9);
        assert_eq!(turbo(0.0), [35, 23, 27]);
    }

    #[test]
    fn reads_middlebury_pfm_bottom_up() {
        let p = crate::shared::shared_data("stereo/motorcycle/disp0GT.pfm");
        let d = read_pfm(&p).unwrap();
        assert_eq!((d.width, d.height, d.channels), (741, 500, 1));
        let finite: Vec<f32> = d.data.iter().copied().filter(|v| v.is_finite()).collect();
        assert!(finite.len() > d.data.len() / 2);
        assert!(finite.iter().all(|&v| (0.0..80.0).contains(&v)));
    }

    #[test]
    fn bad_files_give_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("broken.png");
        std::fs::write(&p, b"\x89PNG\r\n\x1a\nthis is not a png").unwrap();
        assert!(read_rgb(&p).unwrap_err().to_string().contains("broken.png"));
        let img = ramp(4, 4, 1);
        for (name, f) in [("t.pfm", write_pfm as fn(&Path, &Image<f32>) -> Result<()>), ("t.npy", write_npy)] {
            let q = dir.path().join(name);
            f(&q, &img).unwrap();
            let bytes = std::fs::read(&q).unwrap();
            for n in 0..bytes.len() {
                std::fs::write(&q, &bytes[..n]).unwrap();
                let r = if name.ends_with("pfm") { read_pfm(&q) } else { read_npy(&q) };
                assert!(r.unwrap_err().to_string().contains(name), "truncation {n}");
            }
        }
        let q = dir.path().join("d.png");
        write_depth_png16(&q, &img).unwrap();
        assert!(matches!(read_depth_sized(&q, None, 5, 4), Err(IoError::Size { .. })));
    }
}
