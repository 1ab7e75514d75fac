//! Hartley normalisation (Hartley 1997): a similarity T moving a weighted point set's centroid to
//! the origin and its mean distance from it to √2, which makes the 9×9 problems well conditioned.

use crate::flow::Flow;
use nalgebra::{Matrix3, Vector3};

/// A similarity x̂ = s (x − c).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    /// Scale s.
    pub s: f64,
    /// Centre c.
    pub c: (f64, f64),
}

impl Similarity {
    /// The identity.
    pub fn identity() -> Self {
        Similarity { s: 1.0, c: (0.0, 0.0) }
    }

    /// T as a 3×3 matrix.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.s, 0.0, -self.s * self.c.0, 0.0, self.s, -self.s * self.c.1, 0.0, 0.0, 1.0)
    }

    /// Applies T to (x, y).
    #[inline]
    pub fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        (self.s * (x - self.c.0), self.s * (y - self.c.1))
    }

    /// Homogeneous T·(x, y, 1).
    pub fn homogeneous(&self, x: f64, y: f64) -> Vector3<f64> {
        let (a, b) = self.apply(x, y);
        Vector3::new(a, b, 1.0)
    }
}

/// Hartley normalisation of weighted points `(x, y, w)`; identity if the weights sum to 0.
pub fn hartley(points: impl Iterator<Item = (f64, f64, f64)> + Clone) -> Similarity {
    let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for (x, y, w) in points.clone() {
        sw += w;
        sx += w * x;
        sy += w * y;
    }
    if sw <= 0.0 {
        return Similarity::identity();
    }
    let c = (sx / sw, sy / sw);
    let mean_d = points.map(|(x, y, w)| w * ((x - c.0).powi(2) + (y - c.1).powi(2)).sqrt()).sum::<f64>() / sw;
    Similarity { s: if mean_d > 1e-12 { std::f64::consts::SQRT_2 / mean_d } else { 1.0 }, c }
}

/// Normalisations of the first frame's pixels and of their targets x + V(x), weighted by `w`.
pub fn for_flow(flow: &Flow, w: &[f32]) -> (Similarity, Similarity) {
    let width = flow.width;
    let (u, v) = (flow.u(), flow.v());
    let src = (0..flow.pixels()).map(|i| ((i % width) as f64, (i / width) as f64, w[i] as f64));
    let dst = (0..flow.pixels()).map(|i| ((i % width) as f64 + u[i] as f64, (i / width) as f64 + v[i] as f64, w[i] as f64));
    (hartley(src), hartley(dst))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centroid_zero_mean_distance_sqrt2() {
        let pts = [(0.0, 0.0, 1.0), (4.0, 0.0, 1.0), (4.0, 3.0, 1.0), (0.0, 3.0, 1.0), (100.0, 100.0, 0.0)];
        let t = hartley(pts.iter().copied());
        let mapped: Vec<_> = pts[..4].iter().map(|&(x, y, _)| t.apply(x, y)).collect();
        let cx: f64 = mapped.iter().map(|p| p.0).sum::<f64>() / 4.0;
        let d: f64 = mapped.iter().map(|p| (p.0 * p.0 + p.1 * p.1).sqrt()).sum::<f64>() / 4.0;
        assert!(cx.abs() < 1e-12 && (d - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(hartley([(1.0, 1.0, 0.0)].iter().copied()), Similarity::identity());
    }
}
