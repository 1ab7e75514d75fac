//! Motion segmentation by epipolar subspaces (paper Sec. 3.3, Fig. 2), finished as an
//! energy-based multi-model fit (PEARL: Isack & Boykov, IJCV 2012).
//!
//! 1. Sample n visible pixels (stratified, fixed seed) and form their epipolar vectors h_i
//!    (Hartley-normalised) into H (9×n).
//! 2. Self-expression C* = (I + λHᵀH)⁻¹λHᵀH (paper Eq. 9) in closed form from H = UΣVᵀ:
//!    C* = V diag(λσ²/(1 + λσ²)) Vᵀ — the n×n inverse of the paper is never formed (`spectral`).
//! 3. Affinity A = |C*| + |C*ᵀ|; spectral clustering on the normalised Laplacian: k-means
//!    (k-means++ seeding, fixed seed) on the row-normalised eigenvectors, into the given number
//!    of motions or, without one, into `max_motions` clusters that step 5 prunes.
//! 4. One F per cluster (robust 8-point). The clusters only propose motions; the labels come
//!    from minimising over every pixel
//!    `E(l, F) = Σ_p min(d_S(p; F_{l_p}), cap) + Σ_{p~q} w_pq [l_p ≠ l_q] + h·#motions`,
//!    d_S the Sampson distance, w_pq the contrast-sensitive Potts weight of `expansion` (a label
//!    boundary is cheap on an image edge, dear in a flat region), h a cost per motion. The
//!    rounds alternate α-expansion on l, a refit of each F from its pixels (those of its
//!    interior, `interior`: the flow's errors gather along motion boundaries), and the greedy
//!    removal of any motion whose pixels the others take over for less than h (with the number
//!    of motions K given: the cheapest removal or merge of two motions under one refitted F,
//!    until K are left).
//! 5. Every pixel is labelled: where the flow is occluded or leaves the frame its data cost is
//!    0, so the boundary price gives it its neighbours' motion.
//!
//! Why not label each pixel by its smallest residual (tried from b38ac64 to 2ee0fce): in the flat interior of a
//! surface the estimated flow is interpolated, not measured, so its residuals there say little,
//! and a merge threshold on median residuals cannot tell the planar parts of one rigid motion
//! (each admits a family of F) from a slow object; the cost per motion and the boundary price
//! decide both in one energy.

pub mod expansion;
pub mod frames;
pub mod grid;
pub mod interior;
pub mod maxflow;
pub mod spectral;

use crate::energy::epipolar::eight_point;
use crate::energy::epipolar::gram::{h, Correspondences};
use crate::energy::epipolar::normalize::hartley;
use crate::energy::epipolar::sampson::residual;
use crate::error::{Error, Result};
use crate::flow::Flow;
use crate::plane::Plane;
use data_synth::rng::Rng;
use expansion::Potts;
use maxflow::Graph;
use nalgebra::{DMatrix, Matrix3};
use rayon::prelude::*;
pub use spectral::{eigengap, self_expression};

/// α-expansion sweeps of each full-resolution labelling after a grid: the grid's labels are
/// already a near-minimum, and 1 sweep labels as 4 do (32 scenes on a grid of stride 2: mean
/// agreement equal to 0.001) in half the time (Sintel market_5, 1024×436: 2.3 s against 4.5 s).
const FULL_SWEEPS: usize = 1;

/// Settings of the segmentation.
#[derive(Clone, Debug)]
pub struct SegmentParams {
    /// Sampled points.
    pub samples: usize,
    /// λ of the self-expression.
    pub lambda: f64,
    /// Number of motions; None = chosen by the cost per motion, from `max_motions` proposals.
    pub motions: Option<usize>,
    /// Motions proposed by the clustering when their number is not given.
    pub max_motions: usize,
    /// Expansion/refit rounds.
    pub refinements: usize,
    /// Sampson residuals (px) are capped here, so that gross flow errors cost a bounded amount.
    pub cap_px: f64,
    /// β: the price (in px of residual) of a label boundary between two pixels of equal intensity.
    pub boundary: f64,
    /// h / (labelled pixels): the mean residual (px) a motion must save over the image to be kept.
    pub motion_cost: f64,
    /// The mean residual (px) a motion must save over its own pixels to be kept: measured on
    /// data_synth (seeds 51/52, 61/62), true motions save 0.8 (a slow 3 % object, exact flow)
    /// to 5 px (the cap) and the spurious ones that fit an estimated flow's errors 0.05–0.55.
    pub motion_gain: f64,
    /// Largest frame (pixels) segmented as it is; a larger one finds its motions on a grid of
    /// every s-th pixel with at most this many nodes (`grid`), then labels every pixel.
    pub max_pixels: usize,
    /// Smallest motion kept, as a fraction of the labelled pixels.
    pub min_fraction: f64,
    /// Each motion's F is refitted to its pixels at least this far (px, L1) from another
    /// motion's (`interior`): the flow's halos along motion boundaries would pull it off.
    /// 32 scenes, scenes ≥ 90 % from zero / the network by margin: 0 (all pixels) 18 / 22,
    /// 4 px 20 / 23, 8 px 23 / 24, 12 px 21 / 23, 16 px 21 / 24.
    pub interior_px: f64,
    /// Seed of the point sampling and the k-means++ seeding (the same seed gives the same labels).
    pub sample_seed: u64,
}

