//! Labelling of a pixel grid under a contrast-sensitive Potts model by α-expansion (Boykov,
//! Veksler & Zabih, PAMI 2001):
//!
//!   E(l) = Σ_p D_p(l_p) + Σ_{p~q} w_pq [l_p ≠ l_q],   w_pq = β exp(−(I_p − I_q)² / (2⟨(ΔI)²⟩))
//!
//! over 4-connected neighbours, the contrast normalised by the image's mean squared neighbour
//! difference (as GrabCut does), so that β alone sets the price of a boundary: a label edge costs
//! β where the image is flat and little where it has an edge. Each move lets every pixel either
//! keep its label or take α; the move's energy is submodular for the Potts metric and its
//! minimum is one graph cut (Kolmogorov & Zabih's construction, below).

use super::maxflow::Graph;
use crate::plane::Plane;

/// Pairwise weights of a W×H grid: `right[p]` between p and p + 1, `down[p]` between p and p + W.
pub struct Potts {
    pub width: usize,
    pub height: usize,
    pub right: Vec<f64>,
    pub down: Vec<f64>,
}

impl Potts {
    /// w_pq = β exp(−(I_p − I_q)² / (2⟨(ΔI)²⟩)).
    pub fn contrast(image: &Plane, beta: f64) -> Potts {
        let (w, h) = (image.width, image.height);
        let d = &image.data;
        let diff = |p: usize, q: usize| (d[p] as f64 - d[q] as f64).powi(2);
        let (sum, count) = neighbours(w, h).fold((0.0, 0usize), |(s, c), (p, q, _)| (s + diff(p, q), c + 1));
        let scale = 1.0 / (2.0 * (sum / count.max(1) as f64).max(1e-12));
        let (mut right, mut down) = (vec![0.0; w * h], vec![0.0; w * h]);
        for (p, q, is_right) in neighbours(w, h) {
            (if is_right { &mut right } else { &mut down })[p] = beta * (-diff(p, q) * scale).exp();
        }
        Potts { width: w, height: h, right, down }
    }

    /// The neighbour pairs (p, q, w_pq) with w_pq > 0.
    fn pairs(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        neighbours(self.width, self.height).map(|(p, q, is_right)| (p, q, if is_right { self.right[p] } else { self.down[p] })).filter(|&(_, _, c)| c > 0.0)
    }

    /// E(l) for data costs `data[l][p]`.
    pub fn energy(&self, data: &[Vec<f64>], labels: &[u8]) -> f64 {
        let unary: f64 = labels.iter().enumerate().map(|(p, &l)| data[l as usize][p]).sum();
        unary + self.boundary(labels)
    }

    /// Σ_{p~q} w_pq [l_p ≠ l_q]: the price of the labelling's boundaries.
    pub fn boundary(&self, labels: &[u8]) -> f64 {
        self.pairs().filter(|&(p, q, _)| labels[p] != labels[q]).map(|(_, _, c)| c).sum::<f64>()
    }

    /// α-expansion from `labels` (each < data.len()) until a sweep over all labels lowers the
    /// energy by no more than a relative 1e-9, at most `sweeps` sweeps; returns the energy.
    pub fn expand(&self, data: &[Vec<f64>], labels: &mut [u8], sweeps: usize, graph: &mut Graph) -> f64 {
        let mut e = self.energy(data, labels);
        for _ in 0..sweeps {
            let before = e;
            for alpha in 0..data.len() {
                let moved = self.expansion_move(data, labels, alpha as u8, graph);
                let e_moved = self.energy(data, &moved);
                // A move never raises the energy; the test only guards against rounding.
                if e_moved < e {
                    labels.copy_from_slice(&moved);
                    e = e_moved;
                }
            }
            if before - e <= 1e-9 * before.abs() {
                break;
            }
        }
        e
    }

