//! Minimum s–t cut by Boykov & Kolmogorov's maximum flow (PAMI 2004), the algorithm made for
//! image grids: two search trees, grown from the source and the sink over arcs with residual
//! capacity, meet on an augmenting path; after the augmentation, the nodes cut off from their
//! tree (orphans) look for a new parent in the same tree whose root is still a terminal, or
//! become free. Paths are found again from the trees that remain instead of from scratch each
//! phase as Dinic does, which on a 256×192 grid was 40× slower. The one graph cut of the crate:
//! `expansion` builds one per α-expansion move.
//!
//! Nodes are 0..n; the source and the sink are implicit. Each node's terminal capacities are
//! netted (a flow of min(c_s, c_t) through s → p → t is pushed at once), so a node's terminal
//! residual is one signed number: > 0 from the source, < 0 to the sink.

use std::collections::VecDeque;

/// Residual capacities at or below this are treated as saturated.
const EPS: f64 = 1e-12;
/// `parent` of a node in no tree.
const FREE: u32 = u32::MAX;
/// `parent` of a node attached directly to its tree's terminal.
const TERMINAL: u32 = u32::MAX - 1;
/// `parent` of a node cut off from its tree by the last augmentation.
const ORPHAN: u32 = u32::MAX - 2;

/// A flow network, reused across cuts (`clear` keeps the buffers).
#[derive(Default)]
pub struct Graph {
    nodes: usize,
    /// Terminal residual per node: > 0 from the source, < 0 to the sink.
    terminal: Vec<f64>,
    /// Pairwise edges as added: (p, q, c_pq, c_qp).
    pairs: Vec<(u32, u32, f64, f64)>,
    /// The flow accounted for by netting the terminal capacities.
    netted: f64,
    // CSR residual graph: node v's arcs are start[v]..start[v + 1], arc a goes to head[a] with
    // residual cap[a], and its reverse (sister) is rev[a].
    start: Vec<u32>,
    head: Vec<u32>,
    cap: Vec<f64>,
    rev: Vec<u32>,
    // The search trees. parent[v] is the arc from v towards its parent (FREE, TERMINAL or
    // ORPHAN otherwise); in the source tree flow runs parent → v through rev[parent[v]], in the
    // sink tree v → parent through parent[v]. `stamp` and `dist` cache, per augmentation, the
    // distance of a node to its terminal, for the orphans' choice of the nearest new parent.
    parent: Vec<u32>,
    sink_tree: Vec<bool>,
    stamp: Vec<u32>,
    dist: Vec<u32>,
    queued: Vec<bool>,
}

impl Graph {
    /// Empties the graph and sizes it for `nodes` nodes.
    pub fn clear(&mut self, nodes: usize) {
        self.nodes = nodes;
        self.terminal.clear();
        self.terminal.resize(nodes, 0.0);
        self.pairs.clear();
        self.netted = 0.0;
    }

    /// Adds capacity `to_source` on s → p (paid when p ends on the sink side) and `to_sink` on
    /// p → t (paid when p ends on the source side); both ≥ 0.
    pub fn add_terminal(&mut self, p: usize, to_source: f64, to_sink: f64) {
        self.terminal[p] += to_source - to_sink;
        self.netted += to_source.min(to_sink);
    }

    /// Adds the cost a·x_p of a binary x_p (1: p on the sink side): a > 0 on s → p, −a on p → t.
    pub fn add_unary(&mut self, p: usize, a: f64) {
        if a > 0.0 {
            self.add_terminal(p, a, 0.0);
        } else if a < 0.0 {
            self.add_terminal(p, 0.0, -a);
        }
    }

    /// Adds an edge p → q of capacity `pq` (paid when p is on the source side and q on the sink
    /// side) and q → p of capacity `qp`; both ≥ 0.
    pub fn add_edge(&mut self, p: usize, q: usize, pq: f64, qp: f64) {
        if pq > EPS || qp > EPS {
            self.pairs.push((p as u32, q as u32, pq, qp));
        }
    }

    /// After `max_flow`: true for the nodes on the source side of the minimum cut (those of the
    /// source tree: the nodes the source still reaches in the residual graph).
    pub fn source_side(&self) -> Vec<bool> {
        (0..self.nodes).map(|v| self.parent[v] != FREE && !self.sink_tree[v]).collect()
    }

