//! What a training step minimises on one pair, and the upstream gradient it sends into the
//! network: a robust distance to a target flow (distillation, supervised pre-training), or the
//! solver's own energy (unsupervised training, test-time adaptation).

use super::source::Pair;
use crate::energy::{Energy, EnergyParams, Frame, Level};
use crate::error::{Error, Result};
use crate::flow::Flow;
use crate::net::pwc::{OutputGrad, Prediction};
use crate::net::tensor::{data, Tensor};
use crate::net::Pwc;
use crate::plane::Plane;
use crate::pyramid;

/// A loss on one pair.
pub trait Objective: Sync {
    /// Runs the network on `pair`, returns the loss and adds ∂L/∂θ into `grads`.
    fn loss(&self, net: &Pwc, params: &[f32], pair: &Pair, grads: &mut [f32]) -> Result<f64>;
    /// One line for logs and the model card.
    fn describe(&self) -> String;
}

/// ρ(e) = (|e|² + ε²)^q − ε^{2q} summed with weights w over pixels, divided by Σw:
/// at full resolution, and at each coarser decoded level (target area-downsampled, errors in
/// full-resolution pixels) with weight `levels[k]` (coarsest first).
#[derive(Clone, Debug)]
pub struct Supervised {
    /// ε.
    pub eps: f64,
    /// q (½: a smooth end-point error).
    pub q: f64,
    /// Weights of the coarser decoded levels, coarsest first (the finest is the full-resolution loss).
    pub levels: Vec<f64>,
}

impl Default for Supervised {
    fn default() -> Self {
        Supervised { eps: 0.01, q: 0.5, levels: vec![0.125, 0.25] }
    }
}

impl Supervised {
    /// Weighted loss of `pred` (planar u, v) against `target` with weights `w`, errors scaled by
    /// `s`; writes ∂/∂pred (times `alpha`) into `g`.
    #[allow(clippy::too_many_arguments)]
    fn term(&self, pred: &[f32], target: &[f32], w: Option<&[f32]>, n: usize, s: f64, alpha: f64, g: &mut [f32]) -> f64 {
        let wsum: f64 = w.map_or(n as f64, |w| w.iter().map(|&x| x as f64).sum::<f64>()).max(1e-6);
        let e2 = self.eps * self.eps;
        let mut total = 0.0;
        for i in 0..n {
            let wi = w.map_or(1.0, |w| w[i] as f64);
            if wi == 0.0 {
                continue;
            }
            let (du, dv) = (s * (pred[i] - target[i]) as f64, s * (pred[n + i] - target[n + i]) as f64);
            let r = du * du + dv * dv + e2;
            total += wi * (r.powf(self.q) - e2.powf(self.q));
            // ∂ρ/∂pred = 2q r^{q−1} · Δ · s
            let d = alpha * wi * 2.0 * self.q * r.powf(self.q - 1.0) * s / wsum;
            g[i] = (d * du) as f32;
            g[n + i] = (d * dv) as f32;
        }
        alpha * total / wsum
    }
}

fn downsample_to(p: &[f32], w: usize, h: usize, lw: usize, lh: usize) -> Vec<f32> {
    let small = pyramid::downsample(&Plane::from_vec(w, h, p.to_vec()), lw as f32 / w as f32);
    if (small.width, small.height) == (lw, lh) {
        return small.data;
    }
    let mut out = vec![0.0; lw * lh];
    crate::warp::resample(&small, lw, lh, &mut out);
    out
}

impl Objective for Supervised {
    fn loss(&self, net: &Pwc, params: &[f32], pair: &Pair, grads: &mut [f32]) -> Result<f64> {
        let target = pair.target.as_ref().ok_or_else(|| Error::Invalid("a supervised objective needs target flows".into()))?;
        let (pred, tape): (Prediction, _) = net.forward(params, &pair.first, &pair.second)?;
        let (w, h) = (target.width, target.height);
        let n = w * h;
        let mut og = OutputGrad { levels: vec![None; pred.levels.len()], flow: None };
        let mut gfull = Flow::zeros(w, h);
        let mut loss = self.term(&pred.flow.data, &target.data, pair.weight.as_deref(), n, 1.0, 1.0, &mut gfull.data);
        og.flow = Some(gfull);
        let coarse = pred.levels.len() - 1;
        for (k, (_, t)) in pred.levels.iter().take(coarse).enumerate() {
            let alpha = *self.levels.get(k + self.levels.len().saturating_sub(coarse)).unwrap_or(&0.0);
            if alpha == 0.0 {
                continue;
            }
            let (_, lh, lw) = t.dim();
            let (sx, sy) = (lw as f32 / w as f32, lh as f32 / h as f32);
            let mut tl = downsample_to(target.u(), w, h, lw, lh);
            tl.iter_mut().for_each(|x| *x *= sx);
            tl.extend(downsample_to(target.v(), w, h, lw, lh).into_iter().map(|x| x * sy));
            let wl = pair.weight.as_ref().map(|wt| downsample_to(wt, w, h, lw, lh));
            let mut g = vec![0.0f32; 2 * lw * lh];
            loss += self.term(data(t), &tl, wl.as_deref(), lw * lh, (w as f64 / lw as f64).max(h as f64 / lh as f64), alpha, &mut g);
            og.levels[k] = Some(Tensor::from_shape_vec((2, lh, lw), g).expect("level size"));
        }
        net.backward(params, &tape, &og, grads);
        Ok(loss)
    }

    fn describe(&self) -> String {
        format!("supervised: (|e|²+{}²)^{} at full resolution + coarse levels {:?}", self.eps, self.q, self.levels)
    }
}

/// The solver's energy (photometric + smoothness + epipolar, as configured) of the network's
/// full-resolution flow; its analytic gradient ∂E/∂V is backpropagated through the network.
#[derive(Clone, Debug)]
pub struct Unsupervised {
    /// The energy's terms and weights.
    pub energy: EnergyParams,
}

impl Unsupervised {
    /// E(V) and ∂E/∂V of `flow` on `pair`, with the terms re-staged at `flow` (so a fitted F
    /// follows the flow being trained).
    pub fn energy(&self, pair: &Pair, flow: &Flow) -> (f64, Flow) {
        let (f1, f2) = (Frame::new(pair.first.clone()), Frame::new(pair.second.clone()));
        let level = Level::new(&f1, &f2);
        let mut energy = Energy::from_params(&self.energy, &level);
        energy.restage(&level, flow);
        let mut grad = Flow::zeros(flow.width, flow.height);
        let e = energy.eval(&level, flow, &mut grad);
        (e, grad)
    }
}

impl Objective for Unsupervised {
    fn loss(&self, net: &Pwc, params: &[f32], pair: &Pair, grads: &mut [f32]) -> Result<f64> {
        let (pred, tape) = net.forward(params, &pair.first, &pair.second)?;
        let (e, grad) = self.energy(pair, &pred.flow);
        let og = OutputGrad { levels: vec![None; pred.levels.len()], flow: Some(grad) };
        net.backward(params, &tape, &og, grads);
        Ok(e)
    }

    fn describe(&self) -> String {
        format!("unsupervised: the solver's energy {:?}", self.energy)
    }
}
