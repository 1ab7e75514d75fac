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

/// Least weight denominator of the densification (one 8-bit grey level).
const MIN_DIFFERENCE: f32 = 1.0 / 255.0;

/// A pixel counts as moved by the pass (`moved_fraction`) when its flow changed by more than
/// this, the occlusion check's τ: an error the solver's basin does not correct by itself.
pub const MOVED_PX: f32 = 3.0;

/// Shortest frame side the pass takes (two patches at half resolution); smaller frames come back
/// unchanged.
pub const MIN_SIDE: usize = 4 * PATCH;

/// The flow `flow` (from `first` to `second`, all of one size) after one inverse-search pass at
/// half resolution, at full resolution.
pub fn rematch(first: &Plane, second: &Plane, flow: &Flow) -> Flow {
    if first.width.min(first.height) < MIN_SIDE {
        return flow.clone();
    }
    let (a, b) = rayon::join(|| downsample(first, 0.5), || downsample(second, 0.5));
    let start = flow.resized(a.width, a.height);
    search(&a, &b, &start).resized(first.width, first.height)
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
fn search(first: &Plane, second: &Plane, init: &Flow) -> Flow {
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
                    let start = best.0;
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

    /// A square moving 21 px over a still background, started from a flow that has lost it (zero
    /// everywhere but a seed of the true motion on a ninth of the square, as a solver leaves a
    /// fast object): the pass spreads the seed over most of the square and keeps nearly all the
    /// background still, within 1 px (the basin of the solver that refines the result).
    #[test]
    fn propagation_brings_back_a_fast_object_from_a_seed() {
        let (w, h, du) = (192usize, 128usize, 21.0f32);
        let inside = |x: f32, y: f32| (60.0..120.0).contains(&x) && (34.0..94.0).contains(&y);
        // The square carries its own texture, shifted with it; the background stays.
        let frame = |shift: f32| {
            Plane::from_vec(w, h, (0..w * h).map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                if inside(x - shift, y) { texture(x - shift + 500.0, y + 300.0) } else { texture(x, y) }
            }).collect())
        };
        let (a, b) = (frame(0.0), frame(du));
        let mut start = Flow::zeros(w, h);
        let n = w * h;
        for i in 0..n {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            if (64.0..84.0).contains(&x) && (40.0..60.0).contains(&y) {
                start.data[i] = du;
            }
        }
        let f = rematch(&a, &b, &start);
        // Errors on the square's core and on the background away from its edges and from the
        // strip it uncovers.
        let (mut core, mut background) = (Vec::new(), Vec::new());
        for i in 0..n {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            let e = ((f.u()[i] - if inside(x, y) { du } else { 0.0 }).powi(2) + f.v()[i].powi(2)).sqrt();
            let near = |r: f32| [(-r, 0.0), (r, 0.0), (0.0, -r), (0.0, r), (-du - r, 0.0)].iter().any(|&(dx, dy)| inside(x + dx, y + dy));
            if (-6..=6).step_by(6).all(|d| inside(x + d as f32, y + d as f32)) {
                core.push(e);
            } else if !inside(x, y) && !near(6.0) {
                background.push(e);
            }
        }
        let within = |v: &[f32]| v.iter().filter(|&&e| e < 1.0).count() as f64 / v.len() as f64;
        let (c, b) = (within(&core), within(&background));
        println!("square moving {du} px from a seed on a ninth of it: {:.1} % of its core and {:.1} % of the background within 1 px", 100.0 * c, 100.0 * b);
        // From a ninth of the square to most of it, and the background kept.
        assert!(c > 0.5, "{c}");
        assert!(b > 0.95, "{b}");
    }

    /// Frames under MIN_SIDE come back unchanged.
    #[test]
    fn small_frames_come_back_unchanged() {
        let a = Plane::zeros(24, 40);
        let f = Flow::constant(24, 40, 1.5, -0.5);
        assert_eq!(rematch(&a, &a, &f).data, f.data);
    }
}