    /// The maximum flow, equal to the minimum cut's capacity (netted terminals included).
    pub fn max_flow(&mut self) -> f64 {
        self.build();
        let n = self.nodes;
        let mut flow = self.netted;
        let mut active: VecDeque<u32> = VecDeque::new();
        let mut orphans: VecDeque<u32> = VecDeque::new();
        for v in 0..n {
            let t = self.terminal[v];
            if t.abs() > EPS {
                self.parent[v] = TERMINAL;
                self.sink_tree[v] = t < 0.0;
                self.dist[v] = 1;
                self.queued[v] = true;
                active.push_back(v as u32);
            }
        }
        let mut time = 0u32;
        let mut current: Option<usize> = None;
        loop {
            // The node to grow from: the one that just found a path, while it is in a tree, or
            // the next active node.
            // (A node being grown from keeps its `queued` flag, so that it is not queued twice.)
            let i = match current.take() {
                Some(i) if self.parent[i] != FREE => i,
                other => {
                    if let Some(i) = other {
                        self.queued[i] = false;
                    }
                    match self.next_active(&mut active) {
                        Some(i) => i,
                        None => break,
                    }
                }
            };
            let meeting = self.grow(i, &mut active);
            time += 1;
            if let Some(a) = meeting {
                current = Some(i);
                flow += self.augment(a, &mut orphans);
                while let Some(o) = orphans.pop_front() {
                    self.adopt(o as usize, time, &mut active, &mut orphans);
                }
            } else {
                self.queued[i] = false;
            }
        }
        flow
    }

    /// Pops the next queued node that is still in a tree.
    fn next_active(&mut self, active: &mut VecDeque<u32>) -> Option<usize> {
        while let Some(v) = active.pop_front() {
            let v = v as usize;
            self.queued[v] = false;
            if self.parent[v] != FREE {
                self.queued[v] = true;
                return Some(v);
            }
        }
        None
    }

    fn activate(&mut self, v: usize, active: &mut VecDeque<u32>) {
        if !self.queued[v] {
            self.queued[v] = true;
            active.push_back(v as u32);
        }
    }

    /// Grows i's tree over i's arcs; returns the arc from the source tree to the sink tree where
    /// the trees meet, if they do.
    fn grow(&mut self, i: usize, active: &mut VecDeque<u32>) -> Option<usize> {
        let sink = self.sink_tree[i];
        for a in self.start[i] as usize..self.start[i + 1] as usize {
            // Residual capacity in the tree's direction: out of i for the source tree, into i
            // for the sink tree.
            let c = if sink { self.cap[self.rev[a] as usize] } else { self.cap[a] };
            if c <= EPS {
                continue;
            }
            let j = self.head[a] as usize;
            if self.parent[j] == FREE {
                self.parent[j] = self.rev[a];
                self.sink_tree[j] = sink;
                self.stamp[j] = self.stamp[i];
                self.dist[j] = self.dist[i] + 1;
                self.activate(j, active);
            } else if self.sink_tree[j] != sink {
                return Some(if sink { self.rev[a] as usize } else { a });
            } else if self.stamp[j] <= self.stamp[i] && self.dist[j] > self.dist[i] {
                // Re-hang j under i: a shorter way to the terminal.
                self.parent[j] = self.rev[a];
                self.stamp[j] = self.stamp[i];
                self.dist[j] = self.dist[i] + 1;
            }
        }
        None
    }

