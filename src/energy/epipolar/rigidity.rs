//! Is the scene rigid? The test behind `--epipolar auto`: F only where one camera motion
//! explains the flow.
//!
//! The fitted F helps where the scene is stationary and hurts where something moves (the paper's
//! finding, and ours: with F, Middlebury's static Venus, Grove2 and Urban2 gain 11–14 %, while
//! Hydrangea, whose flower moves, loses 322 %). So F is fitted to the flow as the term would fit it
//! (texture-weighted robust 8-point, `sampson::fit_textured`) and the scene counts as rigid when
//! 90 % of the texture weight lies within [`RIGID_P90_PX`] of its epipolar lines:
//!   q₀.₉ = min { r : Σ_{|rᵢ| ≤ r} wᵢ ≥ 0.9 Σ wᵢ },   rᵢ = Sampson distance / scale (full-res px).
//! A moving object is an outlier to the camera's F wherever its motion leaves the epipolar lines;
//! a tenth of the textured pixels more than 0.38 px off them is a second motion, not noise, on
//! flows as accurate as the solver's on rigid scenes (KITTI 2012, Middlebury's static sequences:
//! 0.07–0.35 px; moving parts: 0.41 px and up, measured on the first level of at least 0.7 of
//! full resolution; see the README).

use super::gram::Correspondences;
use super::sampson::{fit_textured, residual};
use crate::energy::Frame;
use crate::flow::Flow;

/// Largest 90th percentile of the texture-weighted Sampson distances (full-resolution pixels) of
/// a rigid scene.
pub const RIGID_P90_PX: f64 = 0.38;

/// The weighted `q`-quantile of |Sampson distance| (full-resolution px) of `flow` (on a level of
/// `scale`) to the F fitted to it; None when nothing moves or nothing can be fitted.
pub fn residual_quantile(flow: &Flow, first: &Frame, visible: &[f32], scale: f64, q: f64) -> Option<f64> {
    let (f, corr) = fit_textured(flow, first, &Correspondences::new(flow, visible))?;
    let w = flow.width;
    let mut r: Vec<(f64, f64)> = (0..flow.pixels())
        .filter(|&i| corr.w[i] > 0.0)
        .map(|i| {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            (residual(&f, x, y, x + flow.u()[i] as f64, y + flow.v()[i] as f64).0.abs() / scale, corr.w[i] as f64)
        })
        .collect();
    r.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = r.iter().map(|p| p.1).sum();
    let mut acc = 0.0;
    r.iter().find(|p| {
        acc += p.1;
        acc >= q * total
    }).map(|p| p.0)
}

/// Whether one rigid motion explains `flow` (see the module's text); false when it cannot be told.
pub fn looks_rigid(flow: &Flow, first: &Frame, visible: &[f32], scale: f64) -> bool {
    residual_quantile(flow, first, visible, scale, 0.9).is_some_and(|r| r <= RIGID_P90_PX)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plane::Plane;

    /// Exact flow, first frame, visibility and the fraction of visible pixels on moving objects.
    fn scene(objects: usize, seed: u64) -> (Flow, Frame, Vec<f32>, f64) {
        let mut c = data_synth::Config::default();
        (c.scene.width, c.scene.height, c.scene.objects) = (160, 120, (objects, objects));
        let s = data_synth::generate(&c, seed, 0);
        let vis: Vec<f32> = s.occluded.iter().map(|&o| if o { 0.0 } else { 1.0 }).collect();
        let seen = vis.iter().filter(|&&v| v > 0.0).count() as f64;
        let moving = s.labels.iter().zip(&vis).filter(|(&l, &v)| v > 0.0 && l != 0 && l != 255).count() as f64;
        (Flow::from_vec(160, 120, s.forward), Frame::new(Plane::from_vec(160, 120, s.frame1)), vis, moving / seen)
    }

    /// Exact flows: a static scene lies on its F's epipolar lines; where moving objects cover a
    /// quarter of the view or more, the 90th percentile falls on them, far off the camera's F; a
    /// still flow cannot be told.
    #[test]
    fn static_scenes_are_rigid_and_moving_objects_are_not() {
        for seed in [3, 4, 5] {
            let (flow, frame, vis, _) = scene(0, seed);
            let q = residual_quantile(&flow, &frame, &vis, 1.0, 0.9).expect("moving camera");
            println!("static scene {seed}: q0.9 = {q:.4} px");
            assert!(looks_rigid(&flow, &frame, &vis, 1.0), "{q}");
        }
        let dynamic: Vec<u64> = (1..60).filter(|&seed| scene(2, seed).3 >= 0.25).take(3).collect();
        assert_eq!(dynamic.len(), 3, "data_synth draws objects covering a quarter of the view");
        for seed in dynamic {
            let (flow, frame, vis, moving) = scene(2, seed);
            let q = residual_quantile(&flow, &frame, &vis, 1.0, 0.9).expect("moving camera");
            println!("two moving objects on {:.0} % of the view, scene {seed}: q0.9 = {q:.4} px", 100.0 * moving);
            assert!(!looks_rigid(&flow, &frame, &vis, 1.0), "{q}");
        }
        let (flow, frame, vis, _) = scene(0, 3);
        let still = Flow::zeros(flow.width, flow.height);
        assert_eq!(residual_quantile(&still, &frame, &vis, 1.0, 0.9), None);
        assert!(!looks_rigid(&still, &frame, &vis, 1.0));
    }

    /// The quantile is in full-resolution pixels: a level's residuals are divided by its scale.
    #[test]
    fn the_quantile_is_in_full_resolution_pixels() {
        let (flow, frame, vis, _) = scene(2, 1);
        let a = residual_quantile(&flow, &frame, &vis, 1.0, 0.9).unwrap();
        let b = residual_quantile(&flow, &frame, &vis, 0.5, 0.9).unwrap();
        assert!(a > 0.1, "{a}");
        assert!((b - 2.0 * a).abs() <= 1e-12 * b, "{a} {b}");
    }
}
