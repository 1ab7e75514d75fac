//! Robust F from every pixel's correspondence.
//!
//! The weighted normalised 8-point algorithm (Hartley & Zisserman, Alg. 11.1): f minimises
//! Σ wᵢ(fᵀhᵢ)² with ‖f‖ = 1 (the eigenvector of the smallest eigenvalue of M = Σwᵢhᵢhᵢᵀ), rank 2
//! is enforced by zeroing F̂'s smallest singular value, and F = T'ᵀF̂T. Least squares alone breaks
//! down with a few percent of outliers (a moving object, bad flow), so: MSAC (RANSAC scored by
//! Σ min(r², τ²)) over minimal 8-point samples drawn, with a fixed seed, from a subset of the
//! pixels, then iteratively reweighted least squares on all pixels with Tukey's biweight
//! (1 − (rᵢ/c)²)² (zero beyond c) of each Sampson residual rᵢ: a redescending weight, since even
//! small weights on a 10 % block of outliers pull the algebraic least squares far off. Each
//! round also divides the weights by the Sampson denominator of the current F, so that the
//! algebraic fit minimises the geometric (Sampson) error.

use super::gram::{h, Correspondences, Matrix9};
use super::distance::{distance_and_denominator, residual};
use crate::flow::Flow;
use nalgebra::Matrix3;
use rayon::prelude::*;

/// Tukey cut-off of the reweighting, in pixels.
const TUKEY_PX: f64 = 3.0;
/// Reweighting rounds.
const ROUNDS: usize = 4;
/// MSAC: hypotheses, scoring subset size, inlier threshold (px).
const HYPOTHESES: usize = 300;
const SUBSET: usize = 2000;
const TAU_PX: f64 = 1.0;
/// The reweighting rounds use at most about this many pixels, on a regular grid: 8 parameters are
/// well determined by far fewer, and the full set at every stage of every level cost 7 % of a
/// KITTI pair's solve.
const FIT_PIXELS: usize = 1 << 16;

/// F (unit Frobenius norm, pixel coordinates of the flow's level) fitted to `flow`; None when
/// no pixel has weight.
pub fn fit(flow: &Flow, corr: &Correspondences) -> Option<Matrix3<f64>> {
    if corr.w_sum <= 0.0 {
        return None;
    }
    let width = flow.width;
    let r_of = |f: &Matrix3<f64>, i: usize| {
        let (x, y) = ((i % width) as f64, (i / width) as f64);
        residual(f, x, y, x + flow.u()[i] as f64, y + flow.v()[i] as f64).0
    };
    let base = grid_weights(flow, &corr.w);
    let fitted: Vec<usize> = (0..flow.pixels()).filter(|&i| base[i] > 0.0).collect();
    let mut f = msac(&fitted, corr, flow, &r_of).unwrap_or_else(|| solve(flow, corr, &base));
    let mut w = base.clone();
    for _ in 0..ROUNDS {
        // Sampson reweighting: the algebraic residual aᵢ = x'ᵢᵀFxᵢ is rᵢ·√dᵢ, so weighting
        // the algebraic fit by 1/dᵢ (dᵢ of the current F) makes it minimise Σ rᵢ², the
        // geometric error, instead of Σ aᵢ², which favours F with large dᵢ where the points are.
        // Measured: F fitted to a refined flow of a static data_synth scene (EPE 0.26) gave 0.299
        // px as a given F against 0.106 with the true F; reweighted, 0.170, and `--epipolar f`
        // on that scene 0.368 → 0.163 (none: 0.259).
        // One pass: each fitted pixel's distance and denominator under the current F.
        let rd: Vec<(usize, f64, f64)> = fitted.par_iter().map(|&i| {
            let (x, y) = ((i % width) as f64, (i / width) as f64);
            let (r, d) = distance_and_denominator(&f, x, y, x + flow.u()[i] as f64, y + flow.v()[i] as f64);
            (i, r, d)
        }).collect();
        // Weights relative to the mean denominator, so that they stay of order one in f32.
        let scale = rd.iter().map(|&(_, _, d)| d).sum::<f64>() / rd.len().max(1) as f64;
        for &(i, r, d) in &rd {
            let t = (r / TUKEY_PX).powi(2);
            w[i] = if t < 1.0 { (base[i] as f64 * (1.0 - t) * (1.0 - t) * scale / d.max(1e-12 * scale)) as f32 } else { 0.0 };
        }
        if w.iter().filter(|&&x| x > 0.0).count() < 8 {
            break; // too few inliers to refine: keep the MSAC estimate
        }
        f = solve(flow, corr, &w);
    }
    Some(f)
}

