//! Re-matching: one pass of dense inverse search (Kroeger, Timofte, Dai & Van Gool, ECCV 2016;
//! OpenCV's DIS) at half resolution, started from a solved flow, to bring back the large
//! displacements that a coarse-to-fine solver loses when its coarse levels blur a fast object
//! away (`RefineConfig::rematch` then refines the result again).
//!
//! 1. Every P×P patch of a grid of stride S in the half-resolution first frame starts from the
//!    given flow at its centre.
//! 2. Two raster sweeps, forward then backward. Each patch first tries the displacements of its
//!    two neighbours already visited (left and above, then right and below) and starts from
//!    whichever of the three costs least; then it descends ([`patch::Template::descend`]). A
//!    descent that ends more than a patch away from its start is not taken (OpenCV's rule).
//!    Propagation is what carries a fast object's displacement from the patches that found it
//!    to those that did not.
//!    A patch whose best start still matches poorly (its cost over half its own contrast: the
//!    flow it was given has lost its object) then tries random displacements around that start,
//!    as PatchMatch does (Barnes, Shechtman, Finkelstein & Goldman, SIGGRAPH 2009): a few at each
//!    radius, from a quarter of the level's longer side down to a pixel, each radius half the
//!    last. It takes one only where it matches well (under a tenth of its contrast) and clearly
//!    better than what it has (under a quarter of its cost). Such a patch seeds the propagation,
//!    which carries the displacement over its object: an object that moves further than a patch
//!    side, and that the start lost everywhere, can be found again.
//! 3. Densification: each pixel takes the mean of the displacements of the patches that cover
//!    it, weighted by 1/max(|I₂(x + uᵢ) − I₁(x)|, 1/255), so that a patch straddling a motion
//!    boundary speaks for the pixels it matches.

pub mod patch;

use crate::flow::Flow;
use crate::plane::Plane;
use crate::pyramid::{downsample, gradients};
use crate::warp;
use patch::{Template, PATCH};
use rayon::prelude::*;

/// Patch stride, in pixels of the half-resolution level (OpenCV's "medium": 3).
const STRIDE: usize = 3;

/// Descent iterations per patch and sweep (OpenCV's "medium": 25 over two sweeps).
const ITERATIONS: usize = 12;

/// The random search of the patches that match poorly (see the module's text).
#[derive(Clone, Copy, Debug)]
pub struct RandomSearch {
    /// Displacements tried at each radius (0: no random search).
    pub tries: usize,
    /// The first radius, a fraction of the level's longer side.
    pub radius: f32,
    /// A patch searches when its cost is over this fraction of its contrast.
    pub poor: f64,
    /// A displacement is taken when its cost is under this fraction of the patch's contrast...
    pub good: f64,
    /// ...and under this fraction of the best cost so far.
    pub margin: f64,
    /// Least RMS contrast per pixel of a patch that searches (intensities in [0, 1]): under it
    /// the costs are noise.
    pub least_contrast: f64,
}

impl RandomSearch {
    /// No random search: starts, propagation and descents alone.
    pub const NONE: RandomSearch = RandomSearch { tries: 0, ..RandomSearch::DEFAULT };

    /// The pass's setting (docs/findings.md, "Random search in the re-match's pass": 8 to 24
    /// tries, and three sets of draws, measured on every group; at `good` 0.15 or 0.2 Sintel's
    /// market_5 loses what its second solve finds).
    pub const DEFAULT: RandomSearch = RandomSearch { tries: 12, radius: 0.25, poor: 0.5, good: 0.1, margin: 0.25, least_contrast: 4.0 / 255.0 };

    /// The better of `best` (a displacement and its cost) and the random displacements around
    /// it, for `template` in `second`: the displacement. `patch` (the patch's index) and
    /// `forward` (the sweep) seed the draws, so that they do not depend on the order in which
    /// patches run.
    fn improve(&self, template: &Template, second: &Plane, mut best: ((f32, f32), f64), patch: usize, forward: bool) -> (f32, f32) {
        let contrast = template.contrast();
        let searches = self.tries > 0
            && template.textured()
            && contrast > (PATCH * PATCH) as f64 * self.least_contrast * self.least_contrast
            && best.1 > self.poor * contrast;
        if !searches {
            return best.0;
        }
        let unit = |bits: u64| (bits & 0xffff) as f32 / 32767.5 - 1.0;
        let mut radius = self.radius * second.width.max(second.height) as f32;
        let mut draw = (patch as u64) << 32 | (forward as u64) << 31;
        while radius >= 1.0 {
            for _ in 0..self.tries {
                draw = draw.wrapping_add(1);
                let z = mix(draw);
                let f = (best.0 .0 + unit(z) * radius, best.0 .1 + unit(z >> 16) * radius);
                let cost = template.cost(second, f.0, f.1);
                if cost < self.margin * best.1 && cost < self.good * contrast {
                    best = (f, cost);
                }
            }
            radius *= 0.5;
        }
        best.0
    }
}

