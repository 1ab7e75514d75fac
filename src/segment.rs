//! Motion segmentation by epipolar subspaces (paper Sec. 3.3, Fig. 2).
//!
//! 1. Sample n visible pixels (stratified on a grid, fixed seed) and form their epipolar vectors
//!    h_i (Hartley-normalised) into H (9×n).
//! 2. Self-expression C* = (I + λHᵀH)⁻¹λHᵀH (paper Eq. 9) in closed form from H = UΣVᵀ:
//!    C* = V diag(λσ²/(1 + λσ²)) Vᵀ — the n×n inverse of the paper is never formed.
//! 3. Affinity A = |C*| + |C*ᵀ|; spectral clustering on the normalised Laplacian
//!    I − D^{−½}AD^{−½}: the number of motions from the largest eigengap (or given), then k-means
//!    (k-means++ seeding, fixed seed) on the row-normalised eigenvectors.
//! 4. One F per cluster (robust 8-point), then alternate: label every pixel by its smallest
//!    Sampson residual, refit each F from its pixels — the clusters seed a multi-model fit that
//!    labels the whole image.
//! 5. Merge: a motion whose pixels another motion's F explains (median Sampson residual under
//!    `merge_px`) is folded into it, and motions under `min_fraction` of the pixels are dropped.
//!    Planar parts of one rigid motion (a wall, a box face) each admit a family of F, so the
//!    clustering may split one motion; this step undoes that. Without `motions`, the clustering
//!    over-segments into `max_motions` and lets the merge decide: measured on data_synth, the
//!    eigengap of the Laplacian alone picked one motion where there were three.

use crate::energy::epipolar::eight_point;
use crate::energy::epipolar::gram::{h, Correspondences};
use crate::energy::epipolar::normalize::hartley;
use crate::energy::epipolar::sampson::residual;
use crate::error::{Error, Result};
use crate::flow::Flow;
use crate::plane::box_sum;
use data_synth::rng::Rng;
use nalgebra::{DMatrix, DVector, Matrix3};
use rayon::prelude::*;

/// Settings of the segmentation.
#[derive(Clone, Debug)]
pub struct SegmentParams {
    /// Sampled points.
    pub samples: usize,
    /// λ of the self-expression.
    pub lambda: f64,
    /// Number of motions; None = from the eigengap (1..=max_motions).
    pub motions: Option<usize>,
    /// Largest number of motions considered by the eigengap.
    pub max_motions: usize,
    /// Label/refit rounds after clustering.
    pub refinements: usize,
    /// Median Sampson residual (px) below which one motion's F absorbs another's pixels.
    pub merge_px: f64,
    /// Smallest motion kept, as a fraction of the labelled pixels.
    pub min_fraction: f64,
    /// Radius of the window over which residuals are averaged for labelling.
    pub window: usize,
}

/// Residuals are capped here before averaging, so one gross flow error does not flip a window.
const RESIDUAL_CAP_PX: f64 = 5.0;

impl Default for SegmentParams {
    fn default() -> Self {
        SegmentParams { samples: 800, lambda: 10.0, motions: None, max_motions: 5, refinements: 5, merge_px: 0.5, min_fraction: 0.005, window: 0 }
    }
}

/// The segmentation.
#[derive(Clone, Debug)]
pub struct Segmentation {
    /// Motion label per pixel (0 = the largest motion); 255 where no label applies (occluded).
    pub labels: Vec<u8>,
    /// One F per motion (level-0 pixel coordinates, unit norm).
    pub fundamentals: Vec<Matrix3<f64>>,
    /// The sampled pixels and their cluster.
    pub samples: Vec<(usize, usize)>,
    /// Eigenvalues of the normalised Laplacian, smallest first (for the eigengap).
    pub spectrum: Vec<f64>,
}

