//! Ingest: copy the input images into the run folder, downscaled to the preset's working size.

use anyhow::{Context, Result};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// One ingested image.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Ingested {
    pub name: String,
    pub source: PathBuf,
    pub width: u32,
    pub height: u32,
    /// Output size / input size.
    pub scale: f64,
}

/// Writes every image of `sources` into `out` (same file name and format: PNG, JPEG, TIFF, BMP, WebP; 8-bit),
/// downscaled by the area average of [`nevstereo_geom::Image::resize_area`] so that its width is at most
/// `max_width` (0 = keep the size). `orient` says whether a photo's EXIF orientation turns its pixels (photos
/// without poses: the written file holds the turned pixels and no tag, so SfM and every later stage see the same
/// pixels) or the stored pixels are kept (posed data sets). Fails on the first image that does not decode, naming it.
pub fn ingest_images(
    sources: &[PathBuf],
    out: &Path,
    max_width: u32,
    orient: nevstereo_io::photo::Orientation,
) -> Result<Vec<Ingested>> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    sources
        .par_iter()
        .map(|src| {
            let name = src.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let img = nevstereo_io::photo::read_photo(src, orient)?;
            let (w, h) = (img.width(), img.height());
            let mut rgb = img.into_rgb8();
            let mut scale = 1.0;
            if max_width > 0 && w > max_width {
                let nh = ((h as f64) * max_width as f64 / w as f64).round().max(1.0) as u32;
                rgb = resize_rgb8(&rgb, max_width, nh);
                scale = max_width as f64 / w as f64;
            }
            let dst = out.join(&name);
            write_rgb8_keep_format(&dst, &rgb)?;
            Ok(Ingested { name, source: src.clone(), width: rgb.width(), height: rgb.height(), scale })
        })
        .collect()
}

/// Area-average resize of an 8-bit RGB image (through [`nevstereo_geom::Image::resize_area`]).
fn resize_rgb8(rgb: &image::RgbImage, w: u32, h: u32) -> image::RgbImage {
    let f = nevstereo_geom::Image {
        width: rgb.width(),
        height: rgb.height(),
        channels: 3,
        data: rgb.as_raw().iter().map(|&v| v as f32 / 255.0).collect(),
    };
    let r = f.resize_area(w, h);
    let data = r.data.iter().map(|&v| (v * 255.0).round().clamp(0.0, 255.0) as u8).collect();
    image::RgbImage::from_raw(w, h, data).expect("the resized buffer has w * h * 3 values")
}

/// Writes an 8-bit RGB image atomically, encoded as its file extension says (PNG if unknown), so that an
/// ingested `.jpg` stays a JPEG.
pub fn write_rgb8_keep_format(path: &Path, rgb: &image::RgbImage) -> Result<()> {
    let fmt = image::ImageFormat::from_path(path).unwrap_or(image::ImageFormat::Png);
    let mut buf = std::io::Cursor::new(Vec::new());
    rgb.write_to(&mut buf, fmt).with_context(|| format!("encoding {}", path.display()))?;
    nevstereo_io::write_atomic(path, buf.get_ref())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use image::ImageEncoder;

    /// A 32x16 JPEG, left half red and right half blue, with EXIF orientation 6 (turn 90 degrees clockwise).
    fn turned_jpeg(path: &std::path::Path) {
        let img = image::RgbImage::from_fn(32, 16, |x, _| image::Rgb(if x < 16 { [255, 0, 0] } else { [0, 0, 255] }));
        let mut exif = b"II*\0\x08\0\0\0\x01\0".to_vec();
        exif.extend_from_slice(&[0x12, 0x01, 3, 0, 1, 0, 0, 0, 6, 0, 0, 0, 0, 0, 0, 0]);
        let mut buf = Vec::new();
        let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, 98);
        enc.set_exif_metadata(exif).unwrap();
        enc.write_image(img.as_raw(), 32, 16, image::ExtendedColorType::Rgb8).unwrap();
        std::fs::write(path, buf).unwrap();
    }

    /// Photos without poses: ingest writes the turned pixels without the tag, and the camera SfM starts from has
    /// the turned size, so SfM and every later stage see the same pixels.
    #[test]
    fn a_turned_photo_is_ingested_turned_with_its_camera() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("photos");
        std::fs::create_dir_all(&src).unwrap();
        turned_jpeg(&src.join("p.jpg"));
        let (scene, _) = crate::data::ingest_scene(&src, &dir.path().join("run"), 0).unwrap();
        let cam = &scene.cameras[scene.frames[0].camera];
        assert_eq!((cam.width, cam.height), (16, 32));
        let out = dir.path().join("run/images/p.jpg");
        assert_eq!(
            nevstereo_io::photo::photo_orientation(&out).unwrap(),
            image::metadata::Orientation::NoTransforms,
            "the ingested file must carry no turn"
        );
        let img = image::open(&out).unwrap().into_rgb8();
        assert_eq!(img.dimensions(), (16, 32));
        // red (the stored left half) is on top after the clockwise turn
        let (top, bottom) = (img.get_pixel(8, 4).0, img.get_pixel(8, 28).0);
        assert!(top[0] > 200 && top[2] < 60 && bottom[2] > 200 && bottom[0] < 60, "{top:?} {bottom:?}");
    }
}
