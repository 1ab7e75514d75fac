//! Procedural textures, band-limited so that point sampling does not alias: value noise summed
//! over octaves with amplitude ∝ 1/frequency (a natural 1/f spectrum), stripes, checkers and
//! blobs (all smoothed at the edges), evaluated at texture coordinates in texels; or a
//! photograph ([`crate::photo`]).

use crate::photo::Photo;
use crate::rng::Rng;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use wide::f64x4;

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
    /// A fixed-size lattice: the noise's masked indices are then within it by type.
    lattice: Box<[f32; LATTICE * LATTICE]>,
    /// Per octave o, its frequency 2^o / base period and its offsets, as vector lanes.
    octaves: OctaveLanes,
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
#[cfg(not(target_feature = "sse4.1"))]
#[inline]
fn fast_floor(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x { t - 1 } else { t }
}

/// Lanes of the octave vectors: [`OCTAVES`] rounded up to whole `f64x4`s.
const LANES: usize = OCTAVES.div_ceil(4) * 4;

/// The octaves' frequencies and lattice offsets, a lane an octave; the lanes past the last
/// octave repeat it, read no lattice and are not added.
#[derive(Clone, Debug)]
struct OctaveLanes {
    /// The period of octave 0, 1 / its frequency.
    period0: f64,
    /// 2^{−o}: an octave's pixels per period over octave 0's (exact products).
    halving: [f64x4; LANES / 4],
    freq: [f64x4; LANES / 4],
    /// Per octave o, the offsets (17 o, 31 o) that decorrelate the octaves.
    offset: [(f64x4, f64x4); LANES / 4],
}

impl OctaveLanes {
    fn new(freq: &[f64; OCTAVES]) -> Self {
        let lane = |i: usize| i.min(OCTAVES - 1);
        OctaveLanes {
            period0: 1.0 / freq[0],
            halving: std::array::from_fn(|v| f64x4::new(std::array::from_fn(|l| 0.5f64.powi(lane(4 * v + l) as i32)))),
            freq: std::array::from_fn(|v| f64x4::new(std::array::from_fn(|l| freq[lane(4 * v + l)]))),
            offset: std::array::from_fn(|v| {
                let o = |l: usize| lane(4 * v + l) as f64;
                (f64x4::new(std::array::from_fn(|l| 17.0 * o(l))), f64x4::new(std::array::from_fn(|l| 31.0 * o(l))))
            }),
        }
    }

    /// Each octave's [`fade`] weight, octave 0 at `px` pixels per period.
    #[inline]
    fn keep(&self, px: f64) -> [f64; LANES] {
        let mut out = [0.0f64; LANES];
        let (two, three) = (f64x4::splat(2.0), f64x4::splat(3.0));
        for (h, chunk) in self.halving.iter().zip(out.chunks_exact_mut(4)) {
            let t = ((f64x4::splat(px) * *h - two) / two).max(f64x4::ZERO).min(f64x4::ONE);
            chunk.copy_from_slice(&(t * t * (three - two * t)).to_array());
        }
        out
    }

    /// Each octave's value noise at (s, t) (minus ½), in octave order.
    #[inline]
    fn noise(&self, lattice: &[f32; LATTICE * LATTICE], s: f64, t: f64) -> [f64; LANES] {
        let mut out = [0.0f64; LANES];
        let (s, t) = (f64x4::splat(s), f64x4::splat(t));
        for (v, chunk) in out.chunks_exact_mut(4).enumerate() {
            let (ss, ts) = (s * self.freq[v] + self.offset[v].0, t * self.freq[v] + self.offset[v].1);
            let (fs, ft) = (floor(ss), floor(ts));
            let (xs, xt) = (ss - fs, ts - ft);
            let three = f64x4::splat(3.0);
            let two = f64x4::splat(2.0);
            let (ws, wt) = (xs * xs * (three - two * xs), xt * xt * (three - two * xt));
            // LATTICE is a power of two: wrapping is a mask (two's complement keeps negatives
            // periodic).
            let mask = LATTICE as i64 - 1;
            let (fs, ft) = (fs.to_array(), ft.to_array());
            let mut corner = [[0.0f64; 4]; 4];
            // The spare lanes past the last octave read nothing (their corners stay 0).
            for l in 0..4.min(OCTAVES - 4 * v) {
                let (i, j) = (fs[l] as i64 & mask, ft[l] as i64 & mask);
                let (i1, j1) = ((i + 1) & mask, (j + 1) & mask);
                let at = |a: i64, b: i64| lattice[b as usize * LATTICE + a as usize] as f64;
                corner[0][l] = at(i, j);
                corner[1][l] = at(i1, j);
                corner[2][l] = at(i, j1);
                corner[3][l] = at(i1, j1);
            }
            let [l00, l10, l01, l11] = corner.map(f64x4::new);
            let top = l00 + ws * (l10 - l00);
            let bot = l01 + ws * (l11 - l01);
            chunk.copy_from_slice(&(top + wt * (bot - top) - f64x4::splat(0.5)).to_array());
        }
        out
    }
}

