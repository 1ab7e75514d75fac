//! Edge-aware first- and second-order smoothness (paper, Sec. 4, after Zimmer et al. and UnFlow):
//!
//!   E_S = 1/N Σ_{c∈{u,v}} Σ_x Σ_{d∈{x,y}} [ λ₁ e^{−α₁|∂_d I₁|} ρ(∂_d c) + λ₂ e^{−α₂|∂²_d I₁|} ρ(∂²_d c) ]
//!
//! with forward differences ∂_d c(x) = c(x + e_d) − c(x) and ∂²_d c(x) = c(x − e_d) − 2c(x) + c(x + e_d)
//! (only where all samples are inside the image), ρ a Charbonnier so the gradient exists. The edge
//! weights depend on the first frame only and are computed once per level.

use super::penalty::Charbonnier;
use super::{sum_rows, Curvature, EnergyParams, Level, Term};
use rayon::prelude::*;
use crate::flow::Flow;

/// Flow difference (px) below which the preconditioner's IRLS weight stops growing.
const PRECOND_DIFF: f32 = 0.1;

/// The edge-aware smoothness term.
pub struct Smoothness {
    lambda1: f32,
    lambda2: f32,
    penalty: Charbonnier,
    /// e^{−α₁|∂ₓI|}, e^{−α₁|∂ᵧI|}, e^{−α₂|∂ₓ²I|}, e^{−α₂|∂ᵧ²I|} (0 where the stencil leaves the image).
    wx1: Vec<f32>,
    wy1: Vec<f32>,
    wx2: Vec<f32>,
    wy2: Vec<f32>,
}

impl Smoothness {
    /// Builds the term and its edge weights from `level.first`.
    pub fn new(level: &Level, p: &EnergyParams) -> Self {
        let (w, h) = (level.width(), level.height());
        let img = &level.first.image.data;
        let n = w * h;
        let (mut wx1, mut wy1, mut wx2, mut wy2) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        // Row by row in parallel (each weight is its own pixel's: the same values on any number
        // of threads).
        let rows = wx1.par_chunks_mut(w).zip(wy1.par_chunks_mut(w)).zip(wx2.par_chunks_mut(w).zip(wy2.par_chunks_mut(w)));
        rows.enumerate().for_each(|(y, ((wx1, wy1), (wx2, wy2)))| {
            for x in 0..w {
                let i = y * w + x;
                if x + 1 < w {
                    wx1[x] = (-p.alpha1 * (img[i + 1] - img[i]).abs()).exp();
                }
                if y + 1 < h {
                    wy1[x] = (-p.alpha1 * (img[i + w] - img[i]).abs()).exp();
                }
                if x >= 1 && x + 1 < w {
                    wx2[x] = (-p.alpha2 * (img[i - 1] - 2.0 * img[i] + img[i + 1]).abs()).exp();
                }
                if y >= 1 && y + 1 < h {
                    wy2[x] = (-p.alpha2 * (img[i - w] - 2.0 * img[i] + img[i + w]).abs()).exp();
                }
            }
        });
        Smoothness { lambda1: p.smooth1, lambda2: p.smooth2, penalty: p.smooth_penalty, wx1, wy1, wx2, wy2 }
    }

    /// The first-order pairs' prices: for the pair of pixel i and its right neighbour
    /// (`right[i]`) or the one below (`down[i]`), the factor of ρ(Δc) per channel, λ₁/N·e^{−α₁|∂I|}
    /// (0 where the neighbour is outside); and ρ. Σ over pairs and channels of factor·ρ(Δc) is the
    /// term's first-order value.
    pub fn first_order_pairs(&self) -> (Vec<f32>, Vec<f32>, Charbonnier) {
        let k = self.lambda1 / self.wx1.len() as f32;
        (self.wx1.iter().map(|w| k * w).collect(), self.wy1.iter().map(|w| k * w).collect(), self.penalty)
    }

