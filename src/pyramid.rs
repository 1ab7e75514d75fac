//! Gaussian image pyramid and image derivatives — the only pyramid in the project.
//!
//! Level l+1 is level l scaled by a factor η ∈ [0.5, 1): blurred by a Gaussian of
//! σ = `ANTI_ALIAS`·√(1/η² − 1) (0.8 px for η = ½, the anti-alias filter of a halving) and
//! resampled with aligned pixel centres, so a factor η = ½ samples the centres of 2×2 blocks.
//! Factors nearer 1 give more, closer levels (Sun, Roth & Black 2010 found η ≈ 0.8 better than ½
//! for warping methods).

use crate::plane::Plane;
use crate::warp;
use rayon::prelude::*;

/// σ of the anti-alias blur per unit of √(1/η² − 1): 0.8/√3, so that halving blurs by 0.8 px.
const ANTI_ALIAS: f32 = 0.462;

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

/// The size of the next level for factor η (rounded up, at least 1).
pub(crate) fn scaled(side: usize, factor: f32) -> usize {
    ((side as f32 * factor).ceil() as usize).max(1)
}

/// The sizes of the first `count` levels of a pyramid of `width`×`height` frames at factor η,
/// finest first: the sizes [`Pyramid::build`] gives its planes, known without building them.
pub fn level_sizes(width: usize, height: usize, count: usize, factor: f32) -> Vec<(usize, usize)> {
    std::iter::successors(Some((width, height)), |&(w, h)| Some((scaled(w, factor), scaled(h, factor)))).take(count).collect()
}

/// Scales a plane by `factor` (sizes rounded up) after anti-alias blurring.
pub fn downsample(src: &Plane, factor: f32) -> Plane {
    let sigma = ANTI_ALIAS * (1.0 / (factor * factor) - 1.0).max(0.0).sqrt();
    let blurred = gaussian_blur(src, sigma);
    let (w, h) = (scaled(src.width, factor), scaled(src.height, factor));
    let mut out = Plane::zeros(w, h);
    warp::resample(&blurred, w, h, &mut out.data);
    out
}

/// Number of levels at factor η so that the coarsest level's shorter side is at least
/// `min_side` pixels.
pub fn level_count(width: usize, height: usize, min_side: usize, factor: f32) -> usize {
    let mut side = width.min(height);
    let mut n = 1;
    while scaled(side, factor) >= min_side.max(2) && scaled(side, factor) < side {
        side = scaled(side, factor);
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
    /// Builds `count` levels (at least 1) at scale factor `factor` between levels.
    pub fn build(base: &Plane, count: usize, factor: f32) -> Self {
        let mut levels = vec![base.clone()];
        while levels.len() < count.max(1) {
            let next = downsample(levels.last().expect("non-empty"), factor);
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

/// Moving a flow between pyramid levels (here, beside the pyramid: the flow type itself knows
/// nothing of warping).
impl crate::flow::Flow {
    /// The field resampled to `width × height`, with vectors scaled by the size ratio, as the
    /// coarse-to-fine solver needs between pyramid levels. Pixel centres are aligned:
    /// x_src = (x + ½)·W_src/W − ½.
    pub fn resized(&self, width: usize, height: usize) -> crate::flow::Flow {
        let sx = self.width as f32 / width as f32;
        let sy = self.height as f32 / height as f32;
        let n = self.pixels();
        let u = crate::plane::Plane::from_vec(self.width, self.height, self.data[..n].to_vec());
        let v = crate::plane::Plane::from_vec(self.width, self.height, self.data[n..].to_vec());
        let mut out = crate::flow::Flow::zeros(width, height);
        let m = width * height;
        let (ou, ov) = out.data.split_at_mut(m);
        crate::warp::resample(&u, width, height, ou);
        crate::warp::resample(&v, width, height, ov);
        ou.iter_mut().for_each(|x| *x /= sx);
        ov.iter_mut().for_each(|x| *x /= sy);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_sizes_and_count() {
        assert_eq!(level_count(584, 388, 16, 0.5), 5); // 388 → 194 → 97 → 49 → 25
        assert_eq!(level_count(10, 10, 16, 0.5), 1);
        assert_eq!(level_count(100, 100, 16, 0.8), 10); // 100 80 64 52 42 34 28 23 19 16
        let p = Pyramid::build(&Plane::zeros(37, 20), 3, 0.5);
        let sizes: Vec<_> = p.levels.iter().map(|l| (l.width, l.height)).collect();
        assert_eq!(sizes, vec![(37, 20), (19, 10), (10, 5)]);
        assert_eq!(level_sizes(37, 20, 3, 0.5), sizes);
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