    /// Pushes the bottleneck along s → … → tail(middle) → head(middle) → … → t; nodes whose
    /// arc to the parent saturates become orphans.
    fn augment(&mut self, middle: usize, orphans: &mut VecDeque<u32>) -> f64 {
        let tail = self.head[self.rev[middle] as usize] as usize;
        let head = self.head[middle] as usize;
        let mut bottleneck = self.cap[middle];
        let mut i = tail;
        while self.parent[i] != TERMINAL {
            let a = self.parent[i] as usize;
            bottleneck = bottleneck.min(self.cap[self.rev[a] as usize]);
            i = self.head[a] as usize;
        }
        bottleneck = bottleneck.min(self.terminal[i]);
        let mut i = head;
        while self.parent[i] != TERMINAL {
            let a = self.parent[i] as usize;
            bottleneck = bottleneck.min(self.cap[a]);
            i = self.head[a] as usize;
        }
        bottleneck = bottleneck.min(-self.terminal[i]);
        self.cap[middle] -= bottleneck;
        self.cap[self.rev[middle] as usize] += bottleneck;
        let mut i = tail;
        while self.parent[i] != TERMINAL {
            let a = self.parent[i] as usize;
            let down = self.rev[a] as usize;
            self.cap[a] += bottleneck;
            self.cap[down] -= bottleneck;
            let up = self.head[a] as usize;
            if self.cap[down] <= EPS {
                self.parent[i] = ORPHAN;
                orphans.push_front(i as u32);
            }
            i = up;
        }
        self.terminal[i] -= bottleneck;
        if self.terminal[i] <= EPS {
            self.parent[i] = ORPHAN;
            orphans.push_front(i as u32);
        }
        let mut i = head;
        while self.parent[i] != TERMINAL {
            let a = self.parent[i] as usize;
            self.cap[self.rev[a] as usize] += bottleneck;
            self.cap[a] -= bottleneck;
            let up = self.head[a] as usize;
            if self.cap[a] <= EPS {
                self.parent[i] = ORPHAN;
                orphans.push_front(i as u32);
            }
            i = up;
        }
        self.terminal[i] += bottleneck;
        if self.terminal[i] >= -EPS {
            self.parent[i] = ORPHAN;
            orphans.push_front(i as u32);
        }
        bottleneck
    }

    /// Finds orphan i a new parent in its tree (the neighbour, linked by residual capacity in
    /// the tree's direction, nearest to a terminal that still roots it), or frees it, making
    /// its children orphans and its tree neighbours active.
    fn adopt(&mut self, i: usize, time: u32, active: &mut VecDeque<u32>, orphans: &mut VecDeque<u32>) {
        let sink = self.sink_tree[i];
        let mut best: Option<(usize, u32)> = None;
        for a in self.start[i] as usize..self.start[i + 1] as usize {
            // Capacity from j into i for the source tree, from i into j for the sink tree.
            let c = if sink { self.cap[a] } else { self.cap[self.rev[a] as usize] };
            let j = self.head[a] as usize;
            if c <= EPS || self.sink_tree[j] != sink || self.parent[j] == FREE {
                continue;
            }
            // Is j rooted at the terminal? Walk up, counting, until a node already checked in
            // this round, the terminal, or an orphan.
            let mut d = 0u32;
            let mut k = j;
            let rooted = loop {
                if self.stamp[k] == time {
                    d += self.dist[k];
                    break true;
                }
                let pa = self.parent[k];
                d += 1;
                if pa == TERMINAL {
                    self.stamp[k] = time;
                    self.dist[k] = 1;
                    break true;
                }
                if pa == ORPHAN || pa == FREE {
                    break false;
                }
                k = self.head[pa as usize] as usize;
            };
            if rooted {
                if best.is_none_or(|(_, bd)| d < bd) {
                    best = Some((a, d));
                }
                // Mark the path's distances for the next orphans.
                let mut k = j;
                let mut dk = d;
                while self.stamp[k] != time {
                    self.stamp[k] = time;
                    self.dist[k] = dk;
                    dk -= 1;
                    k = self.head[self.parent[k] as usize] as usize;
                }
            }
        }
        if let Some((a, d)) = best {
            self.parent[i] = a as u32;
            self.stamp[i] = time;
            self.dist[i] = d + 1;
            return;
        }
        self.parent[i] = FREE;
        for a in self.start[i] as usize..self.start[i + 1] as usize {
            let j = self.head[a] as usize;
            if self.sink_tree[j] != sink || self.parent[j] == FREE {
                continue;
            }
            let c = if sink { self.cap[a] } else { self.cap[self.rev[a] as usize] };
            if c > EPS {
                self.activate(j, active);
            }
            let pa = self.parent[j];
            if pa != TERMINAL && pa != ORPHAN && self.head[pa as usize] as usize == i {
                self.parent[j] = ORPHAN;
                orphans.push_back(j as u32);
            }
        }
    }

