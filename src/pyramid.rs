//! Gaussian image pyramid and image derivatives — the only pyramid in the project.
//!
//! Level l+1 is level l blurred by a Gaussian (σ = `DOWNSAMPLE_SIGMA`, the anti-alias filter for a
//! factor 2) and sampled at the centres of 2×2 blocks: I_{l+1}(x, y) = (G_σ * I_l)(2x + ½, 2y + ½).

use crate::plane::Plane;
use crate::warp;
use rayon::prelude::*;

/// Anti-alias blur before halving (σ ≈ √(2² − 1)/2 as a half-pixel pre-filter, a common choice).
const DOWNSAMPLE_SIGMA: f32 = 0.8;

/// Separable Gaussian blur with replicate borders.
pub fn gaussian_blur(src: &Plane, sigma: f32) -> Plane {
    if sigma <= 0.0 {
        return src.clone();
    }
    let radius = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f32> = (-radius..=radius).map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let sum: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| k / sum).collect();
    let (w, h) = (src.width, src.height);
    let mut tmp = Plane::zeros(w, h);
    tmp.data.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (k, kv) in kernel.iter().enumerate() {
                acc += kv * src.at_clamped(x as isize + k as isize - radius, y as isize);
            }
            *o = acc;
        }
    });
    let mut out = Plane::zeros(w, h);
    out.data.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (k, kv) in kernel.iter().enumerate() {
                acc += kv * tmp.at_clamped(x as isize, y as isize + k as isize - radius);
            }
            *o = acc;
        }
    });
    out
}

/// Halves a plane (rounding sizes up) after anti-alias blurring.
pub fn downsample(src: &Plane) -> Plane {
    let blurred = gaussian_blur(src, DOWNSAMPLE_SIGMA);
    let (w, h) = (src.width.div_ceil(2), src.height.div_ceil(2));
    let mut out = Plane::zeros(w, h);
    warp::resample(&blurred, w, h, &mut out.data);
    out
}

/// Number of levels so that the coarsest level's shorter side is at least `min_side` pixels.
pub fn level_count(width: usize, height: usize, min_side: usize) -> usize {
    let mut side = width.min(height);
    let mut n = 1;
    while side.div_ceil(2) >= min_side.max(2) {
        side = side.div_ceil(2);
        n += 1;
    }
    n
}

/// A Gaussian pyramid; `levels[0]` is the input.
#[derive(Clone, Debug)]
pub struct Pyramid {
    /// Finest first.
    pub levels: Vec<Plane>,
}

impl Pyramid {
    /// Builds `count` levels (at least 1).
    pub fn build(base: &Plane, count: usize) -> Self {
        let mut levels = vec![base.clone()];
        while levels.len() < count.max(1) {
            let next = downsample(levels.last().expect("non-empty"));
            levels.push(next);
        }
        Pyramid { levels }
    }
}

/// Central-difference derivatives (∂I/∂x, ∂I/∂y), one-sided at the borders.
pub fn gradients(src: &Plane) -> (Plane, Plane) {
    let (w, h) = (src.width, src.height);
    let mut gx = Plane::zeros(w, h);
    let mut gy = Plane::zeros(w, h);
    gx.data.par_chunks_mut(w).zip(gy.data.par_chunks_mut(w)).enumerate().for_each(|(y, (rx, ry))| {
        for x in 0..w {
            let (xl, xr) = (x.saturating_sub(1), (x + 1).min(w - 1));
            let (yu, yd) = (y.saturating_sub(1), (y + 1).min(h - 1));
            let at = |xx: usize, yy: usize| src.data[yy * w + xx];
            rx[x] = if xr > xl { (at(xr, y) - at(xl, y)) / (xr - xl) as f32 } else { 0.0 };
            ry[x] = if yd > yu { (at(x, yd) - at(x, yu)) / (yd - yu) as f32 } else { 0.0 };
        }
    });
    (gx, gy)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_sizes_and_count() {
        assert_eq!(level_count(584, 388, 16), 5); // 388 → 194 → 97 → 49 → 25
        assert_eq!(level_count(10, 10, 16), 1);
        let p = Pyramid::build(&Plane::zeros(37, 20), 3);
        let sizes: Vec<_> = p.levels.iter().map(|l| (l.width, l.height)).collect();
        assert_eq!(sizes, vec![(37, 20), (19, 10), (10, 5)]);
    }

    #[test]
    fn blur_preserves_constant_and_mean() {
        let p = Plane::from_vec(9, 7, vec![0.25; 63]);
        let b = gaussian_blur(&p, 1.5);
        assert!(b.data.iter().all(|&x| (x - 0.25).abs() < 1e-6));
    }

    #[test]
    fn gradients_of_a_ramp() {
        let w = 8;
        let p = Plane::from_vec(w, 6, (0..48).map(|i| 0.5 * (i % w) as f32 + 2.0 * (i / w) as f32).collect());
        let (gx, gy) = gradients(&p);
        assert!(gx.data.iter().all(|&g| (g - 0.5).abs() < 1e-5));
        assert!(gy.data.iter().all(|&g| (g - 2.0).abs() < 1e-5));
    }
}
