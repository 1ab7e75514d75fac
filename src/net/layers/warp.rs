//! Backward warping of a feature map by a flow, with the project's one bilinear sampler
//! ([`crate::warp::Stencil`]): `w[ch, p] = f[ch](p + V(p))`, zero where p + V(p) leaves the frame.
//! Backward: `∂V(p) = Σ_ch g[ch, p] ∇f[ch](p + V(p))` (the sampler's exact derivative), and ∂f is
//! g scattered onto the four taps with the bilinear weights.

use crate::net::tensor::{data, data_mut, Tensor};
use crate::warp::Stencil;
use rayon::prelude::*;

/// The stencils of one warp, kept for the backward pass.
#[derive(Clone, Debug, Default)]
pub struct WarpCache {
    stencils: Vec<Option<Stencil>>,
}

/// Warps `f` (C×H×W) by `flow` (2×H×W, u then v, in pixels).
pub fn warp(f: &Tensor, flow: &Tensor, cache: &mut WarpCache) -> Tensor {
    let (c, h, w) = f.dim();
    assert_eq!(flow.dim(), (2, h, w), "flow and features differ in size");
    assert!(w >= 2 && h >= 2, "features of {w}x{h} are too small to warp");
    let fl = data(flow);
    let (u, v) = fl.split_at(h * w);
    cache.stencils.clear();
    cache.stencils.resize(h * w, None);
    cache.stencils.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, s) in row.iter_mut().enumerate() {
            let i = y * w + x;
            *s = Stencil::locate(w, h, x as f32 + u[i], y as f32 + v[i]);
        }
    });
    let src = data(f);
    let mut out = Tensor::zeros((c, h, w));
    data_mut(&mut out).par_chunks_mut(h * w).enumerate().for_each(|(ch, plane)| {
        let p = &src[ch * h * w..][..h * w];
        for (o, s) in plane.iter_mut().zip(&cache.stencils) {
            if let Some(s) = s {
                *o = s.sample(p).0;
            }
        }
    });
    out
}

/// (∂L/∂f, ∂L/∂flow) from ∂L/∂w.
pub fn warp_backward(f: &Tensor, cache: &WarpCache, g: &Tensor) -> (Tensor, Tensor) {
    let (c, h, w) = f.dim();
    let (src, gs) = (data(f), data(g));
    let mut gf = Tensor::zeros((c, h, w));
    data_mut(&mut gf).par_chunks_mut(h * w).enumerate().for_each(|(ch, plane)| {
        let gp = &gs[ch * h * w..][..h * w];
        for (s, &gv) in cache.stencils.iter().zip(gp) {
            if let Some(s) = s {
                let (i, j) = (s.index, s.index + s.stride);
                plane[i] += gv * (1.0 - s.fx) * (1.0 - s.fy);
                plane[i + 1] += gv * s.fx * (1.0 - s.fy);
                plane[j] += gv * (1.0 - s.fx) * s.fy;
                plane[j + 1] += gv * s.fx * s.fy;
            }
        }
    });
    let mut gflow = Tensor::zeros((2, h, w));
    let (gu, gv) = data_mut(&mut gflow).split_at_mut(h * w);
    gu.par_chunks_mut(w).zip(gv.par_chunks_mut(w)).enumerate().for_each(|(y, (ru, rv))| {
        for x in 0..w {
            let i = y * w + x;
            if let Some(s) = &cache.stencils[i] {
                let (mut a, mut b) = (0.0f32, 0.0f32);
                for ch in 0..c {
                    let (_, dx, dy) = s.sample(&src[ch * h * w..][..h * w]);
                    let gval = gs[ch * h * w + i];
                    a += gval * dx;
                    b += gval * dy;
                }
                ru[x] = a;
                rv[x] = b;
            }
        }
    });
    (gf, gflow)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::gradcheck::check_with;

    #[test]
    fn integer_shift_moves_the_features() {
        let f = Tensor::from_shape_fn((2, 5, 6), |(c, y, x)| (c * 100 + y * 10 + x) as f32);
        let flow = Tensor::from_shape_fn((2, 5, 6), |(k, _, _)| if k == 0 { 1.0 } else { 2.0 });
        let out = warp(&f, &flow, &mut WarpCache::default());
        assert_eq!(out[[1, 1, 2]], f[[1, 3, 3]]);
        assert_eq!(out[[0, 4, 0]], 0.0, "outside the frame warps to zero");
    }

    #[test]
    fn gradients_match_finite_differences() {
        // Flow vectors of up to ±1.5 px whose targets stay 0.1 px off the grid lines (kinks of
        // the bilinear sampler) and inside the frame.
        let prepare = |xs: &mut [Tensor]| {
            let (h, w) = (xs[0].dim().1, xs[0].dim().2);
            let fl = &mut xs[1];
            for k in 0..2 {
                for y in 0..h {
                    for x in 0..w {
                        let base = if k == 0 { x } else { y } as f32;
                        let size = if k == 0 { w } else { h } as f32;
                        let mut t = (base + 1.5 * fl[[k, y, x]]).clamp(0.2, size - 1.2);
                        let frac = t - t.floor();
                        if !(0.1..=0.9).contains(&frac) {
                            t = t.floor() + 0.5;
                        }
                        fl[[k, y, x]] = t - base;
                    }
                }
            }
        };
        let err = check_with(
            7,
            &[(3, 6, 7), (2, 6, 7)],
            0,
            &prepare,
            &|_, xs| warp(xs[0], xs[1], &mut WarpCache::default()),
            &|_, xs, g, _| {
                let mut cache = WarpCache::default();
                warp(xs[0], xs[1], &mut cache);
                let (a, b) = warp_backward(xs[0], &cache, g);
                vec![a, b]
            },
        );
        println!("feature warp: relative gradient error {err:.2e}");
        assert!(err < 1e-3, "{err:.2e}");
    }
}
