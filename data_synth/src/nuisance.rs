//! Photometric nuisances for a harder, "final"-like pass: gain and bias change between the frames,
//! vignetting, Gaussian blur and sensor noise. They change the pixels, never the ground truth.

use crate::rng::Rng;
use serde::{Deserialize, Serialize};

/// Drawn nuisance parameters (recorded in the scene JSON).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Nuisances {
    /// Multiplicative gain of frame 2.
    pub gain: f32,
    /// Additive bias of frame 2.
    pub bias: f32,
    /// Vignetting strength (0 = none): I·(1 − k r²), r the normalised radius.
    pub vignetting: f32,
    /// Gaussian blur σ in pixels (both frames).
    pub blur: f32,
    /// Noise standard deviation (intensities in [0, 1]).
    pub noise: f32,
}

impl Nuisances {
    /// Random nuisances of a plausible size.
    pub fn random(rng: &mut Rng) -> Self {
        Nuisances {
            gain: rng.uniform_in(0.85, 1.15) as f32,
            bias: rng.uniform_in(-0.05, 0.05) as f32,
            vignetting: rng.uniform_in(0.0, 0.3) as f32,
            blur: rng.uniform_in(0.0, 1.0) as f32,
            noise: rng.uniform_in(0.0, 0.02) as f32,
        }
    }

    /// Applies them to a frame (`second` selects the gain/bias change).
    pub fn apply(&self, img: &mut [f32], width: usize, height: usize, second: bool, rng: &mut Rng) {
        if self.blur > 0.05 {
            blur(img, width, height, self.blur);
        }
        let (cx, cy) = ((width as f32 - 1.0) / 2.0, (height as f32 - 1.0) / 2.0);
        let r2max = cx * cx + cy * cy;
        for (i, p) in img.iter_mut().enumerate() {
            let (dx, dy) = ((i % width) as f32 - cx, (i / width) as f32 - cy);
            let mut v = *p * (1.0 - self.vignetting * (dx * dx + dy * dy) / r2max);
            if second {
                v = self.gain * v + self.bias;
            }
            v += self.noise * rng.normal() as f32;
            *p = v.clamp(0.0, 1.0);
        }
    }
}

/// Separable Gaussian blur with replicate borders.
fn blur(img: &mut [f32], w: usize, h: usize, sigma: f32) {
    let r = (3.0 * sigma).ceil() as isize;
    let k: Vec<f32> = (-r..=r).map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let s: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|x| x / s).collect();
    let src = img.to_vec();
    let mut tmp = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            tmp[y * w + x] = (-r..=r).map(|d| k[(d + r) as usize] * src[y * w + (x as isize + d).clamp(0, w as isize - 1) as usize]).sum();
        }
    }
    for y in 0..h {
        for x in 0..w {
            img[y * w + x] = (-r..=r).map(|d| k[(d + r) as usize] * tmp[(y as isize + d).clamp(0, h as isize - 1) as usize * w + x]).sum();
        }
    }
}