/// SplitMix64's finaliser: a well-mixed 64-bit value of `x`.
fn mix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// Least weight denominator of the densification (one 8-bit grey level).
const MIN_DIFFERENCE: f32 = 1.0 / 255.0;

/// A pixel counts as moved by the pass (`moved_fraction`) when its flow changed by more than
/// this, the occlusion check's τ: an error the solver's basin does not correct by itself.
pub const MOVED_PX: f32 = 3.0;

/// Shortest frame side the pass takes (two patches at half resolution); smaller frames come back
/// unchanged.
pub const MIN_SIDE: usize = 4 * PATCH;

/// The flow `flow` (from `first` to `second`, all of one size) after one inverse-search pass at
/// half resolution, with the random search `random`, at full resolution.
pub fn rematch(first: &Plane, second: &Plane, flow: &Flow, random: &RandomSearch) -> Flow {
    if first.width.min(first.height) < MIN_SIDE {
        return flow.clone();
    }
    let (a, b) = rayon::join(|| downsample(first, 0.5), || downsample(second, 0.5));
    let start = flow.resized(a.width, a.height);
    search(&a, &b, &start, random).resized(first.width, first.height)
}

/// Fraction of the pixels whose flow differs between `a` and `b` (of one size) by more than
/// [`MOVED_PX`].
pub fn moved_fraction(a: &Flow, b: &Flow) -> f64 {
    let moved = (a.u().iter().zip(a.v()))
        .zip(b.u().iter().zip(b.v()))
        .filter(|&((au, av), (bu, bv))| (au - bu).powi(2) + (av - bv).powi(2) > MOVED_PX * MOVED_PX)
        .count();
    moved as f64 / a.u().len().max(1) as f64
}

/// Patch origins along a side of `n` pixels: every STRIDE, and one flush with the far edge, so
/// that every pixel is covered.
fn origins(n: usize) -> Vec<usize> {
    let last = n - PATCH;
    let mut o: Vec<usize> = (0..=last).step_by(STRIDE).collect();
    if *o.last().expect("n >= PATCH") != last {
        o.push(last);
    }
    o
}

/// One patch of the grid: its template and its displacement.
struct Cell {
    template: Template,
    flow: (f32, f32),
}

/// The pass on one level: search every patch from `init`, then densify.
fn search(first: &Plane, second: &Plane, init: &Flow, random: &RandomSearch) -> Flow {
    let (gx, gy) = gradients(first);
    let (xs, ys) = (origins(first.width), origins(first.height));
    let (rows, cols, w) = (ys.len(), xs.len(), first.width);
    let half = PATCH / 2;
    let mut grid: Vec<Cell> = ys
        .par_iter()
        .flat_map_iter(|&y0| {
            let (gx, gy) = (&gx, &gy);
            xs.iter().map(move |&x0| {
                let c = (y0 + half) * w + x0 + half;
                Cell { template: Template::new(first, gx, gy, x0, y0), flow: (init.u()[c], init.v()[c]) }
            })
        })
        .collect();
    for forward in [true, false] {
        let d: isize = if forward { 1 } else { -1 };
        // Cell (r, c) reads only the two neighbours this sweep has visited, (r, c − d) and
        // (r − d, c), both on the anti-diagonal r + c − d. So the cells of one anti-diagonal
        // are independent and run in parallel, in the sweep's order of diagonals: each cell sees
        // the inputs a raster sweep would give it, and the result is the raster sweep's, bit for
        // bit, without the one core that sweep kept busy.
        let diagonals = rows + cols - 1;
        for step in 0..diagonals {
            let t = if forward { step } else { diagonals - 1 - step };
            // The grid rows that diagonal t crosses; row r's cell there is r·cols + t − r.
            let on = t.saturating_sub(cols - 1)..=t.min(rows - 1);
            let flows: Vec<(f32, f32)> = on
                .clone()
                .into_par_iter()
                .map(|r| {
                    let k = r * cols + t - r;
                    let (r, c) = (r as isize, (t - r) as isize);
                    let neighbours = [(r, c - d), (r - d, c)].map(|(r, c)| (r >= 0 && r < rows as isize && c >= 0 && c < cols as isize).then(|| grid[r as usize * cols + c as usize].flow));
                    let cell = &grid[k];
                    let mut best = (cell.flow, cell.template.cost(second, cell.flow.0, cell.flow.1));
                    for f in neighbours.into_iter().flatten() {
                        let cost = cell.template.cost(second, f.0, f.1);
                        if cost < best.1 {
                            best = (f, cost);
                        }
                    }
                    let start = random.improve(&cell.template, second, best, k, forward);
                    let end = cell.template.descend(second, start, ITERATIONS);
                    let moved = ((end.0 - start.0).powi(2) + (end.1 - start.1).powi(2)).sqrt();
                    if moved <= PATCH as f32 { end } else { start }
                })
                .collect();
            for (r, f) in on.zip(flows) {
                grid[r * cols + t - r].flow = f;
            }
        }
    }
    densify(first, second, &grid, &xs, &ys)
}

