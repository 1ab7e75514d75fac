//! A single-channel f32 image plane, row-major, the type every image-side computation works on.

use rayon::prelude::*;

/// A `width × height` single-channel f32 image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Plane {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `width * height` samples, row-major.
    pub data: Vec<f32>,
}

impl Plane {
    /// A plane of zeros.
    pub fn zeros(width: usize, height: usize) -> Self {
        Plane { width, height, data: vec![0.0; width * height] }
    }

    /// Wraps `data`, `width * height` samples row by row; a buffer of another length is an
    /// error.
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> crate::error::Result<Self> {
        if data.len() != width.saturating_mul(height) {
            return Err(crate::error::Error::Invalid(format!("a {width}x{height} plane needs {} samples, got {}", width.saturating_mul(height), data.len())));
        }
        Ok(Plane { width, height, data })
    }

    /// [`Plane::new`] where the length is right by construction.
    pub(crate) fn from_vec(width: usize, height: usize, data: Vec<f32>) -> Self {
        assert_eq!(data.len(), width * height, "plane data length");
        Plane { width, height, data }
    }

    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True for a plane without pixels.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The sample at (x, y), clamped to the border (replicate padding).
    #[inline]
    pub fn at_clamped(&self, x: isize, y: isize) -> f32 {
        let xc = x.clamp(0, self.width as isize - 1) as usize;
        let yc = y.clamp(0, self.height as isize - 1) as usize;
        self.data[yc * self.width + xc]
    }
}

/// Sums of `v` over (2r+1)² windows clipped to the image (summed-area table).
pub fn box_sum(v: &[f64], w: usize, h: usize, r: usize) -> Vec<f64> {
    let mut sat = vec![0.0f64; (w + 1) * (h + 1)];
    for y in 0..h {
        let mut row = 0.0;
        for x in 0..w {
            row += v[y * w + x];
            sat[(y + 1) * (w + 1) + x + 1] = sat[y * (w + 1) + x + 1] + row;
        }
    }
    let mut out = vec![0.0; w * h];
    out.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, row)| {
        let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
        for (x, o) in row.iter_mut().enumerate() {
            let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
            *o = sat[y1 * (w + 1) + x1] - sat[y0 * (w + 1) + x1] - sat[y1 * (w + 1) + x0] + sat[y0 * (w + 1) + x0];
        }
    });
    out
}