/// Segments `flow` into rigid motions; `visible` marks the pixels that may be sampled and labelled.
pub fn segment(flow: &Flow, visible: &[f32], p: &SegmentParams) -> Result<Segmentation> {
    let (w, hgt) = (flow.width, flow.height);
    let n_pix = flow.pixels();
    let inside = |i: usize| {
        let (x, y) = ((i % w) as f32 + flow.u()[i], (i / w) as f32 + flow.v()[i]);
        visible[i] > 0.0 && x >= 0.0 && y >= 0.0 && x <= (w - 1) as f32 && y <= (hgt - 1) as f32
    };
    let candidates: Vec<usize> = (0..n_pix).filter(|&i| inside(i)).collect();
    if candidates.len() < 16 {
        return Err(Error::Invalid(format!("only {} usable pixels: too few to segment", candidates.len())));
    }
    // Stratified sampling: one random pixel per grid cell, in cell order.
    let mut rng = Rng::new(0x5e6);
    let n = p.samples.clamp(16, candidates.len());
    let step = (candidates.len() as f64 / n as f64).max(1.0);
    let picks: Vec<usize> = (0..n).map(|k| candidates[((k as f64 + rng.uniform()) * step).min((candidates.len() - 1) as f64) as usize]).collect();
    // H of the samples, normalised.
    let pts: Vec<(f64, f64, f64, f64)> = picks.iter().map(|&i| ((i % w) as f64, (i / w) as f64, (i % w) as f64 + flow.u()[i] as f64, (i / w) as f64 + flow.v()[i] as f64)).collect();
    let t1 = hartley(pts.iter().map(|q| (q.0, q.1, 1.0)));
    let t2 = hartley(pts.iter().map(|q| (q.2, q.3, 1.0)));
    let hm = DMatrix::from_fn(9, n, |r, c| {
        let (a, b) = t1.apply(pts[c].0, pts[c].1);
        let (cc, d) = t2.apply(pts[c].2, pts[c].3);
        h(a, b, cc, d)[r]
    });
    let cstar = self_expression(&hm, p.lambda);
    let affinity = DMatrix::from_fn(n, n, |i, j| if i == j { 0.0 } else { cstar[(i, j)].abs() + cstar[(j, i)].abs() });
    let (spectrum, vectors) = laplacian_spectrum(&affinity)?;
    let k = p.motions.unwrap_or(p.max_motions).clamp(1, n.min(20));
    let clusters = kmeans_rows(&vectors.columns(0, k).into_owned(), k, &mut rng);
    // One F per cluster from its samples, then label/refit over the whole image.
    let mut fs: Vec<Matrix3<f64>> = (0..k).filter_map(|c| fit_subset(flow, picks.iter().zip(&clusters).filter(|(_, &l)| l == c).map(|(&i, _)| i))).collect();
    if fs.is_empty() {
        return Err(Error::Invalid("no cluster had enough points to fit a fundamental matrix".into()));
    }
    let mut labels = vec![255u8; n_pix];
    let residuals = |f: &Matrix3<f64>, i: usize| {
        let (x, y) = ((i % w) as f64, (i / w) as f64);
        residual(f, x, y, x + flow.u()[i] as f64, y + flow.v()[i] as f64).0.abs()
    };
    // Each pixel goes to the motion with the smallest Sampson residual averaged over a
    // (2r+1)² window: per-pixel residuals of an estimated flow are too noisy to label by.
    let assign = |fs: &[Matrix3<f64>], labels: &mut [u8]| {
        let maps: Vec<Vec<f64>> = fs
            .par_iter()
            .map(|f| {
                let raw: Vec<f64> = (0..n_pix).map(|i| if inside(i) { residuals(f, i).min(RESIDUAL_CAP_PX) } else { 0.0 }).collect();
                let valid: Vec<f64> = (0..n_pix).map(|i| if inside(i) { 1.0 } else { 0.0 }).collect();
                let (s, c) = (box_sum(&raw, w, hgt, p.window), box_sum(&valid, w, hgt, p.window));
                s.iter().zip(&c).map(|(a, b)| a / b.max(1.0)).collect()
            })
            .collect();
        labels.par_iter_mut().enumerate().for_each(|(i, l)| {
            if inside(i) {
                *l = (0..fs.len()).min_by(|&a, &b| maps[a][i].total_cmp(&maps[b][i])).expect("at least one F") as u8;
            }
        });
    };
    for round in 0..=p.refinements {
        assign(&fs, &mut labels);
        let refit: Vec<Option<Matrix3<f64>>> = (0..fs.len()).map(|j| fit_subset(flow, (0..n_pix).filter(|&i| labels[i] == j as u8))).collect();
        // A model that lost its support is dropped.
        fs = refit.into_iter().flatten().collect();
        if fs.is_empty() {
            return Err(Error::Invalid("segmentation lost every motion model".into()));
        }
        if p.motions.is_none() || round == p.refinements {
            assign(&fs, &mut labels);
            fs = merge(&fs, &labels, p, &residuals);
        }
    }
    assign(&fs, &mut labels);
    // Order motions by size (0 = largest) and relabel.
    let mut counts = vec![0usize; fs.len()];
    labels.iter().filter(|&&l| (l as usize) < fs.len()).for_each(|&l| counts[l as usize] += 1);
    let mut order: Vec<usize> = (0..fs.len()).collect();
    order.sort_by(|&a, &b| counts[b].cmp(&counts[a]).then(a.cmp(&b)));
    let mut rank = vec![0u8; fs.len()];
    order.iter().enumerate().for_each(|(r, &j)| rank[j] = r as u8);
    labels.iter_mut().filter(|l| (**l as usize) < fs.len()).for_each(|l| *l = rank[*l as usize]);
    let fundamentals = order.iter().map(|&j| fs[j]).collect();
    Ok(Segmentation { labels, fundamentals, samples: picks.into_iter().zip(clusters).collect(), spectrum })
}