impl Default for SegmentParams {
    fn default() -> Self {
        SegmentParams { samples: 800, lambda: 10.0, motions: None, max_motions: 5, refinements: 5, cap_px: 5.0, boundary: 1.0, motion_cost: 0.02, motion_gain: 0.7, max_pixels: 100_000, min_fraction: 0.005, interior_px: 8.0, sample_seed: 0x5e6 }
    }
}

/// The segmentation.
#[derive(Clone, Debug)]
pub struct Segmentation {
    /// Motion label of every pixel (0 = the largest motion). Where the flow is occluded or
    /// leaves the frame, the label is the boundary price's choice: its neighbours' motion.
    pub labels: Vec<u8>,
    /// One F per motion (level-0 pixel coordinates, unit norm).
    pub fundamentals: Vec<Matrix3<f64>>,
    /// The sampled pixels and their cluster.
    pub samples: Vec<(usize, usize)>,
    /// Eigenvalues of the normalised Laplacian, smallest first (for the eigengap).
    pub spectrum: Vec<f64>,
}

/// Segments `flow` into rigid motions; `visible` marks the pixels that may be sampled and
/// labelled, `image` (the first frame, the flow's size) places the boundaries.
pub fn segment(flow: &Flow, visible: &[f32], image: &Plane, p: &SegmentParams) -> Result<Segmentation> {
    let (w, hgt) = (flow.width, flow.height);
    if image.width != w || image.height != hgt || visible.len() != flow.pixels() {
        return Err(Error::Invalid(format!("segment: flow {w}×{hgt}, image {}×{}, mask of {} pixels", image.width, image.height, visible.len())));
    }
    let stride = grid::stride(flow.pixels(), p.max_pixels);
    if stride == 1 {
        return fit_and_label(flow, visible, image, p);
    }
    // A large frame: the motions are found on a grid of every stride-th pixel (each graph cut
    // there costs stride² less; KITTI 2012, 1241×376: 5.4 s of cuts), then labelled at full
    // resolution from the grid's labels, with one refit of each F to its full-resolution pixels.
    let g = grid::Grid::new(flow, visible, image, stride);
    let coarse = fit_and_label(&g.flow, &g.visible, &g.image, &g.params(p))?;
    let mut fs: Vec<Matrix3<f64>> = coarse.fundamentals.iter().map(|f| g.to_full(f)).collect();
    let mut labels = g.upsample(&coarse.labels);
    let inside = usable(flow, visible);
    let potts = Potts::contrast(image, p.boundary);
    let mut graph = Graph::default();
    let mut data = data_costs(flow, &inside, &fs, p.cap_px);
    potts.expand(&data, &mut labels, FULL_SWEEPS, &mut graph);
    let keep = interior::interior(&labels, w, hgt, p.interior_px);
    fs = (0..fs.len()).into_par_iter().map(|j| fit_motion(flow, &inside, &labels, j as u8, Some(&keep)).unwrap_or(fs[j])).collect();
    data = data_costs(flow, &inside, &fs, p.cap_px);
    potts.expand(&data, &mut labels, FULL_SWEEPS, &mut graph);
    let samples = coarse.samples.iter().map(|&(i, c)| (g.full_index(i), c)).collect();
    Ok(ordered(labels, &fs, samples, coarse.spectrum))
}

/// Usable pixels: visible, and carried inside the frame (the correspondences' own weights).
fn usable(flow: &Flow, visible: &[f32]) -> Vec<bool> {
    Correspondences::new(flow, visible).w.iter().map(|&x| x > 0.0).collect()
}

