//! Fusion of candidate flows (after Lempitsky, Roth & Rother's FusionFlow, CVPR 2008): per pixel,
//! the vector of one candidate or another, chosen by a minimum cut so that the energy's data
//! terms plus its first-order edge-aware smoothness are least:
//!
//!   E(l) = Σ_p D_p(l_p) + Σ_{p~q} w_pq Σ_{c∈{u,v}} ρ(c_{l_q}(q) − c_{l_p}(p)),
//!
//! with D_p a candidate's pixel cost under the pointwise data terms (`Term::add_pixel_costs`)
//! and w_pq, ρ the smoothness term's own (`Smoothness::first_order_pairs`), so that E is the
//! energy's value without its second-order and epipolar parts.
//!
//! Two candidates are fused by one binary cut (x_p = 0 keeps a, 1 takes b). A pair's term is
//! submodular when V(a,b) + V(b,a) ≥ V(a,a) + V(b,b), which holds where the two candidates
//! disagree more across a pair than each does with itself: the usual case, since each
//! candidate is smooth. Where it fails (both candidates noisy there) the pair's coupling term
//! is truncated to 0 (Rother et al., CVPR 2005), which BK's maxflow can then minimise;
//! QPBO would label those pixels optimally or leave them open, at the price of a graph twice
//! the size. The truncated cut can miss the minimum, so the fused labelling is kept only if
//! its true energy is no higher than either candidate's alone. More candidates are fused one
//! after another into the best so far.

use crate::energy::penalty::Charbonnier;
use crate::energy::smoothness::Smoothness;
use crate::energy::{Energy, EnergyParams, Frame, Level};
use crate::flow::Flow;
use crate::segment::maxflow::Graph;

/// Fuses flows of `from` onto `to` (frames of any one level) under `params`' energy: the data
/// costs of its data terms (census's of each pixel's window under the candidate's whole flow),
/// every pixel counted (so that a candidate gains nothing by calling pixels occluded; a target
/// outside the frame costs nothing), and its first-order smoothness. Returns the fused flow and
/// each candidate's share of its pixels.
pub fn fuse_flows((from, to): (&Frame, &Frame), params: &EnergyParams, flows: &[&Flow]) -> (Flow, Vec<f64>) {
    let level = Level::new(from, to);
    let data = EnergyParams { smooth1: 0.0, smooth2: 0.0, linearize: false, epipolar: Default::default(), ..params.clone() };
    let energy = Energy::from_params(&data, &level);
    let costs: Vec<Vec<f32>> = flows.iter().map(|f| energy.pixel_costs(&level, f)).collect();
    let (right, down, penalty) = Smoothness::new(&level, params).first_order_pairs();
    let pairs = Pairs { width: level.width(), right, down, penalty };
    let candidates: Vec<Candidate> = flows.iter().zip(&costs).map(|(&flow, costs)| Candidate { flow, costs }).collect();
    let (labels, _) = fuse(&candidates, &pairs);
    (compose(&candidates, &labels), shares(&labels, candidates.len()))
}

/// The pairwise prices of a grid: [`crate::energy::smoothness::Smoothness::first_order_pairs`].
pub struct Pairs {
    /// Width of the grid.
    pub width: usize,
    /// Factor of the pair (i, i + 1).
    pub right: Vec<f32>,
    /// Factor of the pair (i, i + width).
    pub down: Vec<f32>,
    /// The robust penalty of a component's difference.
    pub penalty: Charbonnier,
}

impl Pairs {
    /// The pair (p, q)'s price when p takes vector `fp` and q takes `fq`; `factor` its w_pq.
    #[inline]
    fn price(&self, factor: f32, fp: (f32, f32), fq: (f32, f32)) -> f64 {
        factor as f64 * (self.penalty.value(fq.0 - fp.0) as f64 + self.penalty.value(fq.1 - fp.1) as f64)
    }

    /// The pairs of an n-pixel grid: (p, q, w_pq), right neighbours then lower ones per pixel.
    fn each(&self, n: usize) -> impl Iterator<Item = (usize, usize, f32)> + '_ {
        let w = self.width;
        (0..n).flat_map(move |p| [(p % w + 1 < w).then(|| (p, p + 1, self.right[p])), (p + w < n).then(|| (p, p + w, self.down[p]))]).flatten().filter(|&(_, _, c)| c > 0.0)
    }
}

/// A candidate: its flow and its pixels' data costs.
pub struct Candidate<'a> {
    /// The flow.
    pub flow: &'a Flow,
    /// D_p, one per pixel.
    pub costs: &'a [f32],
}

