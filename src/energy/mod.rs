//! The energy over a flow field at one pyramid level: a weighted list of terms behind one trait.
//!
//! E(V) = Σ_t E_t(V). Each term returns its (weighted) value and *adds* its gradient ∂E_t/∂V into a
//! buffer the caller owns, so the solver, the network's unsupervised training and the
//! finite-difference tests all call the same code.

pub mod census;
pub mod curvature;
pub mod epipolar;
pub mod gradient;
pub mod intensity;
pub mod occlusion;
pub mod params;
pub mod penalty;
mod photometric;
pub mod smoothness;

#[cfg(test)]
pub(crate) mod check;

use crate::flow::Flow;
use crate::plane::Plane;
use crate::pyramid;
use crate::warp::CubicPlanes;
use rayon::prelude::*;
use std::sync::OnceLock;

pub use curvature::Curvature;
pub use params::EnergyParams;

/// One frame at one pyramid level with the derivatives the terms need (computed once).
#[derive(Clone, Debug)]
pub struct Frame {
    /// Intensities in [0, 1].
    pub image: Plane,
    /// ∂I/∂x.
    pub gx: Plane,
    /// ∂I/∂y.
    pub gy: Plane,
    /// `image` laid out for bicubic sampling, made on first use.
    cubic_image: OnceLock<CubicPlanes<1>>,
    /// (`gx`, `gy`) laid out for bicubic sampling, made on first use.
    cubic_gradients: OnceLock<CubicPlanes<2>>,
    /// The data normalisation n(x) for the first ζ asked (see [`Frame::normalisation`]).
    normalisation: OnceLock<(f32, Vec<f32>)>,
}

impl Frame {
    /// Precomputes the derivatives of `image`.
    pub fn new(image: Plane) -> Self {
        let (gx, gy) = pyramid::gradients(&image);
        Frame { image, gx, gy, cubic_image: OnceLock::new(), cubic_gradients: OnceLock::new(), normalisation: OnceLock::new() }
    }

    /// The data normalisation n(x) = ζ/√(|∇I(x)|² + ζ²) of the photometric terms at every pixel,
    /// kept for the first ζ asked (the terms of one energy share it): a square root and a division
    /// per pixel and term that every evaluation would otherwise repeat. None for another ζ.
    pub fn normalisation(&self, zeta: f32) -> Option<&[f32]> {
        let (z, n) = self.normalisation.get_or_init(|| {
            let n = self.gx.data.par_iter().zip(&self.gy.data).map(|(&gx, &gy)| photometric::normalisation_of(gx, gy, zeta)).collect();
            (zeta, n)
        });
        (z.to_bits() == zeta.to_bits()).then_some(n.as_slice())
    }

    /// The image as the bicubic sampler reads it.
    pub fn cubic_image(&self) -> &CubicPlanes<1> {
        self.cubic_image.get_or_init(|| CubicPlanes::new([&self.image]))
    }

    /// The two derivative channels as the bicubic sampler reads them.
    pub fn cubic_gradients(&self) -> &CubicPlanes<2> {
        self.cubic_gradients.get_or_init(|| CubicPlanes::new([&self.gx, &self.gy]))
    }
}

/// What the terms see at one level for one direction: the reference frame (`first`), the frame
/// that is warped (`second`), and the non-occlusion mask, fixed within a warping stage.
#[derive(Clone, Debug)]
pub struct Level<'a> {
    /// Frame the flow starts in.
    pub first: &'a Frame,
    /// Frame the flow points into (sampled at x + V(x)).
    pub second: &'a Frame,
    /// 1 where the pixel is visible in both frames, 0 where the forward-backward check says occluded.
    pub visible: Vec<f32>,
    /// Σ visible, at least 1: the photometric terms are normalised by it (paper, Sec. 4).
    pub visible_count: f64,
    /// Size of this level relative to full resolution (1 at the finest level): full-resolution
    /// pixel p_full = (p + ½)/scale − ½. Geometry given at full resolution (a known F) is mapped
    /// to the level with it.
    pub scale: f64,
}

impl<'a> Level<'a> {
    /// A level with every pixel visible.
    pub fn new(first: &'a Frame, second: &'a Frame) -> Self {
        let n = first.image.len();
        Level { first, second, visible: vec![1.0; n], visible_count: n as f64, scale: 1.0 }
    }

    /// Replaces the visibility mask.
    pub fn set_visible(&mut self, visible: Vec<f32>) {
        self.visible_count = visible.iter().map(|&x| x as f64).sum::<f64>().max(1.0);
        self.visible = visible;
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.first.image.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.first.image.height
    }
}