/// The dense flow: per pixel, the photometrically weighted mean of the covering patches'
/// displacements.
fn densify(first: &Plane, second: &Plane, grid: &[Cell], xs: &[usize], ys: &[usize]) -> Flow {
    let (w, h) = (first.width, first.height);
    let mut out = Flow::zeros(w, h);
    let (ou, ov) = out.planes_mut();
    ou.par_chunks_mut(w).zip(ov.par_chunks_mut(w)).enumerate().for_each(|(y, (ru, rv))| {
        let mut acc = vec![(0.0f64, 0.0f64, 0.0f64); w];
        for (j, _) in ys.iter().enumerate().filter(|(_, &y0)| y0 <= y && y < y0 + PATCH) {
            for (i, &x0) in xs.iter().enumerate() {
                let (u, v) = grid[j * xs.len() + i].flow;
                for (x, a) in acc.iter_mut().enumerate().skip(x0).take(PATCH) {
                    let d = warp::sample(second, x as f32 + u, y as f32 + v).value - first.data[y * w + x];
                    let weight = 1.0 / d.abs().max(MIN_DIFFERENCE) as f64;
                    a.0 += weight * u as f64;
                    a.1 += weight * v as f64;
                    a.2 += weight;
                }
            }
        }
        for ((a, u), v) in acc.iter().zip(ru.iter_mut()).zip(rv.iter_mut()) {
            (*u, *v) = ((a.0 / a.2) as f32, (a.1 / a.2) as f32);
        }
    });
    debug_assert!(h > 0);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A band-limited texture with coarse and fine detail, sampled at (x, y).
    fn texture(x: f32, y: f32) -> f32 {
        let mut v = 0.5 + 0.1 * (0.011 * x + 0.3).sin() * (0.013 * y).cos();
        for k in 0..12 {
            let (fx, fy, ph) = (0.05 + 0.031 * k as f32, 0.04 + 0.027 * ((k * 7) % 12) as f32, 0.7 * k as f32);
            v += 0.04 * (fx * x + fy * y + ph).sin() * if k % 2 == 0 { 1.0 } else { -1.0 };
        }
        v
    }

    /// Whether (x, y) lies in the square of the moving-square scenes.
    fn inside(x: f32, y: f32) -> bool {
        (60.0..120.0).contains(&x) && (34.0..94.0).contains(&y)
    }

    /// A 192×128 pair: the square carries its own texture, shifted by `du` px to the right; the
    /// background stays.
    fn moving_square(du: f32) -> (Plane, Plane) {
        let (w, h) = (192usize, 128usize);
        let frame = |shift: f32| {
            Plane::from_vec(w, h, (0..w * h).map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                if inside(x - shift, y) { texture(x - shift + 500.0, y + 300.0) } else { texture(x, y) }
            }).collect())
        };
        (frame(0.0), frame(du))
    }

    /// The shares of the square's core and of the background (away from the square's edges and
    /// from the strip it covers) whose flow in `f` is within 1 px of the truth.
    fn within_1px(f: &Flow, du: f32) -> (f64, f64) {
        let (mut core, mut background) = (Vec::new(), Vec::new());
        for i in 0..f.pixels() {
            let (x, y) = ((i % f.width) as f32, (i / f.width) as f32);
            let e = ((f.u()[i] - if inside(x, y) { du } else { 0.0 }).powi(2) + f.v()[i].powi(2)).sqrt();
            let near = |r: f32| [(-r, 0.0), (r, 0.0), (0.0, -r), (0.0, r), (-du - r, 0.0)].iter().any(|&(dx, dy)| inside(x + dx, y + dy));
            if (-6..=6).step_by(6).all(|d| inside(x + d as f32, y + d as f32)) {
                core.push(e);
            } else if !inside(x, y) && !near(6.0) {
                background.push(e);
            }
        }
        let within = |v: &[f32]| v.iter().filter(|&&e| e < 1.0).count() as f64 / v.len() as f64;
        (within(&core), within(&background))
    }

    /// A square moving 21 px over a still background, started from a flow that has lost it (zero
    /// everywhere but a seed of the true motion on a ninth of the square, as a solver leaves a
    /// fast object): propagation alone (no random search) spreads the seed over most of the
    /// square and keeps nearly all the background still, within 1 px (the basin of the solver
    /// that refines the result). The random search keeps the square, and costs some of the
    /// background beside it: patches that straddle the square's edges, or that it covers, match
    /// poorly at every displacement, and this texture's few sines give them false matches under
    /// a tenth of their contrast (91.5 % of the background within 1 px, against 95.3 % without).
    #[test]
    fn propagation_brings_back_a_fast_object_from_a_seed() {
        let du = 21.0f32;
        let (a, b) = moving_square(du);
        let mut start = Flow::zeros(a.width, a.height);
        for i in 0..start.pixels() {
            let (x, y) = ((i % a.width) as f32, (i / a.width) as f32);
            if (64.0..84.0).contains(&x) && (40.0..60.0).contains(&y) {
                start.data[i] = du;
            }
        }
        let (c, b0) = within_1px(&rematch(&a, &b, &start, &RandomSearch::NONE), du);
        let (cs, bs) = within_1px(&rematch(&a, &b, &start, &RandomSearch::DEFAULT), du);
        println!("square moving {du} px from a seed on a ninth of it: {:.1} % of its core and {:.1} % of the background within 1 px; with the random search {:.1} % and {:.1} %", 100.0 * c, 100.0 * b0, 100.0 * cs, 100.0 * bs);
        // From a ninth of the square to most of it, and the background kept.
        assert!(c > 0.5, "{c}");
        assert!(b0 > 0.95, "{b0}");
        assert!(cs > 0.5, "{cs}");
        assert!(bs > 0.9, "{bs}");
    }

    /// The same square moving 31 px, started from zero everywhere (a solver that lost it
    /// everywhere, no seed left): the descents alone cannot reach a displacement of twice a
    /// patch side, and the pass without its random search leaves the square where it was; with
    /// it, poorly matched patches of the square find the motion, propagation carries it over
    /// the rest, and the background stays still.
    #[test]
    fn random_search_finds_a_fast_object_without_a_seed() {
        let du = 31.0f32;
        let (a, b) = moving_square(du);
        let start = Flow::zeros(a.width, a.height);
        let (c0, b0) = within_1px(&rematch(&a, &b, &start, &RandomSearch::NONE), du);
        let (c1, b1) = within_1px(&rematch(&a, &b, &start, &RandomSearch::DEFAULT), du);
        println!("square moving {du} px from zero: core within 1 px {:.1} % without the random search, {:.1} % with it; background {:.1} % and {:.1} %", 100.0 * c0, 100.0 * c1, 100.0 * b0, 100.0 * b1);
        assert!(c0 < 0.05, "{c0}");
        assert!(c1 > 0.5, "{c1}");
        assert!(b1 > 0.95, "{b1}");
    }

    /// The draws are seeded by the patch and the sweep: the pass gives the same bytes on one
    /// thread as on several.
    #[test]
    fn the_random_search_does_not_depend_on_the_threads() {
        let (w, h) = (160usize, 96usize);
        let a = Plane::from_vec(w, h, (0..w * h).map(|i| texture((i % w) as f32, (i / w) as f32)).collect());
        let b = Plane::from_vec(w, h, (0..w * h).map(|i| texture((i % w) as f32 - 27.0, (i / w) as f32 + 5.0)).collect());
        let start = Flow::zeros(w, h);
        let on = |threads: usize| rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| rematch(&a, &b, &start, &RandomSearch::DEFAULT));
        let (one, three) = (on(1), on(3));
        assert!(one.data.iter().zip(&three.data).all(|(p, q)| p.to_bits() == q.to_bits()));
        // The search did act: the start was zero, the shift is 27 px.
        assert!(moved_fraction(&start, &one) > 0.5, "{}", moved_fraction(&start, &one));
    }

    /// Frames under MIN_SIDE come back unchanged.
    #[test]
    fn small_frames_come_back_unchanged() {
        let a = Plane::zeros(24, 40);
        let f = Flow::constant(24, 40, 1.5, -0.5);
        assert_eq!(rematch(&a, &a, &f, &RandomSearch::DEFAULT).data, f.data);
    }
}