/// D_p = min(d_S(p; F), cap) where the pixel is usable, 0 (no opinion) where it is not.
/// (Weighting it by the texture confidence |∇I|²/(|∇I|² + g₀²), as the F fit does: 4 and 4 of 8
/// scenes of seeds 61/62 against 4 and 5 without.)
fn data_cost(flow: &Flow, inside: &[bool], f: &Matrix3<f64>, cap: f64) -> Vec<f64> {
    let w = flow.width;
    (0..flow.pixels())
        .map(|i| {
            if !inside[i] {
                return 0.0;
            }
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            residual(f, x, y, x + flow.u()[i] as f64, y + flow.v()[i] as f64).0.abs().min(cap)
        })
        .collect()
}

/// [`data_cost`] of each model.
fn data_costs(flow: &Flow, inside: &[bool], fs: &[Matrix3<f64>], cap: f64) -> Vec<Vec<f64>> {
    fs.par_iter().map(|f| data_cost(flow, inside, f, cap)).collect()
}

/// The segmentation of one grid: proposals, then the energy's rounds.
fn fit_and_label(flow: &Flow, visible: &[f32], image: &Plane, p: &SegmentParams) -> Result<Segmentation> {
    let w = flow.width;
    let n_pix = flow.pixels();
    let inside = usable(flow, visible);
    let candidates: Vec<usize> = (0..n_pix).filter(|&i| inside[i]).collect();
    if candidates.len() < 16 {
        return Err(Error::Invalid(format!("only {} usable pixels: too few to segment", candidates.len())));
    }
    // Stratified sampling: one random pixel per stretch of the candidates, in order.
    let mut rng = Rng::new(p.sample_seed);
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
    let (spectrum, vectors) = spectral::laplacian_spectrum(&affinity)?;
    // With K given, still `max_motions` proposals (or K if more): clustering into exactly K
    // mixes motions whenever a cluster boundary is wrong, and the refits cannot undo that (exact
    // flow, seed 61 scene 1: 0.662 with K = 2 proposals, 1.000 from five). The energy then
    // drops the weakest proposals until K are left.
    let k = p.motions.map_or(p.max_motions, |m| m.max(p.max_motions)).clamp(1, n.min(20));
    let clusters = spectral::kmeans_rows(&vectors.columns(0, k).into_owned(), k, &mut rng);
    // One F per cluster from its samples: the proposals.
    let mut fs: Vec<Matrix3<f64>> = (0..k).filter_map(|c| fit_subset(flow, picks.iter().zip(&clusters).filter(|(_, &l)| l == c).map(|(&i, _)| i))).collect();
    if fs.is_empty() {
        return Err(Error::Invalid("no cluster had enough points to fit a fundamental matrix".into()));
    }
    let potts = Potts::contrast(image, p.boundary);
    let motion_cost = p.motion_cost * candidates.len() as f64;
    let mut graph = Graph::default();
    let mut data = data_costs(flow, &inside, &fs, p.cap_px);
    let mut labels: Vec<u8> = (0..n_pix).map(|i| nearest(&data, i, usize::MAX)).collect();
    for round in 0..=p.refinements {
        // The first refit takes each pixel's nearest proposal without the boundary price: a
        // small motion whose proposal, fitted to a mixed cluster, is still poor would lose its
        // pixels to its neighbours before a refit could improve it (exact flow, seed 52: a 5 %
        // motion lost).
        if round > 0 {
            potts.expand(&data, &mut labels, 4, &mut graph);
        }
        // Refit each F from its usable pixels (after the first expansion, from their interior);
        // a model too small to fit or to keep is dropped. Round 0's labels are each pixel's
        // nearest proposal, speckled, so they have no interior to speak of.
        let mut own = vec![0usize; fs.len()];
        labels.iter().zip(&inside).filter(|(_, &v)| v).for_each(|(&l, _)| own[l as usize] += 1);
        let total: usize = own.iter().sum();
        let keep = (round > 0).then(|| interior::interior(&labels, w, flow.height, p.interior_px));
        let refit: Vec<Option<Matrix3<f64>>> = (0..fs.len())
            .map(|j| {
                if (own[j] as f64) < p.min_fraction * total as f64 {
                    return None;
                }
                fit_motion(flow, &inside, &labels, j as u8, keep.as_deref())
            })
            .collect();
        let kept: Vec<usize> = (0..fs.len()).filter(|&j| refit[j].is_some()).collect();
        if kept.is_empty() {
            return Err(Error::Invalid("segmentation lost every motion model".into()));
        }
        fs = kept.iter().map(|&j| refit[j].expect("kept")).collect();
        data = data_costs(flow, &inside, &fs, p.cap_px);
        relabel(&mut labels, &kept, &data);
        // (Selection compares energies, so it waits for labels that expansion has optimised.)
        if round > 0 {
            // Greedy model selection. Without K, a motion must save, against its pixels going
            // each to its best other motion, more than h in all and more than `motion_gain` per
            // pixel of its own; of those that do not, the one saving least is dropped, and
            // again. With K given, the cheapest step is taken whatever it costs, until K are
            // left, and a step may also merge two motions into one F refitted to both.
            while fs.len() > p.motions.unwrap_or(1).max(1) {
                let e = potts.energy(&data, &labels);
                let drops = (0..fs.len()).filter_map(|j| {
                    let (saving, own) = removal_cost(&potts, &data, &labels, e, &inside, j);
                    (p.motions.is_some() || saving < motion_cost || saving < p.motion_gain * own as f64).then_some((Move::Drop(j), saving))
                });
                // Why merges: the parts of one rigid motion can hold two proposals that neither
                // F explains across (a planar wall admits a family of F, and the one fitted to
                // it may miss a static box's parallax in front of it), so dropping either costs
                // much and the K-th motion kept was a spurious one (exact flow, seed 62 scene 0:
                // 0.757 → 1.000). Without K they are not tried: an F refitted to the union
                // also explains a small moving object within a few tenths of a pixel: on 32 scenes
                // of seeds 61–92, merges below 0.05–0.35 px per pixel of the smaller motion took
                // the exact flow's worst scene 0.832 → 0.568–0.777, and the scenes at ≥ 90 %
                // from zero 22 → 16–20 of 32, from the network 23 → 14–24.
                let merges: Vec<(Move, f64)> = if p.motions.is_some() { merge_moves(&potts, flow, &inside, &data, &labels, e, p.cap_px, p.interior_px) } else { Vec::new() };
                match drops.chain(merges).min_by(|a, b| a.1.total_cmp(&b.1)) {
                    None => break,
                    Some((Move::Drop(j), _)) => drop_motion(&mut fs, &mut data, &mut labels, j),
                    Some((Move::Merge(a, b, f, merged), _)) => {
                        // a takes the merged model and b's pixels; b goes.
                        fs[a] = f;
                        data[a] = merged;
                        labels.iter_mut().filter(|l| **l == b as u8).for_each(|l| *l = a as u8);
                        drop_motion(&mut fs, &mut data, &mut labels, b);
                    }
                }
            }
        }
    }
    potts.expand(&data, &mut labels, 4, &mut graph);
    Ok(ordered(labels, &fs, picks.into_iter().zip(clusters).collect(), spectrum))
}