    /// Value and gradient contribution of one channel at pixel (x, y).
    #[inline]
    fn pixel(&self, c: &[f32], w: usize, h: usize, x: usize, y: usize) -> (f32, f32) {
        let i = y * w + x;
        let rho = &self.penalty;
        let (l1, l2) = (self.lambda1, self.lambda2);
        let mut val = 0.0;
        let mut g = 0.0;
        // First order: pairs (i, i+1) and (i, i+w) anchored here; pairs anchored at i−1 and i−w.
        if x + 1 < w {
            let (r, d) = rho.value_derivative(c[i + 1] - c[i]);
            val += l1 * self.wx1[i] * r;
            g -= l1 * self.wx1[i] * d;
        }
        if x >= 1 {
            g += l1 * self.wx1[i - 1] * rho.derivative(c[i] - c[i - 1]);
        }
        if y + 1 < h {
            let (r, d) = rho.value_derivative(c[i + w] - c[i]);
            val += l1 * self.wy1[i] * r;
            g -= l1 * self.wy1[i] * d;
        }
        if y >= 1 {
            g += l1 * self.wy1[i - w] * rho.derivative(c[i] - c[i - w]);
        }
        if l2 > 0.0 {
            // Second order: q(j) = w₂(j) ρ'(c(j−1) − 2c(j) + c(j+1)); ∂/∂c(i) = q(i−1) − 2q(i) + q(i+1).
            let qx = |j: usize| self.wx2[j] * rho.derivative(c[j - 1] - 2.0 * c[j] + c[j + 1]);
            let qy = |j: usize| self.wy2[j] * rho.derivative(c[j - w] - 2.0 * c[j] + c[j + w]);
            if x >= 1 && x + 1 < w {
                let (r, d) = rho.value_derivative(c[i - 1] - 2.0 * c[i] + c[i + 1]);
                val += l2 * self.wx2[i] * r;
                g -= 2.0 * l2 * self.wx2[i] * d;
            }
            if x >= 2 {
                g += l2 * qx(i - 1);
            }
            if x + 2 < w {
                g += l2 * qx(i + 1);
            }
            if y >= 1 && y + 1 < h {
                let (r, d) = rho.value_derivative(c[i - w] - 2.0 * c[i] + c[i + w]);
                val += l2 * self.wy2[i] * r;
                g -= 2.0 * l2 * self.wy2[i] * d;
            }
            if y >= 2 {
                g += l2 * qy(i - w);
            }
            if y + 2 < h {
                g += l2 * qy(i + w);
            }
        }
        (val, g)
    }
}

/// Pixels per branch-free run of the first-order stencil (stack buffers, no allocation).
const RUN: usize = 64;

impl Smoothness {
    /// `pixel` with λ₂ = 0 over the run of `val.len()` pixels from index `i0`, all of whose four
    /// neighbours exist (1 ≤ x < w−1, 1 ≤ y < h−1): value and gradient of one channel per pixel.
    #[inline]
    fn first_order_run(&self, c: &[f32], w: usize, i0: usize, val: &mut [f32], grad: &mut [f32]) {
        let n = val.len();
        let (rho, l1) = (self.penalty, self.lambda1);
        let (centre, right, left) = (&c[i0..i0 + n], &c[i0 + 1..i0 + 1 + n], &c[i0 - 1..i0 - 1 + n]);
        let (down, up) = (&c[i0 + w..i0 + w + n], &c[i0 - w..i0 - w + n]);
        let (wx, wx_left) = (&self.wx1[i0..i0 + n], &self.wx1[i0 - 1..i0 - 1 + n]);
        let (wy, wy_up) = (&self.wy1[i0..i0 + n], &self.wy1[i0 - w..i0 - w + n]);
        let grad = &mut grad[..n];
        for k in 0..n {
            let (r_right, d_right) = rho.value_derivative(right[k] - centre[k]);
            let d_left = rho.derivative(centre[k] - left[k]);
            let (r_down, d_down) = rho.value_derivative(down[k] - centre[k]);
            let d_up = rho.derivative(centre[k] - up[k]);
            let mut v = 0.0;
            v += l1 * wx[k] * r_right;
            v += l1 * wy[k] * r_down;
            let mut g = 0.0;
            g -= l1 * wx[k] * d_right;
            g += l1 * wx_left[k] * d_left;
            g -= l1 * wy[k] * d_down;
            g += l1 * wy_up[k] * d_up;
            val[k] = v;
            grad[k] = g;
        }
    }

