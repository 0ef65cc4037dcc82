//! Photos in every format the readers accept, written here with the `image` crate and read back through
//! nevstereo's readers pixel for pixel (16-bit as `v / 65535`), and EXIF orientation on hand-made files.

use image::metadata::Orientation as Exif;
use image::{DynamicImage, ImageBuffer, Rgb, RgbImage};
use nevstereo_io::image_io;
use nevstereo_io::photo::{self, Orientation};
use std::path::Path;

const W: u32 = 7;
const H: u32 = 5;

fn rgb8() -> RgbImage {
    RgbImage::from_fn(W, H, |x, y| Rgb([(x * 36) as u8, (y * 60 + 3) as u8, ((x * 7 + y * 11) * 5) as u8]))
}

fn rgb16() -> ImageBuffer<Rgb<u16>, Vec<u16>> {
    ImageBuffer::from_fn(W, H, |x, y| {
        Rgb([(x * 9000 + 17) as u16, (y * 16000 + 1) as u16, 65535 - (x * y * 997) as u16])
    })
}

/// Reads `path` through the photo reader and the data-set reader and checks both against `want` in [0, 1].
fn check(path: &Path, want: &[f32]) {
    for (who, img) in [
        ("photo::read_photo_rgb", photo::read_photo_rgb(path, Orientation::Apply).unwrap()),
        ("image_io::read_rgb", image_io::read_rgb(path).unwrap()),
    ] {
        assert_eq!((img.width, img.height, img.channels), (W, H, 3), "{who} {}", path.display());
        let worst = img.data.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(worst < 1e-6, "{who} {}: pixels differ by {worst}", path.display());
    }
    assert_eq!(photo::photo_size(path, Orientation::Apply).unwrap(), (W, H));
    assert_eq!(image_io::image_size(path).unwrap(), (W, H));
}

#[test]
fn eight_bit_png_jpeg_free_formats_read_back_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let img = rgb8();
    let want: Vec<f32> = img.as_raw().iter().map(|&v| v as f32 / 255.0).collect();
    for ext in ["png", "tif", "tiff", "bmp", "webp"] {
        let p = dir.path().join(format!("photo.{ext}"));
        img.save(&p).unwrap();
        check(&p, &want);
        // 8-bit output keeps the values exactly
        assert_eq!(image_io::read_rgb8(&p).unwrap().data, *img.as_raw(), "{ext}");
    }
}

#[test]
fn sixteen_bit_png_and_tiff_keep_their_precision() {
    let dir = tempfile::tempdir().unwrap();
    let img = rgb16();
    let want: Vec<f32> = img.as_raw().iter().map(|&v| v as f32 / 65535.0).collect();
    for ext in ["png", "tif"] {
        let p = dir.path().join(format!("photo16.{ext}"));
        DynamicImage::ImageRgb16(img.clone()).save(&p).unwrap();
        check(&p, &want);
        // and 8-bit readers scale 65535 to 255 (not truncate): v8 = round(v16 / 257)
        let v8 = image_io::read_rgb8(&p).unwrap();
        let worst =
            v8.data.iter().zip(img.as_raw()).map(|(&a, &b)| (a as f64 - b as f64 / 257.0).abs()).fold(0.0, f64::max);
        assert!(worst <= 0.5 + 1e-9, "{ext}: 8-bit values off by {worst}");
    }
}

/// A JPEG 32x16 with four solid 16x8 quadrants (red, green / blue, white) and EXIF orientation `o`.
fn quadrant_jpeg(path: &Path, o: u16) {
    use image::ImageEncoder;
    let colours = [[255u8, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255]];
    let img = RgbImage::from_fn(32, 16, |x, y| Rgb(colours[(x / 16 + 2 * (y / 8)) as usize]));
    // a little-endian TIFF-structured Exif chunk with one IFD entry: Orientation (0x0112), SHORT, 1 value
    let mut exif = b"II*\0\x08\0\0\0\x01\0".to_vec();
    exif.extend_from_slice(&[0x12, 0x01, 3, 0, 1, 0, 0, 0]);
    exif.extend_from_slice(&o.to_le_bytes());
    exif.extend_from_slice(&[0, 0, 0, 0, 0, 0]);
    let mut buf = Vec::new();
    let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, 98);
    enc.set_exif_metadata(exif).unwrap();
    enc.write_image(img.as_raw(), 32, 16, image::ExtendedColorType::Rgb8).unwrap();
    std::fs::write(path, buf).unwrap();
}

fn near(px: &[u8], want: [u8; 3]) -> bool {
    px.iter().zip(want).all(|(&a, b)| (a as i32 - b as i32).abs() <= 24)
}