/// E(l) of a labelling that takes pixel p from candidate `labels[p]`.
pub fn energy(candidates: &[Candidate], pairs: &Pairs, labels: &[u8]) -> f64 {
    let vector = |p: usize| {
        let f = candidates[labels[p] as usize].flow;
        (f.u()[p], f.v()[p])
    };
    let unary: f64 = labels.iter().enumerate().map(|(p, &l)| candidates[l as usize].costs[p] as f64).sum();
    unary + pairs.each(labels.len()).map(|(p, q, c)| pairs.price(c, vector(p), vector(q))).sum::<f64>()
}

/// The labelling within one binary move of `labels` towards candidate `b` with the least
/// (truncated) energy: each pixel keeps its label or takes `b`.
fn fusion_move(candidates: &[Candidate], pairs: &Pairs, labels: &[u8], b: u8, graph: &mut Graph) -> Vec<u8> {
    let n = labels.len();
    let vector = |l: u8, p: usize| {
        let f = candidates[l as usize].flow;
        (f.u()[p], f.v()[p])
    };
    graph.clear(n);
    // E(x_p, x_q) = A + (C − A) x_p + (D − C) x_q + (B + C − A − D)(1 − x_p) x_q, for
    // A = V(kept, kept), B = V(kept_p, b_q), C = V(b_p, kept_q), D = V(b, b).
    let mut unary: Vec<f64> = (0..n).map(|p| candidates[b as usize].costs[p] as f64 - candidates[labels[p] as usize].costs[p] as f64).collect();
    for (p, q, c) in pairs.each(n) {
        let (kp, kq, bp, bq) = (vector(labels[p], p), vector(labels[q], q), vector(b, p), vector(b, q));
        let (a, bb, cc, d) = (pairs.price(c, kp, kq), pairs.price(c, kp, bq), pairs.price(c, bp, kq), pairs.price(c, bp, bq));
        unary[p] += cc - a;
        unary[q] += d - cc;
        graph.add_edge(p, q, (bb + cc - a - d).max(0.0), 0.0);
    }
    for (p, &a) in unary.iter().enumerate() {
        graph.add_unary(p, a);
    }
    graph.max_flow();
    labels.iter().zip(graph.source_side()).map(|(&l, keep)| if keep { l } else { b }).collect()
}

/// The fused labelling of `candidates` (all of one size) and its energy: starting from the best
/// single candidate, one fusion move towards each other candidate in turn, each kept only when
/// it lowers the true energy. Never above the best single candidate's energy.
pub fn fuse(candidates: &[Candidate], pairs: &Pairs) -> (Vec<u8>, f64) {
    let n = candidates[0].costs.len();
    let alone: Vec<f64> = (0..candidates.len()).map(|k| energy(candidates, pairs, &vec![k as u8; n])).collect();
    let best = (0..candidates.len()).min_by(|&a, &b| alone[a].total_cmp(&alone[b])).expect("one candidate at least");
    let (mut labels, mut e) = (vec![best as u8; n], alone[best]);
    let mut graph = Graph::default();
    for b in (0..candidates.len()).filter(|&k| k != best) {
        let moved = fusion_move(candidates, pairs, &labels, b as u8, &mut graph);
        let e_moved = energy(candidates, pairs, &moved);
        if e_moved < e {
            (labels, e) = (moved, e_moved);
        }
    }
    (labels, e)
}

/// The flow that takes pixel p's vector from candidate `labels[p]`.
pub fn compose(candidates: &[Candidate], labels: &[u8]) -> Flow {
    let f0 = candidates[0].flow;
    let mut out = Flow::zeros(f0.width, f0.height);
    let n = labels.len();
    for (p, &l) in labels.iter().enumerate() {
        let f = candidates[l as usize].flow;
        out.data[p] = f.data[p];
        out.data[n + p] = f.data[n + p];
    }
    out
}

