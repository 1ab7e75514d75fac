//! Soft census (ternary) constancy, robust to illumination change (Zabih & Woodfill 1994; the
//! differentiable form of Meister et al., UnFlow, 2018, used by the paper):
//!
//!   t_k(x)   = T(I(x + o_k) − I(x)),  T(d) = 255d / √(0.81 + (255d)²)   (I in [0, 1]),
//!   S(x)     = Σ_k h(t¹_k(x) − t²_k(x)),  h(z) = z² / (0.1 + z²)         (soft Hamming),
//!   E_C      = w/|Ω_v| Σ_x o(x)·in(x) ρ(S(x)),
//!
//! over the (2r+1)² − 1 offsets o_k of the window that stay inside the image, where t² is the
//! transform of the *warped* second frame I₂ʷ(x) = I₂(x + V(x)). With
//! B_k(x) = w/|Ω_v| o·in ρ'(S(x)) h'(z_k(x)) (−T'(d²_k(x))), the gradient with respect to the
//! warped image is G(y) = Σ_k [B_k(y − o_k) − B_k(y)] and ∂E/∂V(y) = G(y) ∇I₂(y + V(y)).

use super::penalty::Charbonnier;
use super::{sum_rows, Level, Term};
use crate::flow::Flow;
use crate::warp::Warped;
use rayon::prelude::*;

/// Intensity scale of the ternary transform (it was designed for 8-bit intensities).
const SCALE: f32 = 255.0;
/// Softness of the ternary transform, 0.9² (UnFlow).
const TERNARY_EPS: f32 = 0.81;
/// Softness of the Hamming distance (UnFlow).
const HAMMING_EPS: f32 = 0.1;

/// T(d) and T'(d) of the soft ternary transform.
#[inline]
pub fn ternary(d: f32) -> (f32, f32) {
    let s = SCALE * d;
    let q = TERNARY_EPS + s * s;
    let r = 1.0 / q.sqrt();
    (s * r, SCALE * TERNARY_EPS * r * r * r)
}

/// h(z) and h'(z) of the soft Hamming distance.
#[inline]
fn hamming(z: f32) -> (f32, f32) {
    let q = HAMMING_EPS + z * z;
    (z * z / q, 2.0 * HAMMING_EPS * z / (q * q))
}

/// Whether (x, y) lies in a `w × h` image.
#[inline]
fn inside((w, h): (usize, usize), x: isize, y: isize) -> bool {
    x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h
}

/// The soft-census term.
pub struct Census {
    weight: f32,
    penalty: Charbonnier,
    offsets: Vec<(isize, isize)>,
}

impl Census {
    /// A term with the given weight, window radius (3 → 7×7) and penalty on S.
    pub fn new(weight: f32, radius: usize, penalty: Charbonnier) -> Self {
        let r = radius as isize;
        let offsets = (-r..=r).flat_map(|dy| (-r..=r).map(move |dx| (dx, dy))).filter(|&o| o != (0, 0)).collect();
        Census { weight, penalty, offsets }
    }

    /// S(x) of pixel (x, y): the soft Hamming distance between the first frame's census and the
    /// warped second frame's, over the window's offsets inside the image.
    #[inline]
    fn distance(&self, (w, h): (usize, usize), i1: &[f32], i2: &[f32], x: usize, y: usize) -> f32 {
        let i = y * w + x;
        let mut s = 0.0f32;
        for &(dx, dy) in &self.offsets {
            let (xn, yn) = (x as isize + dx, y as isize + dy);
            if !inside((w, h), xn, yn) {
                continue;
            }
            let j = yn as usize * w + xn as usize;
            let (t1, _) = ternary(i1[j] - i1[i]);
            let (t2, _) = ternary(i2[j] - i2[i]);
            s += hamming(t1 - t2).0;
        }
        s
    }
}

