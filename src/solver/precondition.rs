//! The L-BFGS solver's initial inverse Hessian H₀ ≈ A⁻¹, from the energy's Hessian model A
//! (`energy::Curvature`: 2×2 data blocks per pixel plus a smoothness Laplacian per channel).
//!
//! - `Diagonal`: H₀ = diag(A)⁻¹ (Jacobi). Cheap, but a flat region gets no help: information
//!   crosses it one pixel per iteration.
//! - `RedBlack`: H₀ = k symmetric red-black block Gauss–Seidel iterations on Ã z = r from z = 0,
//!   Ã being A with the mean of the u and v Laplacians on both channels (half the bytes to
//!   stream: 20 % faster at the same Middlebury EPE, 0.317 against 0.315).
//!   Pixels are coloured like a chequerboard; a pixel's neighbours all have the other colour, so
//!   each half-sweep solves every pixel of one colour exactly (its 2×2 block, u and v coupled)
//!   given the other colour. The half-sweeps run as a wavefront over bands of rows, cache-blocked
//!   in time (see `RedBlack::apply`), with the result of whole sweeps bit for bit. The
//!   sequence R, B, R, …, R is a palindrome, which
//!   makes the operator symmetric, and it is positive definite because Gauss–Seidel converges
//!   on a symmetric positive definite A — so it is a valid H₀ for L-BFGS (Nocedal & Wright
//!   §7.2), and a far better one where the smoothness couples the unknowns.
//!
//! Diagonals are floored at 1e-3 of their mean so that pixels without curvature (no texture,
//! no smoothness pull) do not get unbounded steps.

use super::multigrid::Multigrid;
use crate::energy::{rows_per_task, Curvature};
use rayon::prelude::*;
use wide::f32x8;

/// H₀, applied in place.
pub enum Preconditioner {
    /// diag(A)⁻¹, planar.
    Diagonal(Vec<f32>),
    /// Red-black symmetric Gauss–Seidel.
    RedBlack(Box<RedBlack>),
    /// A multigrid V-cycle with red-black smoothing (see `multigrid`).
    Multigrid(Box<Multigrid>),
}

impl Preconditioner {
    /// Jacobi: the inverse of A's diagonal.
    pub fn diagonal(c: &Curvature) -> Self {
        let d = c.full_diagonal();
        let floor = floor_of(c);
        Preconditioner::Diagonal(d.iter().map(|&x| 1.0 / x.max(floor)).collect())
    }

    /// `iterations` symmetric red-black Gauss–Seidel iterations (at least 1).
    pub fn red_black(c: &Curvature, iterations: usize) -> Self {
        Preconditioner::RedBlack(Box::new(RedBlack::new(c, iterations.max(1))))
    }

    /// One symmetric V-cycle: `smoothing` red-black iterations before and after each coarse
    /// correction, down to a grid of at most [`super::multigrid::COARSEST_PIXELS`] pixels.
    pub fn multigrid(c: &Curvature, smoothing: usize) -> Self {
        Preconditioner::Multigrid(Box::new(Multigrid::new(c, smoothing.max(1), super::multigrid::COARSE_EDGES)))
    }

    /// v ← H₀ v.
    pub fn apply(&mut self, v: &mut [f32]) {
        match self {
            Preconditioner::Diagonal(d) => v.par_iter_mut().zip(d.par_iter()).for_each(|(x, &di)| *x *= di),
            Preconditioner::RedBlack(rb) => rb.apply(v),
            Preconditioner::Multigrid(mg) => mg.apply(v),
        }
    }

    /// yᵀH₀y, by one application to a copy of y.
    pub fn quadratic(&mut self, y: &[f32]) -> f64 {
        let mut z = y.to_vec();
        self.apply(&mut z);
        super::vecops::dot(y, &z)
    }
}

/// The floor of the diagonal entries: 1e-3 of their mean (see the module's doc).
fn floor_of(c: &Curvature) -> f32 {
    (1e-3 * c.diagonal_mean()).max(1e-30) as f32
}

