//! Gradient constancy: E_∇ = w/|Ω_v| Σ_x o(x) [ρ(∂ₓI₂(x+V) − ∂ₓI₁(x)) + ρ(∂ᵧI₂(x+V) − ∂ᵧI₁(x))],
//! robust to additive illumination changes (Brox et al. 2004; paper weight 1).

use super::photometric;

/// The gradient-constancy term: the constancy term over the two derivative channels.
pub type GradientConstancy = photometric::ConstancyTerm<2>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::check;
    use crate::energy::penalty::Charbonnier;
    use crate::warp::Kernel;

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
