//! Procedural textures, band-limited so that point sampling does not alias: value noise summed
//! over octaves with amplitude ∝ 1/frequency (a natural 1/f spectrum), stripes, checkers and
//! blobs (all smoothed at the edges), evaluated at texture coordinates in texels; or a
//! photograph ([`crate::photo`]).

use crate::photo::Photo;
use crate::rng::Rng;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Kinds of texture.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Kind {
    /// Multi-octave 1/f value noise.
    Noise,
    /// Smooth stripes over noise.
    Stripes,
    /// Smooth checkers over noise.
    Checkers,
    /// Soft blobs over noise.
    Blobs,
    /// A photograph (`--textures DIR`).
    Photo,
}

/// Lattice side: the noise repeats every LATTICE cells (≥ 1500 texels at the shortest base period).
const LATTICE: usize = 64;

/// Octaves of the 1/f noise.
const OCTAVES: usize = 6;

/// Σ_o 2^{−o} over the octaves, in the order the sum was always taken.
const NORM: f64 = {
    let (mut n, mut amp, mut o) = (0.0, 1.0, 0);
    while o < OCTAVES {
        n += amp;
        amp *= 0.5;
        o += 1;
    }
    n
};

/// A texture: a random lattice and its parameters.
#[derive(Clone, Debug)]
pub struct Texture {
    kind: Kind,
    /// A fixed-size lattice: the masked indices of `value_noise` are then within it by type.
    lattice: Box<[f32; LATTICE * LATTICE]>,
    /// Per octave o, its frequency 2^o / base period.
    freq: [f64; OCTAVES],
    angle: (f64, f64),
    period: f64,
    blobs: Vec<(f64, f64, f64, f64)>,
    contrast: f64,
    mean: f64,
    photo: Option<Arc<Photo>>,
}

/// Weight of a component of period `period` texels at `footprint` texels per pixel: 1 above
/// 4 pixels per period, 0 below 2 (the Nyquist limit), smooth in between.
#[inline]
fn band_limit(period: f64, footprint: f64) -> f64 {
    fade(period / footprint.max(1e-9))
}