/// One colour's pixels, row by row (`half` slots a row, the last unused on odd rows), in blocks
/// of [`LANES`] pixels that hold each of a pixel's [`FIELDS`] quantities as one vector: a
/// half-sweep's inner loop then reads all of them from one pointer at fixed offsets. As nine
/// planes (with stride-1 reads, which had replaced records and stride-2 reads of the full grid:
/// 11.5 → 7.7 ms on 584×388) the loop kept 17 pointers for 15 registers and reloaded some from
/// the stack at every step.
#[derive(Default)]
struct Colour {
    /// `blocks` (= ⌈half / LANES⌉) a row, h rows; the lanes past a row's last pixel are zero.
    blocks: Vec<Block>,
}

/// Pixels a block holds: one f32x8.
const LANES: usize = 8;

/// A block's quantities, [`FIELDS`] of them, each over the block's [`LANES`] pixels.
type Block = [[f32; LANES]; FIELDS];

/// A pixel's quantities in a [`Block`]: the inverse of its 2×2 block of Ã (uu, uv, vv), its
/// edge weights to the left, right, upper and lower neighbours, and the right-hand side's u and
/// v, gathered once per application.
const FIELDS: usize = 9;
const INV: usize = 0;
const EDGES: usize = 3;
const RHS: usize = 7;

impl Colour {
    /// Quantity `field` of pixel k of row y (`blocks` blocks a row).
    #[cfg(test)]
    fn at(&self, blocks: usize, field: usize, y: usize, k: usize) -> f32 {
        self.blocks[y * blocks + k / LANES][field][k % LANES]
    }
}

/// A band of rows that one task takes through every half-sweep (see [`RedBlack::apply`]).
struct Band {
    /// The rows whose result this band delivers.
    rows: std::ops::Range<usize>,
    /// The first row it solves: the first half-sweep's, `rows.start` less the halo (one row per
    /// later half-sweep), clipped at 0. The last, hi − 1, is `rows.end − 1` plus the halo,
    /// clipped at the frame.
    lo: usize,
    /// The solution's planes for rows lo − 1 ..= hi, z[colour][channel]: (hi − lo + 2) rows of
    /// `half + 2` entries, the first and last rows and the first and last entries of each a
    /// ring of zeros; entry k of image row y at (y − lo + 1)(half + 2) + k + 1.
    z: [[Vec<f32>; 2]; 2],
}

/// The red-black Gauss–Seidel preconditioner; buffers are allocated once per level: 44 bytes a
/// pixel (the memory budget is 300 for the whole solve).
pub struct RedBlack {
    width: usize,
    height: usize,
    half: usize,
    /// Blocks of a colour's row: ⌈half / LANES⌉.
    blocks: usize,
    iterations: usize,
    colours: [Colour; 2],
    bands: Vec<Band>,
}

/// A band recomputes up to 2k rows of its neighbours' (the halo, one row per half-sweep after the
/// first, k iterations), so a band shorter than this many times the 2k + 1 half-sweeps is not
/// split off: a level too short for two such bands is one band, where the redundant rows would
/// cost more than a second worker saves.
const MIN_BAND_SWEEPS: usize = 2;

impl RedBlack {
    pub(super) fn new(c: &Curvature, iterations: usize) -> Self {
        Self::with_bands(c, iterations, rayon::current_num_threads())
    }

