//! Epipolar energies (paper, Sec. 3): global geometric constraints on the correspondences
//! x_i ↦ x'_i = x_i + v_i that the flow defines.
//!
//! Every term works on h_i = vec(x'_i x_iᵀ) (paper Eq. 4) of Hartley-normalised points, weighted by
//! the non-occlusion and in-frame masks. The normalisation and the weights are fixed when a stage
//! starts (`restage`), so within a stage each term is a smooth function of the flow and its
//! gradient is exact:
//! - [`sampson::Sampson`]: robust Sampson distance to an F refitted from the flow (mode `f`),
//!   given (`gtf`), or each pixel's motion's ([`motions`], from a segmentation), Eq. 2;
//! - [`lowrank`]: nuclear norm of H (Eq. 6), smoothed;
//! - [`subspace`]: the union-of-subspaces loss (Eq. 10) in closed form over all pixels.

pub mod calib;
pub mod distance;
pub mod eight_point;
pub mod gram;
pub mod lowrank;
pub mod motions;
pub mod normalize;
pub mod rigidity;
pub mod sampson;
pub mod subspace;

use super::{Level, Term};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Which epipolar term.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum EpipolarMode {
    /// None.
    None,
    /// Sampson distance to F fitted to the current flow (robust 8-point), refitted every stage.
    F,
    /// The rectified F where the pair looks like a rectified stereo pair, else F where the scene
    /// looks rigid ([`rigidity`]); decided once per pair by the solver (the rectified test from a
    /// coarse level on, the rigidity test at the first level of at least `min_scale`); no term
    /// elsewhere (and wherever no solver decides).
    Auto,
    /// Sampson distance to a given F (from calibration), in full-resolution pixel coordinates.
    GtF(Matrix3<f64>),
    /// Nuclear norm of H.
    LowRank,
    /// Union of subspaces.
    Subspace,
    /// Each pixel's own motion's F, from [`EpipolarParams::motions`] (a segmentation's labels
    /// and F's); `backward` for the backward flow's term (set by [`EpipolarParams::reversed`]).
    Motions { backward: bool },
}

/// Settings of the epipolar term.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpipolarParams {
    /// The term.
    pub mode: EpipolarMode,
    /// Its weight μ₂.
    pub weight: f32,
    /// λ of the subspace loss (with M = HHᵀ/Σw, so λ means the same at every level).
    pub lambda: f64,
    /// Charbonnier ε (px) of the robust Sampson penalty.
    pub sampson_eps: f64,
    /// Cut-off (full-resolution px) beyond which the Sampson penalty's pull fades (log penalty,
    /// [`sampson::Sampson::with_cut`]); 0: the Charbonnier alone.
    #[serde(default)]
    pub sampson_cut: f64,
    /// The models estimated from the flow (`f`, `lowrank`, `subspace`) act only on levels of at
    /// least this fraction of full resolution: a coarse level's flow is too blurred to fit F
    /// to, and a wrong F there locks the finer levels onto it (KITTI 2012 000045: 0.81 px
    /// without the term, 1.28 with F on every level, 0.66 from level 0.3 on with the
    /// texture-weighted fit). A given F (`gtf`) acts everywhere.
    pub min_scale: f64,
    /// Mode `motions`: the labels and F's (full resolution, frame 1).
    #[serde(skip)]
    pub motions: Option<Arc<motions::Motions>>,
}

impl Default for EpipolarParams {
    fn default() -> Self {
        EpipolarParams { mode: EpipolarMode::None, weight: 0.0, lambda: 10.0, sampson_eps: 0.5, sampson_cut: 0.0, min_scale: 0.3, motions: None }
    }
}

/// First level (fraction of full resolution) of mode `auto`: its rigidity test, then F. The
/// verdict needs a flow near full resolution: at level 0.3, Middlebury's moving Dimetrodon and
/// RubberWhale looked as rigid as KITTI (README, "Epipolar terms").
pub const AUTO_MIN_SCALE: f64 = 0.7;