/// Each candidate's share of the pixels of a labelling.
pub fn shares(labels: &[u8], candidates: usize) -> Vec<f64> {
    (0..candidates).map(|k| labels.iter().filter(|&&l| l as usize == k).count() as f64 / labels.len().max(1) as f64).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use data_synth::rng::Rng;

    fn random_pairs(rng: &mut Rng, w: usize, h: usize) -> Pairs {
        let n = w * h;
        let mut weight = |edge: bool| if edge { 0.05 + rng.uniform() as f32 } else { 0.0 };
        let right = (0..n).map(|p| weight(p % w + 1 < w)).collect();
        let down = (0..n).map(|p| weight(p + w < n)).collect();
        Pairs { width: w, right, down, penalty: Charbonnier::new(0.01, 0.5) }
    }

    fn random_flow(rng: &mut Rng, w: usize, h: usize, amplitude: f64) -> Flow {
        Flow::new(w, h, (0..2 * w * h).map(|_| ((rng.uniform() - 0.5) * amplitude) as f32).collect()).unwrap()
    }

    /// The cut's labelling of one move is the exact minimum of the move's energy when every pair
    /// is submodular: checked against all 2^12 labellings of a 4×3 grid, with each candidate
    /// constant over the grid (so V(a,a) = V(b,b) = 0 ≤ V(a,b) + V(b,a)) and random costs.
    #[test]
    fn one_move_is_the_brute_force_minimum_on_a_tiny_grid() {
        let (w, h) = (4, 3);
        let n = w * h;
        for seed in 0..20 {
            let mut rng = Rng::new(seed);
            let pairs = random_pairs(&mut rng, w, h);
            let (fa, fb) = (Flow::constant(w, h, rng.uniform() as f32, 0.3), Flow::constant(w, h, -1.0, rng.uniform() as f32 * 2.0));
            let ca: Vec<f32> = (0..n).map(|_| rng.uniform() as f32 * 0.3).collect();
            let cb: Vec<f32> = (0..n).map(|_| rng.uniform() as f32 * 0.3).collect();
            let candidates = [Candidate { flow: &fa, costs: &ca }, Candidate { flow: &fb, costs: &cb }];
            let cut = fusion_move(&candidates, &pairs, &vec![0; n], 1, &mut Graph::default());
            let best = (0..1u32 << n).map(|code| energy(&candidates, &pairs, &(0..n).map(|p| (code >> p & 1) as u8).collect::<Vec<_>>())).fold(f64::INFINITY, f64::min);
            let got = energy(&candidates, &pairs, &cut);
            assert!((got - best).abs() <= 1e-9 * best.abs().max(1.0), "seed {seed}: cut {got}, brute force {best}");
        }
    }

    /// Whatever the candidates (random fields, so that many pairs are not submodular and are
    /// truncated), the fused energy is never above the best single candidate's.
    #[test]
    fn the_fused_energy_is_never_above_the_best_candidates() {
        let (w, h) = (31, 23);
        let n = w * h;
        for seed in 0..10 {
            let mut rng = Rng::new(100 + seed);
            let pairs = random_pairs(&mut rng, w, h);
            let flows: Vec<Flow> = (0..3).map(|k| random_flow(&mut rng, w, h, 1.0 + 4.0 * k as f64)).collect();
            let costs: Vec<Vec<f32>> = (0..3).map(|_| (0..n).map(|_| rng.uniform() as f32).collect()).collect();
            let candidates: Vec<Candidate> = flows.iter().zip(&costs).map(|(flow, costs)| Candidate { flow, costs }).collect();
            let (labels, e) = fuse(&candidates, &pairs);
            let alone = (0..3).map(|k| energy(&candidates, &pairs, &vec![k as u8; n])).fold(f64::INFINITY, f64::min);
            assert!(e <= alone, "seed {seed}: fused {e} above the best candidate's {alone}");
            assert_eq!(e, energy(&candidates, &pairs, &labels));
        }
    }

    /// A data_synth scene: a candidate equal to the exact flow on the left half of the frame and
    /// 6 px off on the right, fused with the reverse. Under the energy's own data and smoothness
    /// terms the fusion takes each half from the candidate that is right there: at least 97 % of
    /// the visible pixels get a vector within 0.5 px of the truth (99.4 % measured; the seam, the
    /// occluded pixels and the flat regions, where the data terms cannot tell, make the rest).
    #[test]
    fn truth_like_regions_are_taken_from_each_candidate() {
        let mut cfg = data_synth::Config::default();
        (cfg.scene.width, cfg.scene.height, cfg.scene.objects) = (160, 120, (1, 1));
        let s = data_synth::generate(&cfg, 7, 0);
        let (w, h) = (160, 120);
        let truth = Flow::new(w, h, s.forward.clone()).unwrap();
        let off = |left: bool| {
            let mut f = truth.clone();
            for p in 0..w * h {
                if (p % w < w / 2) != left {
                    f.data[p] += 6.0;
                }
            }
            f
        };
        let (a, b) = (off(true), off(false));
        let frame = |d: &[f32]| Frame::new(crate::plane::Plane::new(w, h, d.to_vec()).unwrap());
        let frames = (frame(&s.frame1), frame(&s.frame2));
        let (fused, shares) = fuse_flows((&frames.0, &frames.1), &crate::RefineConfig::default().energy, &[&a, &b]);
        let visible: Vec<usize> = (0..w * h).filter(|&p| !s.occluded[p]).collect();
        let right = visible.iter().filter(|&&p| (fused.u()[p] - truth.u()[p]).abs() < 0.5 && (fused.v()[p] - truth.v()[p]).abs() < 0.5).count() as f64 / visible.len() as f64;
        println!("fusion: {:.1} % of the visible pixels within 0.5 px, shares {shares:?}", 100.0 * right);
        assert!(right > 0.97, "{right}");
        assert!(shares.iter().all(|&s| s > 0.3), "{shares:?}");
    }
}
