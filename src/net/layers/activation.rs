//! Leaky ReLU, y = max(x, a·x) with 0 < a ≤ 1 (PWC-Net uses a = 0.1), in place; its derivative is
//! read off the output's sign, so the backward pass needs no copy of the input.

use crate::net::tensor::{data, data_mut, Tensor};
use rayon::prelude::*;

/// y = max(x, a·x), in place.
pub fn leaky_relu(x: &mut Tensor, slope: f32) {
    data_mut(x).par_iter_mut().for_each(|v| {
        if *v < 0.0 {
            *v *= slope
        }
    });
}

/// ∂L/∂x from ∂L/∂y (in place in `g`) and the layer's output `y`.
pub fn leaky_relu_backward(y: &Tensor, g: &mut Tensor, slope: f32) {
    data_mut(g).par_iter_mut().zip(data(y).par_iter()).for_each(|(g, &y)| {
        if y < 0.0 {
            *g *= slope
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::gradcheck::check_with;

    #[test]
    fn gradient_matches_finite_differences() {
        // Inputs are kept at least 0.05 from the kink at 0, where the derivative jumps.
        let away = |xs: &mut [Tensor]| xs[0].mapv_inplace(|v| if v.abs() < 0.05 { v + 0.1f32.copysign(v) } else { v });
        let err = check_with(
            5,
            &[(3, 6, 5)],
            0,
            &away,
            &|_, xs| {
                let mut y = xs[0].clone();
                leaky_relu(&mut y, 0.1);
                y
            },
            &|_, xs, gy, _| {
                let mut y = xs[0].clone();
                leaky_relu(&mut y, 0.1);
                let mut g = gy.clone();
                leaky_relu_backward(&y, &mut g, 0.1);
                vec![g]
            },
        );
        println!("leaky ReLU: relative gradient error {err:.2e}");
        assert!(err < 1e-4, "{err:.2e}");
    }
}
