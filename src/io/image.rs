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
    labels_from(path, decode(path)?)
}

/// The labels of a decoded label image (see [`load_labels`]; `path` names it in the messages).
pub fn labels_from(path: &Path, img: DynamicImage) -> Result<(usize, usize, Vec<u8>)> {
    match img {
        DynamicImage::ImageLuma8(g) => Ok((g.width() as usize, g.height() as usize, g.into_raw())),
        other => Err(Error::format(path, format!("a label image must be 8-bit grayscale, this one is {:?}", other.color()))),
    }
}

/// Decodes an image file, refusing one whose header declares more than [`MAX_SIDE`] a side or
/// [`MAX_PIXELS`] before anything is decoded.
pub fn decode(path: &Path) -> Result<DynamicImage> {
    let open = || std::fs::File::open(path).map(std::io::BufReader::new);
    decode_from(path, || open().map_err(|e| Error::io(path, e)))
}

/// Decodes an image held in memory (`name` is only for the messages), with the same checks as a
/// file: the size is read from the header and refused before anything is decoded.
pub fn decode_bytes(name: &Path, bytes: &[u8]) -> Result<DynamicImage> {
    decode_from(name, || Ok(Cursor::new(bytes)))
}

/// The width and height an image file's header declares, checked against [`MAX_SIDE`] and
/// [`MAX_PIXELS`] without decoding it.
pub fn dimensions(path: &Path) -> Result<(usize, usize)> {
    let open = || std::fs::File::open(path).map(std::io::BufReader::new).map_err(|e| Error::io(path, e));
    header(path, open()?)
}

/// The width and height an image's header declares (see [`dimensions`]), from its bytes.
pub fn dimensions_of(name: &Path, bytes: &[u8]) -> Result<(usize, usize)> {
    header(name, Cursor::new(bytes))
}

fn reader<R: std::io::BufRead + std::io::Seek>(path: &Path, r: R) -> Result<ImageReader<R>> {
    let reader = ImageReader::new(r).with_guessed_format().map_err(|e| Error::io(path, e))?;
    if reader.format().is_none() {
        return Err(Error::format(path, "not a recognised image (PNG, JPEG, PPM/PGM)"));
    }
    Ok(reader)
}

fn header<R: std::io::BufRead + std::io::Seek>(path: &Path, r: R) -> Result<(usize, usize)> {
    let (w, h) = reader(path, r)?.into_dimensions().map_err(|e| Error::format(path, format!("cannot read the image header: {e}")))?;
    if w == 0 || h == 0 {
        return Err(Error::format(path, format!("image of {w}x{h} has no pixels")));
    }
    if w > MAX_SIDE || h > MAX_SIDE || (w as u64) * (h as u64) > MAX_PIXELS {
        return Err(Error::format(path, format!("image of {w}x{h} is too large: at most {MAX_SIDE} pixels a side and {MAX_PIXELS} pixels")));
    }
    Ok((w as usize, h as usize))
}

/// The bytes a decoder may allocate for an image of `w`×`h`: RGBA at 16 bits is 8 bytes a pixel,
/// and a decoder may hold a second, converted copy.
fn alloc_bound(w: usize, h: usize) -> u64 {
    16 * (w as u64) * (h as u64) + (1 << 20)
}

fn decode_from<R: std::io::BufRead + std::io::Seek>(path: &Path, open: impl Fn() -> Result<R>) -> Result<DynamicImage> {
    let (w, h) = header(path, open()?)?;
    let mut reader = reader(path, open()?)?;
    let mut limits = Limits::default();
    limits.max_image_width = Some(w as u32);
    limits.max_image_height = Some(h as u32);
    limits.max_alloc = Some(alloc_bound(w, h));
    reader.limits(limits);
    let img = reader.decode().map_err(|e| Error::format(path, format!("cannot decode image: {e}")))?;
    if (img.width() as usize, img.height() as usize) != (w, h) {
        return Err(Error::format(path, format!("the header says {w}x{h}, the data {}x{}", img.width(), img.height())));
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
    atomic::write_bytes(path, &encode_png(img)?)
}

/// The PNG bytes of an image (see [`write_png`]).
pub fn encode_png(img: &DynamicImage) -> Result<Vec<u8>> {
    let mut buf = Vec::new();
    let encoder = PngEncoder::new_with_quality(Cursor::new(&mut buf), CompressionType::Fast, FilterType::Adaptive);
    img.write_with_encoder(encoder).map_err(|e| Error::Invalid(format!("cannot encode PNG: {e}")))?;
    Ok(buf)
}

/// Writes a plane in [0, 1] as an 8-bit gray PNG.
pub fn write_gray_png(path: &Path, plane: &Plane) -> Result<()> {
    atomic::write_bytes(path, &encode_gray_png(plane)?)
}

/// The 8-bit gray PNG bytes of a plane in [0, 1].
pub fn encode_gray_png(plane: &Plane) -> Result<Vec<u8>> {
    let bytes: Vec<u8> = plane.data.iter().map(|&x| (x.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
    let buf = image::GrayImage::from_raw(plane.width as u32, plane.height as u32, bytes)
        .ok_or_else(|| Error::Invalid("plane size".into()))?;
    encode_png(&DynamicImage::ImageLuma8(buf))
}
