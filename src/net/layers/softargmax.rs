//! Soft-argmax of a cost volume: the expected displacement under a softmax over the search
//! window, a parameter-light flow estimate that is meaningful before any training (the cost
//! volume of even random features peaks at the true shift), which the decoder then corrects.
//!   p_d = exp(β c_d) / Σ_e exp(β c_e),   o = Σ_d p_d δ_d   (δ_d = (dx, dy) of window cell d)
//! Backward (per pixel): ∂o_k/∂c_d = β p_d (δ_{d,k} − o_k),  ∂o_k/∂β = Σ_d p_d c_d (δ_{d,k} − o_k).

use crate::net::layers::correlation::window_offset;
use crate::net::tensor::{data, data_mut, Tensor};
use rayon::prelude::*;

fn offsets(r: usize) -> Vec<(f32, f32)> {
    (0..(2 * r + 1) * (2 * r + 1)).map(|d| window_offset(d, r)).map(|(dx, dy)| (dx as f32, dy as f32)).collect()
}

/// The softmax over the window at pixel i (planes of n pixels), into `p` (max-shifted for range).
#[inline]
fn probabilities(cs: &[f32], n: usize, i: usize, beta: f32, p: &mut [f32]) {
    let m = (0..p.len()).map(|d| cs[d * n + i]).fold(f32::MIN, f32::max);
    let mut z = 0.0f32;
    for (d, q) in p.iter_mut().enumerate() {
        *q = (beta * (cs[d * n + i] - m)).exp();
        z += *q;
    }
    p.iter_mut().for_each(|v| *v /= z);
}

/// The expected displacement (2 × H × W) of cost volume `c` ((2r+1)² × H × W) at inverse temperature `beta`.
pub fn softargmax(c: &Tensor, r: usize, beta: f32) -> Tensor {
    let (dn, h, w) = c.dim();
    assert_eq!(dn, (2 * r + 1) * (2 * r + 1), "cost volume depth does not match the radius");
    let off = offsets(r);
    let cs = data(c);
    let n = h * w;
    let mut out = Tensor::zeros((2, h, w));
    let (ou, ov) = data_mut(&mut out).split_at_mut(n);
    ou.par_chunks_mut(w).zip(ov.par_chunks_mut(w)).enumerate().for_each(|(y, (ru, rv))| {
        let mut p = vec![0.0f32; dn];
        for x in 0..w {
            probabilities(cs, n, y * w + x, beta, &mut p);
            let (a, b) = p.iter().zip(&off).fold((0.0f32, 0.0f32), |(a, b), (&q, o)| (a + q * o.0, b + q * o.1));
            ru[x] = a;
            rv[x] = b;
        }
    });
    out
}

/// (∂L/∂c, ∂L/∂β) from ∂L/∂o.
pub fn softargmax_backward(c: &Tensor, r: usize, beta: f32, g: &Tensor) -> (Tensor, f64) {
    let (dn, h, w) = c.dim();
    let off = offsets(r);
    let n = h * w;
    let (cs, gs) = (data(c), data(g));
    let mut gc = Tensor::zeros((dn, h, w));
    // Rows of the output gradient are written through a per-row scratch, then scattered by plane.
    let rows: Vec<(Vec<f32>, f64)> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut row = vec![0.0f32; dn * w];
            let mut gb = 0.0f64;
            let mut p = vec![0.0f32; dn];
            for x in 0..w {
                let i = y * w + x;
                probabilities(cs, n, i, beta, &mut p);
                let (ou, ov) = p.iter().zip(&off).fold((0.0f32, 0.0f32), |(a, b), (&q, o)| (a + q * o.0, b + q * o.1));
                let (gu, gv) = (gs[i], gs[n + i]);
                for d in 0..dn {
                    let s = gu * (off[d].0 - ou) + gv * (off[d].1 - ov);
                    row[d * w + x] = beta * p[d] * s;
                    gb += (p[d] * cs[d * n + i] * s) as f64;
                }
            }
            (row, gb)
        })
        .collect();
    let mut gbeta = 0.0f64;
    let gcs = data_mut(&mut gc);
    for (y, (row, gb)) in rows.into_iter().enumerate() {
        gbeta += gb;
        for d in 0..dn {
            gcs[d * n + y * w..d * n + (y + 1) * w].copy_from_slice(&row[d * w..(d + 1) * w]);
        }
    }
    (gc, gbeta)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::gradcheck::check;

    #[test]
    fn a_sharp_peak_gives_its_displacement() {
        let mut c = Tensor::zeros((25, 3, 4));
        c[[2 * 5 + 4, 1, 2]] = 10.0; // (dx, dy) = (2, 0)
        let o = softargmax(&c, 2, 5.0);
        assert!((o[[0, 1, 2]] - 2.0).abs() < 1e-6 && o[[1, 1, 2]].abs() < 1e-6);
        assert!(o[[0, 0, 0]].abs() < 1e-6, "a flat volume has zero expected displacement");
    }

    #[test]
    fn gradients_match_finite_differences() {
        // β is the one parameter.
        let err = check(
            14,
            &[(9, 4, 5)],
            1,
            &|p, xs| softargmax(xs[0], 1, 2.0 + p[0]),
            &|p, xs, g, gp| {
                let (gc, gb) = softargmax_backward(xs[0], 1, 2.0 + p[0], g);
                gp[0] += gb as f32;
                vec![gc]
            },
        );
        println!("soft-argmax: relative gradient error {err:.2e}");
        assert!(err < 1e-3, "{err:.2e}");
    }
}
