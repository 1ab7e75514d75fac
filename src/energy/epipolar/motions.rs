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
use std::path::Path;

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

    /// The motions `epiflow segment` writes (or a caller's own masks and F's): a label image
    /// (8-bit grayscale, 255 = no motion) and a JSON `{"motions": [{"label": k, "F": [[…], […],
    /// […]]}, …]}`, each F in full-resolution pixels (x₂ᵀFx₁ = 0). Every label in the image
    /// must be a motion of the JSON, or 255.
    pub fn load(labels: &Path, json: &Path) -> Result<Motions> {
        let png = std::fs::read(labels).map_err(|e| Error::io(labels, e))?;
        let text = std::fs::read(json).map_err(|e| Error::io(json, e))?;
        Motions::decode(labels, &png, json, &text)
    }

    /// [`Motions::load`] of files already read: the label image's bytes and the JSON's (the paths
    /// only name them in the messages).
    pub fn decode(labels: &Path, png: &[u8], json: &Path, text: &[u8]) -> Result<Motions> {
        let (w, h, l) = crate::io::image::labels_from(labels, crate::io::image::decode_bytes(labels, png)?)?;
        let text = std::str::from_utf8(text).map_err(|_| Error::format(json, "not UTF-8 text"))?;
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| Error::format(json, format!("not valid JSON: {e}")))?;
        let list = v.get("motions").and_then(|m| m.as_array()).ok_or_else(|| Error::format(json, "no \"motions\" list"))?;
        let mut fs: Vec<Option<Matrix3<f64>>> = Vec::new();
        for m in list {
            let k = m.get("label").and_then(|k| k.as_u64()).filter(|&k| k < 255).ok_or_else(|| Error::format(json, "each motion needs a \"label\" from 0 to 254"))? as usize;
            let f = super::calib::matrix3(m.get("F").unwrap_or(&serde_json::Value::Null), "F").map_err(|e| Error::format(json, format!("motion {k}: {e}")))?;
            if !f.iter().all(|x| x.is_finite()) || f.norm() == 0.0 {
                return Err(Error::format(json, format!("motion {k}: the fundamental matrix is zero or not finite")));
            }
            if fs.len() <= k {
                fs.resize(k + 1, None);
            }
            if fs[k].replace(f / f.norm()).is_some() {
                return Err(Error::format(json, format!("motion {k} is given twice")));
            }
        }
        if fs.is_empty() {
            return Err(Error::format(json, "the \"motions\" list is empty"));
        }
        if let Some(k) = fs.iter().position(|f| f.is_none()) {
            return Err(Error::format(json, format!("motion {k} is missing (labels must be 0, 1, … without gaps)")));
        }
        if let Some(&bad) = l.iter().find(|&&x| x != 255 && x as usize >= fs.len()) {
            return Err(Error::format(labels, format!("label {bad} has no motion in {} ({} motions)", json.display(), fs.len())));
        }
        Motions::new(w, h, l, fs.into_iter().flatten().collect())
    }
}