/// [`band_limit`] of a component `px` pixels per period.
#[inline]
fn fade(px: f64) -> f64 {
    let t = ((px - 2.0) / 2.0).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// ⌊x⌋ as an integer without a libm call (|x| < 2⁶³).
#[inline]
fn fast_floor(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x { t - 1 } else { t }
}

impl Texture {
    /// A random texture of a random kind; with `photos`, half of them are photographs.
    pub fn random(rng: &mut Rng, photos: &[Arc<Photo>]) -> Self {
        if !photos.is_empty() && rng.uniform() < 0.5 {
            let p = photos[rng.below(photos.len() as u64) as usize].clone();
            let mut t = Self::new(Kind::Photo, rng);
            t.photo = Some(p);
            return t;
        }
        let kind = match rng.below(5) {
            0 | 1 => Kind::Noise,
            2 => Kind::Stripes,
            3 => Kind::Checkers,
            _ => Kind::Blobs,
        };
        Self::new(kind, rng)
    }

    /// A random texture of the given kind.
    pub fn new(kind: Kind, rng: &mut Rng) -> Self {
        let lattice = Box::new(std::array::from_fn(|_| rng.uniform() as f32));
        let a = rng.uniform_in(0.0, std::f64::consts::PI);
        let blobs = (0..24).map(|_| (rng.uniform_in(0.0, 512.0), rng.uniform_in(0.0, 512.0), rng.uniform_in(6.0, 30.0), rng.uniform_in(-1.0, 1.0))).collect();
        Texture {
            kind,
            lattice,
            freq: {
                let base_period = rng.uniform_in(24.0, 64.0);
                std::array::from_fn(|o| (1.0 / base_period) * (1u32 << o) as f64)
            },
            angle: (a.cos(), a.sin()),
            period: rng.uniform_in(8.0, 24.0),
            blobs,
            contrast: rng.uniform_in(0.5, 0.9),
            mean: rng.uniform_in(0.35, 0.65),
            photo: None,
        }
    }

    /// Smooth (cubic-Hermite) value noise at (s, t) with period 1 lattice cell.
    fn value_noise(&self, s: f64, t: f64) -> f64 {
        let (fs, ft) = (fast_floor(s), fast_floor(t));
        let (xs, xt) = (s - fs as f64, t - ft as f64);
        let (ws, wt) = (xs * xs * (3.0 - 2.0 * xs), xt * xt * (3.0 - 2.0 * xt));
        // LATTICE is a power of two: wrapping is a mask (two's complement keeps negatives periodic).
        let mask = LATTICE as i64 - 1;
        let (i, j) = ((fs & mask) as usize, (ft & mask) as usize);
        let (i1, j1) = ((i + 1) & mask as usize, (j + 1) & mask as usize);
        let l = |a: usize, b: usize| self.lattice[b * LATTICE + a] as f64;
        let top = l(i, j) + ws * (l(i1, j) - l(i, j));
        let bot = l(i, j1) + ws * (l(i1, j1) - l(i, j1));
        top + wt * (bot - top) - 0.5
    }

    /// 1/f noise: Σ_o 2^{−o} n(2^o s / P), normalised to about [−0.5, 0.5].
    fn fractal(&self, s: f64, t: f64, footprint: f64) -> f64 {
        let (mut acc, mut amp) = (0.0, 1.0);
        // Pixels per period of octave 0, halved for each next one: the periods halve exactly,
        // and so does their quotient by the footprint (one division instead of one an octave).
        let mut px = (1.0 / self.freq[0]) / footprint.max(1e-9);
        for (o, &freq) in self.freq.iter().enumerate() {
            let keep = fade(px);
            px *= 0.5;
            if keep == 0.0 {
                // The periods halve: every finer octave is cut too.
                break;
            }
            // Offsets decorrelate octaves.
            acc += keep * amp * self.value_noise(s * freq + 17.0 * o as f64, t * freq + 31.0 * o as f64);
            amp *= 0.5;
        }
        acc / NORM * 2.0
    }

    /// Intensity in [0, 1] at texture coordinates (s, t), for a pixel that covers `footprint`
    /// texels: components whose period is under 4 pixels fade out (gone under 2), the
    /// frequency clamping that keeps grazing and distant surfaces from aliasing.
    pub fn sample(&self, s: f64, t: f64, footprint: f64) -> f32 {
        if let Some(p) = &self.photo {
            return p.sample(s, t, footprint);
        }
        let n = self.fractal(s, t, footprint);
        let keep = band_limit(self.period, footprint);
        let pattern = match self.kind {
            Kind::Noise | Kind::Photo => n,
            Kind::Stripes => {
                let p = (s * self.angle.0 + t * self.angle.1) / self.period;
                0.35 * keep * (2.0 * std::f64::consts::PI * p).sin() + 0.6 * n
            }
            Kind::Checkers => {
                // tanh(4ab) has strong odd harmonics: band-limit by the third one.
                let keep = band_limit(self.period / 3.0, footprint);
                let (a, b) = ((std::f64::consts::PI * s / self.period).sin(), (std::f64::consts::PI * t / self.period).sin());
                0.4 * keep * (4.0 * a * b).tanh() + 0.6 * n
            }
            Kind::Blobs => {
                let mut v = 0.5 * n;
                let (sw, tw) = (s.rem_euclid(512.0), t.rem_euclid(512.0));
                for &(bx, by, r, a) in &self.blobs {
                    let dist2 = (sw - bx).powi(2) + (tw - by).powi(2);
                    // Most blobs are far: skip them without the division. The margin keeps the
                    // skip exact (a skipped blob has d² ≥ 4 however the quotient rounds).
                    if dist2 >= 4.000_000_001 * (r * r) {
                        continue;
                    }
                    let d2 = dist2 / (r * r);
                    // A smooth bump of compact support, (1 − d²/4r²)⁴ (no exp); a blob smaller than
                    // 2 pixels fades out.
                    if d2 < 4.0 {
                        let q = 1.0 - 0.25 * d2;
                        v += 0.5 * a * band_limit(2.0 * r, footprint) * (q * q) * (q * q);
                    }
                }
                v
            }
        };
        (self.mean + self.contrast * pattern).clamp(0.0, 1.0) as f32
    }
}
