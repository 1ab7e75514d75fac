//! The guided median's window as it slides along a row: the samples of each flow component kept
//! in value order from one centre to the next, so that a centre pays for the column that enters
//! and the one that leaves, not for sorting its whole window.
//!
//! A window of radius r and stride s samples the k × k points (x − r + s·c, y − r + s·q),
//! c, q ∈ 0..k, k = ⌊2r/s⌋ + 1, clipped to the frame. Moving the centre by s along the row drops
//! the leftmost column and adds one on the right (its k samples put in their places, each by
//! counting the samples below it); the other k − 1 columns keep their values, and so their
//! order. Only the weights change (the range weight follows the centre's intensity, the
//! spatial one its offsets), and they are looked up per sample when the sorted values are
//! scanned. A sample is a u64 whose high half orders as `f32::total_cmp` orders its value and
//! whose low half names its slot: its column's place in a ring of k columns, and its row.

use super::median::{from_ordered, ordered};

/// Samples a side of a window of this radius and stride: offsets −r, −r + s, … up to r.
pub fn samples_per_side(radius: usize, stride: usize) -> usize {
    2 * radius / stride + 1
}

/// Samples of the window within one pixel row of centres, in value order per component.
pub struct Window {
    /// Samples per side.
    k: usize,
    /// Ring position of the leftmost column.
    start: usize,
    /// The window's rows inside the frame: (row q, index of the row's first pixel).
    rows: Vec<(usize, usize)>,
    /// The two components' samples, sorted, each list ending in [`END`].
    u: Vec<u64>,
    v: Vec<u64>,
    /// An entering column's samples, and an insertion's output.
    fresh_u: Vec<u64>,
    fresh_v: Vec<u64>,
    inserted: Vec<u64>,
    /// Each slot's weight at the current centre (0 for a sample left out).
    weights: Vec<f32>,
}

/// How a window weighs its samples: the frame's size and the planes that the weights read.
pub struct Sampling<'a> {
    /// Frame width and height.
    pub size: (usize, usize),
    /// Window radius and stride.
    pub radius: usize,
    pub stride: usize,
    /// The two flow components being filtered (read only).
    pub u: &'a [f32],
    pub v: &'a [f32],
    /// Weight of sample (row q, column c) by its offset from the centre, at q·k + c.
    pub spatial: &'a [f32],
    /// Weight of an intensity difference d ∈ [0, 1], at ⌊d·bins⌋ (clamped to `bins`).
    pub range: &'a [f32],
    pub bins: usize,
    /// The guide image and the visibility (a sample with visibility 0 weighs 0.01 as much).
    pub guide: &'a [f32],
    pub visible: &'a [f32],
    /// Weights below this are left out.
    pub negligible: f32,
}

impl Sampling<'_> {
    /// The frame column of column `c` of the window centred on column x, if inside the frame.
    #[inline]
    fn column(&self, x: usize, c: usize) -> Option<usize> {
        (x + self.stride * c).checked_sub(self.radius).filter(|&xx| xx < self.size.0)
    }
}

/// A sample as a u64 in the order of its value (`f32::total_cmp`'s), its slot below: the
/// ordered integer's sign bit flipped, so that unsigned order matches.
#[inline]
fn key(value: f32, slot: usize) -> u64 {
    (((ordered(value) as u32) ^ 0x8000_0000) as u64) << 32 | slot as u64
}

/// The value of a key.
#[inline]
fn value(key: u64) -> f32 {
    from_ordered(((key >> 32) as u32 ^ 0x8000_0000) as i32)
}

#[inline]
fn slot(key: u64) -> usize {
    key as u32 as usize
}

/// Past every key: a key's low half is a slot, below 2³².
const END: u64 = u64::MAX;

/// Keys put into a list by one pass of [`insert`].
const LANES: usize = 8;

/// `a` (sorted, ending in [`END`]) with the keys of `b` (at most [`LANES`], in any order, none
/// in `a`) put in their places, into `out` (ending in `END`). Each key's place is counted, not
/// searched: a key of `a` moves up by the keys of `b` below it, and a key of `b` lands after the
/// keys of both lists below it. The counts are fixed-width compares against all of `b` at once,
/// with no step waiting on the last one's outcome, as a merge's steps do (0.89 of a branch-free
/// merge's time on a stereo pair's flow; dropping the leaving column in the same pass, 1.15).
fn insert(a: &[u64], b: &[u64], out: &mut Vec<u64>) {
    debug_assert!(b.len() <= LANES);
    let mut fresh = [END; LANES];
    fresh[..b.len()].copy_from_slice(b);
    let a = &a[..a.len() - 1];
    // Every place is written below: what a longer list left need not be cleared.
    out.resize(a.len() + b.len() + 1, END);
    out.truncate(a.len() + b.len() + 1);
    // Keys of `a` below each key of `b` (the spare lanes, END, are not used).
    let mut below = [0usize; LANES];
    for (i, &x) in a.iter().enumerate() {
        let mut shift = 0;
        for (f, n) in fresh.iter().zip(below.iter_mut()) {
            let lower = *f < x;
            shift += lower as usize;
            *n += !lower as usize;
        }
        out[i + shift] = x;
    }
    for (t, &f) in b.iter().enumerate() {
        let among = fresh.iter().map(|&g| (g < f) as usize).sum::<usize>();
        out[below[t] + among] = f;
    }
    out[a.len() + b.len()] = END;
}

