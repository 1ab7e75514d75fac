//! Low-rank loss (paper Eq. 6): the nuclear norm of H, ‖H‖_* = Σσᵢ = tr(M^{1/2}), M = HHᵀ.
//! Smoothed to Σ √(σᵢ² + ε²) = tr((M + ε²I)^{1/2}) so that the gradient exists when H is rank
//! deficient — it always is: rank ≤ 8 for one motion, 6 for zero flow or a pure rotation:
//!   ∂L/∂hᵢ = (wᵢ/Σw)(M + ε²I)^{−1/2} hᵢ,   M = Σ wᵢhᵢhᵢᵀ / Σwᵢ.

use super::gram::{Correspondences, Matrix9};
use crate::energy::{Level, Term};
use crate::flow::Flow;

/// Smoothing ε of the singular values (normalised units).
const EPS: f64 = 1e-3;

/// The low-rank term μ‖H‖_*.
pub struct LowRank {
    weight: f64,
    corr: Option<Correspondences>,
}

impl LowRank {
    /// A term with weight μ.
    pub fn new(weight: f64) -> Self {
        LowRank { weight, corr: None }
    }
}

/// tr((M + ε²)^{1/2}) and (M + ε²)^{−1/2}.
pub fn loss_and_g(m: &Matrix9) -> (f64, Matrix9) {
    let eig = m.symmetric_eigen();
    let mut g = Matrix9::zeros();
    let mut l = 0.0;
    for k in 0..9 {
        let s = (eig.eigenvalues[k].max(0.0) + EPS * EPS).sqrt();
        l += s;
        let q = eig.eigenvectors.column(k);
        g += (q * q.transpose()) / s;
    }
    (l, g)
}

impl Term for LowRank {
    fn name(&self) -> &'static str {
        "lowrank"
    }

    fn restage(&mut self, level: &Level, flow: &Flow) {
        self.corr = Some(Correspondences::new(flow, &level.visible));
    }

    fn eval(&self, level: &Level, flow: &Flow, grad: &mut Flow) -> f64 {
        let fresh;
        let corr = match &self.corr {
            Some(c) => c,
            None => {
                fresh = Correspondences::new(flow, &level.visible);
                &fresh
            }
        };
        let m = corr.gram(flow);
        let (l, g) = loss_and_g(&m);
        corr.add_gradient(flow, &g, self.weight, grad);
        self.weight * l
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::check;

    #[test]
    fn gradient_matches_finite_differences() {
        let err = check::term_gradient_error(&|_| Box::new(LowRank::new(1.0)), 32);
        println!("lowrank: relative gradient error {err:.2e}");
        assert!(err < 1e-3, "relative error {err}");
    }

    #[test]
    fn zero_flow_gives_finite_value_and_gradient() {
        let flow = Flow::zeros(12, 9);
        let corr = Correspondences::new(&flow, &vec![1.0; 108]);
        let m = corr.gram(&flow);
        let (l, g) = loss_and_g(&m);
        assert!(l.is_finite() && g.iter().all(|x| x.is_finite()));
        // Zero flow: x' = x, so H has rank 6.
        let eig = m.symmetric_eigen();
        let small = eig.eigenvalues.iter().filter(|&&e| e.abs() < 1e-9).count();
        assert_eq!(small, 3);
    }
}