    /// As [`RedBlack::new`], in at most `bands` bands (the result is the same for any count).
    fn with_bands(c: &Curvature, iterations: usize, bands: usize) -> Self {
        let (w, h) = (c.width, c.height);
        let n = w * h;
        let (half, s) = (w.div_ceil(2), w + 2);
        let floor = floor_of(c);
        // Edge weights, the mean of the u and v channels' (one Laplacian for both halves the
        // bytes the sweeps stream), on the full grid with a ring of zeros: (h + 2) rows of w + 2;
        // `ex` at (y + 1)(w + 2) + x + 1 joins (x, y) and (x + 1, y), `ey` there joins (x, y) and
        // (x, y + 1). Each colour then takes its pixels' four edges from them.
        let (mut ex, mut ey) = (vec![0.0f32; (h + 2) * s], vec![0.0f32; (h + 2) * s]);
        ex[s..(h + 1) * s].par_chunks_mut(s).zip(ey[s..(h + 1) * s].par_chunks_mut(s)).enumerate().for_each(|(y, (rx, ry))| {
            for x in 0..w {
                let i = y * w + x;
                if x + 1 < w {
                    rx[x + 1] = 0.5 * (c.wx.data[i] + c.wx.data[n + i]);
                }
                if y + 1 < h {
                    ry[x + 1] = 0.5 * (c.wy.data[i] + c.wy.data[n + i]);
                }
            }
        });
        let blocks = half.div_ceil(LANES);
        let mut colours: [Colour; 2] = Default::default();
        for (col, cc) in colours.iter_mut().enumerate() {
            cc.blocks = vec![[[0.0; LANES]; FIELDS]; h * blocks];
            cc.blocks.par_chunks_mut(blocks).enumerate().for_each(|(y, row)| {
                for k in 0..half {
                    let x = 2 * k + ((col + y) & 1);
                    if x >= w {
                        continue;
                    }
                    let (i, p) = (y * w + x, (y + 1) * s + x + 1);
                    let (block, l) = (&mut row[k / LANES], k % LANES);
                    let e = [ex[p - 1], ex[p], ey[p - s], ey[p]];
                    for (f, e) in e.into_iter().enumerate() {
                        block[EDGES + f][l] = e;
                    }
                    let sum = ex[p - 1] + ex[p] + ey[p - s] + ey[p];
                    let (a, b, d) = ((c.diag.data[i] + sum).max(floor), c.cross[i], (c.diag.data[n + i] + sum).max(floor));
                    let det = a * d - b * b;
                    // The data block is a sum of k∇S∇Sᵀ, k ≥ 0, so det ≥ 0 before the edges are
                    // added; drop the coupling if rounding says otherwise.
                    let inv = if det > 1e-6 * a * d { [d / det, -b / det, a / det] } else { [1.0 / a, 0.0, 1.0 / d] };
                    for (f, m) in inv.into_iter().enumerate() {
                        block[INV + f][l] = m;
                    }
                }
            });
        }
        let sweeps = 2 * iterations + 1;
        let count = bands.clamp(1, (h / (MIN_BAND_SWEEPS * sweeps)).max(1));
        let bands = (0..count)
            .map(|i| {
                let rows = i * h / count..(i + 1) * h / count;
                let (lo, hi) = (rows.start.saturating_sub(sweeps - 1), (rows.end + sweeps - 1).min(h));
                let plane = || vec![0.0f32; (hi - lo + 2) * (half + 2)];
                Band { rows, lo, z: [[plane(), plane()], [plane(), plane()]] }
            })
            .collect();
        RedBlack { width: w, height: h, half, blocks, iterations, colours, bands }
    }

