//! Finite-difference check of a layer's backward pass, shared by every layer's tests.
//!
//! The layer is wrapped in the scalar L = Σ r ⊙ y with a fixed random r (sums in f64). Every
//! parameter and every input element is perturbed in turn; central differences
//! D(h) = (L(θ + h e_j) − L(θ − h e_j)) / 2h are Richardson-extrapolated, (4·D(h/2) − D(h))/3, with
//! h = 1e-2, and compared with the backward pass as ‖g − g_fd‖₂ / ‖g_fd‖₂. The layers compute in
//! f32, so the error floor is f32 rounding (about 1e-5 here), not truncation.

use super::tensor::{data, Tensor};
use data_synth::rng::Rng;

/// A tensor of uniform values in [−1, 1].
pub fn random_tensor(rng: &mut Rng, shape: (usize, usize, usize)) -> Tensor {
    Tensor::from_shape_fn(shape, |_| rng.uniform_in(-1.0, 1.0) as f32)
}

/// Forward pass of a layer under test: (parameters, inputs) → output.
pub type Forward<'a> = &'a dyn Fn(&[f32], &[&Tensor]) -> Tensor;
/// Backward pass of a layer under test: (parameters, inputs, ∂L/∂y, ∂L/∂θ to add into) → ∂L/∂inputs.
pub type Backward<'a> = &'a dyn Fn(&[f32], &[&Tensor], &Tensor, &mut [f32]) -> Vec<Tensor>;

fn loss(y: &Tensor, r: &Tensor) -> f64 {
    data(y).iter().zip(data(r)).map(|(&a, &b)| a as f64 * b as f64).sum()
}

/// Relative gradient error of a layer over random parameters (`n_params`) and random inputs of
/// `shapes`; `prepare` may move the inputs away from the layer's kinks.
pub fn check_with(seed: u64, shapes: &[(usize, usize, usize)], n_params: usize, prepare: &dyn Fn(&mut [Tensor]), forward: Forward, backward: Backward) -> f64 {
    let mut rng = Rng::new(seed);
    let mut params: Vec<f32> = (0..n_params).map(|_| rng.uniform_in(-0.5, 0.5) as f32).collect();
    let mut inputs: Vec<Tensor> = shapes.iter().map(|&s| random_tensor(&mut rng, s)).collect();
    prepare(&mut inputs);
    let refs: Vec<&Tensor> = inputs.iter().collect();
    let y = forward(&params, &refs);
    let r = random_tensor(&mut rng, y.dim());
    let mut gp = vec![0.0f32; n_params];
    let gx = backward(&params, &refs, &r, &mut gp);
    assert_eq!(gx.len(), inputs.len());
    let h = 1e-2f32;
    let (mut num, mut den) = (0.0f64, 0.0f64);
    let mut compare = |analytic: f32, fd: f64| {
        num += (analytic as f64 - fd).powi(2);
        den += fd * fd;
    };
    let richardson = |d: &mut dyn FnMut(f32) -> f64| (4.0 * d(0.5 * h) - d(h)) / 3.0;
    for j in 0..n_params {
        let fd = richardson(&mut |step| {
            let x0 = params[j];
            params[j] = x0 + step;
            let lp = loss(&forward(&params, &refs), &r);
            params[j] = x0 - step;
            let lm = loss(&forward(&params, &refs), &r);
            params[j] = x0;
            (lp - lm) / ((x0 + step) as f64 - (x0 - step) as f64)
        });
        compare(gp[j], fd);
    }
    for (i, g) in gx.iter().enumerate() {
        assert_eq!(g.dim(), inputs[i].dim(), "gradient of input {i} has the wrong shape");
        for j in 0..g.len() {
            let fd = richardson(&mut |step| {
                let mut probe = inputs.clone();
                let x0 = probe[i].as_slice().unwrap()[j];
                probe[i].as_slice_mut().unwrap()[j] = x0 + step;
                let lp = loss(&forward(&params, &probe.iter().collect::<Vec<_>>()), &r);
                probe[i].as_slice_mut().unwrap()[j] = x0 - step;
                let lm = loss(&forward(&params, &probe.iter().collect::<Vec<_>>()), &r);
                (lp - lm) / ((x0 + step) as f64 - (x0 - step) as f64)
            });
            compare(data(g)[j], fd);
        }
    }
    assert!(den > 0.0, "gradient is identically zero: the check would be vacuous");
    (num / den).sqrt()
}

/// [`check_with`] without input preparation.
pub fn check(seed: u64, shapes: &[(usize, usize, usize)], n_params: usize, forward: Forward, backward: Backward) -> f64 {
    check_with(seed, shapes, n_params, &|_| {}, forward, backward)
}
