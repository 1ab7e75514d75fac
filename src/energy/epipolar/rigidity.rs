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
//! a tenth of the textured pixels more than 0.365 px off them is a second motion, not noise, on
//! flows as accurate as the solver's on rigid scenes (KITTI 2012, Middlebury's static sequences:
//! 0.07–0.36 px; moving parts: 0.38 px and up, measured on the first level of at least 0.7 of
//! full resolution; see [`RIGID_P90_PX`]).

use rayon::prelude::*;
use super::gram::Correspondences;
use super::sampson::{fit_textured, residual};
use crate::energy::Frame;
use crate::flow::Flow;

/// Largest 90th percentile of the texture-weighted Sampson distances (full-resolution pixels) of
/// a rigid scene.
///
/// Measured at 1c8ab15 on the 32 pairs of `../shared/data`, on the level where the test is
/// taken: the pairs found rigid measure up to 0.336 px under the default settings (Chairs
/// 0000002), 0.356 under `Preset::Fast` (KITTI 2012 000045) and 0.315 under
/// `Preset::Accurate`. The least of the others is Middlebury's Dimetrodon, 0.399 under the
/// default and 0.376 under the accurate preset, where F costs it 0.108 → 0.291 px EPE. The bound
/// lies in that narrow gap.
pub const RIGID_P90_PX: f64 = 0.365;

/// Each textured pixel's |Sampson distance| (full-resolution px) of `flow` (on a level of
/// `scale`) to the F fitted to it, with its texture weight, in pixel order; None when nothing
/// moves or nothing can be fitted.
fn weighted_residuals(flow: &Flow, first: &Frame, visible: &[f32], scale: f64) -> Option<Vec<(f64, f64)>> {
    let (f, corr) = fit_textured(flow, first, &Correspondences::new(flow, visible))?;
    let w = flow.width;
    // In parallel: the collected order is the pixels' order whatever the thread count.
    Some(
        (0..flow.pixels())
            .into_par_iter()
            .filter(|&i| corr.w[i] > 0.0)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                (residual(&f, x, y, x + flow.u()[i] as f64, y + flow.v()[i] as f64).0.abs() / scale, corr.w[i] as f64)
            })
            .collect(),
    )
}

/// The weighted `q`-quantile of |Sampson distance| (full-resolution px) of `flow` (on a level of
/// `scale`) to the F fitted to it; None when nothing moves or nothing can be fitted.
pub fn residual_quantile(flow: &Flow, first: &Frame, visible: &[f32], scale: f64, q: f64) -> Option<f64> {
    let mut r = weighted_residuals(flow, first, visible, scale)?;
    // Stable, so the quantile is the serial one.
    r.par_sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = r.iter().map(|p| p.1).sum();
    let mut acc = 0.0;
    r.iter().find(|p| {
        acc += p.1;
        acc >= q * total
    }).map(|p| p.0)
}

/// Largest texture-weighted ratio Σw|v| / Σw|u| of a rectified stereo pair's flow.
///
/// A rectified pair's flow is (−d, 0), so the ratio measures only the estimate's vertical error:
/// 0.048 on the KITTI 2015 stereo pair and 0.054 on Middlebury's Venus on the first level of at
/// least [`RECTIFIED_SCALE`] (0.02–0.05 on the finer ones). Every other pair of `../shared/data`
/// measures 0.15 or more there (Sintel alley_1 0.17, Hydrangea 0.19, Chairs 0.19 and up, KITTI
/// 2012 0.24, Middlebury's others 0.26 and up); on exact data_synth flows with a moving camera
/// (29 scenes) the least is 0.137.
pub const RECTIFIED_RATIO: f64 = 0.1;

/// Least texture-weighted mean |u| (full-resolution px) for [`looks_rectified`] to decide: below it
/// the ratio is the ratio of two noises.
pub const RECTIFIED_MIN_PX: f64 = 1.0;

/// The rectified test is taken on the first level of at least this fraction of full resolution
/// where it can decide. Coarser levels blur small vertical motions away: Hydrangea, whose camera
/// pans sideways, measures 0.088 at level 0.05 and 0.19 at 0.1. The model pays most on the
/// coarsest levels, where it turns the search for large disparities into a 1-D one (KITTI 2015
/// stereo pair: the rectified F from level 0.05 on gives EPE 1.753, from 0.1 1.788, from 0.3 1.912,
/// against 2.086 without it), so a pair found rectified here is solved again from the coarsest
/// level with it; the levels below this one are a few per cent of the time.
pub const RECTIFIED_SCALE: f64 = 0.1;

/// Whether `flow` (on a level of `scale`) looks like a rectified stereo pair's, horizontal
/// everywhere: Σw|v| ≤ [`RECTIFIED_RATIO`]·Σw|u| over the visible pixels, weighted by texture as
/// the F fit weighs them. None when the horizontal motion is too small to tell
/// ([`RECTIFIED_MIN_PX`]).
pub fn looks_rectified(flow: &Flow, first: &Frame, visible: &[f32], scale: f64) -> Option<bool> {
    let corr = Correspondences::new(flow, visible).with_texture(first);
    let (mut sum_u, mut sum_v, mut sum_w) = (0.0f64, 0.0f64, 0.0f64);
    for ((&w, &u), &v) in corr.w.iter().zip(flow.u()).zip(flow.v()) {
        let w = w as f64;
        sum_u += w * (u as f64).abs();
        sum_v += w * (v as f64).abs();
        sum_w += w;
    }
    if !(sum_w > 0.0 && sum_u / sum_w / scale >= RECTIFIED_MIN_PX) {
        return None;
    }
    Some(sum_v <= RECTIFIED_RATIO * sum_u)
}