/// The segmentation with its motions ordered by size (0 = the largest) and relabelled.
fn ordered(mut labels: Vec<u8>, fs: &[Matrix3<f64>], samples: Vec<(usize, usize)>, spectrum: Vec<f64>) -> Segmentation {
    let mut counts = vec![0usize; fs.len()];
    labels.iter().filter(|&&l| (l as usize) < fs.len()).for_each(|&l| counts[l as usize] += 1);
    let mut order: Vec<usize> = (0..fs.len()).collect();
    order.sort_by(|&a, &b| counts[b].cmp(&counts[a]).then(a.cmp(&b)));
    let mut rank = vec![0u8; fs.len()];
    order.iter().enumerate().for_each(|(r, &j)| rank[j] = r as u8);
    labels.iter_mut().filter(|l| (**l as usize) < fs.len()).for_each(|l| *l = rank[*l as usize]);
    let fundamentals = order.iter().map(|&j| fs[j]).collect();
    Segmentation { labels, fundamentals, samples, spectrum }
}

/// A step of the model selection: drop motion j, or fit one F to motions a and b (b goes).
enum Move {
    Drop(usize),
    Merge(usize, usize, Matrix3<f64>, Vec<f64>),
}

/// Every merge of two motions a < b into one F fitted to both's usable pixels, with what it
/// raises the energy by (from `energy`, that of `labels`).
#[allow(clippy::too_many_arguments)]
fn merge_moves(potts: &Potts, flow: &Flow, inside: &[bool], data: &[Vec<f64>], labels: &[u8], energy: f64, cap: f64, margin: f64) -> Vec<(Move, f64)> {
    let k = data.len();
    let pairs: Vec<(usize, usize)> = (0..k).flat_map(|a| (a + 1..k).map(move |b| (a, b))).collect();
    pairs
        .par_iter()
        .filter_map(|&(a, b)| {
            let union: Vec<u8> = labels.iter().map(|&x| if x == b as u8 { a as u8 } else { x }).collect();
            let keep = interior::interior(&union, flow.width, flow.height, margin);
            let f = fit_motion(flow, inside, &union, a as u8, Some(&keep))?;
            let merged = data_cost(flow, inside, &f, cap);
            let increase = merged_energy(potts, data, labels, &merged, a, b) - energy;
            Some((Move::Merge(a, b, f, merged), increase))
        })
        .collect()
}