impl Term for Census {
    fn name(&self) -> &'static str {
        "census"
    }

    fn eval(&self, level: &Level, flow: &Flow, grad: &mut Flow) -> f64 {
        let (w, h) = (level.width(), level.height());
        let i1 = &level.first.image.data;
        let warped = Warped::new(&level.second.image, flow);
        let i2 = &warped.value;
        let scale = self.weight as f64 / level.visible_count;

        // Pass 1: S(x), the energy, and A(x) = scale·o·in·ρ'(S(x)).
        let mut a = vec![0.0f32; w * h];
        let parts: Vec<f64> = a
            .par_chunks_mut(w)
            .enumerate()
            .map(|(y, arow)| {
                let mut acc = 0.0f64;
                for x in 0..w {
                    let i = y * w + x;
                    let m = level.visible[i] * warped.inside[i];
                    if m == 0.0 {
                        continue;
                    }
                    let s = self.distance((w, h), i1, i2, x, y);
                    let (rv, rd) = self.penalty.value_derivative(s);
                    acc += (m * rv) as f64;
                    arow[x] = scale as f32 * m * rd;
                }
                acc
            })
            .collect();
        let value: f64 = parts.iter().sum::<f64>() * scale;

        // B_k(x): ∂E/∂d²_k(x), where d²_k(x) = I₂ʷ(x + o_k) − I₂ʷ(x).
        let b = |i: usize, j: usize| -> f32 {
            let ai = a[i];
            if ai == 0.0 {
                return 0.0;
            }
            let (t1, _) = ternary(i1[j] - i1[i]);
            let (t2, dt2) = ternary(i2[j] - i2[i]);
            let (_, dh) = hamming(t1 - t2);
            -ai * dh * dt2
        };

        // Pass 2: G(y) = Σ_k [B_k(y − o_k) − B_k(y)], then the chain rule through the warp.
        sum_rows(grad, |y, gu, gv| {
            for x in 0..w {
                let i = y * w + x;
                let mut g = 0.0f32;
                for &(dx, dy) in &self.offsets {
                    let (xn, yn) = (x as isize + dx, y as isize + dy);
                    if inside((w, h), xn, yn) {
                        g -= b(i, yn as usize * w + xn as usize);
                    }
                    let (xp, yp) = (x as isize - dx, y as isize - dy);
                    if inside((w, h), xp, yp) {
                        g += b(yp as usize * w + xp as usize, i);
                    }
                }
                gu[x] += g * warped.du[i];
                gv[x] += g * warped.dv[i];
            }
            0.0
        });
        value
    }

    /// A pixel's cost is ρ(S) of its own window, warped by the whole flow: S depends on the
    /// neighbours' vectors too, so a fusion that takes pixels from several flows prices the
    /// pixels at a seam by each candidate's own neighbourhood. Summed over the pixels it is the
    /// term's value.
    fn add_pixel_costs(&self, level: &Level, flow: &Flow, costs: &mut [f32]) {
        let (w, h) = (level.width(), level.height());
        let i1 = &level.first.image.data;
        let warped = Warped::new(&level.second.image, flow);
        let scale = (self.weight as f64 / level.visible_count) as f32;
        costs.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            for (x, c) in row.iter_mut().enumerate() {
                let i = y * w + x;
                let m = level.visible[i] * warped.inside[i];
                if m != 0.0 {
                    *c += scale * m * self.penalty.value_derivative(self.distance((w, h), i1, &warped.value, x, y)).0;
                }
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::check;

    #[test]
    fn ternary_derivative() {
        for &d in &[-0.2f32, -0.003, 0.0, 0.001, 0.05] {
            let hh = 1e-5f32;
            let fd = (ternary(d + hh).0 as f64 - ternary(d - hh).0 as f64) / (2.0 * hh as f64);
            let an = ternary(d).1 as f64;
            assert!((an - fd).abs() < 2e-2 * (1.0 + an.abs()), "{d}: {an} vs {fd}");
        }
    }

    /// Each pixel's cost sums to the term's value (f32 costs against the f64 sum: a relative
    /// 1e-5), with occluded pixels and targets outside the frame.
    #[test]
    fn pixel_costs_sum_to_the_value() {
        for radius in [1, 3] {
            let (sum, value, occluded_free) = check::pixel_costs_check(&Census::new(0.7, radius, Charbonnier::new(0.01, 0.45)), 13);
            assert!(value > 0.0 && (sum - value).abs() <= 1e-5 * value, "radius {radius}: {sum} against {value}");
            assert!(occluded_free, "an occluded pixel has a cost");
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        for radius in [1, 3] {
            let err = check::term_gradient_error(&|_| Box::new(Census::new(1.0, radius, Charbonnier::new(0.01, 0.45))), 13);
            println!("census r={radius}: relative gradient error {err:.2e}");
            assert!(err < 1e-3, "relative error {err}");
        }
    }
}