/// Keeps the keys (ending in [`END`]) for which `keep` holds, in order, `END` last; branch-free.
fn retain(keys: &mut Vec<u64>, keep: impl Fn(u64) -> bool) {
    let mut kept = 0;
    for i in 0..keys.len() - 1 {
        let e = keys[i];
        keys[kept] = e;
        kept += keep(e) as usize;
    }
    keys[kept] = END;
    keys.truncate(kept + 1);
}

impl Window {
    /// An empty window of `k` samples a side.
    pub fn new(k: usize) -> Window {
        // Each list holds its end marker too.
        let cap = k * k + 1;
        Window {
            k,
            start: 0,
            rows: Vec::with_capacity(k),
            u: Vec::with_capacity(cap),
            v: Vec::with_capacity(cap),
            fresh_u: Vec::with_capacity(k + 1),
            fresh_v: Vec::with_capacity(k + 1),
            inserted: Vec::with_capacity(cap),
            weights: vec![0.0; k * k],
        }
    }

    /// Starts a row of centres: the window's rows that lie inside the frame.
    pub fn begin_row(&mut self, s: &Sampling, y: usize) {
        self.rows.clear();
        let (w, h) = s.size;
        self.rows.extend((0..self.k).filter_map(|q| (y + s.stride * q).checked_sub(s.radius).filter(|&yy| yy < h).map(|yy| (q, yy * w))));
    }

    /// The samples of frame column `xx` at ring position `p`, pushed onto `u` and `v`.
    fn push_column(rows: &[(usize, usize)], k: usize, s: &Sampling, xx: usize, p: usize, u: &mut Vec<u64>, v: &mut Vec<u64>) {
        for &(q, row) in rows {
            let j = row + xx;
            u.push(key(s.u[j], p * k + q));
            v.push(key(s.v[j], p * k + q));
        }
    }

    /// The window of the centre (x, y of the row begun), built from scratch.
    pub fn fill(&mut self, s: &Sampling, x: usize) {
        self.start = 0;
        self.u.clear();
        self.v.clear();
        for c in 0..self.k {
            if let Some(xx) = s.column(x, c) {
                Self::push_column(&self.rows, self.k, s, xx, c, &mut self.u, &mut self.v);
            }
        }
        self.u.sort_unstable();
        self.v.sort_unstable();
        self.u.push(END);
        self.v.push(END);
    }

    /// The window of centre x, from that of centre x − stride.
    pub fn slide(&mut self, s: &Sampling, x: usize) {
        let (k, leaving) = (self.k, self.start);
        let stays = |e: u64| slot(e).wrapping_sub(leaving * k) >= k;
        retain(&mut self.u, stays);
        retain(&mut self.v, stays);
        // The leaving column's ring position takes the entering one, now the rightmost.
        self.start = if leaving + 1 == k { 0 } else { leaving + 1 };
        if let Some(xx) = s.column(x, k - 1) {
            self.fresh_u.clear();
            self.fresh_v.clear();
            Self::push_column(&self.rows, k, s, xx, leaving, &mut self.fresh_u, &mut self.fresh_v);
            for (list, fresh) in [(&mut self.u, &self.fresh_u), (&mut self.v, &self.fresh_v)] {
                for group in fresh.chunks(LANES) {
                    insert(list, group, &mut self.inserted);
                    std::mem::swap(list, &mut self.inserted);
                }
            }
        }
    }

    /// Weighs the samples for the centre (x, y), whose guide intensity is `g0`: w = spatial ·
    /// range · visibility, left out (0) below `negligible`. Returns half the total weight.
    pub fn weigh(&mut self, s: &Sampling, x: usize, g0: f32) -> f64 {
        let k = self.k;
        // Summed by columns: the sums are exact (see `medians`), so their order is free, and the
        // columns' chains of additions overlap.
        let mut total = 0.0f64;
        for c in 0..k {
            let Some(xx) = s.column(x, c) else { continue };
            let p = if self.start + c >= k { self.start + c - k } else { self.start + c };
            let mut column = 0.0f64;
            for &(q, row) in &self.rows {
                let j = row + xx;
                // Through u32: the value lies in [0, bins], and x86-64 converts an f32 to a
                // 64-bit unsigned integer by two conversions and a blend.
                let d = ((s.guide[j] - g0).abs() * s.bins as f32).min(s.bins as f32) as u32 as usize;
                let o = if s.visible[j] > 0.0 { 1.0 } else { 0.01 };
                let wt = s.spatial[q * k + c] * s.range[d] * o;
                let wt = if wt >= s.negligible { wt } else { 0.0 };
                self.weights[p * k + q] = wt;
                column += wt as f64;
            }
            total += column;
        }
        0.5 * total
    }