    /// The residual graph in CSR form and the trees' buffers.
    fn build(&mut self) {
        let n = self.nodes;
        let mut degree = vec![0u32; n];
        for &(p, q, _, _) in &self.pairs {
            degree[p as usize] += 1;
            degree[q as usize] += 1;
        }
        self.start.clear();
        self.start.push(0);
        for v in 0..n {
            let next = self.start[v] + degree[v];
            self.start.push(next);
        }
        let arcs = self.start[n] as usize;
        self.head.clear();
        self.head.resize(arcs, 0);
        self.cap.clear();
        self.cap.resize(arcs, 0.0);
        self.rev.clear();
        self.rev.resize(arcs, 0);
        let mut fill: Vec<u32> = self.start[..n].to_vec();
        for &(p, q, pq, qp) in &self.pairs {
            let (i, j) = (fill[p as usize] as usize, fill[q as usize] as usize);
            fill[p as usize] += 1;
            fill[q as usize] += 1;
            self.head[i] = q;
            self.cap[i] = pq;
            self.rev[i] = j as u32;
            self.head[j] = p;
            self.cap[j] = qp;
            self.rev[j] = i as u32;
        }
        for buf in [&mut self.stamp, &mut self.dist] {
            buf.clear();
            buf.resize(n, 0);
        }
        self.parent.clear();
        self.parent.resize(n, FREE);
        self.sink_tree.clear();
        self.sink_tree.resize(n, false);
        self.queued.clear();
        self.queued.resize(n, false);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use data_synth::rng::Rng;

    /// The minimum cut by enumeration of every source set, for small graphs.
    fn brute_force(n: usize, terminals: &[(f64, f64)], pairs: &[(usize, usize, f64, f64)]) -> f64 {
        (0..1u32 << n)
            .map(|mask| {
                let sink = |v: usize| mask >> v & 1 == 1;
                let mut c = 0.0;
                for (v, &(cs, ct)) in terminals.iter().enumerate() {
                    c += if sink(v) { cs } else { ct };
                }
                for &(p, q, pq, qp) in pairs {
                    if !sink(p) && sink(q) {
                        c += pq;
                    }
                    if sink(p) && !sink(q) {
                        c += qp;
                    }
                }
                c
            })
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn max_flow_equals_the_minimum_cut_by_enumeration() {
        let mut rng = Rng::new(11);
        let mut g = Graph::default();
        for trial in 0..400 {
            let n = 3 + trial % 10;
            let terminals: Vec<(f64, f64)> = (0..n).map(|_| (rng.uniform() * 3.0 * (rng.uniform() < 0.6) as u8 as f64, rng.uniform() * 3.0 * (rng.uniform() < 0.6) as u8 as f64)).collect();
            let pairs: Vec<(usize, usize, f64, f64)> = (0..(1 + trial % 3) * n)
                .map(|_| {
                    let p = rng.below(n as u64) as usize;
                    let q = (p + 1 + rng.below(n as u64 - 1) as usize) % n;
                    (p, q, rng.uniform() * 2.0, rng.uniform() * 2.0 * (rng.uniform() < 0.5) as u8 as f64)
                })
                .collect();
            g.clear(n);
            terminals.iter().enumerate().for_each(|(v, &(cs, ct))| g.add_terminal(v, cs, ct));
            pairs.iter().for_each(|&(p, q, pq, qp)| g.add_edge(p, q, pq, qp));
            let flow = g.max_flow();
            let exact = brute_force(n, &terminals, &pairs);
            assert!((flow - exact).abs() < 1e-9 * exact.max(1.0), "trial {trial}: flow {flow}, minimum cut {exact}");
            // The cut the flow leaves has the same capacity.
            let side = g.source_side();
            let mut cut = 0.0;
            for (v, &(cs, ct)) in terminals.iter().enumerate() {
                cut += if side[v] { ct } else { cs };
            }
            for &(p, q, pq, qp) in &pairs {
                cut += if side[p] && !side[q] { pq } else if !side[p] && side[q] { qp } else { 0.0 };
            }
            assert!((cut - exact).abs() < 1e-9 * exact.max(1.0), "trial {trial}: cut {cut}, minimum {exact}");
        }
    }
}