    /// v ← H₀ v: z = 0, then R, (B, R) × iterations, each half-sweep solving every pixel of one
    /// colour given the other: z_i = B_i⁻¹ (r_i + Σ_j w_ij z_j), B_i the 2×2 block plus Σ_j w_ij
    /// on its diagonal.
    ///
    /// Done as a wavefront, cache-blocked in time: half-sweep s of row y reads only the other
    /// colour's rows y − 1 ..= y + 1 as half-sweep s − 1 left them, so step t solves row t − s of
    /// every half-sweep s in increasing s, and the rows in flight (one per half-sweep, 33 at
    /// 16 iterations) stay in the core's cache, where sweeping the whole level 33 times streamed
    /// it from memory each time. Each band of rows is one task, with a private copy of z that
    /// reaches one row further out per earlier half-sweep (the halo), so bands need nothing from
    /// each other: every value is computed from the same inputs in the same order as by whole
    /// sweeps, and the result is the same bit for bit whatever the bands.
    pub(super) fn apply(&mut self, v: &mut [f32]) {
        let (w, h, half, blocks) = (self.width, self.height, self.half, self.blocks);
        let n = w * h;
        let (vu, vv) = v.split_at_mut(n);
        // Each colour's right-hand side gathered from v.
        for (col, cc) in self.colours.iter_mut().enumerate() {
            cc.blocks.par_chunks_mut(blocks).enumerate().with_min_len(rows_per_task(half)).for_each(|(y, row)| {
                let x0 = (col + y) & 1;
                for (k, x) in (x0..w).step_by(2).enumerate() {
                    let (block, l) = (&mut row[k / LANES], k % LANES);
                    (block[RHS][l], block[RHS + 1][l]) = (vu[y * w + x], vv[y * w + x]);
                }
            });
        }
        // Each band writes its own rows of v.
        let mut outputs = Vec::with_capacity(self.bands.len());
        let (mut ru, mut rv) = (vu, vv);
        for band in &self.bands {
            let len = band.rows.len() * w;
            let (bu, rest_u) = std::mem::take(&mut ru).split_at_mut(len);
            let (bv, rest_v) = std::mem::take(&mut rv).split_at_mut(len);
            (ru, rv) = (rest_u, rest_v);
            outputs.push((bu, bv));
        }
        let (colours, sweeps) = (&self.colours, 2 * self.iterations + 1);
        self.bands.par_iter_mut().zip(outputs).for_each(|(band, (ou, ov))| band.solve(colours, (w, h, half, blocks), sweeps, ou, ov));
    }
    /// res ← res − Ã z over the grid, then `coarse` = Pᵀ res (each coarse cell the sum of its
    /// up to 2×2 children), in one pass over pairs of rows. Ã is the matrix whose Gauss–Seidel
    /// iterations `apply` runs. Pixels of colour `zeroed` get a residual of 0: a half-sweep of
    /// that colour has just solved them exactly. The multigrid cycle's first residual.
    pub(super) fn residual_restricted(&self, res: &mut [f32], z: &[f32], zeroed: Option<usize>, coarse: &mut [f32]) {
        let (w, h) = (self.width, self.height);
        let (wc, nc) = (w.div_ceil(2), w.div_ceil(2) * h.div_ceil(2));
        let (ru, rv) = res.split_at_mut(w * h);
        let (cu, cv) = coarse.split_at_mut(nc);
        let fine = ru.par_chunks_mut(2 * w).zip(rv.par_chunks_mut(2 * w));
        fine.zip(cu.par_chunks_mut(wc).zip(cv.par_chunks_mut(wc))).enumerate().with_min_len(rows_per_task(2 * w)).for_each(|(yc, ((ru, rv), (cu, cv)))| {
            for (j, (ru, rv)) in ru.chunks_mut(w).zip(rv.chunks_mut(w)).enumerate() {
                self.residual_row(2 * yc + j, z, 0, zeroed, ru, rv);
            }
            let rows = ru.len() / w;
            for xc in 0..wc {
                let (mut su, mut sv) = (0.0f32, 0.0f32);
                for j in 0..rows {
                    for x in 2 * xc..(2 * xc + 2).min(w) {
                        su += ru[j * w + x];
                        sv += rv[j * w + x];
                    }
                }
                (cu[xc], cv[xc]) = (su, sv);
            }
        });
    }

    /// res ← res − Ã P e and z ← z + P e, P copying each cell of `e` (planar over the grid one
    /// coarser) to its 2×2 children: the multigrid cycle's coarse correction, in one pass.
    pub(super) fn residual_prolonged(&self, res: &mut [f32], e: &[f32], z: &mut [f32]) {
        let (w, h) = (self.width, self.height);
        let (wc, nc) = (w.div_ceil(2), w.div_ceil(2) * h.div_ceil(2));
        let (ru, rv) = res.split_at_mut(w * h);
        let (zu, zv) = z.split_at_mut(w * h);
        let fine = ru.par_chunks_mut(w).zip(rv.par_chunks_mut(w));
        fine.zip(zu.par_chunks_mut(w).zip(zv.par_chunks_mut(w))).enumerate().with_min_len(rows_per_task(w)).for_each(|(y, ((ru, rv), (zu, zv)))| {
            self.residual_row(y, e, 1, None, ru, rv);
            let (eu, ev) = (&e[(y / 2) * wc..(y / 2) * wc + wc], &e[nc + (y / 2) * wc..nc + (y / 2) * wc + wc]);
            for x in 0..w {
                zu[x] += eu[x / 2];
                zv[x] += ev[x / 2];
            }
        });
    }

    /// Ã at pixel (x, y): its 2×2 block [[a, b], [b, d]], taken back from the stored inverse,
    /// and its edge weights (left, right, up, down).
    #[inline]
    fn model_at(&self, x: usize, y: usize) -> ([f32; 3], [f32; 4]) {
        let k = x >> 1;
        let (m, l) = (&self.colours[(x + y) & 1].blocks[y * self.blocks + k / LANES], k % LANES);
        let (p, q, r) = (m[INV][l], m[INV + 1][l], m[INV + 2][l]);
        let inv = 1.0 / (p * r - q * q);
        ([r * inv, -q * inv, p * inv], [m[EDGES][l], m[EDGES + 1][l], m[EDGES + 2][l], m[EDGES + 3][l]])
    }

