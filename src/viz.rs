//! Flow pictures: the Middlebury colour wheel (Baker et al. 2011) — hue is the direction, saturation
//! the magnitude relative to a maximum — and occlusion masks.

use crate::flow::Flow;
use image::{DynamicImage, RgbImage};

/// The 55 colours of the Middlebury wheel: red→yellow (15), yellow→green (6), green→cyan (4),
/// cyan→blue (11), blue→magenta (13), magenta→red (6).
fn wheel() -> Vec<[f32; 3]> {
    let segments: [(usize, [f32; 3], [f32; 3]); 6] = [
        (15, [255.0, 0.0, 0.0], [255.0, 255.0, 0.0]),
        (6, [255.0, 255.0, 0.0], [0.0, 255.0, 0.0]),
        (4, [0.0, 255.0, 0.0], [0.0, 255.0, 255.0]),
        (11, [0.0, 255.0, 255.0], [0.0, 0.0, 255.0]),
        (13, [0.0, 0.0, 255.0], [255.0, 0.0, 255.0]),
        (6, [255.0, 0.0, 255.0], [255.0, 0.0, 0.0]),
    ];
    let mut out = Vec::with_capacity(55);
    for (n, a, b) in segments {
        for i in 0..n {
            let t = i as f32 / n as f32;
            out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2])]);
        }
    }
    out
}

/// The largest finite vector length in `flow` (at least a tiny positive number).
pub fn max_magnitude(flow: &Flow) -> f32 {
    flow.u().iter().zip(flow.v()).map(|(a, b)| (a * a + b * b).sqrt()).filter(|m| m.is_finite() && *m < 1e9).fold(1e-6, f32::max)
}

/// Colours `flow` on the Middlebury wheel with saturation |V| / `max_flow` (clipped); `None`
/// scales by the field's own maximum. Unknown vectors are black.
pub fn colorize(flow: &Flow, max_flow: Option<f32>) -> DynamicImage {
    let colors = wheel();
    let nc = colors.len() as f32;
    let maxf = max_flow.filter(|m| *m > 0.0).unwrap_or_else(|| max_magnitude(flow));
    let (w, h) = (flow.width, flow.height);
    let mut img = RgbImage::new(w as u32, h as u32);
    for (i, px) in img.pixels_mut().enumerate() {
        let (u, v) = (flow.u()[i], flow.v()[i]);
        if !(u.is_finite() && v.is_finite()) || u.abs() > 1e9 || v.abs() > 1e9 {
            *px = image::Rgb([0, 0, 0]);
            continue;
        }
        let (u, v) = (u / maxf, v / maxf);
        let rad = (u * u + v * v).sqrt();
        let angle = (-v).atan2(-u) / std::f32::consts::PI; // in [−1, 1]
        let fk = (angle + 1.0) / 2.0 * (nc - 1.0);
        let k0 = fk.floor() as usize % colors.len();
        let k1 = (k0 + 1) % colors.len();
        let f = fk - fk.floor();
        let mut rgb = [0u8; 3];
        for c in 0..3 {
            let col = ((1.0 - f) * colors[k0][c] + f * colors[k1][c]) / 255.0;
            let col = if rad <= 1.0 { 1.0 - rad * (1.0 - col) } else { col * 0.75 };
            rgb[c] = (255.0 * col).round().clamp(0.0, 255.0) as u8;
        }
        *px = image::Rgb(rgb);
    }
    DynamicImage::ImageRgb8(img)
}

/// The end-point error of `flow` against the truth as a heat map: black at 0, through red and
/// yellow to white at `max_error` px and beyond; pixels where the truth is unknown are blue-gray.
pub fn error_map(flow: &Flow, truth: &Flow, valid: &[bool], max_error: f32) -> DynamicImage {
    let (w, h) = (flow.width, flow.height);
    let mut img = RgbImage::new(w as u32, h as u32);
    for (i, px) in img.pixels_mut().enumerate() {
        if !valid.get(i).copied().unwrap_or(false) {
            *px = image::Rgb([70, 80, 100]);
            continue;
        }
        let (du, dv) = (flow.u()[i] - truth.u()[i], flow.v()[i] - truth.v()[i]);
        let t = ((du * du + dv * dv).sqrt() / max_error).clamp(0.0, 1.0);
        // Black → red → yellow → white, each a third of the range.
        let ramp = |lo: f32| ((t - lo) * 3.0).clamp(0.0, 1.0);
        *px = image::Rgb([(255.0 * ramp(0.0)) as u8, (255.0 * ramp(1.0 / 3.0)) as u8, (255.0 * ramp(2.0 / 3.0)) as u8]);
    }
    DynamicImage::ImageRgb8(img)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_is_white_and_directions_differ() {
        let mut f = Flow::zeros(3, 1);
        f.data[1] = 1.0; // u = +1 at pixel 1
        f.data[3 + 2] = 1.0; // v = +1 at pixel 2
        let img = colorize(&f, Some(1.0)).to_rgb8();
        assert_eq!(img.get_pixel(0, 0).0, [255, 255, 255]);
        assert_ne!(img.get_pixel(1, 0).0, img.get_pixel(2, 0).0);
        assert_ne!(img.get_pixel(1, 0).0, [255, 255, 255]);
    }
}