/// Folds motions into others whose F explains their pixels and drops tiny ones; returns the
/// surviving models (largest first).
fn merge(fs: &[Matrix3<f64>], labels: &[u8], p: &SegmentParams, residual_of: &(dyn Fn(&Matrix3<f64>, usize) -> f64 + Sync)) -> Vec<Matrix3<f64>> {
    let k = fs.len();
    let members: Vec<Vec<usize>> = (0..k).map(|j| (0..labels.len()).filter(|&i| labels[i] == j as u8).collect()).collect();
    let total: usize = members.iter().map(|m| m.len()).sum();
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&a, &b| members[b].len().cmp(&members[a].len()).then(a.cmp(&b)));
    let mut kept: Vec<usize> = Vec::new();
    for &j in &order {
        if (members[j].len() as f64) < p.min_fraction * total as f64 {
            continue;
        }
        // Median residual of j's pixels (a strided subset) under each kept, larger model.
        let sample: Vec<usize> = members[j].iter().step_by((members[j].len() / 2000).max(1)).copied().collect();
        let explained = kept.iter().any(|&a| {
            let mut r: Vec<f64> = sample.iter().map(|&i| residual_of(&fs[a], i)).collect();
            r.sort_by(f64::total_cmp);
            !r.is_empty() && r[r.len() / 2] < p.merge_px
        });
        if !explained {
            kept.push(j);
        }
    }
    if kept.is_empty() {
        kept.push(order[0]);
    }
    kept.iter().map(|&j| fs[j]).collect()
}

/// C* = V diag(λσ²/(1 + λσ²)) Vᵀ, equal to (I + λHᵀH)⁻¹λHᵀH, from the 9×9 eigenproblem of HHᵀ.
pub fn self_expression(hm: &DMatrix<f64>, lambda: f64) -> DMatrix<f64> {
    let m = hm * hm.transpose();
    let eig = m.symmetric_eigen();
    let n = hm.ncols();
    let mut c = DMatrix::zeros(n, n);
    for k in 0..eig.eigenvalues.len() {
        let s2 = eig.eigenvalues[k];
        if s2 <= 1e-12 * eig.eigenvalues.max().max(1e-300) {
            continue;
        }
        // Right singular vector v = Hᵀu / σ.
        let v: DVector<f64> = hm.transpose() * eig.eigenvectors.column(k) / s2.sqrt();
        c += (&v * v.transpose()) * (lambda * s2 / (1.0 + lambda * s2));
    }
    c
}

/// Eigenvalues (ascending) and eigenvectors of I − D^{−½}AD^{−½}: the one large dense problem
/// (N × N for N samples), solved by faer's self-adjoint eigendecomposition.
fn laplacian_spectrum(a: &DMatrix<f64>) -> Result<(Vec<f64>, DMatrix<f64>)> {
    let n = a.nrows();
    let d: Vec<f64> = (0..n).map(|i| a.row(i).sum().max(1e-12).powf(-0.5)).collect();
    let l = faer::Mat::<f64>::from_fn(n, n, |i, j| (if i == j { 1.0 } else { 0.0 }) - d[i] * a[(i, j)] * d[j]);
    let eig = l.self_adjoint_eigen(faer::Side::Lower).map_err(|e| Error::Solver(format!("Laplacian eigendecomposition: {e:?}")))?;
    let (vals, vecs) = (eig.S().column_vector(), eig.U());
    // faer returns the eigenvalues in nondecreasing order.
    Ok(((0..n).map(|i| vals[i]).collect(), DMatrix::from_fn(n, n, |r, c| vecs[(r, c)])))
}

/// The k ≤ max maximising the gap λ_{k+1} − λ_k of the ascending Laplacian spectrum.
pub fn eigengap(spectrum: &[f64], max: usize) -> usize {
    (1..=max.min(spectrum.len() - 1)).max_by(|&a, &b| (spectrum[a] - spectrum[a - 1]).total_cmp(&(spectrum[b] - spectrum[b - 1]))).unwrap_or(1)
}

