//! A Gauss–Newton/IRLS model of the energy's Hessian ∂²E/∂V², from which the solver builds its
//! preconditioner:
//!
//!   A = blockdiag_x [[uu(x), uv(x)], [uv(x), vv(x)]]  +  L_u ⊕ L_v,
//!
//! a 2×2 block per pixel (the data terms' Jᵀ·ρ'/r·J, which couples u and v: the aperture problem
//! is a rank-1 block) plus, per channel, the weighted graph Laplacian of the pixel grid with
//! weight wx on the edge (x, x+1) and wy on (x, x+w) — first-order smoothness is a sum of
//! robust penalties of exactly these differences, so its IRLS Hessian is this Laplacian. The
//! diagonal alone (what a Jacobi preconditioner keeps) cannot carry information across flat
//! regions; the Laplacian part is what lets a Gauss–Seidel preconditioner do so.

use crate::flow::Flow;

/// The Hessian model over a w×h field; planar like `Flow` (u plane, then v plane) where two
/// channels are stored.
#[derive(Clone, Debug)]
pub struct Curvature {
    pub width: usize,
    pub height: usize,
    /// Diagonal of the per-pixel blocks: uu in the u plane, vv in the v plane.
    pub diag: Flow,
    /// Off-diagonal uv of the per-pixel blocks.
    pub cross: Vec<f32>,
    /// Weights of the horizontal edges (x, x+1), per channel (0 on the last column).
    pub wx: Flow,
    /// Weights of the vertical edges (x, x+w), per channel (0 on the last row).
    pub wy: Flow,
}

impl Curvature {
    /// The zero model.
    pub fn zeros(width: usize, height: usize) -> Self {
        Curvature {
            width,
            height,
            diag: Flow::zeros(width, height),
            cross: vec![0.0; width * height],
            wx: Flow::zeros(width, height),
            wy: Flow::zeros(width, height),
        }
    }

    /// Sets every entry to zero.
    pub fn clear(&mut self) {
        self.diag.clear();
        self.cross.iter_mut().for_each(|x| *x = 0.0);
        self.wx.clear();
        self.wy.clear();
    }

    /// Σ of the weights of the edges at pixel i of channel plane `p` (0 = u, 1 = v): the
    /// Laplacian's diagonal.
    #[inline]
    pub fn edge_sum(&self, p: usize, i: usize) -> f32 {
        self.edge_sum_at(p, i % self.width, i / self.width)
    }

    /// [`Curvature::edge_sum`] of pixel (x, y) (no division by the width).
    #[inline]
    fn edge_sum_at(&self, p: usize, x: usize, y: usize) -> f32 {
        let (w, n) = (self.width, self.width * self.height);
        let (wx, wy) = (&self.wx.data[p * n..(p + 1) * n], &self.wy.data[p * n..(p + 1) * n]);
        let i = y * w + x;
        let mut s = 0.0;
        if x + 1 < w {
            s += wx[i];
        }
        if x >= 1 {
            s += wx[i - 1];
        }
        if y + 1 < self.height {
            s += wy[i];
        }
        if y >= 1 {
            s += wy[i - w];
        }
        s
    }

    /// The diagonal of A, planar: uu + Σ edges (u), vv + Σ edges (v).
    pub fn full_diagonal(&self) -> Vec<f32> {
        let mut d = Vec::with_capacity(2 * self.width * self.height);
        self.for_each_diagonal(|x| d.push(x));
        d
    }

    /// The mean of [`Curvature::full_diagonal`]'s entries, summed in their order in f64,
    /// without building it (the preconditioners' floor).
    pub fn diagonal_mean(&self) -> f64 {
        let mut sum = 0.0f64;
        self.for_each_diagonal(|x| sum += x as f64);
        sum / (2 * self.width * self.height).max(1) as f64
    }

    /// Calls `f` on each diagonal entry of A in planar order.
    fn for_each_diagonal(&self, mut f: impl FnMut(f32)) {
        let n = self.width * self.height;
        for p in 0..2 {
            for y in 0..self.height {
                for x in 0..self.width {
                    f(self.diag.data[p * n + y * self.width + x] + self.edge_sum_at(p, x, y));
                }
            }
        }
    }

    /// out = A x (planar fields). A reference for tests and for scaling; not on a hot path.
    pub fn apply(&self, x: &[f32], out: &mut [f32]) {
        let (w, h, n) = (self.width, self.height, self.width * self.height);
        for i in 0..n {
            out[i] = self.diag.data[i] * x[i] + self.cross[i] * x[n + i];
            out[n + i] = self.cross[i] * x[i] + self.diag.data[n + i] * x[n + i];
        }
        for p in 0..2 {
            let o = p * n;
            for i in 0..n {
                let (cx, cy) = (i % w, i / w);
                if cx + 1 < w {
                    let (e, d) = (self.wx.data[o + i], x[o + i + 1] - x[o + i]);
                    out[o + i] -= e * d;
                    out[o + i + 1] += e * d;
                }
                if cy + 1 < h {
                    let (e, d) = (self.wy.data[o + i], x[o + i + w] - x[o + i]);
                    out[o + i] -= e * d;
                    out[o + i + w] += e * d;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The diagonal, entry by entry, is uu/vv plus the pixel's edges (the Laplacian's row sum),
    /// checked against A applied to unit vectors; and `diagonal_mean` is the f64 mean of those
    /// entries in their order, bit for bit (the preconditioners' floor depends on it).
    #[test]
    fn diagonal_is_that_of_a_and_its_mean_is_exact() {
        let (w, h) = (5, 4);
        let n = w * h;
        let mut rng = data_synth::rng::Rng::new(3);
        let mut c = Curvature::zeros(w, h);
        for k in 0..2 * n {
            c.diag.data[k] = rng.uniform() as f32;
            c.wx.data[k] = if k % w + 1 < w { rng.uniform() as f32 } else { 0.0 };
            c.wy.data[k] = if (k % n) / w + 1 < h { rng.uniform() as f32 } else { 0.0 };
        }
        c.cross.iter_mut().for_each(|x| *x = 0.1 * rng.uniform() as f32);
        let d = c.full_diagonal();
        for (k, &dk) in d.iter().enumerate() {
            let mut e = vec![0.0f32; 2 * n];
            e[k] = 1.0;
            let mut out = vec![0.0f32; 2 * n];
            c.apply(&e, &mut out);
            assert!((out[k] - dk).abs() <= 1e-6 * dk.abs().max(1.0), "entry {k}: A e_k gives {} against {dk}", out[k]);
        }
        let mean = d.iter().map(|&x| x as f64).sum::<f64>() / d.len() as f64;
        assert_eq!(c.diagonal_mean().to_bits(), mean.to_bits());
    }
}