/// Cut-off (px) of mode `auto`'s Sampson penalty: a small moving object that the rigidity test
/// cannot see is let go rather than dragged onto the camera's epipolar lines (dynamic data_synth
/// scenes: 3.572 with the Charbonnier, 3.216 with the cut-off, 3.193 without F; README).
pub const AUTO_SAMPSON_CUT_PX: f64 = 0.25;

/// Cut-off (full-resolution px) of the Sampson penalty when mode `auto` has found a rectified
/// pair: wider than [`AUTO_SAMPSON_CUT_PX`], since the rectified model is not fitted to the flow's
/// errors, and a flow that leaves its lines by more than a pixel is more likely an error to pull
/// back than a moving object. KITTI 2015 stereo pair, the rectified F from level 0.05 on: cut-off
/// 0 (Charbonnier alone) 1.753, 1 px 1.744, 2 px 1.772, 4 px 1.755; 0.25 px (the F default)
/// 1.836. Venus 0.214–0.216 for all of them.
pub const AUTO_RECTIFIED_CUT_PX: f64 = 1.0;

impl EpipolarParams {
    /// Mode `auto` (the default): F at weight 0.1 from level [`AUTO_MIN_SCALE`] on where the scene
    /// looks rigid, with the cut-off penalty.
    pub fn auto() -> Self {
        EpipolarParams { mode: EpipolarMode::Auto, weight: 0.1, min_scale: AUTO_MIN_SCALE, sampson_cut: AUTO_SAMPSON_CUT_PX, ..Default::default() }
    }

    /// Mode `motions`: each pixel's motion's F at weight 0.1, with `auto`'s cut-off, from the
    /// segmentation of the solved flow (the solver solves as `auto` does, segments, and solves
    /// the finest levels again where it finds more than one motion).
    pub fn motions() -> Self {
        EpipolarParams { mode: EpipolarMode::Motions { backward: false }, weight: 0.1, sampson_cut: AUTO_SAMPSON_CUT_PX, ..Default::default() }
    }

    /// The same settings for the backward flow (frame 2 onto frame 1): a given F becomes Fᵀ,
    /// since x₂ᵀFx₁ = 0 is x₁ᵀFᵀx₂ = 0. The fitted and subspace terms fit their own model.
    pub fn reversed(&self) -> Self {
        let mode = match &self.mode {
            EpipolarMode::GtF(f) => EpipolarMode::GtF(f.transpose()),
            EpipolarMode::Motions { backward } => EpipolarMode::Motions { backward: !backward },
            m => *m,
        };
        EpipolarParams { mode, ..self.clone() }
    }
}

