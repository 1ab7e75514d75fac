//! One patch's inverse search (Kroeger et al., "Fast Optical Flow using Dense Inverse Search",
//! ECCV 2016, Sec. 2.1): the displacement u of a P×P patch T of the first frame that lowers the
//! mean-normalised SSD
//!   E(u) = Σ_x [(I₂(x + u) − Ī₂) − (T(x) − T̄)]²,
//! by inverse-compositional Gauss–Newton. The template's zero-mean gradients G(x) = ∇T(x) − ∇T̄
//! and H = Σ G Gᵀ are computed once; each step warps the second frame at the current u, takes the
//! residual r(x), and moves u ← u − H⁻¹ Σ G r. Mean normalisation makes the patch blind to a
//! brightness offset between the frames (and keeps G consistent with it).

use crate::plane::Plane;
use crate::warp;

/// Side of a patch, in pixels.
pub const PATCH: usize = 8;
const N: usize = PATCH * PATCH;

/// Smallest determinant of H relative to its squared trace: below it the patch is an edge, and
/// steps along the unobservable direction are noise.
const MIN_CONDITION: f64 = 1e-6;

/// Least RMS gradient (intensity per pixel, intensities in [0, 1]) of a patch to be searched: a
/// grey level per pixel. Below it H is rounding noise, and H⁻¹ turns that into steps of many
/// pixels.
const MIN_GRADIENT: f64 = 1.0 / 255.0;

/// A template patch of the first frame, ready for the search.
pub struct Template {
    x0: usize,
    y0: usize,
    /// T(x) − T̄.
    values: [f32; N],
    /// Zero-mean gradients.
    gx: [f32; N],
    gy: [f32; N],
    /// H⁻¹ (symmetric: [a, b; b, c]); None for a flat patch or an edge.
    h_inv: Option<[f64; 3]>,
    /// Σ (T(x) − T̄)².
    contrast: f64,
}

impl Template {
    /// The patch with top-left (x0, y0) of `image`, whose gradients are `gx`, `gy`.
    pub fn new(image: &Plane, gx: &Plane, gy: &Plane, x0: usize, y0: usize) -> Self {
        let (mut values, mut tx, mut ty) = ([0.0f32; N], [0.0f32; N], [0.0f32; N]);
        for j in 0..PATCH {
            let row = (y0 + j) * image.width + x0;
            values[j * PATCH..][..PATCH].copy_from_slice(&image.data[row..row + PATCH]);
            tx[j * PATCH..][..PATCH].copy_from_slice(&gx.data[row..row + PATCH]);
            ty[j * PATCH..][..PATCH].copy_from_slice(&gy.data[row..row + PATCH]);
        }
        for a in [&mut values, &mut tx, &mut ty] {
            let mean = a.iter().map(|&v| v as f64).sum::<f64>() / N as f64;
            a.iter_mut().for_each(|v| *v -= mean as f32);
        }
        let (mut hxx, mut hxy, mut hyy) = (0.0f64, 0.0f64, 0.0f64);
        for (&a, &b) in tx.iter().zip(&ty) {
            let (a, b) = (a as f64, b as f64);
            hxx += a * a;
            hxy += a * b;
            hyy += b * b;
        }
        let (det, trace) = (hxx * hyy - hxy * hxy, hxx + hyy);
        let textured = trace > N as f64 * MIN_GRADIENT * MIN_GRADIENT;
        let h_inv = (textured && det > MIN_CONDITION * trace * trace).then(|| [hyy / det, -hxy / det, hxx / det]);
        let contrast = values.iter().map(|&v| v as f64 * v as f64).sum();
        Template { x0, y0, values, gx: tx, gy: ty, h_inv, contrast }
    }

    /// Mean-normalised SSD of the patch displaced by (u, v) in `second` (bilinear, clamped at the
    /// border), with the residuals r(x) in `r`.
    fn residuals(&self, second: &Plane, u: f32, v: f32, r: &mut [f32; N]) -> f64 {
        let mut mean = 0.0f64;
        for j in 0..PATCH {
            for i in 0..PATCH {
                let s = warp::sample(second, (self.x0 + i) as f32 + u, (self.y0 + j) as f32 + v).value;
                r[j * PATCH + i] = s;
                mean += s as f64;
            }
        }
        let mean = (mean / N as f64) as f32;
        let mut ssd = 0.0f64;
        for (rk, &t) in r.iter_mut().zip(&self.values) {
            *rk = *rk - mean - t;
            ssd += (*rk as f64) * (*rk as f64);
        }
        ssd
    }

