//! Brightness constancy: E_I = w/|Ω_v| Σ_x o(x) ρ(I₂(x + V(x)) − I₁(x)) (paper, Eq. of the
//! photometric loss; weight 0.5 there), ρ the generalised Charbonnier.

use super::penalty::Charbonnier;
use super::{photometric, Level, Term};
use crate::flow::Flow;

/// The brightness-constancy term.
pub struct Intensity {
    weight: f32,
    penalty: Charbonnier,
}

impl Intensity {
    /// A term with the given weight and penalty.
    pub fn new(weight: f32, penalty: Charbonnier) -> Self {
        Intensity { weight, penalty }
    }
}

impl Term for Intensity {
    fn name(&self) -> &'static str {
        "intensity"
    }

    fn eval(&self, level: &Level, flow: &Flow, grad: &mut Flow) -> f64 {
        let ch = [(&level.first.image, &level.second.image)];
        photometric::eval(level, &ch, self.penalty, self.weight, flow, grad)
    }

    fn diagonal(&self, level: &Level, flow: &Flow, diag: &mut Flow) {
        let ch = [(&level.first.image, &level.second.image)];
        photometric::diagonal(level, &ch, self.penalty, self.weight, flow, diag);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::check;

    #[test]
    fn gradient_matches_finite_differences() {
        let err = check::term_gradient_error(&|_| Box::new(Intensity::new(0.5, Charbonnier::new(0.01, 0.45))), 11);
        println!("intensity: relative gradient error {err:.2e}");
        assert!(err < 1e-3, "relative error {err}");
    }
}
