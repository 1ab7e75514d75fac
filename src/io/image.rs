//! Frames: PNG (8/16 bit), PPM/PGM, JPEG; gray, gray+alpha, RGB and RGBA, converted to one f32
//! luma plane in [0, 1] with the ITU-R BT.601 weights (0.299, 0.587, 0.114), the ones OpenCV's
//! `cvtColor` uses, so epiflow and the peers see the same gray frames.

use super::atomic;
use crate::error::{Error, Result};
use crate::plane::Plane;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{DynamicImage, ImageReader, Limits};
use std::io::Cursor;
use std::path::Path;

/// Largest frame side accepted.
pub const MAX_SIDE: u32 = 16384;
/// Largest frame accepted, in pixels (the solver needs about 300 bytes per pixel).
pub const MAX_PIXELS: u64 = 64 * 1024 * 1024;

/// Reads an image file as a luma plane in [0, 1].
pub fn load_gray(path: &Path) -> Result<Plane> {
    let img = decode(path)?;
    Ok(to_gray(&img))
}

/// Reads a label image (8-bit grayscale, one label per pixel, as `epiflow segment` writes):
/// width, height and the labels.
pub fn load_labels(path: &Path) -> Result<(usize, usize, Vec<u8>)> {
    match decode(path)? {
        DynamicImage::ImageLuma8(g) => Ok((g.width() as usize, g.height() as usize, g.into_raw())),
        other => Err(Error::format(path, format!("a label image must be 8-bit grayscale, this one is {:?}", other.color()))),
    }
}

fn decode(path: &Path) -> Result<DynamicImage> {
    let mut reader = ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?;
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    limits.max_alloc = Some(MAX_PIXELS * 16);
    reader.limits(limits);
    if reader.format().is_none() {
        return Err(Error::format(path, "not a recognised image (PNG, JPEG, PPM/PGM)"));
    }
    let img = reader.decode().map_err(|e| Error::format(path, format!("cannot decode image: {e}")))?;
    if (img.width() as u64) * (img.height() as u64) > MAX_PIXELS {
        return Err(Error::format(path, format!("image of {}x{} exceeds {MAX_PIXELS} pixels", img.width(), img.height())));
    }
    Ok(img)
}

/// Converts any decoded image to a luma plane in [0, 1].
pub fn to_gray(img: &DynamicImage) -> Plane {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data = match img {
        DynamicImage::ImageLuma8(_) | DynamicImage::ImageLuma16(_) | DynamicImage::ImageLumaA8(_) | DynamicImage::ImageLumaA16(_) => {
            img.to_luma32f().into_raw()
        }
        _ => img
            .to_rgb32f()
            .into_raw()
            .chunks_exact(3)
            .map(|p| 0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2])
            .collect(),
    };
    Plane::from_vec(w, h, data)
}

/// Encodes an 8-bit image buffer as PNG and writes it atomically.
/// Fast deflate: outputs (flow pictures, masks, synthetic frames) are written far more often than
/// they are archived, and the best compression costs several times the encoding time.
pub fn write_png(path: &Path, img: &DynamicImage) -> Result<()> {
    let mut buf = Vec::new();
    let encoder = PngEncoder::new_with_quality(Cursor::new(&mut buf), CompressionType::Fast, FilterType::Adaptive);
    img.write_with_encoder(encoder).map_err(|e| Error::format(path, format!("cannot encode PNG: {e}")))?;
    atomic::write_bytes(path, &buf)
}

/// Writes a plane in [0, 1] as an 8-bit gray PNG.
pub fn write_gray_png(path: &Path, plane: &Plane) -> Result<()> {
    let bytes: Vec<u8> = plane.data.iter().map(|&x| (x.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
    let buf = image::GrayImage::from_raw(plane.width as u32, plane.height as u32, bytes)
        .ok_or_else(|| Error::Invalid("plane size".into()))?;
    write_png(path, &DynamicImage::ImageLuma8(buf))
}
