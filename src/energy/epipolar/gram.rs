//! The epipolar vectors h_i = vec(x'_i x_iᵀ) (paper Eq. 4, column-major, so x'ᵀFx = vec(F)ᵀh) of
//! the normalised correspondences, their scaled Gram matrix M = Σ w_i h_i h_iᵀ / Σ w_i (9×9, built
//! without ever forming the 9×N matrix H), and the chain rule from ∂L/∂h_i to the flow.

use super::normalize::Similarity;
use crate::energy::{sum_rows, Frame, Level, Term};
use crate::flow::Flow;
use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;

/// 9×9.
pub type Matrix9 = SMatrix<f64, 9, 9>;
/// 9-vector.
pub type Vector9 = SVector<f64, 9>;

/// The fixed part of the correspondences within a stage: normalisations and weights.
#[derive(Clone, Debug)]
pub struct Correspondences {
    /// Normalisation of the first frame's pixels.
    pub t1: Similarity,
    /// Normalisation of the targets.
    pub t2: Similarity,
    /// Per-pixel weights (visible and in frame at the start of the stage).
    pub w: Vec<f32>,
    /// Σ w.
    pub w_sum: f64,
}

/// Gradient magnitude (intensity in [0, 1] per pixel) at which a pixel counts half in a fit of F.
pub const TEXTURE_G0: f32 = 0.03;

/// h = vec(x' xᵀ) for normalised x = (a, b), x' = (c, d).
#[inline]
pub fn h(a: f64, b: f64, c: f64, d: f64) -> Vector9 {
    Vector9::from_column_slice(&[c * a, d * a, a, c * b, d * b, b, c, d, 1.0])
}

impl Correspondences {
    /// Fixes weights (`visible` × target inside the frame) and normalisations at `flow`.
    pub fn new(flow: &Flow, visible: &[f32]) -> Self {
        let (w, hgt) = (flow.width as f64, flow.height as f64);
        let (u, v) = (flow.u(), flow.v());
        let wts: Vec<f32> = (0..flow.pixels())
            .map(|i| {
                let (x, y) = ((i % flow.width) as f64 + u[i] as f64, (i / flow.width) as f64 + v[i] as f64);
                let inside = x >= 0.0 && y >= 0.0 && x <= w - 1.0 && y <= hgt - 1.0;
                if inside { visible[i] } else { 0.0 }
            })
            .collect();
        let (t1, t2) = super::normalize::for_flow(flow, &wts);
        let w_sum = wts.iter().map(|&x| x as f64).sum();
        Correspondences { t1, t2, w: wts, w_sum }
    }

    /// The same correspondences with each weight also multiplied by the texture confidence
    /// |∇I|²/(|∇I|² + g₀²) of `first` (g₀ = [`TEXTURE_G0`]): where the image is flat the flow is
    /// only what smoothness filled in, and fitting F to it pulls the epipole off (KITTI 2012:
    /// 0.485 → 0.480 px from level 0.5 on, 0.757 → 0.488 on every level). The normalisations stay.
    pub fn with_texture(&self, first: &Frame) -> Self {
        let (gx, gy) = (&first.gx.data, &first.gy.data);
        let w: Vec<f32> = self.w.iter().zip(gx.iter().zip(gy)).map(|(&w, (&a, &b))| {
            let g2 = a * a + b * b;
            w * g2 / (g2 + TEXTURE_G0 * TEXTURE_G0)
        }).collect();
        let w_sum = w.iter().map(|&x| x as f64).sum();
        Correspondences { t1: self.t1, t2: self.t2, w, w_sum }
    }

    /// Normalised (x, x') of pixel i under `flow`.
    #[inline]
    pub fn points(&self, flow: &Flow, i: usize) -> (f64, f64, f64, f64) {
        let (x, y) = ((i % flow.width) as f64, (i / flow.width) as f64);
        let (a, b) = self.t1.apply(x, y);
        let (c, d) = self.t2.apply(x + flow.u()[i] as f64, y + flow.v()[i] as f64);
        (a, b, c, d)
    }

    /// M = Σ w_i h_i h_iᵀ / Σ w_i (zero if no weight), summed row by row in a fixed order.
    pub fn gram(&self, flow: &Flow) -> Matrix9 {
        self.gram_with(flow, &self.w)
    }

    /// M with other weights `w` (e.g. robust reweighting), normalised by their sum.
    pub fn gram_with(&self, flow: &Flow, w: &[f32]) -> Matrix9 {
        let w_sum: f64 = w.iter().map(|&x| x as f64).sum();
        if w_sum <= 0.0 {
            return Matrix9::zeros();
        }
        let width = flow.width;
        let parts: Vec<Matrix9> = (0..flow.height)
            .into_par_iter()
            .map(|y| {
                let mut m = Matrix9::zeros();
                for i in y * width..(y + 1) * width {
                    let wi = w[i] as f64;
                    if wi > 0.0 {
                        let (a, b, c, d) = self.points(flow, i);
                        let hv = h(a, b, c, d);
                        m.syger(wi, &hv, &hv, 1.0);
                    }
                }
                m
            })
            .collect();
        let mut m = Matrix9::zeros();
        for p in &parts {
            m += p;
        }
        m.fill_upper_triangle_with_lower_triangle();
        m / w_sum
    }

