//! Gradient constancy: E_∇ = w/|Ω_v| Σ_x o(x) [ρ(∂ₓI₂(x+V) − ∂ₓI₁(x)) + ρ(∂ᵧI₂(x+V) − ∂ᵧI₁(x))],
//! robust to additive illumination changes (Brox et al. 2004; paper weight 1).

use super::penalty::Charbonnier;
use super::{photometric, Curvature, Level, Term};
use crate::flow::Flow;
use crate::warp::Kernel;

/// The gradient-constancy term.
pub struct GradientConstancy {
    data: photometric::Data,
}

impl GradientConstancy {
    /// A term with the given weight and penalty, without data normalisation.
    pub fn new(weight: f32, penalty: Charbonnier) -> Self {
        Self::normalised(weight, penalty, 0.0, Kernel::Bilinear)
    }

    /// A term whose residuals are scaled by n(x) = ζ/√(|∇I₁|² + ζ²) (see `photometric`).
    pub fn normalised(weight: f32, penalty: Charbonnier, zeta: f32, kernel: Kernel) -> Self {
        GradientConstancy { data: photometric::Data { penalty, weight, zeta, kernel } }
    }
}

impl Term for GradientConstancy {
    fn name(&self) -> &'static str {
        "gradient"
    }

    fn eval(&self, level: &Level, flow: &Flow, grad: &mut Flow) -> f64 {
        photometric::eval(level, &photometric::Channels::gradients(level, self.data.kernel), self.data, flow, grad)
    }

    fn curvature(&self, level: &Level, flow: &Flow, c: &mut Curvature) {
        photometric::curvature(level, &photometric::Channels::gradients(level, self.data.kernel), self.data, flow, c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::check;

    #[test]
    fn gradient_matches_finite_differences() {
        for kernel in [Kernel::Bilinear, Kernel::Bicubic] {
            for zeta in [0.0, 0.05] {
                let err = check::term_gradient_error(&|_| Box::new(GradientConstancy::normalised(1.0, Charbonnier::new(0.01, 0.45), zeta, kernel)), 12);
                println!("gradient constancy ({kernel:?}, ζ = {zeta}): relative gradient error {err:.2e}");
                assert!(err < 1e-3, "{kernel:?}, ζ = {zeta}: relative error {err}");
            }
        }
    }
}