    /// A component's sorted samples, without the end marker.
    fn samples<'a>(&self, keys: &'a [u64]) -> &'a [u64] {
        &keys[..keys.len() - 1]
    }

    /// The weighted medians of the two components: in value order, the first value at which
    /// the cumulative weight reaches `half` (from [`Window::weigh`]). Every partial sum is exact
    /// (f32 weights in [10⁻⁴, 1], at most 41² of them, span fewer than 53 bits), so the value
    /// is that of any order of summation, and samples of equal value may come in any order.
    /// None when no sample counts (a window that misses its centre, whose stride does not divide
    /// its radius, can leave every sample out).
    pub fn medians(&self, half: f64) -> Option<(f32, f32)> {
        if half <= 0.0 {
            return None;
        }
        let median = |keys: &[u64]| {
            let mut acc = 0.0f64;
            for &e in keys {
                acc += self.weights[slot(e)] as f64;
                if acc >= half {
                    return value(e);
                }
            }
            keys.last().map_or(0.0, |&e| value(e))
        };
        Some((median(self.samples(&self.u)), median(self.samples(&self.v))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Keys order as `total_cmp` orders their values, and give back the value's bits and slot.
    #[test]
    fn keys_keep_the_value_order_and_bits() {
        let vals = [f32::NEG_INFINITY, -3.5, -1e-30, -0.0, 0.0, 1e-30, 0.25, 7.0, f32::INFINITY];
        for &a in &vals {
            for &b in &vals {
                assert_eq!((key(a, 5) >> 32).cmp(&(key(b, 900) >> 32)), a.total_cmp(&b), "{a} vs {b}");
            }
            let e = key(a, 1680);
            assert_eq!((value(e).to_bits(), slot(e)), (a.to_bits(), 1680));
        }
    }

    /// Sliding the window along a row gives, at every centre, the samples (values and slots'
    /// weights) of the window filled there from scratch, in the same value order: for radii,
    /// strides and widths that clip the window at both ends.
    #[test]
    fn a_slid_window_is_the_window_filled_there() {
        let mut rng = data_synth::rng::Rng::new(3);
        for (w, h, radius, stride) in [(23usize, 9usize, 6usize, 2usize), (11, 7, 4, 1), (30, 12, 7, 3), (5, 5, 6, 2)] {
            let n = w * h;
            // Rounded values, so that ties of value occur.
            let u: Vec<f32> = (0..n).map(|_| (rng.normal() as f32 * 2.0).round() * 0.5).collect();
            let v: Vec<f32> = (0..n).map(|_| rng.normal() as f32).collect();
            let guide: Vec<f32> = (0..n).map(|_| rng.uniform() as f32).collect();
            let visible: Vec<f32> = (0..n).map(|_| (rng.uniform() < 0.8) as u8 as f32).collect();
            let k = samples_per_side(radius, stride);
            let spatial: Vec<f32> = (0..k * k).map(|_| rng.uniform() as f32).collect();
            let range: Vec<f32> = (0..=64).map(|b| (-(b as f32) / 16.0).exp()).collect();
            let s = Sampling { size: (w, h), radius, stride, u: &u, v: &v, spatial: &spatial, range: &range, bins: 64, guide: &guide, visible: &visible, negligible: 0.05 };
            let (mut slid, mut filled) = (Window::new(k), Window::new(k));
            // A list's (value, weight) pairs; it must end in the end marker.
            let listed = |win: &Window, keys: &[u64]| {
                assert_eq!(keys.last(), Some(&END));
                win.samples(keys).iter().map(|&e| (value(e).to_bits(), win.weights[slot(e)].to_bits())).collect::<Vec<_>>()
            };
            for y in 0..h {
                slid.begin_row(&s, y);
                filled.begin_row(&s, y);
                for class in 0..stride.min(w) {
                    for (step, x) in (class..w).step_by(stride).enumerate() {
                        if step == 0 {
                            slid.fill(&s, x);
                        } else {
                            slid.slide(&s, x);
                        }
                        filled.fill(&s, x);
                        let g0 = guide[y * w + x];
                        let (a, b) = (slid.weigh(&s, x, g0), filled.weigh(&s, x, g0));
                        assert_eq!(a, b);
                        // Equal values may sit in either order; their weights then differ, so
                        // compare the sorted (value, weight) lists.
                        let mut pairs = [listed(&slid, &slid.u), listed(&filled, &filled.u), listed(&slid, &slid.v), listed(&filled, &filled.v)];
                        pairs.iter_mut().for_each(|p| p.sort_unstable());
                        assert_eq!(pairs[0], pairs[1], "u at ({x}, {y}), {w}x{h} r{radius} s{stride}");
                        assert_eq!(pairs[2], pairs[3], "v at ({x}, {y})");
                        assert_eq!(slid.medians(a), filled.medians(b));
                    }
                }
            }
        }
    }
}
