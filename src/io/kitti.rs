//! KITTI flow and disparity PNGs.
//! Flow: 16-bit RGB, u = (R − 2¹⁵)/64, v = (G − 2¹⁵)/64, valid = B > 0.
//! Disparity: 16-bit gray, d = value/256, 0 = unknown.

use super::atomic;
use crate::error::{Error, Result};
use crate::flow::Flow;
use image::{DynamicImage, ImageBuffer, ImageReader, Rgb};
use std::io::Cursor;
use std::path::Path;

fn open16(path: &Path) -> Result<DynamicImage> {
    ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?
        .decode()
        .map_err(|e| Error::format(path, format!("cannot decode PNG: {e}")))
}

/// Reads a KITTI flow PNG: the field (invalid pixels hold 0) and its validity.
pub fn read(path: &Path) -> Result<(Flow, Vec<bool>)> {
    let img = match open16(path)? {
        DynamicImage::ImageRgb16(b) => b,
        DynamicImage::ImageRgba16(b) => DynamicImage::ImageRgba16(b).to_rgb16(),
        other => {
            return Err(Error::format(path, format!("not a 16-bit RGB KITTI flow PNG ({:?})", other.color())))
        }
    };
    let (w, h) = (img.width() as usize, img.height() as usize);
    let n = w * h;
    let mut flow = Flow::zeros(w, h);
    let mut valid = vec![false; n];
    let (u, v) = flow.planes_mut();
    for (i, p) in img.pixels().enumerate() {
        if p[2] > 0 {
            u[i] = (p[0] as f32 - 32768.0) / 64.0;
            v[i] = (p[1] as f32 - 32768.0) / 64.0;
            valid[i] = true;
        }
    }
    Ok((flow, valid))
}

/// Encodes a field as a KITTI 16-bit PNG; pixels with non-finite values or `valid == false` get B = 0.
pub fn encode(flow: &Flow, valid: Option<&[bool]>) -> Result<Vec<u8>> {
    let n = flow.pixels();
    let (u, v) = (flow.u(), flow.v());
    let q = |x: f32| (x as f64 * 64.0 + 32768.0).round().clamp(0.0, 65535.0) as u16;
    let mut raw = Vec::with_capacity(3 * n);
    for i in 0..n {
        let ok = u[i].is_finite() && v[i].is_finite() && valid.is_none_or(|m| m[i]);
        if ok {
            raw.extend_from_slice(&[q(u[i]), q(v[i]), 1]);
        } else {
            raw.extend_from_slice(&[32768, 32768, 0]);
        }
    }
    let img: ImageBuffer<Rgb<u16>, Vec<u16>> = ImageBuffer::from_raw(flow.width as u32, flow.height as u32, raw)
        .ok_or_else(|| Error::Invalid("flow size".into()))?;
    let mut buf = Vec::new();
    DynamicImage::ImageRgb16(img)
        .write_to(&mut Cursor::new(&mut buf), image::ImageFormat::Png)
        .map_err(|e| Error::Invalid(format!("cannot encode KITTI PNG: {e}")))?;
    Ok(buf)
}

/// Writes a KITTI flow PNG atomically.
pub fn write(path: &Path, flow: &Flow, valid: Option<&[bool]>) -> Result<()> {
    atomic::write_bytes(path, &encode(flow, valid)?)
}

/// Reads a KITTI disparity PNG as (disparity, valid).
pub fn read_disparity(path: &Path) -> Result<(Vec<f32>, Vec<bool>, usize, usize)> {
    let img = match open16(path)? {
        DynamicImage::ImageLuma16(b) => b,
        other => return Err(Error::format(path, format!("not a 16-bit gray disparity PNG ({:?})", other.color()))),
    };
    let (w, h) = (img.width() as usize, img.height() as usize);
    let raw = img.into_raw();
    let d = raw.iter().map(|&x| x as f32 / 256.0).collect();
    let valid = raw.iter().map(|&x| x > 0).collect();
    Ok((d, valid, w, h))
}