    /// Σ (T(x) − T̄)²: the cost of a match that explains none of the patch's contrast, the scale
    /// its costs are judged on.
    pub fn contrast(&self) -> f64 {
        self.contrast
    }

    /// Whether the patch is descended (it has texture in both directions).
    pub fn textured(&self) -> bool {
        self.h_inv.is_some()
    }

    /// The mean-normalised SSD at (u, v).
    pub fn cost(&self, second: &Plane, u: f32, v: f32) -> f64 {
        self.residuals(second, u, v, &mut [0.0; N])
    }

    /// Gauss–Newton steps from `start`, at most `iterations`, until the cost stops falling (the
    /// step that found it so is kept, as in OpenCV's DIS); a flat patch or an edge stays at
    /// `start`.
    pub fn descend(&self, second: &Plane, start: (f32, f32), iterations: usize) -> (f32, f32) {
        let Some([a, b, c]) = self.h_inv else { return start };
        let (mut u, mut v) = start;
        let mut r = [0.0f32; N];
        let mut previous = f64::INFINITY;
        for _ in 0..iterations {
            let cost = self.residuals(second, u, v, &mut r);
            let (mut bx, mut by) = (0.0f64, 0.0f64);
            for ((&gx, &gy), &rk) in self.gx.iter().zip(&self.gy).zip(&r) {
                bx += gx as f64 * rk as f64;
                by += gy as f64 * rk as f64;
            }
            u -= (a * bx + b * by) as f32;
            v -= (b * bx + c * by) as f32;
            if cost >= previous {
                break;
            }
            previous = cost;
        }
        (u, v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth texture; frame 2 is frame 1 shifted by a sub-pixel amount plus a brightness offset.
    fn frames(du: f32, dv: f32, offset: f32) -> (Plane, Plane) {
        let (w, h) = (40, 32);
        let f = |x: f32, y: f32| 0.5 + 0.2 * (0.31 * x).sin() * (0.23 * y).cos() + 0.1 * (0.17 * x + 0.29 * y).sin();
        let a = Plane::from_vec(w, h, (0..w * h).map(|i| f((i % w) as f32, (i / w) as f32)).collect());
        let b = Plane::from_vec(w, h, (0..w * h).map(|i| f((i % w) as f32 - du, (i / w) as f32 - dv) + offset).collect());
        (a, b)
    }

    /// The descent recovers a shift of a textured patch to a tenth of a pixel whatever the
    /// brightness offset, and lowers its cost a hundredfold. (Not to a hundredth of a pixel: the
    /// bilinear interpolation of the second frame biases the sub-pixel estimate, by 0.07 px on
    /// this texture; the solver that refines the result interpolates bicubically.)
    #[test]
    fn recovers_a_subpixel_shift_under_a_brightness_offset() {
        for (du, dv, offset) in [(1.3f32, -0.6f32, 0.0f32), (-2.2, 1.7, 0.1)] {
            let (a, b) = frames(du, dv, offset);
            let (gx, gy) = crate::pyramid::gradients(&a);
            let t = Template::new(&a, &gx, &gy, 16, 12);
            let (u, v) = t.descend(&b, (0.0, 0.0), 30);
            let (start, end) = (t.cost(&b, 0.0, 0.0), t.cost(&b, u, v));
            println!("shift ({du}, {dv}), offset {offset}: found ({u:.4}, {v:.4}), cost {start:.3e} → {end:.3e}");
            assert!((u - du).abs() < 0.1 && (v - dv).abs() < 0.1, "({u}, {v}) against ({du}, {dv})");
            assert!(end < 1e-2 * start, "{end} against {start}");
        }
    }

    /// A flat patch is not searched: the start comes back unchanged.
    #[test]
    fn a_flat_patch_keeps_its_start() {
        let a = Plane::from_vec(20, 20, vec![0.5; 400]);
        let (gx, gy) = crate::pyramid::gradients(&a);
        let t = Template::new(&a, &gx, &gy, 4, 4);
        assert_eq!(t.descend(&a, (0.7, -0.2), 10), (0.7, -0.2));
    }
}
