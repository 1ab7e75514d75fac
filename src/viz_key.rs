//! The key under a flow picture: the colour wheel at the picture's scale and that scale written
//! out ("max 12.5 px"), so that a picture can be read on its own. The text is drawn with a 5×7
//! bitmap font of the few characters it needs: no font file is read.

use crate::flow::Flow;
use crate::viz::colorize;
use image::{Rgb, RgbImage};

/// The glyphs: each row is 5 bits, the most significant on the left.
fn glyph(c: char) -> [u8; 7] {
    match c {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        '.' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C],
        'm' => [0x00, 0x00, 0x1A, 0x15, 0x15, 0x11, 0x11],
        'a' => [0x00, 0x00, 0x0E, 0x01, 0x0F, 0x11, 0x0F],
        'x' => [0x00, 0x00, 0x11, 0x0A, 0x04, 0x0A, 0x11],
        'p' => [0x00, 0x00, 0x1E, 0x11, 0x1E, 0x10, 0x10],
        _ => [0; 7],
    }
}

/// Draws `text` at (x, y) in `scale`-fold pixels.
fn draw_text(img: &mut RgbImage, text: &str, x: u32, y: u32, scale: u32, colour: Rgb<u8>) {
    for (k, c) in text.chars().enumerate() {
        let rows = glyph(c);
        for (r, bits) in rows.iter().enumerate() {
            for b in 0..5u32 {
                if bits & (0x10 >> b) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let (px, py) = (x + (k as u32 * 6 + b) * scale + dx, y + r as u32 * scale + dy);
                        if px < img.width() && py < img.height() {
                            img.put_pixel(px, py, colour);
                        }
                    }
                }
            }
        }
    }
}

/// The scale written as the key writes it: "max 12.5 px".
pub fn scale_text(max_flow: f32) -> String {
    if max_flow >= 100.0 {
        format!("max {max_flow:.0} px")
    } else {
        format!("max {max_flow:.1} px")
    }
}

/// `picture` (the flow's colour wheel picture at `max_flow`) with a key strip under it: the wheel
/// (its rim is `max_flow`) and the scale in text.
pub fn with_key(picture: &RgbImage, max_flow: f32) -> RgbImage {
    let (w, h) = picture.dimensions();
    let scale = if w >= 240 { 2 } else { 1 };
    let strip = (9 * scale).max(7 * scale + 8).max(36);
    let mut out = RgbImage::from_pixel(w, h + strip, Rgb([255, 255, 255]));
    image::imageops::replace(&mut out, picture, 0, 0);
    // The wheel: a disc whose every pixel's flow is its offset from the centre, scaled so that
    // the rim is max_flow (beyond it the colours darken, as in the picture).
    let d = (strip - 4) as usize;
    let r = d as f32 / 2.0;
    let mut wheel = Flow::zeros(d, d);
    {
        let (u, v) = wheel.planes_mut();
        for i in 0..d * d {
            let (x, y) = ((i % d) as f32 + 0.5 - r, (i / d) as f32 + 0.5 - r);
            (u[i], v[i]) = (x / r * max_flow, y / r * max_flow);
        }
    }
    let disc = colorize(&wheel, Some(max_flow)).to_rgb8();
    for (x, y, p) in disc.enumerate_pixels() {
        let (dx, dy) = (x as f32 + 0.5 - r, y as f32 + 0.5 - r);
        if dx * dx + dy * dy <= r * r && x + 2 < w {
            out.put_pixel(x + 2, h + 2 + y, *p);
        }
    }
    let text_y = h + (strip - 7 * scale) / 2;
    draw_text(&mut out, &scale_text(max_flow), d as u32 + 8, text_y, scale, Rgb([0, 0, 0]));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_key_adds_a_strip_with_the_wheel_and_the_scale() {
        let picture = RgbImage::from_pixel(100, 50, Rgb([10, 20, 30]));
        let keyed = with_key(&picture, 12.5);
        assert_eq!(keyed.width(), 100);
        assert!(keyed.height() > 50);
        // The picture is kept as it was.
        assert!((0..100).all(|x| (0..50).all(|y| keyed.get_pixel(x, y).0 == [10, 20, 30])));
        // The strip holds the text (black pixels) and the wheel (coloured pixels).
        let strip: Vec<[u8; 3]> = (0..100).flat_map(|x| (50..keyed.height()).map(move |y| (x, y))).map(|(x, y)| keyed.get_pixel(x, y).0).collect();
        assert!(strip.contains(&[0, 0, 0]), "no text");
        assert!(strip.iter().any(|p| p[0] != p[1] || p[1] != p[2]), "no wheel");
        assert_eq!(scale_text(12.5), "max 12.5 px");
        assert_eq!(scale_text(250.0), "max 250 px");
    }
}
