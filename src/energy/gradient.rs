//! Gradient constancy: E_∇ = w/|Ω_v| Σ_x o(x) [ρ(∂ₓI₂(x+V) − ∂ₓI₁(x)) + ρ(∂ᵧI₂(x+V) − ∂ᵧI₁(x))],
//! robust to additive illumination changes (Brox et al. 2004; paper weight 1).

use super::penalty::Charbonnier;
use super::{photometric, Curvature, Level, Term};
use crate::flow::Flow;
use crate::warp::Kernel;

/// The gradient-constancy term.
pub struct GradientConstancy(photometric::Constancy);

impl GradientConstancy {
    /// A term with the given weight and penalty, without data normalisation.
    pub fn new(weight: f32, penalty: Charbonnier) -> Self {
        Self::normalised(weight, penalty, 0.0, Kernel::Bilinear)
    }

    /// The same term, linearised at each warping stage's flow (see `photometric::Linear`).
    pub fn linearised(mut self, linear: bool) -> Self {
        self.0.linearise = linear;
        self
    }

    /// A term whose residuals are scaled by n(x) = ζ/√(|∇I₁|² + ζ²) (see `photometric`).
    pub fn normalised(weight: f32, penalty: Charbonnier, zeta: f32, kernel: Kernel) -> Self {
        GradientConstancy(photometric::Constancy::new(photometric::Data { penalty, weight, zeta, kernel }))
    }

    /// The channels this term compares.
    fn channels<'a>(&self, level: &Level<'a>) -> photometric::Channels<'a, 2> {
        photometric::Channels::gradients(level, self.0.data.kernel)
    }
}

impl Term for GradientConstancy {
    fn name(&self) -> &'static str {
        "gradient"
    }

    fn eval(&self, level: &Level, flow: &Flow, grad: &mut Flow) -> f64 {
        self.0.eval(level, &self.channels(level), flow, grad)
    }

    fn restage(&mut self, level: &Level, flow: &Flow) {
        let channels = self.channels(level);
        self.0.restage(level, &channels, flow);
    }

    fn relinearize(&mut self, level: &Level, flow: &Flow) {
        let channels = self.channels(level);
        self.0.relinearize(level, &channels, flow);
    }

    fn curvature(&self, level: &Level, flow: &Flow, c: &mut Curvature) {
        self.0.curvature(level, &self.channels(level), flow, c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::check;

    /// Linearised (`linearised(true)`): at the flow it was linearised at, the exact term's value
    /// and gradient; away from it, a gradient that matches finite differences of its own value.
    #[test]
    fn linearised_term_agrees_at_its_flow_and_has_its_own_gradient() {
        for kernel in [Kernel::Bilinear, Kernel::Bicubic] {
            for zeta in [0.0, 0.05] {
                let (value, grad, fd) = check::linearised_errors(&|linear| Box::new(GradientConstancy::normalised(1.0, Charbonnier::new(0.01, 0.45), zeta, kernel).linearised(linear)), 13);
                println!("gradientconstancy linearised ({kernel:?}, ζ = {zeta}): at V₀ value {value:.1e}, gradient {grad:.1e} from the exact term's; gradient at V₀ + δ {fd:.2e} from finite differences");
                assert!(value < 1e-5 && grad < 1e-5, "{kernel:?}, ζ = {zeta}: {value}, {grad}");
                assert!(fd < 1e-3, "{kernel:?}, ζ = {zeta}: relative error {fd}");
            }
        }
    }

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
