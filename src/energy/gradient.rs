//! Gradient constancy: E_∇ = w/|Ω_v| Σ_x o(x) [ρ(∂ₓI₂(x+V) − ∂ₓI₁(x)) + ρ(∂ᵧI₂(x+V) − ∂ᵧI₁(x))],
//! robust to additive illumination changes (Brox et al. 2004; paper weight 1).

use super::penalty::Charbonnier;
use super::{photometric, Level, Term};
use crate::flow::Flow;

/// The gradient-constancy term.
pub struct GradientConstancy {
    weight: f32,
    penalty: Charbonnier,
}

impl GradientConstancy {
    /// A term with the given weight and penalty.
    pub fn new(weight: f32, penalty: Charbonnier) -> Self {
        GradientConstancy { weight, penalty }
    }
}

impl Term for GradientConstancy {
    fn name(&self) -> &'static str {
        "gradient"
    }

    fn eval(&self, level: &Level, flow: &Flow, grad: &mut Flow) -> f64 {
        let ch = [(&level.first.gx, &level.second.gx), (&level.first.gy, &level.second.gy)];
        photometric::eval(level, &ch, self.penalty, self.weight, flow, grad)
    }

    fn diagonal(&self, level: &Level, flow: &Flow, diag: &mut Flow) {
        let ch = [(&level.first.gx, &level.second.gx), (&level.first.gy, &level.second.gy)];
        photometric::diagonal(level, &ch, self.penalty, self.weight, flow, diag);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::check;

    #[test]
    fn gradient_matches_finite_differences() {
        let err = check::term_gradient_error(&|_| Box::new(GradientConstancy::new(1.0, Charbonnier::new(0.01, 0.45))), 12);
        println!("gradient constancy: relative gradient error {err:.2e}");
        assert!(err < 1e-3, "relative error {err}");
    }
}
