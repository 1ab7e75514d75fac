//! The shared body of the pointwise constancy terms (intensity, gradient):
//!   E = w/|Ω_v| Σ_x o(x)·in(x) Σ_c ρ(S_c(x + V(x)) − R_c(x)),
//! with o the non-occlusion mask, in the in-frame mask, R_c a channel of the first frame and S_c
//! the same channel of the second. ∂E/∂V(x) = w/|Ω_v| o·in Σ_c ρ'(r_c) ∇S_c(x + V(x)).

use super::penalty::Charbonnier;
use super::{sum_rows, Level};
use crate::flow::Flow;
use crate::plane::Plane;
use crate::warp::Stencil;

/// Evaluates the pointwise term over the channel pairs `(reference, warped)`.
pub(super) fn eval(
    level: &Level,
    channels: &[(&Plane, &Plane)],
    penalty: Charbonnier,
    weight: f32,
    flow: &Flow,
    grad: &mut Flow,
) -> f64 {
    let (w, h) = (level.width(), level.height());
    let scale = weight as f64 / level.visible_count;
    let (u, v) = (flow.u(), flow.v());
    let s = scale as f32;
    let total = sum_rows(grad, |y, gu, gv| {
        let mut acc = 0.0f64;
        for x in 0..w {
            let i = y * w + x;
            let vis = level.visible[i];
            if vis == 0.0 {
                continue;
            }
            // Pixels whose target leaves the frame are masked (they contribute nothing).
            let Some(st) = Stencil::locate(w, h, x as f32 + u[i], y as f32 + v[i]) else { continue };
            let mut row_val = 0.0f32;
            let (mut du, mut dv) = (0.0f32, 0.0f32);
            for (reference, warped) in channels {
                let (value, sx, sy) = st.sample(&warped.data);
                let (r, d) = penalty.value_derivative(value - reference.data[i]);
                row_val += r;
                du += d * sx;
                dv += d * sy;
            }
            acc += (vis * row_val) as f64;
            gu[x] += s * vis * du;
            gv[x] += s * vis * dv;
        }
        acc
    });
    total * scale
}

/// Residual (intensity units) below which the preconditioner's IRLS weight stops growing.
const PRECOND_RESIDUAL: f32 = 0.02;

/// Gauss–Newton diagonal of the pointwise term: w/|Ω_v| o·in Σ_c ρ'(r_c)/r_c (∂S_c/∂x)², likewise y.
pub(super) fn diagonal(level: &Level, channels: &[(&Plane, &Plane)], penalty: Charbonnier, weight: f32, flow: &Flow, diag: &mut Flow) {
    let (w, h) = (level.width(), level.height());
    let s = (weight as f64 / level.visible_count) as f32;
    let (u, v) = (flow.u(), flow.v());
    sum_rows(diag, |y, du, dv| {
        for x in 0..w {
            let i = y * w + x;
            let vis = level.visible[i];
            if vis == 0.0 {
                continue;
            }
            let Some(st) = Stencil::locate(w, h, x as f32 + u[i], y as f32 + v[i]) else { continue };
            for (reference, warped) in channels {
                let (value, sx, sy) = st.sample(&warped.data);
                let k = s * vis * penalty.irls_weight_at_least(value - reference.data[i], PRECOND_RESIDUAL);
                du[x] += k * sx * sx;
                dv[x] += k * sy * sy;
            }
        }
        0.0
    });
}