/// Whether one rigid motion explains `flow` (see the module's text); false when it cannot be told.
///
/// The quantile is at most the bound exactly when the pixels within the bound hold 90 % of the
/// weight, so this sums the weights in pixel order instead of sorting the residuals as
/// [`residual_quantile`] does (the sort was a few per cent of a `fast` solve).
pub fn looks_rigid(flow: &Flow, first: &Frame, visible: &[f32], scale: f64) -> bool {
    let Some(r) = weighted_residuals(flow, first, visible, scale) else {
        return false;
    };
    let (within, total) = r.iter().fold((0.0f64, 0.0f64), |(a, t), &(d, w)| (if d <= RIGID_P90_PX { a + w } else { a }, t + w));
    total > 0.0 && within >= 0.9 * total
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

    /// Σw|v| / Σw|u| of `flow` under the texture weights `looks_rectified` uses.
    fn ratio(flow: &Flow, frame: &Frame, vis: &[f32]) -> f64 {
        let corr = Correspondences::new(flow, vis).with_texture(frame);
        let s = |c: &[f32]| corr.w.iter().zip(c).map(|(&w, &x)| w as f64 * (x as f64).abs()).sum::<f64>();
        s(flow.v()) / s(flow.u())
    }

    /// Exact flows: data_synth's rectified stereo pairs look rectified, and so does one with
    /// vertical noise of 5 % of its disparities; a scene whose camera also moves up or down or
    /// rotates is never found rectified when its vertical flow is more than twice the threshold's
    /// share (and most are found not to be); a flow of less than a pixel cannot be told, at any
    /// level.
    #[test]
    fn stereo_pairs_look_rectified_and_other_camera_motions_do_not() {
        let make = |seed: u64, stereo: bool| {
            let mut c = data_synth::Config::default();
            (c.scene.width, c.scene.height, c.scene.objects, c.scene.stereo) = (160, 120, (0, 2), stereo);
            let s = data_synth::generate(&c, seed, 0);
            let vis: Vec<f32> = s.occluded.iter().map(|&o| if o { 0.0 } else { 1.0 }).collect();
            (Flow::from_vec(160, 120, s.forward), Frame::new(Plane::from_vec(160, 120, s.frame1)), vis)
        };
        let mut rng = data_synth::rng::Rng::new(5);
        for seed in 1..6 {
            let (mut flow, frame, vis) = make(seed, true);
            assert_eq!(looks_rectified(&flow, &frame, &vis, 1.0), Some(true), "stereo scene {seed}");
            let n = flow.pixels();
            for i in 0..n {
                let d = flow.data[i].abs() as f64;
                flow.data[n + i] = (0.05 * d * rng.normal()) as f32;
            }
            println!("stereo scene {seed} with vertical noise: ratio {:.4}", ratio(&flow, &frame, &vis));
            assert_eq!(looks_rectified(&flow, &frame, &vis, 1.0), Some(true), "stereo scene {seed} with noise");
        }
        let mut decided = 0;
        for seed in 1..30 {
            let (flow, frame, vis) = make(seed, false);
            let r = ratio(&flow, &frame, &vis);
            let verdict = looks_rectified(&flow, &frame, &vis, 1.0);
            if r > 2.0 * RECTIFIED_RATIO {
                // Not rectified, or (under a pixel of horizontal motion) undecided.
                assert_ne!(verdict, Some(true), "scene {seed}, ratio {r:.3}");
                decided += usize::from(verdict == Some(false));
            }
        }
        println!("{decided} of 29 moving-camera scenes found not rectified, with a vertical share over twice the threshold's");
        assert!(decided >= 20, "{decided}");
        // Under a pixel of horizontal motion, at full resolution or on a level of half the size.
        let (flow, frame, vis) = make(1, true);
        let small = Flow::from_vec(160, 120, flow.data.iter().map(|&x| x * 0.5 / flow.u().iter().map(|u| u.abs()).fold(0.0, f32::max)).collect());
        assert_eq!(looks_rectified(&small, &frame, &vis, 1.0), None);
        assert_eq!(looks_rectified(&small, &frame, &vis, 0.5), None);
        assert_eq!(looks_rectified(&Flow::zeros(160, 120), &frame, &vis, 1.0), None);
    }

    /// The weight sum of `looks_rigid` decides as the sorted quantile does: on static scenes
    /// with noise added until their 90th percentile crosses the bound, both ways.
    #[test]
    fn the_weight_sum_decides_as_the_quantile() {
        let mut rng = data_synth::rng::Rng::new(11);
        let (mut rigid, mut not) = (0, 0);
        for seed in [3, 4, 5, 6] {
            let (exact, frame, vis, _) = scene(0, seed);
            for sigma in [0.0, 0.1, 0.2, 0.25, 0.3, 0.35, 0.4, 0.5, 0.8] {
                let flow = Flow::from_vec(exact.width, exact.height, exact.data.iter().map(|&x| x + (sigma * rng.normal()) as f32).collect());
                for scale in [1.0, 0.5] {
                    let q = residual_quantile(&flow, &frame, &vis, scale, 0.9);
                    let want = q.is_some_and(|q| q <= RIGID_P90_PX);
                    assert_eq!(looks_rigid(&flow, &frame, &vis, scale), want, "scene {seed}, noise {sigma}, scale {scale}: q0.9 = {q:?}");
                    if want { rigid += 1 } else { not += 1 }
                }
            }
        }
        println!("{rigid} rigid and {not} not, the same verdict both ways");
        assert!(rigid >= 8 && not >= 8, "{rigid} {not}");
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
