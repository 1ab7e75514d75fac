//! Brightness constancy: E_I = w/|Ω_v| Σ_x o(x) ρ(I₂(x + V(x)) − I₁(x)) (paper, Eq. of the
//! photometric loss; weight 0.5 there), ρ the generalised Charbonnier.

use super::photometric;

/// The brightness-constancy term: the constancy term over the one intensity channel.
pub type Intensity = photometric::ConstancyTerm<1>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::check;
    use crate::energy::penalty::Charbonnier;
    use crate::energy::{Level, Term};
    use crate::flow::Flow;
    use crate::warp::Kernel;

    /// Linearised (`linearised(true)`): at the flow it was linearised at, the exact term's value
    /// and gradient; away from it, a gradient that matches finite differences of its own value.
    #[test]
    fn linearised_term_agrees_at_its_flow_and_has_its_own_gradient() {
        for kernel in [Kernel::Bilinear, Kernel::Bicubic] {
            for zeta in [0.0, 0.05] {
                let (value, grad, fd) = check::linearised_errors(&|linear| Box::new(Intensity::normalised(0.5, Charbonnier::new(0.01, 0.45), zeta, kernel).linearised(linear)), 13);
                println!("intensity linearised ({kernel:?}, ζ = {zeta}): at V₀ value {value:.1e}, gradient {grad:.1e} from the exact term's; gradient at V₀ + δ {fd:.2e} from finite differences");
                assert!(value < 1e-5 && grad < 1e-5, "{kernel:?}, ζ = {zeta}: {value}, {grad}");
                assert!(fd < 1e-3, "{kernel:?}, ζ = {zeta}: relative error {fd}");
            }
        }
    }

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