    /// IRLS diagonal of the second-order stencils of one channel at pixel (x, y): Σ over the
    /// stencils touching it of λ₂ w ρ'(d)/d times the squared stencil coefficient (4 at the
    /// centre, 1 at either end). The first-order part is exact as a Laplacian (`Curvature`).
    #[inline]
    fn second_order_diagonal(&self, c: &[f32], w: usize, h: usize, x: usize, y: usize) -> f32 {
        let i = y * w + x;
        let rho = &self.penalty;
        let l2 = self.lambda2;
        let mut d = 0.0;
        let second = |j: usize, step: usize, wt: &[f32]| wt[j] * rho.irls_weight_at_least(c[j - step] - 2.0 * c[j] + c[j + step], PRECOND_DIFF);
        if x >= 1 && x + 1 < w {
            d += 4.0 * l2 * second(i, 1, &self.wx2);
        }
        if x >= 2 {
            d += l2 * second(i - 1, 1, &self.wx2);
        }
        if x + 2 < w {
            d += l2 * second(i + 1, 1, &self.wx2);
        }
        if y >= 1 && y + 1 < h {
            d += 4.0 * l2 * second(i, w, &self.wy2);
        }
        if y >= 2 {
            d += l2 * second(i - w, w, &self.wy2);
        }
        if y + 2 < h {
            d += l2 * second(i + w, w, &self.wy2);
        }
        d
    }
}