/// ⌊x⌋ in each lane (|x| < 2⁶³): one instruction where the CPU rounds vectors (SSE4.1), else
/// lane by lane through an integer, without a libm call.
#[inline]
fn floor(x: f64x4) -> f64x4 {
    #[cfg(target_feature = "sse4.1")]
    {
        x.floor()
    }
    #[cfg(not(target_feature = "sse4.1"))]
    {
        f64x4::new(x.to_array().map(|v| fast_floor(v) as f64))
    }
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
        let base_period = rng.uniform_in(24.0, 64.0);
        let freq = std::array::from_fn(|o| (1.0 / base_period) * (1u32 << o) as f64);
        Texture {
            kind,
            lattice,
            octaves: OctaveLanes::new(&freq),
            angle: (a.cos(), a.sin()),
            period: rng.uniform_in(8.0, 24.0),
            blobs,
            contrast: rng.uniform_in(0.5, 0.9),
            mean: rng.uniform_in(0.35, 0.65),
            photo: None,
        }
    }

    /// 1/f noise: Σ_o 2^{−o} n(2^o s / P), normalised to about [−0.5, 0.5], where n is smooth
    /// (cubic-Hermite) value noise of period 1 lattice cell.
    ///
    /// The octaves are independent until their sum, so the noise goes across them as vectors,
    /// a lane an octave ([`OctaveLanes`]); the sum is then taken octave by octave in order, with
    /// the same operations as one octave at a time, so the value is the same to the bit. An
    /// octave that the footprint cuts is computed and not added.
    fn fractal(&self, s: f64, t: f64, footprint: f64) -> f64 {
        // Pixels per period of octave 0, halved for each next one: the periods halve exactly,
        // and so does their quotient by the footprint (one division instead of one an octave).
        let px = self.octaves.period0 / footprint.max(1e-9);
        let keep = self.octaves.keep(px);
        // The periods halve, so the weights fall: the first cut octave cuts every finer one.
        let kept = keep[..OCTAVES].iter().take_while(|&&k| k != 0.0).count();
        if kept == 0 {
            return 0.0;
        }
        let noise = self.octaves.noise(&self.lattice, s, t);
        let (mut acc, mut amp) = (0.0, 1.0);
        for o in 0..kept {
            acc += keep[o] * amp * noise[o];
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The 1/f noise one octave at a time, as the definition reads.
    fn fractal_by_octave(tex: &Texture, s: f64, t: f64, footprint: f64) -> f64 {
        let floor = |x: f64| x.floor();
        let noise = |s: f64, t: f64| {
            let (fs, ft) = (floor(s), floor(t));
            let (xs, xt) = (s - fs, t - ft);
            let (ws, wt) = (xs * xs * (3.0 - 2.0 * xs), xt * xt * (3.0 - 2.0 * xt));
            let m = LATTICE as i64;
            let l = |a: i64, b: i64| tex.lattice[b.rem_euclid(m) as usize * LATTICE + a.rem_euclid(m) as usize] as f64;
            let (i, j) = (fs as i64, ft as i64);
            let top = l(i, j) + ws * (l(i + 1, j) - l(i, j));
            let bot = l(i, j + 1) + ws * (l(i + 1, j + 1) - l(i, j + 1));
            top + wt * (bot - top) - 0.5
        };
        let (mut acc, mut amp) = (0.0, 1.0);
        let mut px = tex.octaves.period0 / footprint.max(1e-9);
        for o in 0..OCTAVES {
            let keep = fade(px);
            px *= 0.5;
            if keep == 0.0 {
                break;
            }
            let freq = tex.octaves.freq[o / 4].to_array()[o % 4];
            acc += keep * amp * noise(s * freq + 17.0 * o as f64, t * freq + 31.0 * o as f64);
            amp *= 0.5;
        }
        acc / NORM * 2.0
    }

    #[test]
    fn octaves_in_lanes_are_the_octave_by_octave_noise_to_the_bit() {
        let mut rng = Rng::new(3);
        for kind in [Kind::Noise, Kind::Stripes, Kind::Checkers, Kind::Blobs] {
            let tex = Texture::new(kind, &mut rng);
            let mut cut = [0usize; OCTAVES + 1];
            for _ in 0..20_000 {
                // Texture coordinates on both sides of 0 (the lattice wraps negatives), and
                // footprints from a fraction of a texel to beyond the coarsest octave's period.
                let (s, t) = (rng.uniform_in(-3000.0, 3000.0), rng.uniform_in(-3000.0, 3000.0));
                let footprint = 10f64.powf(rng.uniform_in(-1.0, 2.0));
                let (lanes, reference) = (tex.fractal(s, t, footprint), fractal_by_octave(&tex, s, t, footprint));
                assert_eq!(lanes.to_bits(), reference.to_bits(), "({s}, {t}) footprint {footprint}: {lanes} against {reference}");
                let kept = tex.octaves.keep(tex.octaves.period0 / footprint)[..OCTAVES].iter().take_while(|&&k| k != 0.0).count();
                cut[kept] += 1;
            }
            // Every count of kept octaves, none to all, was exercised.
            assert!(cut.iter().all(|&c| c > 0), "{cut:?}");
        }
    }
}
