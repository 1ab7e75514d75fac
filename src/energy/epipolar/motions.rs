//! Several rigid motions at once (the hard counterpart of the union of subspaces): each pixel
//! of the first frame carries the label of its motion and each motion its F, as
//! `epiflow segment` finds them, so that the Sampson term can hold every pixel to its own
//! motion's epipolar lines, x'ᵀF_{l(x)}x = 0, where a single F (mode `f`) would drag the moving
//! objects onto the camera's lines.
//!
//! The labels and the F's are at full resolution; a level looks them up at
//! p_full = (p + ½)/scale − ½ (nearest pixel) and maps each F with [`super::calib::to_level`].

use crate::error::{Error, Result};
use nalgebra::Matrix3;

/// Motion labels of frame 1 and one F per motion (full-resolution px, x₂ᵀFx₁ = 0).
#[derive(Clone, Debug, PartialEq)]
pub struct Motions {
    pub width: usize,
    pub height: usize,
    /// Motion of every pixel of frame 1; a label with no F (e.g. 255) puts its pixel under no
    /// epipolar constraint.
    pub labels: Vec<u8>,
    pub fundamentals: Vec<Matrix3<f64>>,
}

impl Motions {
    pub fn new(width: usize, height: usize, labels: Vec<u8>, fundamentals: Vec<Matrix3<f64>>) -> Result<Motions> {
        if labels.len() != width * height || width == 0 || height == 0 {
            return Err(Error::Invalid(format!("motions: {} labels for a {width}×{height} frame", labels.len())));
        }
        if fundamentals.iter().any(|f| f.iter().any(|x| !x.is_finite())) {
            return Err(Error::Invalid("motions: a fundamental matrix is not finite".into()));
        }
        Ok(Motions { width, height, labels, fundamentals })
    }

    /// The label at the full-resolution point (x, y), nearest pixel, clamped to the frame.
    #[inline]
    pub fn label_at(&self, x: f64, y: f64) -> u8 {
        let xi = (x.round().max(0.0) as usize).min(self.width - 1);
        let yi = (y.round().max(0.0) as usize).min(self.height - 1);
        self.labels[yi * self.width + xi]
    }
}