/// `w` on every s-th pixel of every s-th row and 0 elsewhere, with the smallest step s that
/// leaves at most [`FIT_PIXELS`] pixels (s = 1 on small levels).
fn grid_weights(flow: &Flow, w: &[f32]) -> Vec<f32> {
    let step = ((flow.pixels() as f64 / FIT_PIXELS as f64).sqrt().ceil() as usize).max(1);
    let width = flow.width;
    w.iter().enumerate().map(|(i, &wi)| if (i % width).is_multiple_of(step) && (i / width).is_multiple_of(step) { wi } else { 0.0 }).collect()
}

/// The best MSAC hypothesis over the pixels `candidates`, or None with fewer than 8.
fn msac(candidates: &[usize], corr: &Correspondences, flow: &Flow, r_of: &(dyn Fn(&Matrix3<f64>, usize) -> f64 + Sync)) -> Option<Matrix3<f64>> {
    if candidates.len() < 8 {
        return None;
    }
    let mut rng = data_synth::rng::Rng::new(0x8f);
    let subset: Vec<usize> = (0..SUBSET.min(candidates.len())).map(|_| candidates[rng.below(candidates.len() as u64) as usize]).collect();
    let samples: Vec<[usize; 8]> = (0..HYPOTHESES).map(|_| std::array::from_fn(|_| subset[rng.below(subset.len() as u64) as usize])).collect();
    let scored: Vec<(f64, Matrix3<f64>)> = samples
        .par_iter()
        .map(|sample| {
            let mut m = Matrix9::zeros();
            for &i in sample {
                let (a, b, c, d) = corr.points(flow, i);
                let hv = h(a, b, c, d);
                m += hv * hv.transpose();
            }
            let f = from_gram(&m, corr);
            let cost: f64 = subset.iter().map(|&j| r_of(&f, j).powi(2).min(TAU_PX * TAU_PX)).sum();
            (cost, f)
        })
        .collect();
    // First minimum in sample order: deterministic for any thread count.
    scored.into_iter().fold(None, |best: Option<(f64, Matrix3<f64>)>, c| match best {
        Some(b) if b.0 <= c.0 => Some(b),
        _ => Some(c),
    }).map(|b| b.1)
}

fn solve(flow: &Flow, corr: &Correspondences, w: &[f32]) -> Matrix3<f64> {
    from_gram(&corr.gram_with(flow, w), corr)
}

/// F from the Gram matrix of normalised correspondences: smallest eigenvector, rank 2, denormalised.
fn from_gram(m: &Matrix9, corr: &Correspondences) -> Matrix3<f64> {
    let eig = m.symmetric_eigen();
    let k = (0..9).min_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b])).expect("9 eigenvalues");
    let fv = eig.eigenvectors.column(k);
    let fhat = Matrix3::from_column_slice(fv.as_slice());
    let svd = fhat.svd(true, true);
    let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v_t"));
    let mut s = svd.singular_values;
    let kmin = (0..3).min_by(|&a, &b| s[a].total_cmp(&s[b])).expect("3 values");
    s[kmin] = 0.0;
    let fhat2 = u * Matrix3::from_diagonal(&s) * vt;
    let f = corr.t2.matrix().transpose() * fhat2 * corr.t1.matrix();
    let n = f.norm();
    if n > 0.0 { f / n } else { f }
}

#[cfg(test)]
mod tests {
    use super::*;
    use data_synth::camera::{fundamental, Intrinsics, Rigid};
    use nalgebra::Vector3;