#[test]
fn exif_orientation_of_a_jpeg_is_applied() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("turned.jpg");
    quadrant_jpeg(&p, 6);
    assert_eq!(photo::photo_orientation(&p).unwrap(), Exif::Rotate90);
    assert_eq!(photo::photo_size(&p, Orientation::Apply).unwrap(), (16, 32));
    assert_eq!(photo::photo_size(&p, Orientation::Stored).unwrap(), (32, 16));
    let img = photo::read_photo(&p, Orientation::Apply).unwrap().into_rgb8();
    assert_eq!(img.dimensions(), (16, 32));
    // 90 degrees clockwise: the stored top row (red | green) becomes the right column, top to bottom; the stored
    // bottom row (blue | white) the left column
    assert!(near(&img.get_pixel(12, 4).0, [255, 0, 0]), "{:?}", img.get_pixel(12, 4));
    assert!(near(&img.get_pixel(12, 28).0, [0, 255, 0]), "{:?}", img.get_pixel(12, 28));
    assert!(near(&img.get_pixel(3, 4).0, [0, 0, 255]), "{:?}", img.get_pixel(3, 4));
    assert!(near(&img.get_pixel(3, 28).0, [255, 255, 255]), "{:?}", img.get_pixel(3, 28));
    // the stored pixels stay as they are under Stored
    let kept = photo::read_photo(&p, Orientation::Stored).unwrap().into_rgb8();
    assert_eq!(kept.dimensions(), (32, 16));
    assert!(near(&kept.get_pixel(4, 4).0, [255, 0, 0]));
    // 3 = half a turn: same size, red ends bottom right
    quadrant_jpeg(&p, 3);
    let img = photo::read_photo(&p, Orientation::Apply).unwrap().into_rgb8();
    assert_eq!(img.dimensions(), (32, 16));
    assert!(near(&img.get_pixel(28, 12).0, [255, 0, 0]), "{:?}", img.get_pixel(28, 12));
}

/// A hand-made uncompressed little-endian RGB TIFF, 3x2, with an Orientation tag.
fn oriented_tiff(path: &Path, orientation: u16, px: &[[u8; 3]; 6]) {
    let entry = |tag: u16, typ: u16, value: u32| {
        let mut e = tag.to_le_bytes().to_vec();
        e.extend_from_slice(&typ.to_le_bytes());
        e.extend_from_slice(&1u32.to_le_bytes());
        e.extend_from_slice(&value.to_le_bytes());
        e
    };
    let (short, long) = (3u16, 4u16);
    let (bps_at, data_at) = (8 + 2 + 11 * 12 + 4, 8 + 2 + 11 * 12 + 4 + 6);
    let mut f = b"II*\0\x08\0\0\0".to_vec();
    f.extend_from_slice(&11u16.to_le_bytes());
    f.extend(entry(256, short, 3)); // width
    f.extend(entry(257, short, 2)); // height
    let mut bps = entry(258, short, bps_at as u32); // BitsPerSample: 3 values at bps_at
    bps[4..8].copy_from_slice(&3u32.to_le_bytes());
    f.extend(bps);
    f.extend(entry(259, short, 1)); // no compression
    f.extend(entry(262, short, 2)); // RGB
    f.extend(entry(273, long, data_at as u32)); // strip offset
    f.extend(entry(274, short, orientation as u32));
    f.extend(entry(277, short, 3)); // samples per pixel
    f.extend(entry(278, short, 2)); // rows per strip
    f.extend(entry(279, long, 18)); // strip bytes
    f.extend(entry(284, short, 1)); // chunky
    f.extend_from_slice(&0u32.to_le_bytes());
    assert_eq!(f.len(), bps_at);
    f.extend_from_slice(&[8, 0, 8, 0, 8, 0]);
    f.extend(px.iter().flatten());
    std::fs::write(path, f).unwrap();
}

#[test]
fn exif_orientation_of_a_tiff_is_applied() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("turned.tif");
    // stored rows: a b c / d e f
    let px = [[10, 0, 0], [20, 0, 0], [30, 0, 0], [40, 0, 0], [50, 0, 0], [60, 0, 0]];
    oriented_tiff(&p, 1, &px);
    let plain = photo::read_photo(&p, Orientation::Apply).unwrap().into_rgb8();
    let red = |img: &RgbImage| img.pixels().map(|p| p.0[0]).collect::<Vec<_>>();
    assert_eq!((plain.dimensions(), red(&plain)), ((3, 2), vec![10, 20, 30, 40, 50, 60]));
    oriented_tiff(&p, 6, &px);
    assert_eq!(photo::photo_orientation(&p).unwrap(), Exif::Rotate90);
    let img = photo::read_photo(&p, Orientation::Apply).unwrap().into_rgb8();
    // 90 degrees clockwise: rows d a / e b / f c
    assert_eq!((img.dimensions(), red(&img)), ((2, 3), vec![40, 10, 50, 20, 60, 30]));
    assert_eq!(photo::photo_size(&p, Orientation::Apply).unwrap(), (2, 3));
    oriented_tiff(&p, 8, &px);
    let img = photo::read_photo(&p, Orientation::Apply).unwrap().into_rgb8();
    // 8 = 90 degrees counter-clockwise: rows c f / b e / a d
    assert_eq!((img.dimensions(), red(&img)), ((2, 3), vec![30, 60, 20, 50, 10, 40]));
}

#[test]
fn a_folder_of_bmps_and_tiffs_reads_as_a_data_set() {
    let dir = tempfile::tempdir().unwrap();
    rgb8().save(dir.path().join("a.bmp")).unwrap();
    DynamicImage::ImageRgb16(rgb16()).save(dir.path().join("b.tif")).unwrap();
    rgb8().save(dir.path().join("c.webp")).unwrap();
    quadrant_jpeg(&dir.path().join("d.jpg"), 6);
    let s = nevstereo_io::read_scene(dir.path()).unwrap();
    assert_eq!(s.format, "images");
    let names: Vec<&str> = s.frames.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["a.bmp", "b.tif", "c.webp", "d.jpg"]);
    let sizes: Vec<(u32, u32)> =
        s.frames.iter().map(|f| (s.cameras[f.camera].width, s.cameras[f.camera].height)).collect();
    // the turned JPEG's camera has the turned size, the size ingest writes and SfM sees
    assert_eq!(sizes, [(W, H), (W, H), (W, H), (16, 32)]);
}
