//! A coarse grid for segmenting large frames: every s-th pixel of each s-th row. The flow is
//! sampled, not averaged (an average across a motion boundary belongs to neither motion), and
//! expressed in grid units, x_g = x/s and v_g = v/s, so the grid is a frame of its own.
//!
//! Points map by S = diag(s, s, 1): x = S x_g. From x'ᵀ F x = x'_gᵀ (S F S) x_g, a grid
//! F_g = S F S is F = S⁻¹ F_g S⁻¹ at full resolution, and distances on the grid are 1/s of the
//! full ones. With N_g ≈ N/s² nodes and boundaries L/s edges long, the energy
//!   Σ_p min(d_S, cap) + β Σ w_pq [l_p ≠ l_q] + h·#motions
//! keeps its balance when cap, the gains per pixel and h per labelled pixel shrink by s, and
//! β by s² (data ≈ N d/s³ against boundaries ≈ β_g L/s).

use super::SegmentParams;
use crate::flow::Flow;
use crate::plane::Plane;
use crate::pyramid::gaussian_blur;
use nalgebra::Matrix3;

/// The grid step for a frame of `pixels`: the smallest s with pixels / s² ≤ `max_pixels`.
pub fn stride(pixels: usize, max_pixels: usize) -> usize {
    let mut s = 1;
    while pixels > max_pixels.max(1) * s * s {
        s += 1;
    }
    s
}

/// The full-resolution index of node gi of a grid gw nodes wide, stride s, over a frame w wide.
fn full_index(gi: usize, gw: usize, s: usize, w: usize) -> usize {
    (gi / gw) * s * w + (gi % gw) * s
}

/// The grid of a frame.
pub struct Grid {
    pub stride: usize,
    /// Full-resolution width and height.
    width: usize,
    height: usize,
    /// The flow at the grid's pixels, in grid units.
    pub flow: Flow,
    pub visible: Vec<f32>,
    /// The first frame, blurred by σ = s/2 against aliasing, at the grid's pixels.
    pub image: Plane,
}

impl Grid {
    pub fn new(flow: &Flow, visible: &[f32], image: &Plane, stride: usize) -> Grid {
        let (w, h, s) = (flow.width, flow.height, stride);
        let (gw, gh) = (w.div_ceil(s), h.div_ceil(s));
        let at = |gi: usize| full_index(gi, gw, s, w);
        let inv = 1.0 / s as f32;
        let mut data = vec![0.0f32; 2 * gw * gh];
        for gi in 0..gw * gh {
            data[gi] = flow.u()[at(gi)] * inv;
            data[gw * gh + gi] = flow.v()[at(gi)] * inv;
        }
        let blurred = gaussian_blur(image, 0.5 * s as f32);
        Grid {
            stride,
            width: w,
            height: h,
            flow: Flow::from_vec(gw, gh, data),
            visible: (0..gw * gh).map(|gi| visible[at(gi)]).collect(),
            image: Plane::from_vec(gw, gh, (0..gw * gh).map(|gi| blurred.data[at(gi)]).collect()),
        }
    }

    /// The settings that give the grid's energy the full frame's balance (see the module).
    pub fn params(&self, p: &SegmentParams) -> SegmentParams {
        let s = self.stride as f64;
        SegmentParams { cap_px: p.cap_px / s, motion_gain: p.motion_gain / s, motion_cost: p.motion_cost / s, boundary: p.boundary / (s * s), interior_px: p.interior_px / s, ..p.clone() }
    }

    /// A grid F at full resolution, F = S⁻¹ F_g S⁻¹, rescaled to unit norm.
    pub fn to_full(&self, f: &Matrix3<f64>) -> Matrix3<f64> {
        let inv = 1.0 / self.stride as f64;
        let si = Matrix3::new(inv, 0.0, 0.0, 0.0, inv, 0.0, 0.0, 0.0, 1.0);
        let full = si * f * si;
        full / full.norm().max(f64::MIN_POSITIVE)
    }

    /// The full-resolution index of grid node `gi`.
    pub fn full_index(&self, gi: usize) -> usize {
        full_index(gi, self.flow.width, self.stride, self.width)
    }

    /// Grid labels at full resolution: each pixel takes its nearest node's.
    pub fn upsample(&self, labels: &[u8]) -> Vec<u8> {
        let (s, gw, gh) = (self.stride, self.flow.width, self.flow.height);
        let node = |x: usize, n: usize| ((x + s / 2) / s).min(n - 1);
        (0..self.width * self.height).map(|i| labels[node(i / self.width, gh) * gw + node(i % self.width, gw)]).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::epipolar::sampson::residual;

    #[test]
    fn stride_keeps_the_grid_within_the_budget() {
        assert_eq!(stride(256 * 192, 100_000), 1);
        assert_eq!(stride(100_000, 100_000), 1);
        assert_eq!(stride(100_001, 100_000), 2);
        assert_eq!(stride(1241 * 376, 100_000), 3);
        assert_eq!(stride(7, 0), 3);
    }

    /// The grid's flow and the rescaled F describe the same correspondences: a residual on the
    /// grid is the full-resolution one over s.
    #[test]
    fn grid_distances_are_full_distances_over_the_stride() {
        let (w, h, s) = (41, 29, 3);
        let mut flow = Flow::zeros(w, h);
        for i in 0..w * h {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            flow.data[i] = 0.7 + 0.05 * x - 0.02 * y;
            flow.data[w * h + i] = -0.4 + 0.03 * y + 0.01 * x;
        }
        let image = Plane::from_vec(w, h, (0..w * h).map(|i| (i % 7) as f32 / 7.0).collect());
        let g = Grid::new(&flow, &vec![1.0; w * h], &image, s);
        assert_eq!((g.flow.width, g.flow.height), (14, 10));
        let fg = Matrix3::new(0.1, -0.7, 0.3, 0.6, 0.05, -0.2, -0.25, 0.4, 0.02);
        let f = g.to_full(&fg);
        let scale = {
            let si = Matrix3::new(1.0 / s as f64, 0.0, 0.0, 0.0, 1.0 / s as f64, 0.0, 0.0, 0.0, 1.0);
            (si * fg * si).norm()
        };
        for gi in [0, 5, 17, 60, 139] {
            let (gx, gy) = ((gi % 14) as f64, (gi / 14) as f64);
            let rg = residual(&fg, gx, gy, gx + g.flow.u()[gi] as f64, gy + g.flow.v()[gi] as f64).0;
            let i = g.full_index(gi);
            assert_eq!(i, (gi / 14) * s * w + (gi % 14) * s);
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            let r = residual(&f, x, y, x + flow.u()[i] as f64, y + flow.v()[i] as f64).0;
            // The Sampson distance does not depend on F's scale.
            assert!((r - s as f64 * rg).abs() < 1e-6 * (1.0 + r.abs()), "node {gi}: {r} against {s} × {rg} (F scale {scale})");
        }
        let up = g.upsample(&(0..140).map(|k| k as u8).collect::<Vec<_>>());
        assert_eq!(up[0], 0);
        assert_eq!(up[w + 1], 0); // (1, 1) is nearest node (0, 0)
        assert_eq!(up[2 * w + 2], 15); // (2, 2) rounds to node (1, 1)
        assert_eq!(up[w * h - 1], 139);
    }
}