    /// Row y of res ← res − Ã x, `x` planar over this grid (`shift` 0) or over one 2^shift
    /// times coarser, each of its cells standing for its 2^shift × 2^shift pixels. Each pixel's
    /// 2×2 block is taken back from its stored inverse.
    fn residual_row(&self, y: usize, x: &[f32], shift: u32, zeroed: Option<usize>, ru: &mut [f32], rv: &mut [f32]) {
        let (w, h) = (self.width, self.height);
        let (wx, hx) = (w.div_ceil(1 << shift), h.div_ceil(1 << shift));
        let (xu, xv) = x.split_at(wx * hx);
        let row = |y: usize| (y >> shift) * wx..(y >> shift) * wx + wx;
        let (up, dn) = (y.saturating_sub(1), (y + 1).min(h - 1));
        let (cu, uu, du) = (&xu[row(y)], &xu[row(up)], &xu[row(dn)]);
        let (cv, uv, dv) = (&xv[row(y)], &xv[row(up)], &xv[row(dn)]);
        for xx in 0..w {
            if zeroed == Some((xx + y) & 1) {
                (ru[xx], rv[xx]) = (0.0, 0.0);
                continue;
            }
            let ([a, b, d], [el, er, eu, ed]) = self.model_at(xx, y);
            let (c, left, right) = (xx >> shift, xx.saturating_sub(1) >> shift, (xx + 1).min(w - 1) >> shift);
            let su = a * cu[c] + b * cv[c] - (el * cu[left] + er * cu[right] + eu * uu[c] + ed * du[c]);
            let sv = b * cu[c] + d * cv[c] - (el * cv[left] + er * cv[right] + eu * uv[c] + ed * dv[c]);
            ru[xx] -= su;
            rv[xx] -= sv;
        }
    }

    /// PᵀÃP one grid coarser (⌈w/2⌉ × ⌈h/2⌉) as a `Curvature`, P copying each coarse cell to
    /// its up to 2×2 children: each coarse block is the sum of the children's blocks of Ã less
    /// their edges (the data blocks), and each coarse edge the sum of the fine edges between the
    /// two cells, times `coarse_edges` (1 = Galerkin), on both channels.
    pub(super) fn coarsened(&self, coarse_edges: f32) -> Curvature {
        let (w, h) = (self.width, self.height);
        let (wc, hc) = (w.div_ceil(2), h.div_ceil(2));
        let nc = wc * hc;
        let mut out = Curvature::zeros(wc, hc);
        let (du, dv) = out.diag.data.split_at_mut(nc);
        let (wx, wy) = (&mut out.wx.data[..nc], &mut out.wy.data[..nc]);
        let rows = du.par_chunks_mut(wc).zip(dv.par_chunks_mut(wc)).zip(out.cross.par_chunks_mut(wc)).zip(wx.par_chunks_mut(wc).zip(wy.par_chunks_mut(wc)));
        rows.enumerate().with_min_len(rows_per_task(2 * w)).for_each(|(yc, (((du, dv), cr), (wx, wy)))| {
            for y in 2 * yc..(2 * yc + 2).min(h) {
                for x in 0..w {
                    let xc = x >> 1;
                    let ([a, b, d], edges) = self.model_at(x, y);
                    let sum = edges[0] + edges[1] + edges[2] + edges[3];
                    du[xc] += a - sum;
                    dv[xc] += d - sum;
                    cr[xc] += b;
                    if x & 1 == 1 {
                        wx[xc] += coarse_edges * edges[1];
                    }
                    if y & 1 == 1 {
                        wy[xc] += coarse_edges * edges[3];
                    }
                }
            }
        });
        let (wx, wy) = (out.wx.data.split_at_mut(nc), out.wy.data.split_at_mut(nc));
        wx.1.copy_from_slice(wx.0);
        wy.1.copy_from_slice(wy.0);
        out
    }
}