/// The energy of `labels` with motions a and b made one, of data costs `merged`.
fn merged_energy(potts: &Potts, data: &[Vec<f64>], labels: &[u8], merged: &[f64], a: usize, b: usize) -> f64 {
    let l: Vec<u8> = labels.iter().map(|&x| if x == b as u8 { a as u8 } else { x }).collect();
    let unary: f64 = l.iter().enumerate().map(|(p, &x)| if x == a as u8 { merged[p] } else { data[x as usize][p] }).sum();
    unary + potts.boundary(&l)
}

/// Removes motion `drop`; its pixels go to their nearest remaining motion.
fn drop_motion(fs: &mut Vec<Matrix3<f64>>, data: &mut Vec<Vec<f64>>, labels: &mut [u8], drop: usize) {
    let kept: Vec<usize> = (0..fs.len()).filter(|&j| j != drop).collect();
    fs.remove(drop);
    data.remove(drop);
    relabel(labels, &kept, data);
}

/// What motion j saves: the energy with each of its pixels given to its best other motion, less
/// `energy`, that of `labels`; and how many usable pixels it holds.
fn removal_cost(potts: &Potts, data: &[Vec<f64>], labels: &[u8], energy: f64, inside: &[bool], j: usize) -> (f64, usize) {
    let mut l = labels.to_vec();
    let mut own = 0usize;
    l.iter_mut().enumerate().filter(|(_, x)| **x == j as u8).for_each(|(i, x)| {
        *x = nearest(data, i, j);
        own += inside[i] as usize;
    });
    (potts.energy(data, &l) - energy, own)
}

/// The motion of smallest data cost at pixel i, other than `except`.
fn nearest(data: &[Vec<f64>], i: usize, except: usize) -> u8 {
    (0..data.len()).filter(|&j| j != except).min_by(|&a, &b| data[a][i].total_cmp(&data[b][i])).expect("another motion") as u8
}

/// After the models were cut down to `kept` (old indices, in order): renumbers the labels, and
/// gives the pixels of a dropped model their nearest surviving one.
fn relabel(labels: &mut [u8], kept: &[usize], data: &[Vec<f64>]) {
    let mut map = [u8::MAX; 256];
    kept.iter().enumerate().for_each(|(new, &old)| map[old] = new as u8);
    for (i, l) in labels.iter_mut().enumerate() {
        *l = if map[*l as usize] == u8::MAX { nearest(data, i, usize::MAX) } else { map[*l as usize] };
    }
}

/// F of motion j, fitted to its usable pixels that `keep` marks (the interior), or to all of them
/// without `keep` or when fewer than a third of them (or 64) are marked: a slim or small region
/// has little interior, and a fit to a few pixels is worse than one that includes the boundary's.
fn fit_motion(flow: &Flow, inside: &[bool], labels: &[u8], j: u8, keep: Option<&[bool]>) -> Option<Matrix3<f64>> {
    let own: Vec<usize> = (0..labels.len()).filter(|&i| inside[i] && labels[i] == j).collect();
    if let Some(keep) = keep {
        let inner: Vec<usize> = own.iter().copied().filter(|&i| keep[i]).collect();
        if inner.len() >= 64 && 3 * inner.len() >= own.len() {
            return fit_subset(flow, inner.into_iter());
        }
    }
    fit_subset(flow, own.into_iter())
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
    fn agreement_uses_the_best_permutation() {
        let truth = [0u8, 0, 1, 1, 2, 2, 255];
        let labels = [2u8, 2, 0, 0, 1, 0, 1];
        let a = agreement(&labels, &truth, &[true; 7]);
        assert!((a - 5.0 / 6.0).abs() < 1e-12, "{a}");
    }
}
