//! 2-D convolution by im2col and one GEMM.
//!
//! `y[o, p] = b[o] + Σ_{c,ky,kx} W[o, c, ky, kx] · x[c, s·py + ky − pad, s·px + kx − pad]`
//! (zero outside the input). With the patch matrix X_col (cin·k² × Ho·Wo):
//!   forward   Y = W·X_col + b,
//!   backward  ∂W += ∂Y·X_colᵀ,  ∂b += Σ_p ∂Y[·, p],  ∂X_col = Wᵀ·∂Y, then col2im (the adjoint of
//!   im2col) scatters ∂X_col back onto ∂x.

use crate::net::gemm::matmul;
use crate::net::tensor::{data, data_mut, Tensor};
use rayon::prelude::*;
use std::ops::Range;

/// A k×k convolution with zero padding k/2, stride 1 or 2, and its slice of the parameters.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Conv {
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Kernel side (odd).
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Offset of the weights (cout × cin·k², row-major) in the parameter vector; the cout biases follow.
    pub offset: usize,
}

/// Largest patch matrix [`Conv::infer`] builds at once, in floats (16 MB).
const PATCH_LIMIT: usize = 1 << 22;

/// What the backward pass needs from the forward pass.
#[derive(Clone, Debug, Default)]
pub struct ConvCache {
    /// The patch matrix.
    pub cols: Vec<f32>,
    /// Input shape.
    pub input: (usize, usize, usize),
}

impl Conv {
    /// A convolution whose parameters start at `offset`.
    pub fn new(cin: usize, cout: usize, k: usize, stride: usize, offset: usize) -> Self {
        assert!(k % 2 == 1 && stride >= 1);
        Conv { cin, cout, k, stride, offset }
    }

    /// Number of parameters (weights and biases).
    pub fn len(&self) -> usize {
        self.cout * self.cin * self.k * self.k + self.cout
    }

    /// Whether the layer has no parameters (never: kept for clippy's len/is_empty pairing).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Range of the weights in the parameter vector.
    pub fn weights(&self) -> Range<usize> {
        self.offset..self.offset + self.cout * self.cin * self.k * self.k
    }

    /// Range of the biases in the parameter vector.
    pub fn biases(&self) -> Range<usize> {
        let w = self.weights();
        w.end..w.end + self.cout
    }

    /// Output side for an input side: ⌊(n + 2·pad − k)/s⌋ + 1 = ⌈n/s⌉ for k = 3, s ≤ 2.
    pub fn out_side(&self, n: usize) -> usize {
        (n + 2 * (self.k / 2) - self.k) / self.stride + 1
    }

    /// The patch matrix of output rows `rows`: (cin·k·k) × (|rows|·wo).
    fn im2col(&self, x: &Tensor, rows: Range<usize>, cols: &mut Vec<f32>) {
        let (c, h, w) = x.dim();
        assert_eq!(c, self.cin, "convolution expects {} input channels, got {c}", self.cin);
        let wo = self.out_side(w);
        let (k, s, pad) = (self.k, self.stride, (self.k / 2) as isize);
        let xs = data(x);
        let band = rows.len() * wo;
        // Every entry is written below (the zeros of the padding included), so a reused buffer
        // is only resized, not cleared first.
        cols.resize(c * k * k * band, 0.0);
        cols.par_chunks_mut(band).enumerate().for_each(|(row, out)| {
            let (ch, ky, kx) = (row / (k * k), (row / k) % k, row % k);
            let plane = &xs[ch * h * w..(ch + 1) * h * w];
            // The outputs whose tap ix = s·ox + kx − pad lies inside the row: ox ∈ [lo, hi).
            let lo = ((pad - kx as isize).max(0) as usize).div_ceil(s).min(wo);
            let hi = ((w as isize + pad - kx as isize).max(0) as usize).div_ceil(s).clamp(lo, wo);
            for (j, oy) in rows.clone().enumerate() {
                let iy = (oy * s + ky) as isize - pad;
                let dst = &mut out[j * wo..(j + 1) * wo];
                if iy < 0 || iy >= h as isize {
                    dst.fill(0.0);
                    continue;
                }
                let src = &plane[iy as usize * w..(iy as usize + 1) * w];
                dst[..lo].fill(0.0);
                dst[hi..].fill(0.0);
                if hi == lo {
                    continue;
                }
                // Output lo's tap, inside the row by the choice of lo (s·lo + kx ≥ pad).
                let taps = &src[lo * s + kx - pad as usize..];
                if s == 1 {
                    dst[lo..hi].copy_from_slice(&taps[..hi - lo]);
                } else {
                    for (d, &v) in dst[lo..hi].iter_mut().zip(taps.iter().step_by(s)) {
                        *d = v;
                    }
                }
            }
        });
    }