    /// The best labelling within one α-expansion of `labels`. Pixel p gets a binary x_p
    /// (0: keep l_p, on the source side; 1: take α, on the sink side). For a pair with
    /// A = V(l_p, l_q), B = V(l_p, α), C = V(α, l_q), D = V(α, α) = 0,
    ///   E(x_p, x_q) = A + (C − A) x_p + (D − C) x_q + (B + C − A − D)(1 − x_p) x_q,
    /// whose last coefficient is ≥ 0 for a metric V: an edge p → q of that capacity.
    fn expansion_move(&self, data: &[Vec<f64>], labels: &[u8], alpha: u8, graph: &mut Graph) -> Vec<u8> {
        let n = labels.len();
        graph.clear(n);
        // Unary coefficients a_p of x_p.
        let mut unary: Vec<f64> = (0..n).map(|p| data[alpha as usize][p] - data[labels[p] as usize][p]).collect();
        for (p, q, c) in self.pairs() {
            let v = |a: u8, b: u8| if a == b { 0.0 } else { c };
            let (a, b, cc) = (v(labels[p], labels[q]), v(labels[p], alpha), v(alpha, labels[q]));
            unary[p] += cc - a;
            unary[q] -= cc;
            graph.add_edge(p, q, b + cc - a, 0.0);
        }
        // a x_p: a > 0 is paid on the sink side (s → p), a < 0 is −a paid on the source side.
        for (p, &a) in unary.iter().enumerate() {
            graph.add_unary(p, a);
        }
        graph.max_flow();
        let keep = graph.source_side();
        labels.iter().zip(&keep).map(|(&l, &k)| if k { l } else { alpha }).collect()
    }
}

/// The 4-connected neighbour pairs of a W×H grid, p ascending and (p, p + 1) before (p, p + W):
/// (p, q, whether q is p's right neighbour).
fn neighbours(w: usize, h: usize) -> impl Iterator<Item = (usize, usize, bool)> {
    (0..w * h).flat_map(move |p| [(p % w + 1 < w).then_some((p, p + 1, true)), (p / w + 1 < h).then_some((p, p + w, false))]).flatten()
}

#[cfg(test)]
mod tests {
    use super::*;
    use data_synth::rng::Rng;

    /// Every labelling of a tiny grid.
    fn global_minimum(potts: &Potts, data: &[Vec<f64>]) -> f64 {
        let (n, k) = (potts.width * potts.height, data.len());
        (0..k.pow(n as u32))
            .map(|mut code| {
                let labels: Vec<u8> = (0..n)
                    .map(|_| {
                        let l = (code % k) as u8;
                        code /= k;
                        l
                    })
                    .collect();
                potts.energy(data, &labels)
            })
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn two_labels_reach_the_global_minimum_and_more_stay_within_twice_it() {
        let mut rng = Rng::new(5);
        let mut graph = Graph::default();
        for trial in 0..30 {
            let (w, h, k) = (3 + trial % 2, 3, 2 + trial % 2);
            let image = Plane::from_vec(w, h, (0..w * h).map(|_| rng.uniform() as f32).collect());
            let potts = Potts::contrast(&image, 0.3 + rng.uniform());
            let data: Vec<Vec<f64>> = (0..k).map(|_| (0..w * h).map(|_| rng.uniform() * 2.0).collect()).collect();
            let mut labels = vec![0u8; w * h];
            let e = potts.expand(&data, &mut labels, 10, &mut graph);
            assert!((e - potts.energy(&data, &labels)).abs() < 1e-12);
            let best = global_minimum(&potts, &data);
            // One expansion move is exact for two labels; for more, α-expansion's local
            // minimum is within 2·max V / min V of the optimum on the pairwise part (here < 2×).
            if k == 2 {
                assert!((e - best).abs() < 1e-9, "trial {trial}: expansion {e}, optimum {best}");
            } else {
                assert!(e >= best - 1e-12 && e <= 2.0 * best, "trial {trial}: expansion {e}, optimum {best}");
            }
        }
    }

    #[test]
    fn a_boundary_follows_the_image_edge_where_the_data_cannot_tell() {
        // Left half dark, right half bright; the data prefer label 0 on the two leftmost columns
        // and label 1 on the two rightmost, and are silent (equal costs) between: the cheapest
        // boundary is the image's edge, not one next to the data.
        let (w, h) = (10, 6);
        let image = Plane::from_vec(w, h, (0..w * h).map(|p| if p % w < 5 { 0.1 } else { 0.9 }).collect());
        let potts = Potts::contrast(&image, 1.0);
        let data: Vec<Vec<f64>> = (0..2).map(|l| (0..w * h).map(|p| if p % w >= 8 { [5.0, 0.0][l] } else if p % w < 2 { [0.0, 5.0][l] } else { 0.0 }).collect()).collect();
        let mut labels = vec![0u8; w * h];
        potts.expand(&data, &mut labels, 10, &mut Graph::default());
        for p in 0..w * h {
            assert_eq!(labels[p], (p % w >= 5) as u8, "pixel {p}");
        }
    }
}