/// One weighted term of the energy.
pub trait Term: Send + Sync {
    /// Short name, used in reports.
    fn name(&self) -> &'static str;
    /// Returns the term's weighted value and adds its gradient with respect to the flow into `grad`.
    fn eval(&self, level: &Level, flow: &Flow, grad: &mut Flow) -> f64;
    /// Between warping stages: recompute whatever depends on the flow (masks, a fitted model).
    fn restage(&mut self, _level: &Level, _flow: &Flow) {}
    /// Within a stage: a term linearised at the stage's flow linearises again at `flow`
    /// (masks and fitted models stay as the stage set them).
    fn relinearize(&mut self, _level: &Level, _flow: &Flow) {}
    /// Adds a positive semi-definite model of ∂²E/∂V² at `flow` into `c` (Gauss–Newton for the
    /// data terms, the IRLS weights of the robust penalties; see `Curvature`). Only the
    /// solver's preconditioner uses it, so a term may leave it out (the default).
    fn curvature(&self, _level: &Level, _flow: &Flow, _c: &mut Curvature) {}
    /// `eval` and `curvature` at one flow (the solve's first evaluation, whose Hessian model builds
    /// the preconditioner). A term that samples the frames for both may do it once; the result
    /// must be the two calls' to the bit.
    fn eval_with_curvature(&self, level: &Level, flow: &Flow, grad: &mut Flow, c: &mut Curvature) -> f64 {
        let v = self.eval(level, flow, grad);
        self.curvature(level, flow, c);
        v
    }
    /// Adds each pixel's share of the term's value at `flow` into `costs` (one per pixel, summing
    /// to `eval`'s value), for the terms that are a sum over pixels of the pixel's own vector
    /// (the pointwise data terms); the others add nothing. The fusion of candidate flows
    /// (`solver::fusion`) compares candidates pixel by pixel with it.
    fn add_pixel_costs(&self, _level: &Level, _flow: &Flow, _costs: &mut [f32]) {}
}

/// The total energy: the sum of its terms.
#[derive(Default)]
pub struct Energy {
    terms: Vec<Box<dyn Term>>,
}

impl Energy {
    /// An energy with no terms.
    pub fn new() -> Self {
        Energy { terms: Vec::new() }
    }

    /// Adds a term.
    pub fn push(&mut self, term: Box<dyn Term>) {
        self.terms.push(term);
    }

    /// Each pixel's data cost at `flow`: the sum of the terms' [`Term::add_pixel_costs`].
    pub fn pixel_costs(&self, level: &Level, flow: &Flow) -> Vec<f32> {
        let mut costs = vec![0.0f32; flow.pixels()];
        for t in &self.terms {
            t.add_pixel_costs(level, flow, &mut costs);
        }
        costs
    }

    /// The standard energy from `params`: photometric terms with non-zero weight, then smoothness.
    pub fn from_params(params: &EnergyParams, level: &Level) -> Self {
        let mut e = Energy::new();
        if params.intensity > 0.0 {
            e.push(Box::new(intensity::Intensity::normalised(params.intensity, params.data_penalty, params.zeta, params.intensity_kernel).linearised(params.linearize)));
        }
        if params.gradient > 0.0 {
            e.push(Box::new(gradient::GradientConstancy::normalised(params.gradient, params.data_penalty, params.zeta, params.gradient_kernel).linearised(params.linearize)));
        }
        if params.census > 0.0 {
            e.push(Box::new(census::Census::new(params.census, params.census_radius, params.census_penalty)));
        }
        if params.smooth1 > 0.0 || params.smooth2 > 0.0 {
            e.push(Box::new(smoothness::Smoothness::new(level, params)));
        }
        if let Some(t) = epipolar::term(&params.epipolar, level) {
            e.push(t);
        }
        e
    }