impl Term for Smoothness {
    fn name(&self) -> &'static str {
        "smoothness"
    }

    fn eval(&self, level: &Level, flow: &Flow, grad: &mut Flow) -> f64 {
        let (w, h) = (level.width(), level.height());
        let scale = 1.0 / (w * h) as f64;
        let (u, v) = (flow.u(), flow.v());
        let s = scale as f32;
        sum_rows(grad, |y, gu, gv| {
            let mut acc = 0.0f64;
            let at = |x: usize, acc: &mut f64, gu: &mut [f32], gv: &mut [f32]| {
                let (vu, du) = self.pixel(u, w, h, x, y);
                let (vv, dv) = self.pixel(v, w, h, x, y);
                *acc += (vu + vv) as f64;
                gu[x] += s * du;
                gv[x] += s * dv;
            };
            if self.lambda2 != 0.0 || y == 0 || y + 1 >= h || w < 3 {
                (0..w).for_each(|x| at(x, &mut acc, gu, gv));
                return acc;
            }
            // Interior of an interior row: every neighbour exists, so the stencil runs without
            // branches (and vectorises); the sums keep `pixel`'s order, so the value is the same
            // to the bit.
            at(0, &mut acc, gu, gv);
            let mut x0 = 1;
            while x0 + 1 < w {
                let n = RUN.min(w - 1 - x0);
                let (mut vu, mut du, mut vv, mut dv) = ([0.0f32; RUN], [0.0f32; RUN], [0.0f32; RUN], [0.0f32; RUN]);
                self.first_order_run(u, w, y * w + x0, &mut vu[..n], &mut du[..n]);
                self.first_order_run(v, w, y * w + x0, &mut vv[..n], &mut dv[..n]);
                for k in 0..n {
                    acc += (vu[k] + vv[k]) as f64;
                }
                for (g, d) in gu[x0..x0 + n].iter_mut().zip(&du[..n]) {
                    *g += s * d;
                }
                for (g, d) in gv[x0..x0 + n].iter_mut().zip(&dv[..n]) {
                    *g += s * d;
                }
                x0 += n;
            }
            at(w - 1, &mut acc, gu, gv);
            acc
        }) * scale
    }

    /// First order: edge weights s λ₁ w₁ ρ'(d)/d of the differences d (IRLS, floored at
    /// `PRECOND_DIFF`); second order: its diagonal.
    fn curvature(&self, level: &Level, flow: &Flow, c: &mut Curvature) {
        let (w, h) = (level.width(), level.height());
        let n = w * h;
        let s = 1.0 / n as f32;
        let (rho, l1) = (&self.penalty, self.lambda1);
        for (p, ch) in [flow.u(), flow.v()].into_iter().enumerate() {
            let o = p * n;
            let (ex, ey, dg) = (&mut c.wx.data[o..o + n], &mut c.wy.data[o..o + n], &mut c.diag.data[o..o + n]);
            // One loop per kind of edge, so that the border tests leave the pixel loops (which
            // then vectorise); each entry gets the same additions as pixel by pixel.
            ex.par_chunks_mut(w).zip(ey.par_chunks_mut(w)).zip(dg.par_chunks_mut(w)).enumerate().for_each(|(y, ((ex, ey), dg))| {
                let row = y * w;
                for x in 0..w.saturating_sub(1) {
                    let i = row + x;
                    ex[x] += s * l1 * self.wx1[i] * rho.irls_weight_at_least(ch[i + 1] - ch[i], PRECOND_DIFF);
                }
                if y + 1 < h {
                    for x in 0..w {
                        let i = row + x;
                        ey[x] += s * l1 * self.wy1[i] * rho.irls_weight_at_least(ch[i + w] - ch[i], PRECOND_DIFF);
                    }
                }
                if self.lambda2 > 0.0 {
                    for (x, d) in dg.iter_mut().enumerate() {
                        *d += s * self.second_order_diagonal(ch, w, h, x, y);
                    }
                }
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::check;

    /// Both paths: first + second order (per pixel) and first order alone (the branch-free runs).
    #[test]
    fn gradient_matches_finite_differences() {
        for (smooth2, seed, path) in [(0.3, 14, "1st+2nd order"), (0.0, 15, "1st order, branch-free runs")] {
            let p = EnergyParams { smooth1: 0.7, smooth2, smooth_penalty: Charbonnier::new(0.1, 0.5), ..Default::default() };
            let err = check::term_gradient_error(&|l| Box::new(Smoothness::new(l, &p)), seed);
            println!("smoothness ({path}): relative gradient error {err:.2e}");
            assert!(err < 1e-3, "relative error {err}");
        }
    }

    /// First order alone takes the branch-free runs: their value and gradient equal `pixel`'s at
    /// every pixel, to the bit, on a level wide enough for several runs per row (64 + 64 + 20
    /// interior pixels).
    #[test]
    fn first_order_runs_match_the_pixel_stencil() {
        let p = EnergyParams { smooth1: 0.7, smooth2: 0.0, smooth_penalty: Charbonnier::new(0.1, 0.5), ..Default::default() };
        let mut rng = data_synth::rng::Rng::new(6);
        let (w, h) = (150, 7);
        let f = check::random_frame(&mut rng, w, h);
        let level = Level::new(&f, &f);
        let t = Smoothness::new(&level, &p);
        let flow = check::random_flow(&mut rng, w, h, 2.0);
        let mut grad = Flow::zeros(w, h);
        let value = t.eval(&level, &flow, &mut grad);
        let s = 1.0 / (w * h) as f64;
        let (mut want, mut want_u, mut want_v) = (0.0f64, vec![0.0f32; w * h], vec![0.0f32; w * h]);
        for y in 0..h {
            let mut row = 0.0f64;
            for x in 0..w {
                let ((vu, du), (vv, dv)) = (t.pixel(flow.u(), w, h, x, y), t.pixel(flow.v(), w, h, x, y));
                row += (vu + vv) as f64;
                want_u[y * w + x] += s as f32 * du;
                want_v[y * w + x] += s as f32 * dv;
            }
            want += row;
        }
        assert_eq!(value.to_bits(), (want * s).to_bits());
        assert!(grad.u().iter().zip(&want_u).chain(grad.v().iter().zip(&want_v)).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn constant_flow_costs_only_the_epsilon_floor() {
        let mut rng = data_synth::rng::Rng::new(3);
        let f = check::random_frame(&mut rng, 9, 8);
        let level = Level::new(&f, &f);
        let p = EnergyParams { smooth2: 0.5, ..Default::default() };
        let t = Smoothness::new(&level, &p);
        let mut g = Flow::zeros(9, 8);
        let flat = Flow::constant(9, 8, 2.0, -1.0);
        let e0 = t.eval(&level, &flat, &mut g);
        assert!(g.data.iter().all(|x| x.abs() < 1e-6));
        let mut bumpy = flat.clone();
        bumpy.data[20] += 1.0;
        assert!(t.eval(&level, &bumpy, &mut g) > e0);
    }
}