    /// y = conv(x); the patch matrix is left in `cache` for [`Conv::backward`].
    pub fn forward(&self, params: &[f32], x: &Tensor, cache: &mut ConvCache) -> Tensor {
        let (_, h, w) = x.dim();
        let (ho, wo) = (self.out_side(h), self.out_side(w));
        self.im2col(x, 0..ho, &mut cache.cols);
        cache.input = x.dim();
        let mut y = Tensor::zeros((self.cout, ho, wo));
        self.apply_patches(params, &cache.cols, data_mut(&mut y));
        y
    }

    /// out (cout × n) = W · cols + b, for a patch matrix `cols` of n columns.
    fn apply_patches(&self, params: &[f32], cols: &[f32], out: &mut [f32]) {
        let n = out.len() / self.cout;
        out.par_chunks_mut(n).zip(params[self.biases()].par_iter()).for_each(|(row, &bias)| row.fill(bias));
        matmul(out, &params[self.weights()], cols, self.cout, n, self.cin * self.k * self.k, false, false, true);
    }

    /// y = conv(x) without keeping the patch matrix, built a band of output rows at a time so
    /// that it stays under `PATCH_LIMIT` floats: at full resolution the whole matrix of a 3×3
    /// convolution of 12 channels is 108 floats per output pixel, which made the network's
    /// inference, not the solver, the peak of `refine`'s memory. Each output element is the same
    /// dot product over cin·k·k as in [`Conv::forward`].
    pub fn infer(&self, params: &[f32], x: &Tensor, scratch: &mut Vec<f32>) -> Tensor {
        let (_, h, w) = x.dim();
        let (ho, wo) = (self.out_side(h), self.out_side(w));
        let kk = self.cin * self.k * self.k;
        let band_rows = (PATCH_LIMIT / (kk * wo).max(1)).clamp(1, ho.max(1));
        let mut y = Tensor::zeros((self.cout, ho, wo));
        let mut out = Vec::new();
        for r0 in (0..ho).step_by(band_rows) {
            let rows = r0..(r0 + band_rows).min(ho);
            let n = rows.len() * wo;
            self.im2col(x, rows.clone(), scratch);
            out.resize(self.cout * n, 0.0);
            self.apply_patches(params, scratch, &mut out);
            let ys = data_mut(&mut y);
            for (ch, band) in out.chunks(n).enumerate() {
                ys[ch * ho * wo + r0 * wo..ch * ho * wo + r0 * wo + n].copy_from_slice(band);
            }
        }
        y
    }