impl Band {
    /// All `sweeps` half-sweeps over this band and its halo, then z scattered into the band's
    /// rows of v (`ou`, `ov`).
    fn solve(&mut self, colours: &[Colour; 2], (w, h, half, blocks): (usize, usize, usize, usize), sweeps: usize, ou: &mut [f32], ov: &mut [f32]) {
        for p in self.z.iter_mut().flatten() {
            p.fill(0.0);
        }
        let (a, b, lo) = (self.rows.start, self.rows.end, self.lo);
        // Half-sweep s is needed on rows reaching (sweeps − 1 − s) beyond the band: the last
        // (red) on the band itself, each earlier one a row further, for the next to read.
        let reach = |s: usize| (a.saturating_sub(sweeps - 1 - s), (b + sweeps - 1 - s).min(h));
        let last = reach(0).1 + sweeps - 1;
        for t in lo..last {
            for s in 0..sweeps.min(t + 1) {
                let y = t - s;
                let (from, to) = reach(s);
                if y < from {
                    break; // y falls and `from` rises with s
                }
                if y < to {
                    self.sweep_row(&colours[s & 1], s & 1, y, w, (half, blocks));
                }
            }
        }
        let sz = half + 2;
        for (y, (ru, rv)) in (a..b).zip(ou.chunks_mut(w).zip(ov.chunks_mut(w))) {
            for x in 0..w {
                let at = (y - lo + 1) * sz + x / 2 + 1;
                let z = &self.z[(x + y) & 1];
                (ru[x], rv[x]) = (z[0][at], z[1][at]);
            }
        }
    }