    /// Adds Σ_i coef·(w_i/Σw)·(G h_i)ᵀ ∂h_i/∂v_i into `grad`: the flow gradient of a loss whose
    /// derivative with respect to h_i is coef·(w_i/Σw)·G h_i.
    pub fn add_gradient(&self, flow: &Flow, g: &Matrix9, coef: f64, grad: &mut Flow) {
        if self.w_sum <= 0.0 {
            return;
        }
        let width = flow.width;
        let k = coef / self.w_sum * self.t2.s;
        sum_rows(grad, |y, gu, gv| {
            for x in 0..width {
                let i = y * width + x;
                let wi = self.w[i] as f64;
                if wi == 0.0 {
                    continue;
                }
                let (a, b, c, d) = self.points(flow, i);
                let gh = g * h(a, b, c, d);
                // ∂h/∂c = (a, 0, 0, b, 0, 0, 1, 0, 0), ∂h/∂d = (0, a, 0, 0, b, 0, 0, 1, 0), ∂c/∂u = ∂d/∂v = s'.
                gu[x] += (k * wi * (gh[0] * a + gh[3] * b + gh[6])) as f32;
                gv[x] += (k * wi * (gh[1] * a + gh[4] * b + gh[7])) as f32;
            }
            0.0
        });
    }
}

/// A loss of the Gram matrix alone, L(M): its value and the G with ∂L/∂hᵢ = (wᵢ/Σw) G hᵢ.
pub type GramLoss = fn(&Matrix9, f64) -> (f64, Matrix9);

/// A term μ·L(M) for a loss of the Gram matrix (low-rank, subspace): the correspondences are fixed
/// at `restage`, every evaluation builds M and chains ∂L/∂hᵢ back to the flow.
pub struct GramTerm {
    name: &'static str,
    weight: f64,
    param: f64,
    loss: GramLoss,
    corr: Option<Correspondences>,
}

impl GramTerm {
    /// μ·loss(M, param), reported as `name`.
    pub fn new(name: &'static str, weight: f64, param: f64, loss: GramLoss) -> Self {
        GramTerm { name, weight, param, loss, corr: None }
    }
}

impl Term for GramTerm {
    fn name(&self) -> &'static str {
        self.name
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
        let (l, g) = (self.loss)(&corr.gram(flow), self.param);
        corr.add_gradient(flow, &g, self.weight, grad);
        self.weight * l
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    /// Flat pixels drop out of the fit, textured ones keep their weight in proportion to
    /// |∇I|²/(|∇I|² + g₀²); the normalisations do not move.
    #[test]
    fn texture_weights_drop_flat_pixels() {
        let (w, hgt) = (12, 6);
        // Left half flat, right half a ramp of slope 3 g₀ per pixel (|∇I|² = 9 g₀² → weight 0.9).
        let slope = 3.0 * TEXTURE_G0;
        let img = crate::plane::Plane::from_vec(w, hgt, (0..w * hgt).map(|i| 0.5 + slope * ((i % w) as f32 - 6.0).max(0.0)).collect());
        let frame = Frame::new(img);
        let flow = Flow::zeros(w, hgt);
        let corr = Correspondences::new(&flow, &vec![1.0; w * hgt]);
        let tex = corr.with_texture(&frame);
        assert_eq!((tex.t1, tex.t2), (corr.t1, corr.t2));
        for y in 0..hgt {
            assert_eq!(tex.w[y * w + 2], 0.0, "flat pixel keeps weight");
            let wi = tex.w[y * w + 9];
            assert!((wi - 0.9).abs() < 1e-3, "ramp pixel weight {wi}");
        }
        assert!((tex.w_sum - tex.w.iter().map(|&x| x as f64).sum::<f64>()).abs() < 1e-9);
    }

    #[test]
    fn h_is_vec_of_outer_product() {
        let f = Matrix3::new(0.1, -0.4, 0.3, 0.7, 0.2, -0.5, 0.9, 0.05, -0.2);
        let (x, xp) = (Vector3::new(0.3, -1.2, 1.0), Vector3::new(-0.7, 0.4, 1.0));
        let hv = h(x[0], x[1], xp[0], xp[1]);
        let fv = Vector9::from_column_slice(f.as_slice());
        assert!(((xp.transpose() * f * x)[0] - fv.dot(&hv)).abs() < 1e-12);
    }
}