    /// Term names, in order.
    pub fn names(&self) -> Vec<&'static str> {
        self.terms.iter().map(|t| t.name()).collect()
    }

    /// E(V); `grad` is overwritten with ∂E/∂V.
    pub fn eval(&self, level: &Level, flow: &Flow, grad: &mut Flow) -> f64 {
        self.eval_each(level, flow, grad, |_| {})
    }

    /// [`Energy::eval`], also writing each term's value into `parts` (cleared first, in term
    /// order); the total is the one `eval` returns, to the bit.
    pub fn eval_parts(&self, level: &Level, flow: &Flow, grad: &mut Flow, parts: &mut Vec<f64>) -> f64 {
        parts.clear();
        self.eval_each(level, flow, grad, |v| parts.push(v))
    }

    /// The sum of the terms in order, each term's value also handed to `each`.
    fn eval_each(&self, level: &Level, flow: &Flow, grad: &mut Flow, mut each: impl FnMut(f64)) -> f64 {
        grad.clear();
        self.terms
            .iter()
            .map(|t| {
                let v = t.eval(level, flow, grad);
                each(v);
                v
            })
            .sum()
    }

    /// [`Energy::eval_parts`] and [`Energy::curvature`] at one flow, each term doing both in one
    /// call (`Term::eval_with_curvature`); `c` is overwritten. The same values, gradient and model.
    pub fn eval_parts_with_curvature(&self, level: &Level, flow: &Flow, grad: &mut Flow, parts: &mut Vec<f64>, c: &mut Curvature) -> f64 {
        parts.clear();
        grad.clear();
        c.clear();
        self.terms
            .iter()
            .map(|t| {
                let v = t.eval_with_curvature(level, flow, grad, c);
                parts.push(v);
                v
            })
            .sum()
    }

    /// Each term's value (gradients go to a scratch field).
    pub fn eval_terms(&self, level: &Level, flow: &Flow) -> Vec<(&'static str, f64)> {
        let mut scratch = Flow::zeros(flow.width, flow.height);
        self.terms.iter().map(|t| (t.name(), t.eval(level, flow, &mut scratch))).collect()
    }

    /// The sum of the terms' Hessian models; `c` is overwritten.
    pub fn curvature(&self, level: &Level, flow: &Flow, c: &mut Curvature) {
        c.clear();
        for t in &self.terms {
            t.curvature(level, flow, c);
        }
    }

    /// Lets every linearised term linearise again at `flow` (see `Term::relinearize`).
    pub fn relinearize(&mut self, level: &Level, flow: &Flow) {
        for t in &mut self.terms {
            t.relinearize(level, flow);
        }
    }

    /// Lets every term refit what depends on the flow.
    pub fn restage(&mut self, level: &Level, flow: &Flow) {
        for t in &mut self.terms {
            t.restage(level, flow);
        }
    }
}

/// Rows of `width` pixels per parallel task, at least: enough work (about 8 k pixels) that a
/// task is not dominated by rayon's scheduling, which at the small pyramid levels it was (a
/// tenth of the run time went to waking and parking threads).
pub fn rows_per_task(width: usize) -> usize {
    (8192 / width.max(1)).max(1)
}

/// Runs `row(y, grad_u_row, grad_v_row) -> partial value` over all rows in parallel and sums the
/// partial values in row order, so the result is bit-identical for any number of threads.
pub(crate) fn sum_rows<F>(grad: &mut Flow, row: F) -> f64
where
    F: Fn(usize, &mut [f32], &mut [f32]) -> f64 + Sync,
{
    let h = grad.height;
    sum_rows_with(grad, rayon::iter::repeat_n((), h), |y, gu, gv, ()| row(y, gu, gv))
}

/// [`sum_rows`] with a second per-row item handed to `row` beside the gradient's rows (`extra`
/// yields one per row, e.g. the rows of other planes the pass writes), summed the same way.
pub(crate) fn sum_rows_with<E, I, F>(grad: &mut Flow, extra: I, row: F) -> f64
where
    E: Send,
    I: IndexedParallelIterator<Item = E>,
    F: Fn(usize, &mut [f32], &mut [f32], E) -> f64 + Sync,
{
    sum_rows_in(grad, extra, || (), |(), y, gu, gv, e| row(y, gu, gv, e))
}

/// [`sum_rows_with`] with a scratch value that `scratch` makes once per task of rows (not once
/// per row), handed to `row` with each of the task's rows: what a row needs for its work (the
/// photometric terms' run buffers, some 20 KB) is then neither made nor cleared per row. `row`
/// must not let a row's result depend on what an earlier row left in it.
pub(crate) fn sum_rows_in<S, E, I, F>(grad: &mut Flow, extra: I, scratch: impl Fn() -> S + Sync + Send, row: F) -> f64
where
    E: Send,
    I: IndexedParallelIterator<Item = E>,
    F: Fn(&mut S, usize, &mut [f32], &mut [f32], E) -> f64 + Sync,
{
    let w = grad.width;
    let (gu, gv) = grad.planes_mut();
    let parts: Vec<f64> = gu
        .par_chunks_mut(w)
        .zip(gv.par_chunks_mut(w))
        .zip(extra)
        .enumerate()
        .with_min_len(rows_per_task(w))
        .map_init(scratch, |s, (y, ((a, b), e))| row(s, y, a, b, e))
        .collect();
    parts.iter().sum()
}