    /// Row y of a half-sweep of colour `col` (`me`), given the other colour's z.
    /// z has a zero guard ring and the edges of missing neighbours are zero, so the loop has no
    /// boundary branches: a missing neighbour reads a guard zero through a zero edge weight.
    fn sweep_row(&mut self, me: &Colour, col: usize, y: usize, w: usize, (half, blocks): (usize, usize)) {
        let (sz, yb) = (half + 2, y - self.lo + 1);
        let (first, second) = self.z.split_at_mut(1);
        let ([zu, zv], [ou, ov]) = if col == 0 { (&mut first[0], &second[0]) } else { (&mut second[0], &first[0]) };
        let x0 = (col + y) & 1;
        let count = (w - x0).div_ceil(2);
        fn part(p: &[f32], from: usize, len: usize) -> &[f32] {
            &p[from..from + len]
        }
        // Pixel k of this row is x = x0 + 2k; its left and right neighbours are the other
        // colour's padded entries x0 + k and x0 + k + 1 of the same row, the upper and
        // lower ones entry k + 1 of the rows above and below.
        let row = |p| (part(p, yb * sz + x0, count + 1), part(p, (yb - 1) * sz + 1, count), part(p, (yb + 1) * sz + 1, count));
        let ((lru, upu, dnu), (lrv, upv, dnv)) = (row(ou), row(ov));
        let at = yb * sz + 1;
        let (zu, zv) = (&mut zu[at..at + count], &mut zv[at..at + count]);
        let own = &me.blocks[y * blocks..(y + 1) * blocks];
        let full = count / LANES;
        // Whole blocks as f32x8; each lane's sums are the scalar tail's, in the same order.
        let lanes = |p: &[f32], k: usize| f32x8::from(<[f32; LANES]>::try_from(&p[k..k + LANES]).expect("a block of lanes"));
        for (b, m) in own[..full].iter().enumerate() {
            let k = b * LANES;
            let f = |i: usize| f32x8::from(m[i]);
            let bu = f(RHS) + f(EDGES) * lanes(lru, k) + f(EDGES + 1) * lanes(lru, k + 1) + f(EDGES + 2) * lanes(upu, k) + f(EDGES + 3) * lanes(dnu, k);
            let bv = f(RHS + 1) + f(EDGES) * lanes(lrv, k) + f(EDGES + 1) * lanes(lrv, k + 1) + f(EDGES + 2) * lanes(upv, k) + f(EDGES + 3) * lanes(dnv, k);
            zu[k..k + LANES].copy_from_slice(&(f(INV) * bu + f(INV + 1) * bv).to_array());
            zv[k..k + LANES].copy_from_slice(&(f(INV + 1) * bu + f(INV + 2) * bv).to_array());
        }
        for k in full * LANES..count {
            let (m, l) = (&own[k / LANES], k % LANES);
            let f = |i: usize| m[i][l];
            let bu = f(RHS) + f(EDGES) * lru[k] + f(EDGES + 1) * lru[k + 1] + f(EDGES + 2) * upu[k] + f(EDGES + 3) * dnu[k];
            let bv = f(RHS + 1) + f(EDGES) * lrv[k] + f(EDGES + 1) * lrv[k + 1] + f(EDGES + 2) * upv[k] + f(EDGES + 3) * dnv[k];
            (zu[k], zv[k]) = (f(INV) * bu + f(INV + 1) * bv, f(INV + 1) * bu + f(INV + 2) * bv);
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A random SPD model: PSD 2×2 blocks and positive edge weights, some regions flat. The
    /// channels share their edge weights, as the preconditioner's Laplacian does (it takes the
    /// channel mean), so that A⁻¹ is what many iterations must converge to.
    fn random_model(w: usize, h: usize, seed: u64) -> Curvature {
        random_model_with(w, h, seed, 1.0, 0.05, true)
    }

    /// A random SPD model: data blocks k s sᵀ with k uniform in [0, `data`) (1e-4 on the left
    /// third where `flat_third`), edge weights uniform in [`edges`, `edges` + 1).
    pub(crate) fn random_model_with(w: usize, h: usize, seed: u64, data: f32, edges: f32, flat_third: bool) -> Curvature {
        let mut rng = data_synth::rng::Rng::new(seed);
        let n = w * h;
        let mut c = Curvature::zeros(w, h);
        for i in 0..n {
            let flat = flat_third && (i % w) < w / 3;
            let (sx, sy) = (rng.uniform() as f32 - 0.5, rng.uniform() as f32 - 0.5);
            let k = if flat { 1e-4 } else { data * rng.uniform() as f32 };
            c.diag.data[i] = k * sx * sx;
            c.diag.data[n + i] = k * sy * sy;
            c.cross[i] = k * sx * sy;
            let (ex, ey) = (edges + rng.uniform() as f32, edges + rng.uniform() as f32);
            for p in 0..2 {
                if i % w + 1 < w {
                    c.wx.data[p * n + i] = ex;
                }
                if i / w + 1 < h {
                    c.wy.data[p * n + i] = ey;
                }
            }
        }
        c
    }

    pub(crate) fn random_field(n: usize, seed: u64) -> Vec<f32> {
        let mut rng = data_synth::rng::Rng::new(seed);
        (0..n).map(|_| rng.uniform() as f32 - 0.5).collect()
    }

    /// |yᵀPx − xᵀPy| / max(|yᵀPx|, |xᵀPy|), and Px, Py.
    pub(crate) fn asymmetry(p: &mut Preconditioner, x: &[f32], y: &[f32]) -> (f64, Vec<f32>, Vec<f32>) {
        let (mut px, mut py) = (x.to_vec(), y.to_vec());
        p.apply(&mut px);
        p.apply(&mut py);
        let (a, b) = (dot(y, &px), dot(x, &py));
        ((a - b).abs() / a.abs().max(b.abs()), px, py)
    }

    pub(crate) fn dot(a: &[f32], b: &[f32]) -> f64 {
        a.iter().zip(b).map(|(&x, &y)| x as f64 * y as f64).sum()
    }

    #[test]
    fn red_black_is_symmetric_positive_and_approaches_the_inverse() {
        let (w, h) = (13, 9); // odd sizes: rows of unequal colour counts
        let c = random_model(w, h, 5);
        let (x, y) = (random_field(2 * w * h, 1), random_field(2 * w * h, 2));
        let mut residuals = Vec::new();
        for iters in [1, 3, 10, 40, 1000] {
            let mut p = Preconditioner::red_black(&c, iters);
            let (asym, px, py) = asymmetry(&mut p, &x, &y);
            println!("red-black, {iters} iterations: |yᵀPx − xᵀPy| / |yᵀPx| = {asym:.1e}");
            assert!(asym < 1e-5, "not symmetric: {asym}");
            assert!(dot(&x, &px) > 0.0 && dot(&y, &py) > 0.0, "not positive");
            // ‖A P x − x‖ / ‖x‖ must fall towards 0 as the iterations grow.
            let mut apx = vec![0.0; x.len()];
            c.apply(&px, &mut apx);
            let r: f64 = apx.iter().zip(&x).map(|(&a, &b)| (a - b) as f64 * (a - b) as f64).sum::<f64>().sqrt() / dot(&x, &x).sqrt();
            residuals.push(r);
        }
        println!("‖APx − x‖/‖x‖ by iterations 1, 3, 10, 40, 1000: {residuals:?}");
        assert!(residuals.windows(2).all(|p| p[1] < p[0]), "{residuals:?}");
        // Gauss–Seidel converges on an SPD matrix, so many iterations give A⁻¹ itself.
        assert!(residuals[4] < 1e-4, "{residuals:?}");
    }

    /// The preconditioner by whole half-sweeps over the full grid, one after another, the
    /// schedule that the banded wavefront must reproduce: the same blocks and edges (taken from
    /// the colour planes) and each pixel's sum in the same order, neighbours outside the frame
    /// reading 0.
    fn whole_sweeps(rb: &RedBlack, v: &[f32]) -> Vec<f32> {
        let (w, h) = (rb.width, rb.height);
        let n = w * h;
        let mut z = vec![0.0f32; 2 * n];
        for s in 0..2 * rb.iterations + 1 {
            let col = s & 1;
            let me = &rb.colours[col];
            for y in 0..h {
                for x in ((col + y) & 1..w).step_by(2) {
                    let at = |c: usize, xx: isize, yy: isize| if xx < 0 || yy < 0 || xx >= w as isize || yy >= h as isize { 0.0 } else { z[c * n + yy as usize * w + xx as usize] };
                    let (xi, yi) = (x as isize, y as isize);
                    let e = |i: usize| me.at(rb.blocks, EDGES + i, y, x / 2);
                    let b = |c: usize| v[c * n + y * w + x] + e(0) * at(c, xi - 1, yi) + e(1) * at(c, xi + 1, yi) + e(2) * at(c, xi, yi - 1) + e(3) * at(c, xi, yi + 1);
                    let (bu, bv) = (b(0), b(1));
                    let m = |i: usize| me.at(rb.blocks, INV + i, y, x / 2);
                    (z[y * w + x], z[n + y * w + x]) = (m(0) * bu + m(1) * bv, m(1) * bu + m(2) * bv);
                }
            }
        }
        z
    }

    #[test]
    fn banded_wavefront_is_whole_sweeps_bit_for_bit() {
        // Odd width (rows of unequal colour counts), tall enough for five bands at 3 iterations.
        let (w, h) = (13, 75);
        let c = random_model(w, h, 11);
        let v = random_field(2 * w * h, 4);
        for iterations in [1, 3] {
            for bands in 1..=5 {
                let mut rb = RedBlack::with_bands(&c, iterations, bands);
                let expected = whole_sweeps(&rb, &v);
                let mut got = v.clone();
                rb.apply(&mut got);
                let same = got.iter().zip(&expected).all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{iterations} iterations in {} bands differ from whole sweeps", rb.bands.len());
                // Applied twice, stale z from the first application must not leak into the second.
                let mut again = v.clone();
                rb.apply(&mut again);
                assert!(again.iter().zip(&got).all(|(a, b)| a.to_bits() == b.to_bits()), "a second application differs");
            }
            assert_eq!(RedBlack::with_bands(&c, iterations, 5).bands.len(), 5.min(h / (MIN_BAND_SWEEPS * (2 * iterations + 1))));
        }
    }

    #[test]
    fn red_black_beats_jacobi_as_an_inverse() {
        let (w, h) = (24, 16);
        let c = random_model(w, h, 9);
        let x = random_field(2 * w * h, 3);
        let resid = |p: &mut Preconditioner| {
            let mut px = x.clone();
            p.apply(&mut px);
            let mut apx = vec![0.0; x.len()];
            c.apply(&px, &mut apx);
            apx.iter().zip(&x).map(|(&a, &b)| (a - b) as f64 * (a - b) as f64).sum::<f64>().sqrt()
        };
        let (j, rb) = (resid(&mut Preconditioner::diagonal(&c)), resid(&mut Preconditioner::red_black(&c, 2)));
        println!("‖APx − x‖: Jacobi {j:.3e}, red-black (2) {rb:.3e}");
        assert!(rb < j, "red-black is not a better inverse than Jacobi");
    }
}