/// k-means on the rows of `x` (row-normalised), k-means++ seeding, 100 Lloyd rounds at most.
fn kmeans_rows(x: &DMatrix<f64>, k: usize, rng: &mut Rng) -> Vec<usize> {
    let n = x.nrows();
    let rows: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            let r: Vec<f64> = x.row(i).iter().copied().collect();
            let norm = r.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
            r.iter().map(|v| v / norm).collect()
        })
        .collect();
    let d2 = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| (p - q).powi(2)).sum::<f64>();
    let mut centres = vec![rows[rng.below(n as u64) as usize].clone()];
    while centres.len() < k {
        let dist: Vec<f64> = rows.iter().map(|r| centres.iter().map(|c| d2(r, c)).fold(f64::MAX, f64::min)).collect();
        let total: f64 = dist.iter().sum();
        let mut t = rng.uniform() * total;
        let mut pick = n - 1;
        for (i, &d) in dist.iter().enumerate() {
            if t < d {
                pick = i;
                break;
            }
            t -= d;
        }
        centres.push(rows[pick].clone());
    }
    let mut labels = vec![0usize; n];
    for _ in 0..100 {
        let new: Vec<usize> = rows.iter().map(|r| (0..k).min_by(|&a, &b| d2(r, &centres[a]).total_cmp(&d2(r, &centres[b]))).expect("k ≥ 1")).collect();
        let changed = new != labels;
        labels = new;
        for (c, centre) in centres.iter_mut().enumerate() {
            let members: Vec<&Vec<f64>> = rows.iter().zip(&labels).filter(|(_, &l)| l == c).map(|(r, _)| r).collect();
            if !members.is_empty() {
                for (j, v) in centre.iter_mut().enumerate() {
                    *v = members.iter().map(|m| m[j]).sum::<f64>() / members.len() as f64;
                }
            }
        }
        if !changed {
            break;
        }
    }
    labels
}

/// Robust F from the pixels `idx` of `flow` (None with fewer than 8).
fn fit_subset(flow: &Flow, idx: impl Iterator<Item = usize>) -> Option<Matrix3<f64>> {
    let mut w = vec![0.0f32; flow.pixels()];
    let mut count = 0;
    for i in idx {
        w[i] = 1.0;
        count += 1;
    }
    if count < 8 {
        return None;
    }
    let corr = Correspondences::new(flow, &w);
    eight_point::fit(flow, &corr)
}

/// Fraction of pixels (where `truth` is not 255 and `mask`) on which `labels` agree with `truth`
/// under the best one-to-one relabelling (exhaustive over permutations, up to 7 labels).
pub fn agreement(labels: &[u8], truth: &[u8], mask: &[bool]) -> f64 {
    let kl = labels.iter().filter(|&&l| l != 255).map(|&l| l as usize + 1).max().unwrap_or(1);
    let kt = truth.iter().filter(|&&l| l != 255).map(|&l| l as usize + 1).max().unwrap_or(1);
    let k = kl.max(kt).min(7);
    let mut conf = vec![vec![0usize; k]; k];
    let mut total = 0usize;
    for i in 0..labels.len() {
        if mask[i] && labels[i] != 255 && truth[i] != 255 && (labels[i] as usize) < k && (truth[i] as usize) < k {
            conf[labels[i] as usize][truth[i] as usize] += 1;
            total += 1;
        }
    }
    if total == 0 {
        return 0.0;
    }
    let mut perm: Vec<usize> = (0..k).collect();
    let mut best = 0usize;
    permute(&mut perm, 0, &mut |p| best = best.max((0..k).map(|a| conf[a][p[a]]).sum()));
    best as f64 / total as f64
}

/// Calls `f` on every ordering of `p[at..]` (p itself restored afterwards).
pub(crate) fn permute(p: &mut Vec<usize>, at: usize, f: &mut dyn FnMut(&[usize])) {
    if at == p.len() {
        f(p);
        return;
    }
    for i in at..p.len() {
        p.swap(at, i);
        permute(p, at + 1, f);
        p.swap(at, i);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_self_expression_equals_the_inverse_formula() {
        let mut rng = Rng::new(2);
        let n = 120;
        let hm = DMatrix::from_fn(9, n, |_, _| rng.normal());
        let lambda = 3.0;
        let g = hm.transpose() * &hm;
        let explicit = (DMatrix::<f64>::identity(n, n) + &g * lambda).lu().solve(&(&g * lambda)).unwrap();
        let closed = self_expression(&hm, lambda);
        let rel = (&explicit - &closed).norm() / explicit.norm();
        println!("C*: relative difference {rel:.1e}");
        assert!(rel < 1e-9);
    }

    #[test]
    fn agreement_uses_the_best_permutation() {
        let truth = [0u8, 0, 1, 1, 2, 2, 255];
        let labels = [2u8, 2, 0, 0, 1, 0, 1];
        let a = agreement(&labels, &truth, &[true; 7]);
        assert!((a - 5.0 / 6.0).abs() < 1e-12, "{a}");
    }

    #[test]
    fn eigengap_picks_the_largest_gap() {
        assert_eq!(eigengap(&[0.0, 0.01, 0.02, 0.9, 0.95], 4), 3);
        assert_eq!(eigengap(&[0.0, 0.8, 0.85], 2), 1);
    }
}
