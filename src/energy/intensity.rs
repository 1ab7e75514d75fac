//! Brightness constancy: E_I = w/|Ω_v| Σ_x o(x) ρ(I₂(x + V(x)) − I₁(x)) (paper, Eq. of the
//! photometric loss; weight 0.5 there), ρ the generalised Charbonnier.

use super::penalty::Charbonnier;
use super::{photometric, Curvature, Level, Term};
use crate::flow::Flow;
use crate::warp::Kernel;

/// The brightness-constancy term.
pub struct Intensity {
    data: photometric::Data,
}

impl Intensity {
    /// A term with the given weight and penalty, without data normalisation.
    pub fn new(weight: f32, penalty: Charbonnier) -> Self {
        Self::normalised(weight, penalty, 0.0, Kernel::Bilinear)
    }

    /// A term whose residuals are scaled by n(x) = ζ/√(|∇I₁|² + ζ²) (see `photometric`).
    pub fn normalised(weight: f32, penalty: Charbonnier, zeta: f32, kernel: Kernel) -> Self {
        Intensity { data: photometric::Data { penalty, weight, zeta, kernel } }
    }
}

impl Term for Intensity {
    fn name(&self) -> &'static str {
        "intensity"
    }

    fn eval(&self, level: &Level, flow: &Flow, grad: &mut Flow) -> f64 {
        photometric::eval(level, &photometric::Channels::image(level, self.data.kernel), self.data, flow, grad)
    }

    fn curvature(&self, level: &Level, flow: &Flow, c: &mut Curvature) {
        photometric::curvature(level, &photometric::Channels::image(level, self.data.kernel), self.data, flow, c);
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
                let err = check::term_gradient_error(&|_| Box::new(Intensity::normalised(0.5, Charbonnier::new(0.01, 0.45), zeta, kernel)), 11);
                println!("intensity ({kernel:?}, ζ = {zeta}): relative gradient error {err:.2e}");
                assert!(err < 1e-3, "{kernel:?}, ζ = {zeta}: relative error {err}");
            }
        }
    }

    /// The frame keeps n(x) for the first ζ asked; a term with another ζ computes its own, and
    /// both give the values of a frame that never cached any.
    #[test]
    fn normalisation_table_serves_only_its_own_zeta() {
        let mut rng = data_synth::rng::Rng::new(4);
        let (w, h) = (13, 9);
        let (f1, f2) = (check::random_frame(&mut rng, w, h), check::random_frame(&mut rng, w, h));
        let flow = check::random_flow(&mut rng, w, h, 1.0);
        let eval = |first: &crate::energy::Frame, zeta: f32| {
            let level = Level::new(first, &f2);
            let mut g = Flow::zeros(w, h);
            let e = Intensity::normalised(1.0, Charbonnier::new(0.01, 0.5), zeta, Kernel::Bilinear).eval(&level, &flow, &mut g);
            (e, g.data)
        };
        let fresh = |zeta: f32| eval(&crate::energy::Frame::new(f1.image.clone()), zeta);
        let (a, b) = (fresh(0.05), fresh(0.01));
        assert_ne!(a.0, b.0);
        assert_eq!(eval(&f1, 0.05), a);
        assert!(f1.normalisation(0.05).is_some() && f1.normalisation(0.01).is_none());
        assert_eq!(eval(&f1, 0.01), b);
    }
}
