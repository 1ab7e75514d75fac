//! Bilinear resizing of a flow, vectors rescaled with the size: the same resampling as
//! [`crate::flow::Flow::resized`] between the solver's levels (pixel centres aligned,
//! x_src = (x + ½)·w/W − ½, clamped to the frame), and its adjoint for the backward pass.

use crate::net::tensor::{data, data_mut, Tensor};
use crate::plane::Plane;
use crate::warp;

/// Resizes `flow` (2×h×w) to 2×H×W; u is multiplied by W/w and v by H/h.
pub fn upsample_flow(flow: &Tensor, height: usize, width: usize) -> Tensor {
    let (c, h, w) = flow.dim();
    assert_eq!(c, 2, "a flow has two channels");
    let mut out = Tensor::zeros((2, height, width));
    let src = data(flow);
    // Divided by the source/destination ratio, exactly as Flow::resized does.
    let ratios = [w as f32 / width as f32, h as f32 / height as f32];
    for (k, dst) in data_mut(&mut out).chunks_mut(height * width).enumerate() {
        let plane = Plane::from_vec(w, h, src[k * h * w..(k + 1) * h * w].to_vec());
        warp::resample(&plane, width, height, dst);
        dst.iter_mut().for_each(|v| *v /= ratios[k]);
    }
    out
}

/// The taps (i0, i1, weight of i1) of output coordinate `o` of `dst` samples over `src` samples:
/// the clamping rule of [`warp::sample`].
#[inline]
fn taps(o: usize, src: usize, dst: usize) -> (usize, usize, f32) {
    if src == 1 {
        return (0, 0, 0.0);
    }
    let s = (o as f32 + 0.5) * (src as f32 / dst as f32) - 0.5;
    let c = s.clamp(0.0, (src - 1) as f32);
    let i0 = (c as usize).min(src - 2);
    (i0, i0 + 1, c - i0 as f32)
}

/// ∂L/∂flow (2×h×w) from ∂L/∂out (2×H×W): the transpose of [`upsample_flow`].
pub fn upsample_flow_backward(g: &Tensor, h: usize, w: usize) -> Tensor {
    let (_, height, width) = g.dim();
    let scales = [1.0 / (w as f32 / width as f32), 1.0 / (h as f32 / height as f32)];
    let xt: Vec<_> = (0..width).map(|x| taps(x, w, width)).collect();
    let gs = data(g);
    let mut out = Tensor::zeros((2, h, w));
    for (k, dst) in data_mut(&mut out).chunks_mut(h * w).enumerate() {
        for y in 0..height {
            let (y0, y1, fy) = taps(y, h, height);
            let row = &gs[(k * height + y) * width..][..width];
            for (x, &gv) in row.iter().enumerate() {
                let (x0, x1, fx) = xt[x];
                let gv = gv * scales[k];
                dst[y0 * w + x0] += gv * (1.0 - fx) * (1.0 - fy);
                dst[y0 * w + x1] += gv * fx * (1.0 - fy);
                dst[y1 * w + x0] += gv * (1.0 - fx) * fy;
                dst[y1 * w + x1] += gv * fx * fy;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flow::Flow;
    use crate::net::gradcheck::check;

    #[test]
    fn agrees_with_the_solvers_flow_resize() {
        let flow = Tensor::from_shape_fn((2, 5, 7), |(k, y, x)| (k as f32 + 1.0) * (x as f32 * 0.3 - y as f32 * 0.7));
        let up = upsample_flow(&flow, 11, 16);
        let f = Flow::from_vec(7, 5, data(&flow).to_vec()).resized(16, 11);
        assert_eq!(data(&up), &f.data[..]);
    }

    #[test]
    fn backward_is_the_adjoint() {
        for &(h, w, hh, ww) in &[(5, 7, 10, 14), (4, 6, 29, 45), (6, 6, 3, 4)] {
            let err = check(8, &[(2, h, w)], 0, &|_, xs| upsample_flow(xs[0], hh, ww), &|_, xs, g, _| vec![upsample_flow_backward(g, xs[0].dim().1, xs[0].dim().2)]);
            println!("upsample {h}x{w} -> {hh}x{ww}: relative gradient error {err:.2e}");
            assert!(err < 1e-4, "{err:.2e}");
        }
    }
}
