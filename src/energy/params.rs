//! Weights and constants of the standard energy, with defaults in one place.

use super::epipolar::EpipolarParams;
use super::penalty::Charbonnier;
use crate::warp::Kernel;
use serde::{Deserialize, Serialize};

/// Weights and constants of the photometric and smoothness terms.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnergyParams {
    /// Weight of brightness constancy (paper: 0.5).
    pub intensity: f32,
    /// Weight of gradient constancy (paper: 1).
    pub gradient: f32,
    /// Weight of the soft census term (paper: 1).
    pub census: f32,
    /// Census window radius (3 → 7×7).
    pub census_radius: usize,
    /// Penalty on intensity and gradient residuals (intensities in [0, 1]).
    pub data_penalty: Charbonnier,
    /// ζ of the data normalisation ζ/√(|∇I₁|² + ζ²) of the intensity and gradient residuals
    /// (0 = off).
    pub zeta: f32,
    /// Interpolation of the second frame in brightness constancy.
    #[serde(default = "bilinear")]
    pub intensity_kernel: Kernel,
    /// Interpolation of the second frame's gradient channels in gradient constancy. Bicubic by
    /// measurement (README, "Interpolation"): Middlebury 0.268 → 0.255, Sintel clean 5.873 →
    /// 5.291; bicubic brightness constancy as well gave 0.257 and 5.738.
    #[serde(default = "bilinear")]
    pub gradient_kernel: Kernel,
    /// Penalty on the soft Hamming distance of the census term.
    pub census_penalty: Charbonnier,
    /// Weight of first-order smoothness.
    pub smooth1: f32,
    /// Weight of second-order smoothness.
    pub smooth2: f32,
    /// Edge sensitivity α₁ of the first-order weight exp(−α₁|∇I|) (I in [0, 1]).
    pub alpha1: f32,
    /// Edge sensitivity α₂ of the second-order weight exp(−α₂|∇²I|).
    pub alpha2: f32,
    /// Penalty on flow differences (pixels).
    pub smooth_penalty: Charbonnier,
    /// The epipolar term, if any.
    pub epipolar: EpipolarParams,
    /// Linearise the intensity and gradient terms at each warping stage's flow (see
    /// `photometric::Linear`) instead of interpolating the second frame at every evaluation.
    #[serde(default)]
    pub linearize: bool,
}

/// The kernel of a serialised configuration without the field: one written before 553417f
/// (a `--report`'s `config`), when every data term sampled bilinearly.
fn bilinear() -> Kernel {
    Kernel::Bilinear
}

impl Default for EnergyParams {
    fn default() -> Self {
        EnergyParams {
            intensity: 0.5,
            gradient: 1.0,
            census: 0.0,
            census_radius: 3,
            data_penalty: Charbonnier::new(0.001, 0.5),
            zeta: 0.01,
            intensity_kernel: Kernel::Bilinear,
            gradient_kernel: Kernel::Bicubic,
            census_penalty: Charbonnier::new(0.01, 0.45),
            smooth1: 0.01,
            smooth2: 0.0,
            alpha1: 10.0,
            alpha2: 10.0,
            smooth_penalty: Charbonnier::new(0.01, 0.5),
            epipolar: EpipolarParams::auto(),
            linearize: false,
        }
    }
}
