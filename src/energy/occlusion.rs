//! Occlusion by forward-backward consistency (paper, Sec. 4; Meister et al. 2018). With
//! δ(x) = V_f(x) + V_b(x + V_f(x)) (V_b sampled bilinearly), a pixel is occluded where
//!   absolute:  |δ|  > τ                                   (τ = 3 px at full resolution, the paper's)
//!   relative:  |δ|² > α₁(|V_f|² + |V_b(x+V_f)|²) + α₂      (α₁ = 0.01, α₂ = 0.5 px², UnFlow's)
//! The mask is held fixed within one warping stage, which keeps the energy smooth in V.

use crate::flow::Flow;
use crate::warp::Stencil;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Which forward-backward test marks a pixel occluded.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum OcclusionCheck {
    /// Never occluded.
    None,
    /// |δ| > τ (in full-resolution pixels).
    Absolute {
        /// τ in pixels.
        tau: f32,
    },
    /// |δ|² > α₁(|V_f|² + |V_b|²) + α₂.
    Relative {
        /// α₁, dimensionless.
        alpha1: f32,
        /// α₂ in full-resolution px².
        alpha2: f32,
    },
}

impl OcclusionCheck {
    /// The paper's absolute test, τ = 3 px.
    pub const PAPER: OcclusionCheck = OcclusionCheck::Absolute { tau: 3.0 };
    /// UnFlow's relative test.
    pub const RELATIVE: OcclusionCheck = OcclusionCheck::Relative { alpha1: 0.01, alpha2: 0.5 };
}

/// Per pixel of `fwd`'s first frame: (|δ|², |V_f|² + |V_b(x+V_f)|²), the two quantities every
/// forward-backward test compares.
pub fn consistency(fwd: &Flow, bwd: &Flow) -> Vec<(f32, f32)> {
    let (w, h) = (fwd.width, fwd.height);
    let (bu, bv) = (bwd.u(), bwd.v());
    let (fu, fv) = (fwd.u(), fwd.v());
    let mut out = vec![(0.0f32, 0.0f32); w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let i = y * w + x;
            // One clamped stencil for both channels: the values of `warp::sample` at the point.
            let (_, st) = Stencil::locate_clamped(w, h, x as f32 + fu[i], y as f32 + fv[i]);
            let (ub, vb) = (st.sample(bu).0, st.sample(bv).0);
            let (du, dv) = (fu[i] + ub, fv[i] + vb);
            *o = (du * du + dv * dv, fu[i] * fu[i] + fv[i] * fv[i] + ub * ub + vb * vb);
        }
    });
    out
}

/// Visibility of each pixel of `fwd`'s first frame (1 visible, 0 occluded). `scale` is the
/// level's size relative to full resolution (0.5 one level up), so that τ and α₂ keep their
/// full-resolution meaning at every level.
pub fn visibility(fwd: &Flow, bwd: &Flow, check: OcclusionCheck, scale: f32) -> Vec<f32> {
    if check == OcclusionCheck::None {
        return vec![1.0; fwd.pixels()];
    }
    consistency(fwd, bwd)
        .into_par_iter()
        .map(|(d2, m2)| {
            let occluded = match check {
                OcclusionCheck::None => false,
                OcclusionCheck::Absolute { tau } => d2 > (tau * scale) * (tau * scale),
                OcclusionCheck::Relative { alpha1, alpha2 } => d2 > alpha1 * m2 + alpha2 * scale * scale,
            };
            if occluded {
                0.0
            } else {
                1.0
            }
        })
        .collect()
}

/// Fraction of the pixels that a `visibility` mask marks occluded.
pub fn occluded_fraction(visible: &[f32]) -> f64 {
    visible.iter().filter(|&&v| v == 0.0).count() as f64 / visible.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The backward flow at x + V_f(x) is `warp::sample`'s bilinear value, bit for bit, inside the
    /// frame, beyond its borders (clamped) and at non-finite targets.
    #[test]
    fn consistency_samples_the_backward_flow_as_warp_does() {
        let (w, h) = (9, 7);
        let mut rng = data_synth::rng::Rng::new(4);
        let mut field = |scale: f64| Flow::from_vec(w, h, (0..2 * w * h).map(|_| ((rng.uniform() - 0.5) * scale) as f32).collect());
        let mut fwd = field(12.0);
        let bwd = field(3.0);
        fwd.data[3] = f32::NAN;
        fwd.data[w * h + 5] = f32::INFINITY;
        let planes = [crate::plane::Plane::from_vec(w, h, bwd.u().to_vec()), crate::plane::Plane::from_vec(w, h, bwd.v().to_vec())];
        for (i, &(d2, m2)) in consistency(&fwd, &bwd).iter().enumerate() {
            let (fu, fv) = (fwd.u()[i], fwd.v()[i]);
            let (px, py) = ((i % w) as f32 + fu, (i / w) as f32 + fv);
            let [ub, vb] = [0, 1].map(|c| crate::warp::sample(&planes[c], px, py).value);
            let (du, dv) = (fu + ub, fv + vb);
            assert_eq!(d2.to_bits(), (du * du + dv * dv).to_bits(), "pixel {i}");
            assert_eq!(m2.to_bits(), (fu * fu + fv * fv + ub * ub + vb * vb).to_bits(), "pixel {i}");
        }
    }

    #[test]
    fn consistent_translation_is_visible_and_inconsistent_is_not() {
        let f = Flow::constant(10, 8, 2.0, 1.0);
        let b = Flow::constant(10, 8, -2.0, -1.0);
        assert!(visibility(&f, &b, OcclusionCheck::PAPER, 1.0).iter().all(|&m| m == 1.0));
        let wrong = Flow::constant(10, 8, 2.0, 3.0);
        assert!(visibility(&f, &wrong, OcclusionCheck::PAPER, 1.0).iter().all(|&m| m == 0.0));
        // Relative test: |δ| = 4 > sqrt(0.01·(5 + 13) + 0.5).
        assert!(visibility(&f, &wrong, OcclusionCheck::RELATIVE, 1.0).iter().all(|&m| m == 0.0));
        assert!(visibility(&f, &wrong, OcclusionCheck::None, 1.0).iter().all(|&m| m == 1.0));
    }
}