/// The term `p` asks for at `level`, or None.
pub fn term(p: &EpipolarParams, level: &Level) -> Option<Box<dyn Term>> {
    if p.weight <= 0.0 {
        return None;
    }
    // Given models (an F, or the motions) act on every level; estimated ones wait.
    let estimated = !matches!(p.mode, EpipolarMode::GtF(_) | EpipolarMode::Motions { .. });
    if estimated && level.scale < p.min_scale {
        return None;
    }
    match p.mode {
        EpipolarMode::None | EpipolarMode::Auto => None,
        EpipolarMode::F => Some(Box::new(sampson::Sampson::fitted(p.weight as f64, p.sampson_eps).with_cut(p.sampson_cut * level.scale))),
        EpipolarMode::GtF(f) => Some(Box::new(sampson::Sampson::given(p.weight as f64, p.sampson_eps, calib::to_level(&f, level.scale)).with_cut(p.sampson_cut * level.scale))),
        EpipolarMode::LowRank => Some(Box::new(lowrank::term(p.weight as f64))),
        EpipolarMode::Subspace => Some(Box::new(subspace::term(p.weight as f64, p.lambda))),
        EpipolarMode::Motions { backward } => {
            let m = p.motions.clone()?;
            Some(Box::new(sampson::Sampson::motions(p.weight as f64, p.sampson_eps, m, level.scale, backward).with_cut(p.sampson_cut * level.scale)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::check;
    use crate::flow::Flow;
    use data_synth::rng::Rng;

    /// The backward flow's constraint is x₁ᵀFᵀx₂ = 0: a given F is transposed, nothing else changes.
    #[test]
    fn reversed_transposes_a_given_f() {
        let f = nalgebra::Matrix3::new(0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9);
        let p = EpipolarParams { mode: EpipolarMode::GtF(f), weight: 0.1, ..Default::default() };
        assert_eq!(p.reversed().mode, EpipolarMode::GtF(f.transpose()));
        assert_eq!(p.reversed().reversed(), p);
        let fitted = EpipolarParams { mode: EpipolarMode::F, ..p.clone() };
        assert_eq!(fitted.reversed(), fitted);
    }

    fn modes() -> Vec<EpipolarMode> {
        vec![EpipolarMode::F, EpipolarMode::GtF(calib::rectified()), EpipolarMode::LowRank, EpipolarMode::Subspace]
    }

    /// Zero flow (H of rank 6), a pure rotation-like field, every pixel occluded, and fewer valid
    /// pixels than the 8-point algorithm needs: every term stays finite, value and gradient.
    #[test]
    fn degenerate_inputs_give_finite_values_and_gradients() {
        let mut rng = Rng::new(4);
        let (w, h) = (16, 12);
        let f1 = check::random_frame(&mut rng, w, h);
        let f2 = check::random_frame(&mut rng, w, h);
        let n = w * h;
        let mut rotation = Flow::zeros(w, h);
        for i in 0..n {
            let (x, y) = ((i % w) as f32 - 7.5, (i / w) as f32 - 5.5);
            rotation.data[i] = -0.05 * y;
            rotation.data[n + i] = 0.05 * x;
        }
        let cases: Vec<(&str, Flow, Vec<f32>)> = vec![
            ("zero flow", Flow::zeros(w, h), vec![1.0; n]),
            ("rotation", rotation.clone(), vec![1.0; n]),
            ("all occluded", rotation.clone(), vec![0.0; n]),
            ("5 valid pixels", rotation, (0..n).map(|i| if i < 5 { 1.0 } else { 0.0 }).collect()),
        ];
        for mode in modes() {
            for (name, flow, vis) in &cases {
                let mut level = Level::new(&f1, &f2);
                level.set_visible(vis.clone());
                let p = EpipolarParams { mode, weight: 1.0, ..Default::default() };
                let mut t = term(&p, &level).expect("a term");
                t.restage(&level, flow);
                let mut g = Flow::zeros(w, h);
                let v = t.eval(&level, flow, &mut g);
                assert!(v.is_finite() && g.is_finite(), "{mode:?} on {name}: value {v}");
            }
        }
    }

    #[test]
    fn weight_zero_or_mode_none_gives_no_term() {
        let mut rng = Rng::new(5);
        let f = check::random_frame(&mut rng, 8, 8);
        let level = Level::new(&f, &f);
        assert!(term(&EpipolarParams { mode: EpipolarMode::Subspace, weight: 0.0, ..Default::default() }, &level).is_none());
        assert!(term(&EpipolarParams { mode: EpipolarMode::None, weight: 1.0, ..Default::default() }, &level).is_none());
    }

    /// Below `min_scale` only a given F acts; at or above it every mode does.
    #[test]
    fn estimated_models_wait_for_fine_levels() {
        let mut rng = Rng::new(6);
        let f = check::random_frame(&mut rng, 8, 8);
        let mut level = Level::new(&f, &f);
        for (scale, active) in [(0.2, false), (0.3, true), (1.0, true)] {
            level.scale = scale;
            for mode in modes() {
                let p = EpipolarParams { mode, weight: 1.0, ..Default::default() };
                let expect = active || matches!(mode, EpipolarMode::GtF(_));
                assert_eq!(term(&p, &level).is_some(), expect, "{mode:?} at scale {scale}");
            }
        }
    }
}
