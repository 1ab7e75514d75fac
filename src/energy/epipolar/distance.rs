//! The Sampson distance of a correspondence to a fundamental matrix (paper Eq. 2) and its
//! derivatives: what the fits (`eight_point`), the term (`sampson`) and the segmentation share.

use nalgebra::{Matrix3, Vector3};

/// Keeps the denominator positive at the epipoles and for F = 0.
pub(crate) const DEN_EPS: f64 = 1e-18;

/// The parts of the Sampson distance r = a/√b of (x, y) ↦ (xp, yp): Fp, Fᵀq, the algebraic
/// residual a = qᵀFp and the denominator b = (Fp)₁² + (Fp)₂² + (Fᵀq)₁² + (Fᵀq)₂² (+ a guard).
#[inline]
fn parts(f: &Matrix3<f64>, x: f64, y: f64, xp: f64, yp: f64) -> (Vector3<f64>, Vector3<f64>, f64, f64) {
    let p = Vector3::new(x, y, 1.0);
    let q = Vector3::new(xp, yp, 1.0);
    let fp = f * p;
    let ftq = f.transpose() * q;
    let a = q.dot(&fp);
    let b = fp[0] * fp[0] + fp[1] * fp[1] + ftq[0] * ftq[0] + ftq[1] * ftq[1] + DEN_EPS;
    (fp, ftq, a, b)
}

/// The signed Sampson distance r and its denominator b (the squared norm that turns the
/// algebraic residual a = r√b into a distance).
#[inline]
pub fn distance_and_denominator(f: &Matrix3<f64>, x: f64, y: f64, xp: f64, yp: f64) -> (f64, f64) {
    let (_, _, a, b) = parts(f, x, y, xp, yp);
    (a / b.sqrt(), b)
}

/// r and (∂r/∂x', ∂r/∂y') for the correspondence (x, y) ↦ (xp, yp).
#[inline]
pub fn residual(f: &Matrix3<f64>, x: f64, y: f64, xp: f64, yp: f64) -> (f64, f64, f64) {
    let (fp, ftq, a, b) = parts(f, x, y, xp, yp);
    // One division for the three quotients (the hot loop of `auto`'s rigid scenes).
    let inv_sb = 1.0 / b.sqrt();
    let r = a * inv_sb;
    // ∂a/∂q_j = (Fp)_j; ∂b/∂q_j = 2[(Fᵀq)₀F_j0 + (Fᵀq)₁F_j1]; ∂r/∂q_j = ∂a/√b − a ∂b/(2b√b)
    // = ((Fp)_j − r/√b ((Fᵀq)₀F_j0 + (Fᵀq)₁F_j1)) / √b.
    let d = |j: usize| (fp[j] - r * inv_sb * (ftq[0] * f[(j, 0)] + ftq[1] * f[(j, 1)])) * inv_sb;
    (r, d(0), d(1))
}
