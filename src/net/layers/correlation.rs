//! The cost volume: correlation of the first frame's features with the (warped) second frame's
//! over a square search window of radius r,
//!   c[d, y, x] = (1/C) Σ_ch f1[ch, y, x] · f2[ch, y + dy, x + dx],  d = (dy + r)(2r + 1) + (dx + r),
//! with f2 zero outside the frame. Backward:
//!   ∂f1[ch, y, x] = (1/C) Σ_d g[d, y, x] f2[ch, y + dy, x + dx],
//!   ∂f2[ch, y + dy, x + dx] += (1/C) g[d, y, x] f1[ch, y, x].
//! Both passes run along rows of x, so the inner loops are contiguous.

use crate::net::tensor::{data, data_mut, Tensor};
use rayon::prelude::*;

/// The displacement (dx, dy) of window cell d (row-major over the (2r+1)² window), shared with
/// the soft-argmax, which must read the cost volume in the same layout.
#[inline]
pub fn window_offset(d: usize, r: usize) -> (isize, isize) {
    let side = 2 * r + 1;
    ((d % side) as isize - r as isize, (d / side) as isize - r as isize)
}

/// Indices i of [0, n) for which i + shift also lies in [0, n).
#[inline]
fn valid(shift: isize, n: usize) -> std::ops::Range<usize> {
    let lo = (-shift).max(0) as usize;
    let hi = (n as isize - shift).clamp(0, n as isize) as usize;
    lo.min(hi)..hi
}

/// The cost volume of `f1` against `f2` (same shape) with search radius `r`.
pub fn correlation(f1: &Tensor, f2: &Tensor, r: usize) -> Tensor {
    assert_eq!(f1.dim(), f2.dim(), "correlated features differ in shape");
    let (c, h, w) = f1.dim();
    let side = 2 * r + 1;
    let (a, b) = (data(f1), data(f2));
    let norm = 1.0 / c as f32;
    let mut out = Tensor::zeros((side * side, h, w));
    // One task per output plane d: every write of a task lands in its own plane.
    data_mut(&mut out).par_chunks_mut(h * w).enumerate().for_each(|(d, plane)| {
        let (dx, dy) = window_offset(d, r);
        let xs = valid(dx, w);
        if xs.is_empty() {
            return; // the shift leaves the frame: the plane stays zero
        }
        let x2 = (xs.start as isize + dx) as usize;
        for y in valid(dy, h) {
            let y2 = (y as isize + dy) as usize;
            let row = &mut plane[y * w..(y + 1) * w];
            for ch in 0..c {
                let r1 = &a[(ch * h + y) * w..][..w];
                let r2 = &b[(ch * h + y2) * w..][..w];
                for ((o, &p), &q) in row[xs.clone()].iter_mut().zip(&r1[xs.clone()]).zip(&r2[x2..]) {
                    *o += p * q;
                }
            }
            row.iter_mut().for_each(|v| *v *= norm);
        }
    });
    out
}

/// (∂L/∂f1, ∂L/∂f2) from ∂L/∂c.
pub fn correlation_backward(f1: &Tensor, f2: &Tensor, r: usize, g: &Tensor) -> (Tensor, Tensor) {
    let (c, h, w) = f1.dim();
    let side = 2 * r + 1;
    let (a, b, gs) = (data(f1), data(f2), data(g));
    let norm = 1.0 / c as f32;
    let mut g1 = Tensor::zeros((c, h, w));
    let mut g2 = Tensor::zeros((c, h, w));
    // One task per channel: both gradients of channel ch depend on channel ch only.
    data_mut(&mut g1).par_chunks_mut(h * w).zip(data_mut(&mut g2).par_chunks_mut(h * w)).enumerate().for_each(|(ch, (p1, p2))| {
        let (a, b) = (&a[ch * h * w..][..h * w], &b[ch * h * w..][..h * w]);
        for d in 0..side * side {
            let (dx, dy) = window_offset(d, r);
            let xs = valid(dx, w);
            for y in valid(dy, h) {
                let y2 = (y as isize + dy) as usize;
                let grow = &gs[(d * h + y) * w..][..w];
                for x in xs.clone() {
                    let x2 = (x as isize + dx) as usize;
                    let gv = grow[x] * norm;
                    p1[y * w + x] += gv * b[y2 * w + x2];
                    p2[y2 * w + x2] += gv * a[y * w + x];
                }
            }
        }
    });
    (g1, g2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::gradcheck::{check, random_tensor};
    use data_synth::rng::Rng;

    #[test]
    fn peaks_at_the_true_shift() {
        // f2 is f1 shifted by (dx, dy) = (2, -1): the cost volume must peak at that offset.
        let mut rng = Rng::new(4);
        let f1 = random_tensor(&mut rng, (8, 12, 14));
        let mut f2 = Tensor::zeros((8, 12, 14));
        for c in 0..8 {
            for y in 0..12 {
                for x in 0..14 {
                    let (xs, ys) = (x as isize - 2, y as isize + 1);
                    if xs >= 0 && ys < 12 {
                        f2[[c, y, x]] = f1[[c, ys as usize, xs as usize]];
                    }
                }
            }
        }
        let cv = correlation(&f1, &f2, 3);
        let (y, x) = (5, 6);
        let best = (0..49).max_by(|&i, &j| cv[[i, y, x]].total_cmp(&cv[[j, y, x]])).unwrap();
        assert_eq!(((best / 7) as isize - 3, (best % 7) as isize - 3), (-1, 2));
    }

    #[test]
    fn gradients_match_finite_differences() {
        let err = check(
            6,
            &[(3, 6, 7), (3, 6, 7)],
            0,
            &|_, xs| correlation(xs[0], xs[1], 2),
            &|_, xs, g, _| {
                let (a, b) = correlation_backward(xs[0], xs[1], 2, g);
                vec![a, b]
            },
        );
        println!("correlation r=2: relative gradient error {err:.2e}");
        assert!(err < 1e-3, "{err:.2e}");
    }
}
