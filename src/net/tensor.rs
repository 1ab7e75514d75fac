//! Activations are channel-major `C × H × W` f32 arrays (one sample; a batch is a list of them).

use ndarray::{s, Array3, Axis};

/// One activation: channels × rows × columns, standard (row-major) layout.
pub type Tensor = Array3<f32>;

/// The contiguous data of a tensor in standard layout.
#[inline]
pub fn data(t: &Tensor) -> &[f32] {
    t.as_slice().expect("tensors are kept in standard layout")
}

/// The contiguous data of a tensor in standard layout, mutable.
#[inline]
pub fn data_mut(t: &mut Tensor) -> &mut [f32] {
    t.as_slice_mut().expect("tensors are kept in standard layout")
}

/// (channels, height, width).
#[inline]
pub fn shape(t: &Tensor) -> (usize, usize, usize) {
    t.dim()
}

/// Channels of `parts` stacked in order (all of the same height and width).
pub fn concat(parts: &[&Tensor]) -> Tensor {
    let views: Vec<_> = parts.iter().map(|t| t.view()).collect();
    ndarray::concatenate(Axis(0), &views).expect("concatenated tensors share height and width")
}

/// Splits `t` along the channels into pieces of `sizes` channels (the adjoint of [`concat()`]).
pub fn split(t: &Tensor, sizes: &[usize]) -> Vec<Tensor> {
    let mut start = 0;
    sizes
        .iter()
        .map(|&n| {
            let part = t.slice(s![start..start + n, .., ..]).to_owned();
            start += n;
            part
        })
        .collect()
}

/// `a += b`, elementwise.
pub fn add_into(a: &mut Tensor, b: &Tensor) {
    *a += b;
}
