//! The shared body of the pointwise constancy terms (intensity, gradient):
//!   E = w/|Ω_v| Σ_x o(x)·in(x) Σ_c ρ(n(x)·(S_c(x + V(x)) − R_c(x))),
//! with the data normalisation n(x) = ζ/√(|∇I₁(x)|² + ζ²) (Zimmer et al. 2011; DeepFlow uses
//! the same): without it, textured pixels dominate the data term and flat ones are left to the
//! smoothness; ζ = 0 turns it off (n = 1).
//! with o the non-occlusion mask, in the in-frame mask, R_c a channel of the first frame and S_c
//! the same channel of the second. ∂E/∂V(x) = w/|Ω_v| o·in Σ_c ρ'(r_c) ∇S_c(x + V(x)), where
//! S_c(x + V(x)) and its ∇ come from the term's interpolation kernel (`warp::Kernel`).

use super::penalty::Charbonnier;
use super::{sum_rows, Curvature, Level};
use rayon::prelude::*;
use crate::flow::Flow;
use crate::plane::Plane;
use crate::warp::{Kernel, Stencil};

/// n(x) of the data normalisation at pixel i (1 when ζ = 0).
#[inline]
fn normalisation(level: &Level, zeta: f32, i: usize) -> f32 {
    if zeta > 0.0 {
        let (gx, gy) = (level.first.gx.data[i], level.first.gy.data[i]);
        zeta / (gx * gx + gy * gy + zeta * zeta).sqrt()
    } else {
        1.0
    }
}

/// A pixel that contributes — visible, with its target x + V(x) inside the second frame (pixels
/// that leave the frame are masked) — as (visibility, stencil at the target, n(x)).
#[inline]
fn contributing(level: &Level, zeta: f32, u: &[f32], v: &[f32], x: usize, y: usize) -> Option<(f32, Stencil, f32)> {
    let (w, h) = (level.width(), level.height());
    let i = y * w + x;
    let vis = level.visible[i];
    if vis == 0.0 {
        return None;
    }
    let st = Stencil::locate(w, h, x as f32 + u[i], y as f32 + v[i])?;
    Some((vis, st, normalisation(level, zeta, i)))
}

/// How a constancy term compares the frames.
#[derive(Clone, Copy, Debug)]
pub(super) struct Data {
    /// Robust penalty.
    pub penalty: Charbonnier,
    /// Term weight.
    pub weight: f32,
    /// ζ of the data normalisation (0 = off).
    pub zeta: f32,
    /// How the second frame's channels are interpolated at x + V(x).
    pub kernel: Kernel,
}

/// Pixels per branch-free run (a stack buffer of values, no allocation).
const RUN: usize = 64;

/// Evaluates the pointwise term over the channel pairs `(reference, warped)`.
///
/// Each row goes in runs without branches, so that the loop vectorises: a pixel that does not
/// contribute (occluded, or its target outside the frame) is sampled at the clamped target and
/// weighted 0, which adds exactly 0 — the value is the one of summing contributing pixels only.
pub(super) fn eval<const C: usize>(level: &Level, channels: &[(&Plane, &Plane); C], data: Data, flow: &Flow, grad: &mut Flow) -> f64 {
    // One loop per kernel, so that neither carries the other's branch.
    match data.kernel {
        Kernel::Bilinear => eval_runs::<C, false>(level, channels, data, flow, grad),
        Kernel::Bicubic => eval_runs::<C, true>(level, channels, data, flow, grad),
    }
}

fn eval_runs<const C: usize, const CUBIC: bool>(level: &Level, channels: &[(&Plane, &Plane); C], data: Data, flow: &Flow, grad: &mut Flow) -> f64 {
    let Data { penalty, weight, zeta, .. } = data;
    let (w, h) = (level.width(), level.height());
    let scale = weight as f64 / level.visible_count;
    let (u, v) = (flow.u(), flow.v());
    let s = scale as f32;
    let total = sum_rows(grad, |y, gu, gv| {
        let row = y * w;
        let mut acc = 0.0f64;
        let mut values = [0.0f32; RUN];
        let mut x0 = 0;
        while x0 < w {
            let n = RUN.min(w - x0);
            for (k, value_out) in values[..n].iter_mut().enumerate() {
                let (x, i) = (x0 + k, row + x0 + k);
                let (inside, st) = Stencil::locate_clamped(w, h, x as f32 + u[i], y as f32 + v[i]);
                let vis = if inside { level.visible[i] } else { 0.0 };
                let nrm = normalisation(level, zeta, i);
                let mut pixel_value = 0.0f32;
                let (mut du, mut dv) = (0.0f32, 0.0f32);
                let cubic = st.cubic();
                for (reference, warped) in channels {
                    // CUBIC is a constant: each instance keeps one of the two samplers.
                    let (value, sx, sy) = if CUBIC { cubic.sample(&warped.data) } else { st.sample(&warped.data) };
                    let (r, d) = penalty.value_derivative(nrm * (value - reference.data[i]));
                    pixel_value += r;
                    du += nrm * d * sx;
                    dv += nrm * d * sy;
                }
                *value_out = vis * pixel_value;
                gu[x] += s * vis * du;
                gv[x] += s * vis * dv;
            }
            for &value in &values[..n] {
                acc += value as f64;
            }
            x0 += n;
        }
        acc
    });
    total * scale
}

/// Residual (intensity units) below which the preconditioner's IRLS weight stops growing.
const PRECOND_RESIDUAL: f32 = 0.02;

/// Gauss–Newton blocks of the pointwise term: w/|Ω_v| o·in Σ_c n² ρ'(n r_c)/(n r_c) ∇S_c ∇S_cᵀ
/// (the IRLS weight floored, see `PRECOND_RESIDUAL`), added into `c.diag` (uu, vv) and `c.cross` (uv).
pub(super) fn curvature(level: &Level, channels: &[(&Plane, &Plane)], data: Data, flow: &Flow, c: &mut Curvature) {
    let Data { penalty, weight, zeta, kernel } = data;
    let w = level.width();
    let s = (weight as f64 / level.visible_count) as f32;
    let (u, v) = (flow.u(), flow.v());
    let (duu, dvv) = c.diag.planes_mut();
    duu.par_chunks_mut(w).zip(dvv.par_chunks_mut(w)).zip(c.cross.par_chunks_mut(w)).enumerate().for_each(|(y, ((duu, dvv), duv))| {
        for x in 0..w {
            let i = y * w + x;
            let Some((vis, st, nrm)) = contributing(level, zeta, u, v, x, y) else { continue };
            for (reference, warped) in channels {
                let (value, sx, sy) = match kernel {
                    Kernel::Bilinear => st.sample(&warped.data),
                    Kernel::Bicubic => st.sample_cubic(&warped.data),
                };
                let k = s * vis * nrm * nrm * penalty.irls_weight_at_least(nrm * (value - reference.data[i]), PRECOND_RESIDUAL);
                duu[x] += k * sx * sx;
                duv[x] += k * sx * sy;
                dvv[x] += k * sy * sy;
            }
        }
    });
}