    /// Flow of a random-depth scene under a camera motion, with a block of outliers.
    fn scene(outliers: bool, scale: usize) -> (Flow, Matrix3<f64>) {
        // Flows of 3–12 px (× scale), well above the 1 px inlier threshold, as at a fine pyramid level.
        let (w, h) = (80 * scale, 60 * scale);
        let s = scale as f64;
        let k = Intrinsics { f: 80.0 * s, cx: (w as f64 - 1.0) / 2.0, cy: (h as f64 - 1.0) / 2.0 };
        let motion = Rigid::about(Vector3::new(0.01, -0.02, 0.005), Vector3::zeros(), Vector3::new(0.5, 0.15, 0.3));
        let mut rng = data_synth::rng::Rng::new(9);
        let mut flow = Flow::zeros(w, h);
        let n = w * h;
        for i in 0..n {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            let z = rng.uniform_in(4.0, 12.0);
            let p = motion.apply(&(k.ray(x, y) * z));
            let (x2, y2) = k.project(&p).unwrap();
            flow.data[i] = (x2 - x) as f32;
            flow.data[n + i] = (y2 - y) as f32;
            // An independently moving block: 10 % of the pixels.
            if outliers && (i % w) < 24 * scale && (i / w) < 20 * scale {
                flow.data[i] += 6.0;
                flow.data[n + i] -= 4.0;
            }
        }
        (flow, fundamental(&k, &motion))
    }

    fn same_up_to_sign(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        (a - b).norm().min((a + b).norm())
    }

    #[test]
    fn recovers_f_with_and_without_outliers() {
        for outliers in [false, true] {
            let (flow, f_true) = scene(outliers, 1);
            let corr = Correspondences::new(&flow, &vec![1.0; flow.pixels()]);
            let f = fit(&flow, &corr).unwrap();
            let d = same_up_to_sign(&f, &f_true);
            let ls = same_up_to_sign(&solve(&flow, &corr, &corr.w), &f_true);
            let width = flow.width;
            let r_of = |f: &Matrix3<f64>, i: usize| {
                let (x, y) = ((i % width) as f64, (i / width) as f64);
                residual(f, x, y, x + flow.u()[i] as f64, y + flow.v()[i] as f64).0
            };
            let all: Vec<usize> = (0..flow.pixels()).filter(|&i| corr.w[i] > 0.0).collect();
            let m = msac(&all, &corr, &flow, &r_of).unwrap();
            let cost = |f: &Matrix3<f64>| (0..flow.pixels()).map(|i| r_of(f, i).powi(2).min(1.0)).sum::<f64>();
            println!("least squares only: {ls:.2e}; msac {:.2e} cost {:.1} vs true cost {:.1}", same_up_to_sign(&m, &f_true), cost(&m), cost(&f_true));
            println!("8-point (outliers: {outliers}): ‖F − F_true‖ = {d:.2e}");
            assert!(d < 1e-3, "{d}");
            assert!(f.determinant().abs() < 1e-9);
        }
    }

    /// Above [`FIT_PIXELS`] the fit runs on a regular grid of pixels (here every 2nd pixel of
    /// every 2nd row of 172 800): F is recovered as well, outliers and all.
    #[test]
    fn recovers_f_on_a_pixel_grid_of_a_large_field() {
        let (flow, f_true) = scene(true, 6);
        assert!(flow.pixels() > 2 * FIT_PIXELS);
        let corr = Correspondences::new(&flow, &vec![1.0; flow.pixels()]);
        let used = grid_weights(&flow, &corr.w).iter().filter(|&&w| w > 0.0).count();
        assert!(used <= FIT_PIXELS && used * 10 > FIT_PIXELS, "{used} pixels used");
        let d = same_up_to_sign(&fit(&flow, &corr).unwrap(), &f_true);
        println!("8-point on {used} of {} pixels: ‖F − F_true‖ = {d:.2e}", flow.pixels());
        assert!(d < 1e-3, "{d}");
    }
}
