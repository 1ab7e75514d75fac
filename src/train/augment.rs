//! Augmentation of a training pair: a random crop, horizontal and vertical flips (with the flow's
//! sign flipped to match) and photometric jitter (gain, bias, gamma, noise; a small part of the
//! gain drawn per frame, as exposure changes between frames).

use super::source::Pair;
use crate::flow::Flow;
use crate::plane::Plane;
use data_synth::rng::Rng;

/// What augmentation does.
#[derive(Clone, Debug)]
pub struct Augment {
    /// Crop size (width, height); pairs smaller than that are used whole.
    pub crop: (usize, usize),
    /// Flip left-right with probability ½.
    pub hflip: bool,
    /// Flip up-down with probability ½.
    pub vflip: bool,
    /// Photometric jitter.
    pub photometric: bool,
}

fn crop_plane(p: &Plane, x0: usize, y0: usize, w: usize, h: usize, hflip: bool, vflip: bool) -> Plane {
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        let sy = if vflip { y0 + h - 1 - y } else { y0 + y };
        for x in 0..w {
            let sx = if hflip { x0 + w - 1 - x } else { x0 + x };
            out.push(p.data[sy * p.width + sx]);
        }
    }
    Plane::from_vec(w, h, out)
}

impl Augment {
    /// The augmented version of `pair` under `rng`.
    pub fn apply(&self, pair: &Pair, rng: &mut Rng) -> Pair {
        let (fw, fh) = (pair.first.width, pair.first.height);
        let (w, h) = (self.crop.0.min(fw), self.crop.1.min(fh));
        let x0 = rng.below((fw - w + 1) as u64) as usize;
        let y0 = rng.below((fh - h + 1) as u64) as usize;
        let hf = self.hflip && rng.uniform() < 0.5;
        let vf = self.vflip && rng.uniform() < 0.5;
        let mut first = crop_plane(&pair.first, x0, y0, w, h, hf, vf);
        let mut second = crop_plane(&pair.second, x0, y0, w, h, hf, vf);
        let target = pair.target.as_ref().map(|t| {
            let n = t.pixels();
            let u = Plane::from_vec(t.width, t.height, t.data[..n].to_vec());
            let v = Plane::from_vec(t.width, t.height, t.data[n..].to_vec());
            let (mut cu, mut cv) = (crop_plane(&u, x0, y0, w, h, hf, vf), crop_plane(&v, x0, y0, w, h, hf, vf));
            if hf {
                cu.data.iter_mut().for_each(|x| *x = -*x);
            }
            if vf {
                cv.data.iter_mut().for_each(|x| *x = -*x);
            }
            cu.data.extend_from_slice(&cv.data);
            Flow::from_vec(w, h, cu.data)
        });
        let weight = pair.weight.as_ref().map(|wt| crop_plane(&Plane::from_vec(fw, fh, wt.clone()), x0, y0, w, h, hf, vf).data);
        if self.photometric {
            let gain = rng.uniform_in(0.7, 1.3);
            let bias = rng.uniform_in(-0.1, 0.1);
            let gamma = rng.uniform_in(0.7, 1.4);
            let noise = rng.uniform_in(0.0, 0.02);
            for img in [&mut first, &mut second] {
                let g = gain * rng.uniform_in(0.97, 1.03);
                for x in img.data.iter_mut() {
                    let y = (*x as f64).clamp(0.0, 1.0).powf(gamma) * g + bias + noise * rng.normal();
                    *x = y.clamp(0.0, 1.0) as f32;
                }
            }
        }
        Pair { first, second, target, weight }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flips_keep_the_flow_consistent_with_the_frames() {
        // A pair with constant flow (2, −1): after any crop and flip, frame 1 at x equals frame 2
        // at x + V(x) on the integer grid.
        let (w, h) = (20, 16);
        let f1: Vec<f32> = (0..w * h).map(|i| ((i * 7919) % 101) as f32 / 100.0).collect();
        let mut f2 = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let (sx, sy) = (x as isize - 2, y as isize + 1);
                if sx >= 0 && sy < h as isize {
                    f2[y * w + x] = f1[sy as usize * w + sx as usize];
                }
            }
        }
        let pair = Pair { first: Plane::from_vec(w, h, f1), second: Plane::from_vec(w, h, f2), target: Some(Flow::constant(w, h, 2.0, -1.0)), weight: None };
        let aug = Augment { crop: (12, 10), hflip: true, vflip: true, photometric: false };
        let mut rng = Rng::new(1);
        for _ in 0..8 {
            let a = aug.apply(&pair, &mut rng);
            let t = a.target.as_ref().unwrap();
            let (u, v) = (t.u()[0], t.v()[0]);
            assert!(u.abs() == 2.0 && v.abs() == 1.0);
            for y in 2..8usize {
                for x in 3..9usize {
                    let (x2, y2) = ((x as f32 + u) as usize, (y as f32 + v) as usize);
                    assert_eq!(a.first.data[y * 12 + x], a.second.data[y2 * 12 + x2]);
                }
            }
        }
    }
}
