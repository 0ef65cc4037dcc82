//! A JPEG cut short decodes without an error (the decoder fills the missing rows), so the readers check that
//! the file is complete first: after the last start-of-scan marker (`FF DA`) there must be an end-of-image
//! marker (`FF D9`). Entropy-coded data cannot contain either (an `FF` data byte is stuffed as `FF 00`), and an
//! EXIF thumbnail's own markers come before the main image's scans.

use crate::{IoError, Result};
use std::path::Path;

/// Whether the bytes start like a JPEG (SOI marker).
fn is_jpeg(bytes: &[u8]) -> bool {
    bytes.starts_with(&[0xFF, 0xD8, 0xFF])
}

/// Fails, naming the file, when a JPEG has no end-of-image marker after its last scan; other files pass.
pub fn check_complete(path: &Path, bytes: &[u8]) -> Result<()> {
    if !is_jpeg(bytes) {
        return Ok(());
    }
    let last_sos = bytes.windows(2).rposition(|w| w == [0xFF, 0xDA]);
    let complete = match last_sos {
        Some(i) => bytes[i + 2..].windows(2).any(|w| w == [0xFF, 0xD9]),
        None => false,
    };
    if !complete {
        return Err(IoError::Truncated {
            path: path.to_path_buf(),
            what: format!(
                "JPEG image data ({} bytes, no end-of-image marker after the {}: the file is cut short)",
                bytes.len(),
                if last_sos.is_some() { "last scan" } else { "header (no scan at all)" }
            ),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn jpeg() -> Vec<u8> {
        let img =
            image::RgbImage::from_fn(64, 48, |x, y| image::Rgb([(x * 4) as u8, (y * 5) as u8, ((x ^ y) * 3) as u8]));
        let mut buf = std::io::Cursor::new(Vec::new());
        image::DynamicImage::ImageRgb8(img).write_to(&mut buf, image::ImageFormat::Jpeg).unwrap();
        buf.into_inner()
    }

    #[test]
    fn a_complete_jpeg_passes_and_a_cut_one_is_named() {
        let j = jpeg();
        let p = Path::new("photos/0001.jpg");
        check_complete(p, &j).unwrap();
        // cut at every length past the header: always refused
        for cut in (20..j.len() - 1).step_by(7) {
            let e = check_complete(p, &j[..cut]).unwrap_err().to_string();
            assert!(e.contains("photos/0001.jpg") && e.contains("cut short"), "{cut}: {e}");
        }
        // the image crate decodes the cut file without an error: the check is what catches it
        assert!(check_complete(p, &j[..j.len() / 2]).is_err());
        // not a JPEG: not this check's business
        check_complete(p, b"\x89PNG....").unwrap();
    }
}
