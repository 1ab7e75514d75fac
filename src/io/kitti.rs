//! KITTI flow and disparity PNGs.
//! Flow: 16-bit RGB, u = (R − 2¹⁵)/64, v = (G − 2¹⁵)/64, valid = B > 0.
//! Disparity: 16-bit gray, d = value/256, 0 = unknown.

use super::atomic;
use crate::error::{Error, Result};
use crate::flow::Flow;
use image::{DynamicImage, ImageBuffer, Rgb};
use std::io::Cursor;
use std::path::Path;

fn open16(path: &Path) -> Result<DynamicImage> {
    super::image::decode(path)
}

/// Reads a KITTI flow PNG: the field (invalid pixels hold 0) and its validity.
pub fn read(path: &Path) -> Result<(Flow, Vec<bool>)> {
    from_image(path, open16(path)?)
}

/// Decodes KITTI flow PNG bytes (`name` is only for the messages).
pub fn decode(name: &Path, bytes: &[u8]) -> Result<(Flow, Vec<bool>)> {
    from_image(name, super::image::decode_bytes(name, bytes)?)
}

fn from_image(path: &Path, img: DynamicImage) -> Result<(Flow, Vec<bool>)> {
    let img = match img {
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

/// Whether a component fits the format: (x·64 + 2¹⁵) rounds into 0..=65535, i.e. x in
/// [−512, 511.98] px.
fn representable(x: f32) -> bool {
    x.is_finite() && (0.0..=65535.0).contains(&(x as f64 * 64.0 + 32768.0).round())
}

/// How many vectors of `flow` the format cannot hold (non-finite, or a component outside
/// [−512, 511.98] px): [`encode`] writes them as invalid, where clamping would have stored a
/// wrong vector marked valid.
pub fn out_of_range(flow: &Flow) -> usize {
    flow.u().iter().zip(flow.v()).filter(|(a, b)| !(representable(**a) && representable(**b))).count()
}

/// Encodes a field as a KITTI 16-bit PNG; pixels with non-finite values, with a component the
/// format cannot hold (see [`out_of_range`]) or with `valid == false` get B = 0.
pub fn encode(flow: &Flow, valid: Option<&[bool]>) -> Result<Vec<u8>> {
    let n = flow.pixels();
    let (u, v) = (flow.u(), flow.v());
    let q = |x: f32| (x as f64 * 64.0 + 32768.0).round().clamp(0.0, 65535.0) as u16;
    let mut raw = Vec::with_capacity(3 * n);
    for i in 0..n {
        let ok = representable(u[i]) && representable(v[i]) && valid.is_none_or(|m| m[i]);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A vector the format cannot hold is written as invalid, never clamped to a wrong vector
    /// marked valid; the edges of the range round-trip.
    #[test]
    fn vectors_beyond_the_range_are_written_invalid() {
        let mut f = Flow::zeros(4, 1);
        {
            let (u, v) = f.planes_mut();
            u.copy_from_slice(&[1000.0, -512.0, 511.984_38, 3.25]);
            v.copy_from_slice(&[0.0, 0.0, -600.0, -1.5]);
        }
        assert_eq!(out_of_range(&f), 2);
        let (back, valid) = decode(Path::new("t.png"), &encode(&f, None).unwrap()).unwrap();
        assert_eq!(valid, vec![false, true, false, true]);
        assert_eq!((back.u()[1], back.u()[3], back.v()[3]), (-512.0, 3.25, -1.5));
    }
}
