//! Robust penalties. The generalised Charbonnier ρ(x) = (x² + ε²)^q is smooth everywhere (so the
//! gradient exists for L-BFGS) and behaves like |x|^{2q} away from 0; q = ½ is the classic
//! Charbonnier, q = 0.45 the slightly non-convex variant of Sun, Roth and Black (2010).

use serde::{Deserialize, Serialize};

/// ρ(x) = (x² + ε²)^q.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Charbonnier {
    /// ε: the scale below which the penalty is quadratic.
    pub eps: f32,
    /// q: the exponent (½ for the classic Charbonnier).
    pub q: f32,
}

impl Charbonnier {
    /// A penalty with the given ε and exponent.
    pub const fn new(eps: f32, q: f32) -> Self {
        Charbonnier { eps, q }
    }

    /// ρ(x).
    #[inline]
    pub fn value(&self, x: f32) -> f32 {
        let s = x * x + self.eps * self.eps;
        if self.q == 0.5 {
            s.sqrt()
        } else {
            s.powf(self.q)
        }
    }

    /// ρ'(x) = 2 q x (x² + ε²)^{q−1}.
    #[inline]
    pub fn derivative(&self, x: f32) -> f32 {
        let s = x * x + self.eps * self.eps;
        if self.q == 0.5 {
            x / s.sqrt()
        } else {
            2.0 * self.q * x * s.powf(self.q - 1.0)
        }
    }

    /// The IRLS weight ρ'(x)/x = 2q (x² + ε²)^{q−1}: the curvature of the quadratic that majorises
    /// ρ at x, used for Gauss–Newton-style preconditioning.
    #[inline]
    pub fn irls_weight(&self, x: f32) -> f32 {
        self.irls_weight_at_least(x, 0.0)
    }

    /// ρ'(x)/x evaluated at max(|x|, x0): the IRLS weight capped at that of a residual of x0, so
    /// that a preconditioner built from it does not freeze pixels whose residual happens to be
    /// near zero (the curvature of ρ there, ≈ 1/ε, holds only within ε of the minimum).
    #[inline]
    pub fn irls_weight_at_least(&self, x: f32, x0: f32) -> f32 {
        let x = x.abs().max(x0);
        let s = x * x + self.eps * self.eps;
        if self.q == 0.5 {
            1.0 / s.sqrt()
        } else {
            2.0 * self.q * s.powf(self.q - 1.0)
        }
    }

    /// (ρ(x), ρ'(x)) of the classic Charbonnier, q = ½, whatever `q` holds: √(x² + ε²) and
    /// x/√(x² + ε²). What [`Charbonnier::value_derivative`] gives when q = ½, without the branch,
    /// for loops that should vectorise.
    #[inline(always)]
    pub fn classic_value_derivative(&self, x: f32) -> (f32, f32) {
        let r = (x * x + self.eps * self.eps).sqrt();
        (r, x / r)
    }

    /// (ρ(x), ρ'(x)) together (one power evaluation).
    #[inline]
    pub fn value_derivative(&self, x: f32) -> (f32, f32) {
        if self.q == 0.5 {
            self.classic_value_derivative(x)
        } else {
            let s = x * x + self.eps * self.eps;
            let p = s.powf(self.q - 1.0);
            (p * s, 2.0 * self.q * x * p)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivative_matches_finite_difference() {
        for p in [Charbonnier::new(0.01, 0.45), Charbonnier::new(0.1, 0.5)] {
            for &x in &[-2.0f32, -0.3, 0.0, 0.05, 1.7] {
                let h = 1e-3f64;
                let f = |t: f64| (t * t + (p.eps as f64).powi(2)).powf(p.q as f64);
                let fd = (f(x as f64 + h) - f(x as f64 - h)) / (2.0 * h);
                let (v, d) = p.value_derivative(x);
                assert!((v as f64 - f(x as f64)).abs() < 1e-5);
                assert!((d as f64 - fd).abs() < 1e-3 * (1.0 + fd.abs()), "{x}: {d} vs {fd}");
                assert_eq!(d, p.derivative(x));
            }
        }
    }
}