    /// Given ∂L/∂y, adds ∂L/∂W and ∂L/∂b into `grads` (the whole parameter vector's gradient) and
    /// returns ∂L/∂x.
    pub fn backward(&self, params: &[f32], cache: &ConvCache, gy: &Tensor, grads: &mut [f32]) -> Tensor {
        let (c, h, w) = cache.input;
        let (_, ho, wo) = gy.dim();
        let (k, s, pad) = (self.k, self.stride, (self.k / 2) as isize);
        let kk = self.cin * k * k;
        let g = data(gy);
        matmul(&mut grads[self.weights()], g, &cache.cols, self.cout, kk, ho * wo, false, true, true);
        let gb = self.biases();
        grads[gb].par_iter_mut().zip(g.par_chunks(ho * wo)).for_each(|(b, row)| *b += row.iter().map(|&x| x as f64).sum::<f64>() as f32);
        let mut gcols = vec![0.0f32; kk * ho * wo];
        matmul(&mut gcols, &params[self.weights()], g, kk, ho * wo, self.cout, true, false, false);
        // col2im: each input channel gathers from its own k² rows of the patch matrix only.
        let mut gx = Tensor::zeros((c, h, w));
        data_mut(&mut gx).par_chunks_mut(h * w).enumerate().for_each(|(ch, plane)| {
            for ky in 0..k {
                for kx in 0..k {
                    let row = &gcols[((ch * k + ky) * k + kx) * ho * wo..][..ho * wo];
                    for oy in 0..ho {
                        let iy = (oy * s + ky) as isize - pad;
                        if iy < 0 || iy >= h as isize {
                            continue;
                        }
                        let dst = &mut plane[iy as usize * w..(iy as usize + 1) * w];
                        for ox in 0..wo {
                            let ix = (ox * s + kx) as isize - pad;
                            if ix >= 0 && ix < w as isize {
                                dst[ix as usize] += row[oy * wo + ox];
                            }
                        }
                    }
                }
            }
        });
        gx
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::gradcheck::{check, random_tensor};
    use data_synth::rng::Rng;

    #[test]
    fn matches_a_direct_convolution() {
        let mut rng = Rng::new(1);
        // Sides down to 1, so that a tap row can be all padding, and kernels of 1, 3 and 5.
        for (stride, k, (h, w)) in [(1, 3, (7, 6)), (2, 3, (7, 6)), (1, 3, (1, 1)), (2, 3, (2, 5)), (2, 5, (5, 1)), (1, 5, (3, 8)), (2, 1, (4, 7))] {
            let conv = Conv::new(3, 4, k, stride, 0);
            let params: Vec<f32> = (0..conv.len()).map(|_| rng.uniform_in(-1.0, 1.0) as f32).collect();
            let x = random_tensor(&mut rng, (3, h, w));
            let y = conv.forward(&params, &x, &mut ConvCache::default());
            assert_eq!(y.dim(), (4, conv.out_side(h), conv.out_side(w)));
            // Inference builds the same patches a band of rows at a time, into a reused buffer.
            let mut scratch = vec![f32::NAN; 3];
            assert_eq!(conv.infer(&params, &x, &mut scratch), y, "stride {stride}, k {k}, {h}x{w}");
            let pad = (k / 2) as isize;
            for o in 0..4 {
                for py in 0..y.dim().1 {
                    for px in 0..y.dim().2 {
                        let mut s = params[conv.biases()][o] as f64;
                        for c in 0..3 {
                            for ky in 0..k {
                                for kx in 0..k {
                                    let (iy, ix) = ((py * stride + ky) as isize - pad, (px * stride + kx) as isize - pad);
                                    if iy >= 0 && ix >= 0 && iy < h as isize && ix < w as isize {
                                        s += params[((o * 3 + c) * k + ky) * k + kx] as f64 * x[[c, iy as usize, ix as usize]] as f64;
                                    }
                                }
                            }
                        }
                        assert!((y[[o, py, px]] as f64 - s).abs() < 1e-5, "stride {stride}, k {k}, {h}x{w}");
                    }
                }
            }
        }
    }

    #[test]
    fn gradients_match_finite_differences() {
        for stride in [1, 2] {
            let conv = Conv::new(3, 5, 3, stride, 0);
            let err = check(
                11 + stride as u64,
                &[(3, 9, 8)],
                conv.len(),
                &|p, xs| conv.forward(p, xs[0], &mut ConvCache::default()),
                &|p, xs, gy, gp| {
                    let mut cache = ConvCache::default();
                    conv.forward(p, xs[0], &mut cache);
                    vec![conv.backward(p, &cache, gy, gp)]
                },
            );
            println!("conv 3x3 stride {stride}: relative gradient error {err:.2e}");
            assert!(err < 1e-3, "conv stride {stride}: {err:.2e}");
        }
    }
}
