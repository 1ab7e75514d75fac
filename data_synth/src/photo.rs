//! Photographs as textures (`epiflow synth --textures DIR`): a mip pyramid of box-filtered
//! halvings, sampled bilinearly with wrap-around and trilinearly across levels by the pixel's
//! footprint, so a photo on a distant or grazing surface does not alias.

/// A gray photograph in [0, 1] and its mip levels.
#[derive(Clone, Debug)]
pub struct Photo {
    levels: Vec<(usize, usize, Vec<f32>)>,
    /// Photo pixels per texture texel (1 for a photograph; a procedural tile rendered finer
    /// than the scene's texel grid keeps its edges sharp where a texel spans several pixels).
    scale: f64,
}

impl Photo {
    /// Builds the pyramid of a `width × height` image (at least 2×2).
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Option<Self> {
        if width < 2 || height < 2 || data.len() != width * height || data.iter().any(|x| !x.is_finite()) {
            return None;
        }
        let mut levels = vec![(width, height, data)];
        while let Some((w, h, d)) = levels.last().filter(|(w, h, _)| *w >= 4 && *h >= 4) {
            let (w, h) = (*w, *h);
            let (nw, nh) = (w / 2, h / 2);
            let mut next = vec![0.0f32; nw * nh];
            for y in 0..nh {
                for x in 0..nw {
                    let at = |xx: usize, yy: usize| d[yy * w + xx];
                    next[y * nw + x] = 0.25 * (at(2 * x, 2 * y) + at(2 * x + 1, 2 * y) + at(2 * x, 2 * y + 1) + at(2 * x + 1, 2 * y + 1));
                }
            }
            levels.push((nw, nh, next));
        }
        Some(Photo { levels, scale: 1.0 })
    }

    /// The same photo with `scale` photo pixels per texture texel (positive and finite).
    pub fn scaled(mut self, scale: f64) -> Self {
        assert!(scale.is_finite() && scale > 0.0, "photo scale must be positive");
        self.scale = scale;
        self
    }

    fn bilinear(&self, level: usize, s: f64, t: f64) -> f64 {
        let (w, h, d) = &self.levels[level];
        let scale = (1u64 << level) as f64;
        let (x, y) = (s / scale, t / scale);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let wrap = |v: f64, n: usize| (v as i64).rem_euclid(n as i64) as usize;
        let (xa, xb, ya, yb) = (wrap(x0, *w), wrap(x0 + 1.0, *w), wrap(y0, *h), wrap(y0 + 1.0, *h));
        let at = |xx: usize, yy: usize| d[yy * w + xx] as f64;
        let top = at(xa, ya) + fx * (at(xb, ya) - at(xa, ya));
        let bot = at(xa, yb) + fx * (at(xb, yb) - at(xa, yb));
        top + fy * (bot - top)
    }

    /// Intensity at texture coordinates (s, t) in texture texels (× `scale` photo pixels), for a
    /// pixel covering `footprint` texels.
    pub fn sample(&self, s: f64, t: f64, footprint: f64) -> f32 {
        let (s, t, footprint) = (s * self.scale, t * self.scale, footprint * self.scale);
        let lod = footprint.max(1.0).log2().min((self.levels.len() - 1) as f64);
        let l0 = lod.floor() as usize;
        let f = lod - l0 as f64;
        let v0 = self.bilinear(l0, s, t);
        let v = if f > 0.0 && l0 + 1 < self.levels.len() { v0 + f * (self.bilinear(l0 + 1, s, t) - v0) } else { v0 };
        v.clamp(0.0, 1.0) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pyramid_and_sampling() {
        let (w, h) = (8, 4);
        let data: Vec<f32> = (0..w * h).map(|i| (i % w) as f32 / 8.0).collect();
        let p = Photo::new(w, h, data).unwrap();
        assert_eq!(p.levels.len(), 2);
        assert!((p.sample(3.0, 1.0, 1.0) - 3.0 / 8.0).abs() < 1e-6);
        assert!((p.sample(3.5, 1.0, 1.0) - 3.5 / 8.0).abs() < 1e-6);
        // Wraps around.
        assert!((p.sample(11.0, 5.0, 1.0) - 3.0 / 8.0).abs() < 1e-6);
        assert!(Photo::new(1, 1, vec![0.5]).is_none());
        assert!(Photo::new(2, 2, vec![0.5, f32::NAN, 0.0, 0.0]).is_none());
    }
}
