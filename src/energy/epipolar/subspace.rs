//! Union-of-subspaces loss (paper Eq. 10), in closed form over every pixel.
//!
//! With C* = (I + λHᵀH)⁻¹λHᵀH (Eq. 9) and H = UΣVᵀ, both parts of Eq. 10 are functions of the
//! singular values: ½‖C*‖² + λ/2‖HC* − H‖² = ½ Σ λσᵢ²/(1 + λσᵢ²). Hence, with M = HHᵀ (9×9),
//!   L = ½ tr(λM (I + λM)⁻¹),   ∂L/∂H = λ (I + λM)⁻² H,
//! so loss and gradient cost O(81 N) where the paper samples 2000 points and inverts a
//! 2000×2000 matrix. Scale convention: M = Σ wᵢhᵢhᵢᵀ / Σwᵢ, so λ and the weight μ₂ mean the same
//! at every resolution and pyramid level (the loss is per unit weight).

use super::gram::{GramTerm, Matrix9};

/// The subspace term μ·L with the given λ.
pub fn term(weight: f64, lambda: f64) -> GramTerm {
    GramTerm::new("subspace", weight, lambda, loss_and_g)
}

/// L(M) and ∂L/∂M-derived G = λ(I + λM)⁻² (so ∂L/∂hᵢ = (wᵢ/Σw) G hᵢ).
pub fn loss_and_g(m: &Matrix9, lambda: f64) -> (f64, Matrix9) {
    let eig = m.symmetric_eigen();
    let mut g = Matrix9::zeros();
    let mut l = 0.0;
    for k in 0..9 {
        let s2 = eig.eigenvalues[k].max(0.0);
        l += 0.5 * lambda * s2 / (1.0 + lambda * s2);
        let q = eig.eigenvectors.column(k);
        g += (q * q.transpose()) * (lambda / (1.0 + lambda * s2).powi(2));
    }
    (l, g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::check;
    use data_synth::rng::Rng;
    use nalgebra::DMatrix;

    #[test]
    fn closed_form_equals_the_papers_explicit_formula() {
        let mut rng = Rng::new(5);
        let lambda = 0.7;
        for n in [300usize, 800, 2000] {
            // H: 9×n with a rank-8 part plus noise, as epipolar vectors look.
            let h = DMatrix::from_fn(9, n, |r, _| if r == 8 { 1.0 } else { rng.normal() * 0.5 });
            let gram = h.transpose() * &h; // n×n
            let ident = DMatrix::<f64>::identity(n, n);
            let c = (&ident + &gram * lambda).lu().solve(&(&gram * lambda)).expect("invertible");
            let explicit = 0.5 * c.norm_squared() + 0.5 * lambda * (&h * &c - &h).norm_squared();
            let m = &h * h.transpose();
            let m9 = Matrix9::from_iterator(m.iter().copied());
            let (closed, _) = loss_and_g(&m9, lambda);
            let rel = (closed - explicit).abs() / explicit;
            println!("subspace loss, N = {n}: explicit {explicit:.10}, closed form {closed:.10}, relative difference {rel:.1e}");
            assert!(rel < 1e-9, "{rel}");
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let err = check::term_gradient_error(&|_| Box::new(term(1.0, 10.0)), 31);
        println!("subspace: relative gradient error {err:.2e}");
        assert!(err < 1e-3, "relative error {err}");
    }
}
