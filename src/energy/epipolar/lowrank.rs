//! Low-rank loss (paper Eq. 6): the nuclear norm of H, ‖H‖_* = Σσᵢ = tr(M^{1/2}), M = HHᵀ.
//! Smoothed to Σ √(σᵢ² + ε²) = tr((M + ε²I)^{1/2}) so that the gradient exists when H is rank
//! deficient — it always is: rank ≤ 8 for one motion, 6 for zero flow or a pure rotation:
//!   ∂L/∂hᵢ = (wᵢ/Σw)(M + ε²I)^{−1/2} hᵢ,   M = Σ wᵢhᵢhᵢᵀ / Σwᵢ.

use super::gram::{GramTerm, Matrix9};

/// Smoothing ε of the singular values (normalised units).
const EPS: f64 = 1e-3;

/// The low-rank term μ‖H‖_*.
pub fn term(weight: f64) -> GramTerm {
    GramTerm::new("lowrank", weight, EPS, loss_and_g)
}

/// tr((M + ε²)^{1/2}) and (M + ε²)^{−1/2}.
pub fn loss_and_g(m: &Matrix9, eps: f64) -> (f64, Matrix9) {
    let eig = m.symmetric_eigen();
    let mut g = Matrix9::zeros();
    let mut l = 0.0;
    for k in 0..9 {
        let s = (eig.eigenvalues[k].max(0.0) + eps * eps).sqrt();
        l += s;
        let q = eig.eigenvectors.column(k);
        g += (q * q.transpose()) / s;
    }
    (l, g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::check;
    use crate::energy::epipolar::gram::Correspondences;
    use crate::flow::Flow;

    #[test]
    fn gradient_matches_finite_differences() {
        let err = check::term_gradient_error(&|_| Box::new(term(1.0)), 32);
        println!("lowrank: relative gradient error {err:.2e}");
        assert!(err < 1e-3, "relative error {err}");
    }

    #[test]
    fn zero_flow_gives_finite_value_and_gradient() {
        let flow = Flow::zeros(12, 9);
        let corr = Correspondences::new(&flow, &vec![1.0; 108]);
        let m = corr.gram(&flow);
        let (l, g) = loss_and_g(&m, EPS);
        assert!(l.is_finite() && g.iter().all(|x| x.is_finite()));
        // Zero flow: x' = x, so H has rank 6.
        let eig = m.symmetric_eigen();
        let small = eig.eigenvalues.iter().filter(|&&e| e.abs() < 1e-9).count();
        assert_eq!(small, 3);
    }
}
