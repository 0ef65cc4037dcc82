//! Photos as a camera wrote them: PNG (8/16-bit), JPEG, TIFF (8/16-bit), BMP, WebP, with their EXIF orientation.
//!
//! A photo's EXIF orientation says how the stored pixels are turned for display. Two policies:
//! - [`Orientation::Apply`]: the pixels are turned as the tag says (photos without poses: ingest writes the turned
//!   pixels, without the tag, and SfM estimates the cameras on exactly those pixels);
//! - [`Orientation::Stored`]: the stored pixels are kept (posed data sets: COLMAP and nerfstudio computed their
//!   cameras on the stored pixels, they do not apply the tag), with a warning naming the file.
//!
//! 16-bit images keep their precision in [`read_photo`]'s float output (`v / 65535`).

use crate::{IoError, Result};
use image::{ImageDecoder, ImageReader};
use std::io::Cursor;
use std::path::Path;

/// What to do with a photo's EXIF orientation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Orientation {
    /// Turn the pixels as the tag says.
    Apply,
    /// Keep the stored pixels (warned when the tag asks for a turn).
    Stored,
}

fn decode_err(path: &Path, e: impl std::fmt::Display) -> IoError {
    IoError::Decode { path: path.to_path_buf(), msg: e.to_string() }
}

fn decoder(path: &Path) -> Result<impl ImageDecoder> {
    let bytes = std::fs::read(path).map_err(|e| IoError::io(path, e))?;
    ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| decode_err(path, e))?
        .into_decoder()
        .map_err(|e| decode_err(path, e))
}

/// The EXIF number (1-8) of an orientation, as photo tools print it.
pub fn exif_number(o: image::metadata::Orientation) -> u8 {
    o.to_exif()
}

/// True when the orientation swaps width and height (a quarter turn).
pub fn swaps_axes(o: image::metadata::Orientation) -> bool {
    use image::metadata::Orientation as O;
    matches!(o, O::Rotate90 | O::Rotate270 | O::Rotate90FlipH | O::Rotate270FlipH)
}

/// The orientation tag of a photo (`NoTransforms` when it has none).
pub fn photo_orientation(path: &Path) -> Result<image::metadata::Orientation> {
    decoder(path)?.orientation().map_err(|e| decode_err(path, e))
}

fn warn_stored(path: &Path, o: image::metadata::Orientation) {
    if o != image::metadata::Orientation::NoTransforms {
        tracing::warn!(
            "{}: EXIF orientation {} not applied: the data set's cameras refer to the stored pixels (as COLMAP and \
             nerfstudio read them)",
            path.display(),
            exif_number(o)
        );
    }
}

/// Size (width, height) of a photo without decoding its pixels, after `orient`.
pub fn photo_size(path: &Path, orient: Orientation) -> Result<(u32, u32)> {
    let mut d = decoder(path)?;
    let (w, h) = d.dimensions();
    let o = d.orientation().map_err(|e| decode_err(path, e))?;
    match orient {
        Orientation::Apply if swaps_axes(o) => Ok((h, w)),
        Orientation::Apply => Ok((w, h)),
        Orientation::Stored => {
            warn_stored(path, o);
            Ok((w, h))
        }
    }
}

/// Decodes a photo, turned per `orient`.
pub fn read_photo(path: &Path, orient: Orientation) -> Result<image::DynamicImage> {
    let mut d = decoder(path)?;
    let o = d.orientation().map_err(|e| decode_err(path, e))?;
    let mut img = image::DynamicImage::from_decoder(d).map_err(|e| decode_err(path, e))?;
    match orient {
        Orientation::Apply => img.apply_orientation(o),
        Orientation::Stored => warn_stored(path, o),
    }
    Ok(img)
}

/// A photo as RGB floats in [0, 1] (16-bit: `v / 65535`), turned per `orient`.
pub fn read_photo_rgb(path: &Path, orient: Orientation) -> Result<nevstereo_geom::Image<f32>> {
    let img = read_photo(path, orient)?.into_rgb32f();
    let (w, h) = img.dimensions();
    Ok(nevstereo_geom::Image { width: w, height: h, channels: 3, data: img.into_raw() })
}
